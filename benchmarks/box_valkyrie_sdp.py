"""SDP2* build and solve times of the box Valkyrie (16 pairs) per solver.

Run ``python3 benchmarks/box_valkyrie_sdp.py [--full]``. Each case is
:func:`pwaqr_drake.experiments.box_valkyrie.synthesize` (SDP2* on (19)/(20) with the
penetration slabs, which ``synthesize_pl`` splits exactly into an x and a z problem,
``synthesis.decoupled_groups``): one pass (``refine=False``) per solver, and the whole
``synthesize_pl`` (scale retries, recentred pass, gain refinement, certificate) with Clarabel.
The default runs Clarabel; ``--full`` adds SCS and CSDP (minutes). Writes
``benchmarks/results/box_valkyrie_sdp.json``.
"""

import argparse
import time
from pathlib import Path

from pwaqr_drake.experiments import box_valkyrie as experiment
from pwaqr_drake.experiments import write_json
from pwaqr_drake.synthesis import decoupled_groups
from pwaqr_drake.systems import box_valkyrie as bv


def case(label, params, solver, refine):
    """One call of ``synthesize``: its times, status and total wall time."""
    start = time.perf_counter()
    result = experiment.synthesize(params, solver=solver, refine=refine)
    return {"case": label, "solver": solver, "success": result.success,
            "build_time": result.report.build_time, "solve_time": result.report.solve_time,
            "total_time": time.perf_counter() - start, "status": result.report.status,
            "message": result.message}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="also SCS and CSDP (minutes)")
    parser.add_argument("--out", type=Path, default=None, help="JSON file to write")
    args = parser.parse_args(argv)
    params = bv.BoxValkyrieParameters()
    pwa = bv.make_system(params)
    Q, R = pwa.per_mode_costs(*bv.cost_matrices(params))
    names = bv.state_names()
    groups = [[names[i] for i in states]
              for states, _ in decoupled_groups(pwa, Q, R, None, bv.penetration_slabs(pwa))]
    solvers = ["clarabel", "scs", "csdp"] if args.full else ["clarabel"]
    rows = [case("one pass (refine=False)", params, solver, False) for solver in solvers]
    rows.append(case("synthesize_pl (scale retries, recentred pass, certificate)", params,
                     "clarabel", True))
    out = args.out or Path(__file__).resolve().parent / "results" / "box_valkyrie_sdp.json"
    write_json(out, {"groups": groups, "cases": rows})
    print("state groups:", groups)
    for row in rows:
        print(row)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
