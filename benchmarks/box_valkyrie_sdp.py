"""SDP2* build and solve times of the box Valkyrie (16 pairs) per solver and formulation.

Run ``python3 benchmarks/box_valkyrie_sdp.py [--full]``. Each case is one solve pass of
``synthesis._Formulation`` (first scale, no recentring) so that the formulations compare
like for like; the default runs Clarabel on the split (x/z) formulation and the whole
``synthesize_pl``; ``--full`` adds the unsplit formulation and SCS/CSDP (minutes). Writes
``benchmarks/results/box_valkyrie_sdp.json``.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

from pwaqr_drake.solvers import make_options, make_solver
from pwaqr_drake.synthesis import _Formulation, decoupled_groups
from pwaqr_drake.systems import box_valkyrie as bv


def one_pass(pwa, Q, R, slabs, groups, solver):
    start = time.perf_counter()
    formulation = _Formulation(pwa, Q, R, "SDP2*", None, pwa.all_transitions(), slabs,
                               [np.eye(pwa.num_states)] * pwa.num_modes, groups)
    build = time.perf_counter() - start
    name, instance = make_solver(solver)
    result, solve = formulation.solve(instance, make_options(name, instance))
    return {"solver": solver, "groups": len(groups), "build_time": build, "solve_time": solve,
            "status": str(result.get_solution_result())}


def main(full):
    params = bv.BoxValkyrieParameters()
    pwa = bv.make_system(params)
    Q, R = pwa.per_mode_costs(*bv.cost_matrices(params))
    slabs = bv.penetration_slabs(pwa)
    split = decoupled_groups(pwa, Q, R, None, slabs)
    whole = [(np.arange(pwa.num_states), np.arange(pwa.num_inputs))]
    cases = [("split", split, "clarabel")]
    if full:
        cases += [("whole", whole, "clarabel"), ("split", split, "scs"), ("split", split, "csdp")]
    rows = [dict(formulation=label, **one_pass(pwa, Q, R, slabs, groups, solver))
            for label, groups, solver in cases]
    start = time.perf_counter()
    result = bv.synthesize(params)
    rows.append({"formulation": "synthesize_pl (split, scale retries, recentred pass, "
                                "certificate)", "solver": "clarabel",
                 "build_time": result.report.build_time, "solve_time": result.report.solve_time,
                 "total_time": time.perf_counter() - start, "status": result.message})
    out = Path(__file__).resolve().parent / "results" / "box_valkyrie_sdp.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    for row in rows:
        print(row)


if __name__ == "__main__":
    main("--full" in sys.argv)
