"""SDP2* synthesis time of the box Valkyrie (12 states, 8 inputs, 16 pairs) per solver.

Run ``python3 benchmarks/box_valkyrie_sdp.py [--full]``. SDP2* on (19)/(20) with the
penetration slabs, three ways:

* ``decoupled``: as :func:`pwaqr_drake.experiments.box_valkyrie.synthesize` does it, with the
  exact split into an x and a z problem (``synthesis.decoupled_groups``);
* ``whole``: the same SDP with one block per pair over all states (``decouple=False``);
* ``hidden``: the model in dense random coordinates ``x = S z``
  (:func:`pwaqr_drake.testing.change_coordinates`), where no structure is visible, as a
  user's model of a robot would be.

Each is run as ``synthesize_pl`` as a user calls it, per solver (Clarabel's PyPI build by
default; ``--full`` adds Drake's bundled Clarabel, minutes), and ``decoupled`` also as one
pass (``refine=False``). Writes ``benchmarks/results/box_valkyrie_sdp.json``.
"""

import argparse
import time
from pathlib import Path

from pwaqr_drake import synthesize_pl
from pwaqr_drake.experiments import write_json
from pwaqr_drake.synthesis.coordinates import decoupled_groups
from pwaqr_drake.systems import box_valkyrie as bv
from pwaqr_drake.testing import change_coordinates, hiding_transform


def case(label, problem, solver, refine=True, decouple=True):
    """One ``synthesize_pl`` call: its times, passes, status and total wall time."""
    pwa, Q, R, slabs = problem
    start = time.perf_counter()
    result = synthesize_pl(pwa, Q, R, method="SDP2*", slabs=slabs, solver=solver,
                           refine=refine, decouple=decouple)
    return {"case": label, "solver": solver, "refine": refine, "success": result.success,
            "total_time": time.perf_counter() - start,
            "build_time": result.report.build_time, "solve_time": result.report.solve_time,
            "passes": [{"kind": p.kind, "status": p.status, "iterations": p.iterations,
                        "solve_time": p.solve_time} for p in result.report.passes],
            "message": result.message}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="also Drake's Clarabel (minutes)")
    parser.add_argument("--out", type=Path, default=None, help="JSON file to write")
    args = parser.parse_args(argv)
    params = bv.BoxValkyrieParameters()
    pwa = bv.make_system(params)
    Q, R = pwa.per_mode_costs(*bv.cost_matrices(params))
    slabs = bv.penetration_slabs(pwa)
    names = bv.state_names()
    groups = [[names[i] for i in states] for states, _ in decoupled_groups(pwa, Q, R, None, slabs)]
    original = (pwa, Q, R, slabs)
    hidden = change_coordinates(pwa, hiding_transform(pwa.num_states), Q, R, slabs)
    rows = []
    for solver in (["clarabel", "drake-clarabel"] if args.full else ["clarabel"]):
        rows += [case("decoupled", original, solver),
                 case("decoupled, one pass", original, solver, refine=False),
                 case("whole", original, solver, decouple=False),
                 case("hidden", hidden, solver)]
        for row in rows[-4:]:
            print(f"{row['solver']:14s} {row['case']:20s} {row['total_time']:7.2f} s "
                  f"passes {[(p['kind'], p['iterations']) for p in row['passes']]} "
                  f"certified={row['success']}", flush=True)
    out = args.out or Path(__file__).resolve().parent / "results" / "box_valkyrie_sdp.json"
    write_json(out, {"groups": groups, "cases": rows})
    print("state groups:", groups)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
