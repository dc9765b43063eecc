"""PWA controllers with full-form V (Section IV) against SDP2* on the contact-wall systems.

A thin script over :mod:`pwaqr_drake.experiments.pwa_controller` (see its docstring): SDP2*,
the PL-BMI alternation and the full PWA alternation on the same seeded initial states, and
the printed (29) once per system to record that it is infeasible.

Usage::

    python3 benchmarks/pwa_vs_pl.py            # 400 states per system
    python3 benchmarks/pwa_vs_pl.py --quick    # 50 states (also with PWAQR_QUICK=1)

Writes ``results/pwa_vs_pl.json`` (``pwa_vs_pl_quick.json`` in quick mode) and prints a table.
"""

import argparse
import os
from pathlib import Path

from pwaqr_drake.experiments import pwa_controller as experiment
from pwaqr_drake.experiments import to_json, write_json
from pwaqr_drake.experiments.contract import Size

RESULTS = Path(__file__).resolve().parent / "results"


def pwa_details(result):
    """``q``, ``r``, ``b`` and the cell minima of V of a certified PWA synthesis."""
    full = result.pwa_result
    if full is None or not full.success:
        return None
    return {"q": full.q, "r": full.r, "b": full.b,
            "cell_minima": {str(k): v for k, v in full.certificate.cell_minima.items()}}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=None, help="JSON file to write")
    args = parser.parse_args(argv)
    quick = args.quick or os.environ.get("PWAQR_QUICK") == "1"
    results = experiment.run(None, Size.QUICK if quick else Size.FULL).systems
    out = args.out or RESULTS / ("pwa_vs_pl_quick.json" if quick else "pwa_vs_pl.json")
    write_json(out, {
        "config": {"states": experiment.STATE_COUNT["quick" if quick else "full"],
                   "steps": experiment.STEPS, "seed": experiment.SAMPLE_SEED,
                   "box": experiment.SAMPLE_FRACTION},
        "systems": [{**to_json(result), "pwa_details": to_json(pwa_details(result))}
                    for result in results]})
    print(f"{'system':15s} {'controller':10s} {'cost':>11s} {'bound':>11s} {'wall cost':>10s} "
          f"{'wall bound':>10s} {'K-steps':>7s} {'time s':>7s}")
    for result in results:
        for record in result.controllers:
            if record.evaluation is None:
                print(f"{result.system:15s} {record.name:10s} failed: {record.message}")
                continue
            e = record.evaluation
            print(f"{result.system:15s} {record.name:10s} {e.cost:11.2f} {e.bound:11.2f} "
                  f"{e.wall_cost:10.2f} {e.wall_bound:10.2f} {record.k_steps:>7} "
                  f"{record.seconds:7.2f}")
        print(f"{result.system:15s} printed (29): {result.printed_29_message}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
