"""Cell-bounded synthesis on the two contact systems, and SDP2* against the no-contact LQR.

A thin script over :mod:`pwaqr_drake.experiments.contact_walls` (see its docstring for what
is measured): every cell-bounded method from a fixed x0, SDP2* from seeded initial states,
and SDP2* against the LQR of the free mode for ``Q = I`` and for the contact cost
``Q_wall = 100 Q``.

Usage::

    python3 benchmarks/contact_walls.py --quick     # 20 initial states per system
    python3 benchmarks/contact_walls.py             # 100 initial states per system

Writes ``benchmarks/results/contact_walls[_quick].json`` (``--out``) and prints Markdown tables.
"""

import argparse
import platform
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from pwaqr_drake.experiments import contact_walls as experiment
from pwaqr_drake.experiments import write_json
from pwaqr_drake.experiments.contract import Size

RESULTS = Path(__file__).resolve().parent / "results"


def _number(value, digits=3):
    return "-" if value is None else f"{value:.{digits}g}"


def _spread(spread):
    return " / ".join(_number(value) for value in (spread.min, spread.median, spread.max))


def format_tables(results):
    """The three Markdown tables of the printed report."""
    lines = ["| system | method | success | worst pair margin | worst sample | lambda (1,0,0) "
             "| lambda (1,1,0) | t | build s | solve s | bound x0 | cost x0 |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for result in results:
        for row in result.methods:
            lambdas = {(i, j, p): value for i, j, p, value in row.multipliers}
            lines.append(
                f"| {result.system} | {row.method} | {row.success} "
                f"| {_number(row.worst_pair_margin)} | {_number(row.worst_sample)} "
                f"| {_number(lambdas.get((1, 0, 0)), 4)} | {_number(lambdas.get((1, 1, 0)), 4)} "
                f"| {_number(row.margin_t)} | {row.build_time:.4f} | {row.solve_time:.4f} "
                f"| {_number(row.bound, 5)} | {_number(row.cost, 5)} |")
    lines += ["", "| system | SDP2* runs | converged | hit the wall "
              "| cost / bound (min / median / max) |", "|---|---|---|---|---|"]
    for result in results:
        samples = result.samples
        if samples is not None:
            lines.append(f"| {result.system} | {samples.count} | {samples.converged} "
                         f"| {samples.hits_wall} | {_spread(samples.cost_over_bound)} |")
    lines += ["", "| system | cost | wall hits (SDP2* / LQR / either) | failures (SDP2* / LQR) "
              "| SDP2* cheaper | SDP2*/LQR on hits (min / median / max) |",
              "|---|---|---|---|---|---|"]
    for result in results:
        for row in result.lqr:
            if not row.success:
                lines.append(f"| {result.system} | {row.cost} | SDP2* failed: {row.message} "
                             "| | | |")
                continue
            lines.append(
                f"| {result.system} | {row.cost} | {row.hits_sdp2} / {row.hits_lqr} / "
                f"{row.hits_either} | {row.failures_sdp2} / {row.failures_lqr} "
                f"| {row.sdp2_wins} of {row.hits_either} | {_spread(row.ratio_on_hits)} |")
    return "\n".join(lines)


def main(argv=None):
    counts = experiment.SAMPLE_COUNT
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"{counts['quick']} initial states per system instead of "
                             f"{counts['full']}")
    parser.add_argument("--out", type=Path, default=None, help="JSON file to write")
    args = parser.parse_args(argv)
    out = args.out or RESULTS / ("contact_walls_quick.json" if args.quick else "contact_walls.json")
    start = time.perf_counter()
    results = experiment.run(None, Size.QUICK if args.quick else Size.FULL).systems
    wall_time = time.perf_counter() - start
    config = {"quick": args.quick, "steps": experiment.STEPS, "converged": experiment.CONVERGED,
              "sample_fraction": experiment.SAMPLE_FRACTION,
              "sample_seed": experiment.SAMPLE_SEED,
              "sample_count": counts["quick" if args.quick else "full"],
              "contact_weight": experiment.CONTACT_WEIGHT, "wall_time": wall_time}
    environment = {"python": platform.python_version(), "platform": platform.platform(),
                   "drake": version("drake"), "numpy": np.__version__}
    write_json(out, {"config": config, "environment": environment, "systems": results})
    print(format_tables(results))
    print(f"\n{wall_time:.1f} s; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
