"""Cell-bounded synthesis on the two contact systems, and SDP2* against the no-contact LQR.

For the spring wall and the pendulum-and-wall systems (``pwaqr_drake.systems``) this script
measures:

* ``methods``: every cell-bounded method (SDP1*-SDP4*, eqs. (21), (23)-(25) on (19)/(20),
  and ``"stabilize"``, (10)/(11)): success, the certificate's worst pair margin and worst
  sampled margin, the P-space S-procedure multipliers ``lambda`` of (9), the stabilize
  margin ``t``, build and solve times, and from the fixed ``x0`` of
  ``tests/test_contact_walls.py`` the bound (14) and the realized cost (12);
* ``sdp2_samples``: SDP2* from seeded initial states uniform in 0.6 x the domain box:
  convergence count, realized cost / bound (14), number of runs that hit the wall;
* ``lqr``: SDP2* against the DARE gain of the free mode 0 applied in every cell (the
  controller that ignores contact), on the same initial states, for the cost of the system
  module (``Q = I``) and for the contact cost ``Q_wall = 100 Q`` on the wall cell. The cost
  ratio SDP2* / LQR is taken over the runs in which either controller hits the wall; a run
  that leaves the domain or does not converge counts as a failure with infinite cost.

Usage::

    python3 benchmarks/contact_walls.py --quick     # 20 initial states per system
    python3 benchmarks/contact_walls.py             # 100 initial states per system

Writes ``benchmarks/results/contact_walls[_quick].json`` (``--out``) and prints Markdown tables.
"""

import argparse
import json
import platform
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from pwaqr_drake import PiecewiseAffineControlLaw, synthesize_pl
from pwaqr_drake.cells import bounding_box
from pwaqr_drake.evaluation import initial_states_in_box, run_closed_loop
from pwaqr_drake.systems import pendulum_wall, spring_wall
from pwaqr_drake.testing import dare_gain

RESULTS = Path(__file__).resolve().parent / "results"
SYSTEMS = {"spring_wall": spring_wall, "pendulum_wall": pendulum_wall}
#: The fixed initial states of tests/test_contact_walls.py; both lie in the wall cell.
X0 = {"spring_wall": np.array([2.0, 0.0]), "pendulum_wall": np.array([0.2, 0.5])}
METHODS = ("SDP1*", "SDP2*", "SDP3*", "SDP4*", "stabilize")
#: SDP1* and SDP4* are solved for the fixed x0 (their objective depends on it).
NEEDS_X0 = ("SDP1*", "SDP4*")
#: Steps simulated per run: every certified closed loop here is below CONVERGED well before.
STEPS = 400
#: A run has converged when ``|x_STEPS| <= CONVERGED``; then the remaining cost is negligible
#: and the summed stage costs are the cost (12).
CONVERGED = 1e-6
SAMPLE_FRACTION, SAMPLE_SEED = 0.6, 7
SAMPLE_COUNT = {"quick": 20, "full": 100}
#: ``Q_wall = CONTACT_WEIGHT * Q`` on the wall cell in the contact-cost comparison.
CONTACT_WEIGHT = 100.0
WALL_MODE = 1


def domain_box(pwa, fraction):
    """``fraction`` times the bounding box of the domain, as ``(lower, upper)`` (2n LPs)."""
    lower, upper = bounding_box(pwa.domain.A(), pwa.domain.b())
    return fraction * lower, fraction * upper


def finite_or_none(value):
    """``value`` as a float, or None when it is not finite (JSON has no inf or nan)."""
    value = float(value)
    return value if np.isfinite(value) else None


def spread(values):
    """``{"min", "median", "max"}`` of ``values`` (None for non-finite or no values)."""
    values = np.asarray(values, dtype=float)
    if not values.size:
        return {"min": None, "median": None, "max": None}
    return {"min": finite_or_none(np.min(values)), "median": finite_or_none(np.median(values)),
            "max": finite_or_none(np.max(values))}


def costs_with_failures(runs):
    """The runs' costs with ``inf`` for every run that left the domain or did not converge."""
    return np.where(runs.converged(CONVERGED), runs.costs, np.inf)


