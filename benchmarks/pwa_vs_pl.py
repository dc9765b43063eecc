"""PWA controllers with full-form V (Section IV) against SDP2* on the contact-wall systems.

For each system, three certified controllers are compared on the same seeded initial states
(uniform in 60% of the domain box):

* ``SDP2*``: the PL controller of (23) on (19)/(20) (:func:`pwaqr_drake.synthesize_pl`), the
  start of the alternation;
* ``PL-BMI``: the alternation of :func:`pwaqr_drake.bmi.synthesize_pwa` with ``affine=False``
  (``q = r = b = 0``): the same P-space cell terms and objective, a PL controller;
* ``PWA``: the full alternation (``u = K_i x + b_i``, ``V = x'P x + 2 q'x + r``).

Recorded per controller: the summed closed-loop cost (12) over the runs that stayed in the
domain, the summed certified bound (``V(x0)``), the same two sums over the runs that hit
the wall (visit mode 1), whether every run converged and stayed within its bound; for the
alternations also the objective and time per step. The printed (29) (``cell_bounds=False``)
is run once per system to record that it is infeasible. The box Valkyrie is included only
if ``pwaqr_drake.systems.box_valkyrie`` exists.

Usage::

    python3 benchmarks/pwa_vs_pl.py            # 400 states per system
    python3 benchmarks/pwa_vs_pl.py --quick    # 50 states (also with PWAQR_QUICK=1)

Writes ``results/pwa_vs_pl.json`` (``pwa_vs_pl_quick.json`` in quick mode) and prints a table.
"""

import argparse
import dataclasses
import importlib
import json
import os
import time
from pathlib import Path

import numpy as np

from pwaqr_drake import synthesize_pl
from pwaqr_drake.bmi import synthesize_pwa
from pwaqr_drake.evaluation import initial_states_in_box, run_closed_loop

RESULTS = Path(__file__).resolve().parent / "results"
SYSTEMS = ("spring_wall", "pendulum_wall", "box_valkyrie")


def evaluate(pwa, module, law, bound, states, steps):
    runs = run_closed_loop(pwa, law, states, steps, module.Q, module.R)
    bounds = np.array([bound(x0) for x0 in states])
    stayed = np.isfinite(runs.costs)
    hits = runs.visiting(1) & stayed
    return {
        "cost": float(runs.costs[stayed].sum()), "bound": float(bounds[stayed].sum()),
        "wall_cost": float(runs.costs[hits].sum()), "wall_bound": float(bounds[hits].sum()),
        "runs": int(len(states)), "stayed": int(stayed.sum()), "wall_hits": int(hits.sum()),
        "all_converged": bool(np.all(runs.converged(1e-6)[stayed])),
        "all_within_bound": bool(np.all(runs.costs[stayed] <= bounds[stayed] * (1 + 1e-9))),
    }


def alternation_record(result):
    return {"success": result.success, "message": result.message,
            "solve_time": result.solve_time,
            "k_steps": sum(1 for e in result.iterations if e.step == "K"),
            "iterations": [dataclasses.asdict(e) for e in result.iterations]}


def run_system(name, count, steps):
    try:
        module = importlib.import_module(f"pwaqr_drake.systems.{name}")
    except ModuleNotFoundError:
        return {"skipped": f"pwaqr_drake.systems.{name} does not exist"}
    pwa = module.make_system()
    began = time.perf_counter()
    start = synthesize_pl(pwa, module.Q, module.R, method="SDP2*")
    start_time = time.perf_counter() - began
    if not start.success:
        return {"skipped": f"SDP2* failed: {start.message}"}
    pwa_result = synthesize_pwa(pwa, module.Q, module.R, start=start)
    pl_result = synthesize_pwa(pwa, module.Q, module.R, start=start, affine=False)
    printed = synthesize_pwa(pwa, module.Q, module.R, start=start, cell_bounds=False)
    half = len(pwa.domain.b()) // 2
    states = initial_states_in_box(-0.6 * pwa.domain.b()[half:], 0.6 * pwa.domain.b()[:half],
                                   count, seed=3)
    record = {"sdp2_star": {"time": start_time, **evaluate(pwa, module, start.controller,
                                                           start.cost_bound, states, steps)},
              "printed_29": {"success": printed.success, "message": printed.message}}
    for key, result in (("pl_bmi", pl_result), ("pwa", pwa_result)):
        record[key] = alternation_record(result)
        if result.success:
            record[key].update(evaluate(pwa, module, result.controller, result.cost_bound,
                                        states, steps))
    if pwa_result.success:
        record["pwa"].update(q=[v.tolist() for v in pwa_result.q], r=list(pwa_result.r),
                             b=[v.tolist() for v in pwa_result.b],
                             cell_minima={str(k): v for k, v in
                                          pwa_result.certificate.cell_minima.items()})
    return record


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    quick = args.quick or os.environ.get("PWAQR_QUICK") == "1"
    count = 50 if quick else 400
    results = {"config": {"states": count, "steps": args.steps, "seed": 3, "box": 0.6}}
    for name in SYSTEMS:
        results[name] = run_system(name, count, args.steps)
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / ("pwa_vs_pl_quick.json" if quick else "pwa_vs_pl.json")
    out.write_text(json.dumps(results, indent=2))
    print(f"{'system':15s} {'controller':10s} {'cost':>11s} {'bound':>11s} {'wall cost':>10s} "
          f"{'wall bound':>10s} {'K-steps':>7s} {'time s':>7s}")
    for name in SYSTEMS:
        record = results[name]
        if "skipped" in record:
            print(f"{name:15s} skipped: {record['skipped']}")
            continue
        for key in ("sdp2_star", "pl_bmi", "pwa"):
            row = record[key]
            if "cost" not in row:
                print(f"{name:15s} {key:10s} failed: {row['message']}")
                continue
            print(f"{name:15s} {key:10s} {row['cost']:11.2f} {row['bound']:11.2f} "
                  f"{row['wall_cost']:10.2f} {row['wall_bound']:10.2f} "
                  f"{row.get('k_steps', '-'):>7} "
                  f"{row.get('solve_time', row.get('time', 0.0)):7.2f}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