def method_record(pwa, module, method, x0):
    """Synthesize one method and evaluate it from ``x0``; a JSON-ready dict."""
    result = synthesize_pl(pwa, module.Q, module.R, method=method,
                           x0=x0 if method in NEEDS_X0 else None)
    record = {"method": method, "success": result.success, "message": result.message,
              "status": result.report.status, "build_time": result.report.build_time,
              "solve_time": result.report.solve_time, "gamma": result.gamma,
              "margin_t": result.margin,
              "multipliers": [{"pair": [i, j], "slab": p, "lambda": value}
                              for (i, j, p), value in sorted(result.multipliers.items())]}
    if result.certificate is not None:
        record.update(worst_pair_margin=result.certificate.worst_pair_margin,
                      worst_sample=finite_or_none(result.certificate.worst_sample))
    if result.success:
        runs = run_closed_loop(pwa, result.controller, [x0], STEPS, module.Q, module.R)
        record.update(x0=x0.tolist(), cost=finite_or_none(costs_with_failures(runs)[0]),
                      hits_wall=bool(runs.visiting(WALL_MODE)[0]),
                      # "stabilize" certifies a decrease of V only, not the cost (12).
                      bound=None if method == "stabilize" else result.cost_bound(x0))
    return record, result


def sample_record(pwa, module, result, states):
    """SDP2* from many initial states: convergence, cost / bound (14), wall hits."""
    runs = run_closed_loop(pwa, result.controller, states, STEPS, module.Q, module.R)
    bounds = np.array([result.cost_bound(x0) for x0 in states])
    return {"count": len(states), "converged": int(runs.converged(CONVERGED).sum()),
            "hits_wall": int(runs.visiting(WALL_MODE).sum()),
            "cost_over_bound": spread(costs_with_failures(runs) / bounds)}


def lqr_record(pwa, module, label, Q, states):
    """SDP2* (synthesized for the per-mode cost ``Q``) against the mode-0 LQR."""
    Q = pwa.per_mode_costs(Q, module.R)[0]
    result = synthesize_pl(pwa, Q, module.R, method="SDP2*")
    if not result.success:
        return {"cost": label, "success": False, "message": result.message}
    # The LQR knows only the free dynamics and the free-flight cost Q_0.
    K_lqr, _ = dare_gain(pwa.A[0], pwa.B[0], Q[0], module.R)
    lqr = PiecewiseAffineControlLaw(pwa, [K_lqr] * pwa.num_modes)
    ours = run_closed_loop(pwa, result.controller, states, STEPS, Q, module.R)
    theirs = run_closed_loop(pwa, lqr, states, STEPS, Q, module.R)
    hits = ours.visiting(WALL_MODE) | theirs.visiting(WALL_MODE)
    ours_cost, theirs_cost = costs_with_failures(ours), costs_with_failures(theirs)
    with np.errstate(invalid="ignore"):
        ratio = ours_cost[hits] / theirs_cost[hits]
    # Both failing (inf / inf = nan) is a tie, not a win.
    ratio = np.where(np.isnan(ratio), 1.0, ratio)
    return {"cost": label, "success": True, "Q_wall": Q[WALL_MODE].tolist(),
            "K_lqr": K_lqr.tolist(), "K_sdp2": [k.tolist() for k in result.K],
            "hits_sdp2": int(ours.visiting(WALL_MODE).sum()),
            "hits_lqr": int(theirs.visiting(WALL_MODE).sum()), "hits_either": int(hits.sum()),
            "failures_sdp2": int(np.sum(~ours.converged(CONVERGED))),
            "failures_lqr": int(np.sum(~theirs.converged(CONVERGED))),
            "sdp2_wins": int(np.sum(ratio < 1)), "ratio_on_hits": spread(ratio),
            "ratio_all_runs": spread(ours_cost / theirs_cost)}


def run(quick):
    """Every section for every system, as a JSON-ready dict keyed by system name."""
    records = {}
    for name, module in SYSTEMS.items():
        pwa = module.make_system()
        methods, results = [], {}
        for method in METHODS:
            record, results[method] = method_record(pwa, module, method, X0[name])
            methods.append(record)
        states = initial_states_in_box(*domain_box(pwa, SAMPLE_FRACTION),
                                       SAMPLE_COUNT["quick" if quick else "full"], SAMPLE_SEED)
        sdp2 = results["SDP2*"]
        records[name] = {
            "methods": methods,
            "sdp2_samples": sample_record(pwa, module, sdp2, states) if sdp2.success else None,
            "lqr": [lqr_record(pwa, module, "Q = I", module.Q, states),
                    lqr_record(pwa, module, f"Q_wall = {CONTACT_WEIGHT:g} Q", [
                        module.Q if i != WALL_MODE else CONTACT_WEIGHT * module.Q
                        for i in range(pwa.num_modes)], states)]}
    return records


def _number(value, digits=3):
    return "-" if value is None else f"{value:.{digits}g}"


def _spread(values):
    return " / ".join(_number(values[key]) for key in ("min", "median", "max"))


def format_tables(records):
    """The three Markdown tables of the printed report."""
    lines = ["| system | method | success | worst pair margin | worst sample | lambda (1,0,0) "
             "| lambda (1,1,0) | t | build s | solve s | bound x0 | cost x0 |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, record in records.items():
        for row in record["methods"]:
            lambdas = {tuple(item["pair"]) + (item["slab"],): item["lambda"]
                       for item in row["multipliers"]}
            lines.append(
                f"| {name} | {row['method']} | {row['success']} "
                f"| {_number(row.get('worst_pair_margin'))} | {_number(row.get('worst_sample'))} "
                f"| {_number(lambdas.get((1, 0, 0)), 4)} | {_number(lambdas.get((1, 1, 0)), 4)} "
                f"| {_number(row['margin_t'])} | {row['build_time']:.4f} | {row['solve_time']:.4f} "
                f"| {_number(row.get('bound'), 5)} | {_number(row.get('cost'), 5)} |")
    lines += ["", "| system | SDP2* runs | converged | hit the wall "
              "| cost / bound (min / median / max) |", "|---|---|---|---|---|"]
    for name, record in records.items():
        samples = record["sdp2_samples"]
        if samples is not None:
            lines.append(f"| {name} | {samples['count']} | {samples['converged']} "
                         f"| {samples['hits_wall']} | {_spread(samples['cost_over_bound'])} |")
    lines += ["", "| system | cost | wall hits (SDP2* / LQR / either) | failures (SDP2* / LQR) "
              "| SDP2* cheaper | SDP2*/LQR on hits (min / median / max) |",
              "|---|---|---|---|---|---|"]
    for name, record in records.items():
        for row in record["lqr"]:
            if not row["success"]:
                lines.append(f"| {name} | {row['cost']} | SDP2* failed: {row['message']} | | | |")
                continue
            lines.append(
                f"| {name} | {row['cost']} | {row['hits_sdp2']} / {row['hits_lqr']} / "
                f"{row['hits_either']} | {row['failures_sdp2']} / {row['failures_lqr']} "
                f"| {row['sdp2_wins']} of {row['hits_either']} | {_spread(row['ratio_on_hits'])} |")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"{SAMPLE_COUNT['quick']} initial states per system instead of "
                             f"{SAMPLE_COUNT['full']}")
    parser.add_argument("--out", type=Path, default=None, help="JSON file to write")
    args = parser.parse_args(argv)
    out = args.out or RESULTS / ("contact_walls_quick.json" if args.quick else "contact_walls.json")
    start = time.perf_counter()
    records = run(args.quick)
    wall_time = time.perf_counter() - start
    config = {"quick": args.quick, "steps": STEPS, "converged": CONVERGED,
              "sample_fraction": SAMPLE_FRACTION, "sample_seed": SAMPLE_SEED,
              "sample_count": SAMPLE_COUNT["quick" if args.quick else "full"],
              "contact_weight": CONTACT_WEIGHT, "wall_time": wall_time}
    environment = {"python": platform.python_version(), "platform": platform.platform(),
                   "drake": version("drake"), "numpy": np.__version__}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"config": config, "environment": environment,
                               "systems": records}, indent=1))
    print(format_tables(records))
    print(f"\n{wall_time:.1f} s; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
