"""Hybrid MPC (MIQP) against the offline SDP controllers: online time and closed-loop cost.

The paper claims that MIQP hybrid MPC "scales badly with the number of time steps and is too
slow for online computation" while the SDP controllers are computed offline. This script
measures, for every entry of :data:`SYSTEMS` that takes part in a section:

* ``online``: seconds per control step of the PL controller (mode lookup + gain, the SDP2 or
  SDP2* law) and of one MIQP solve of :class:`pwaqr_drake.mpc.HybridMPC` at each horizon, in
  both formulations, from each initial state; the ratio of the medians;
* ``cost``: closed-loop cost (12), summed until convergence, of SDP1/2/4 (or the starred
  methods) and of receding-horizon MPC from each initial state; the ratio MPC / SDP;
* ``fig4``: the Fig. 4 sweep (least-cost method of SDP1-SDP4 per initial state) of the 4-cell
  system, on the chosen executor;
* ``side_by_side``: :func:`pwaqr_drake.mpc_comparison.compare` on the 4-cell and the two wall
  systems: closed-loop cost and online seconds per step of the PL law, the PWA law,
  certified short-horizon MPC (N = 1..3) and MIQP MPC (N = 5, 10, 20, best back end), with
  the cost ratio to MIQP MPC(N = 10) and the sampled certificate of certified MPC;
* ``backends``: time to proven optimality of every MIQP back end on the pendulum-and-wall
  problem at N = 10 and 20 with the DARE terminal cost and the LQR-invariant terminal set.

Usage::

    python3 benchmarks/mpc_vs_sdp.py --quick              # < 1 minute, used by the tests
    python3 benchmarks/mpc_vs_sdp.py                      # the full record
    python3 benchmarks/mpc_vs_sdp.py --executor dask --workers 2 --mpc-solver bnb

Writes ``mpc_vs_sdp[_quick].json`` and PNG plots to ``--out`` (default benchmarks/results/).
A system is one :class:`BenchmarkSystem` entry of :data:`SYSTEMS`; add one to benchmark it.
"""

import argparse
import importlib.util
import json
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from pydrake.math import DiscreteAlgebraicRiccatiEquation

from pwaqr_drake import synthesize_pl
from pwaqr_drake.errors import MethodError
from pwaqr_drake.evaluation import initial_states_in_domain
from pwaqr_drake.mpc import HybridMPC, MPCSolveError
from pwaqr_drake.mpc_comparison import ComparisonSystem, compare, miqp
from pwaqr_drake.sweep import FIG4_METHODS, ClosedLoopCost, closed_loop_cost, plot_best, run_tasks
from pwaqr_drake.sweep import sweep as sdp_sweep
from pwaqr_drake.systems import four_cell, pendulum_wall, spring_wall

RESULTS = Path(__file__).resolve().parent / "results"


def grid(lower, upper, points, skip_origin=True):
    """A ``points x points`` grid of 2-D initial states on the box ``[lower, upper]``."""
    axes = [np.linspace(lo, hi, points) for lo, hi in zip(lower, upper)]
    states = np.array([[a, b] for a in axes[0] for b in axes[1]])
    return states[np.linalg.norm(states, axis=1) > 0] if skip_origin else states


@dataclass(frozen=True)
class BenchmarkSystem:
    """One system of the benchmark.

    Attributes
    ----------
    name : str
    make : callable
        ``make() -> PiecewiseAffineSystem`` (module-level, so that tasks pickle).
    Q, R : cost matrices of (12)
    state_bounds, input_bounds : (lower, upper) or None
        Passed to :class:`HybridMPC` (state bounds are needed when the domain is unbounded).
    full_states, quick_states : ndarray, shape (k, n)
        Initial states of the full and the quick run.
    sdp_methods : tuple of str
        The SDP controllers of the cost section (SDP1/2/4, or SDP1*/2*/4* for affine modes).
    online_method : str
        The x0-independent controller timed in the online section.
    sections : tuple of str
        Which of ``"online"``, ``"cost"``, ``"fig4"`` include this system.
    max_steps : int
        Closed-loop steps allowed before a trajectory counts as not converged.
    terminal : {"none", "dare"}
        The MPC terminal cost: none, or ``x_N' P x_N`` with ``P`` the DARE solution of the
        first mode containing the origin (without it, short-horizon MPC on an unstable
        system can settle away from the origin: measured on the pendulum at N = 5).
    tol : float
        Convergence test of :func:`closed_loop_cost`. The MPC loop cannot go much further:
        SCIP's feasibility tolerance is ~1e-6, and Drake's branch and bound fails near the
        origin (measured: at ``|x| ~ 2e-5`` on the pendulum a Clarabel relaxation ended in
        a numerical error). The cost left after ``|x| <= 1e-4 |x0|`` is ~1e-7 of the total.
    """

    name: str
    make: object
    Q: np.ndarray
    R: np.ndarray
    state_bounds: tuple | None
    input_bounds: tuple | None
    full_states: np.ndarray
    quick_states: np.ndarray
    sdp_methods: tuple
    online_method: str
    sections: tuple
    max_steps: int = 1000
    terminal: str = "none"
    tol: float = 1e-4

    def initial_states(self, quick):
        return self.quick_states if quick else self.full_states

    def mpc(self, horizon, formulation, solver):
        """The :class:`HybridMPC` of this system."""
        pwa = self.make()
        terminal = None
        if self.terminal == "dare":
            i = pwa.origin_modes[0]
            terminal = DiscreteAlgebraicRiccatiEquation(pwa.A[i], pwa.B[i], self.Q, self.R)
        return HybridMPC(pwa, horizon, self.Q, self.R, terminal_cost=terminal,
                         input_bounds=self.input_bounds,
                         state_bounds=self.state_bounds, formulation=formulation, solver=solver,
                         solver_options=MPC_LIMITS[solver])


#: Per-solve limits, so that a hard instance is reported (status) instead of hanging.
MPC_LIMITS = {"scip": {"limits/time": 60.0}, "bnb": {"max_explored_nodes": 5000},
              "gurobi": {"TimeLimit": 60.0}, "mosek": {}}

# The box Valkyrie (systems/box_valkyrie.py, when it lands) is one more entry here, with
# sections=("online",), the 20-state bounds of its domain, and online_method "SDP2" or "SDP2*".
SYSTEMS = [
    BenchmarkSystem(
        name="four_cell", make=four_cell.make_system, Q=four_cell.Q, R=four_cell.R,
        # The 4-cell cells are whole quadrants: MPC needs state bounds. These and the input
        # bounds are far from active on the trajectories from the grid.
        state_bounds=([-10.0, -10.0], [10.0, 10.0]), input_bounds=([-20.0], [20.0]),
        full_states=grid([-5, -5], [5, 5], 4), quick_states=np.array([[-4.0, -5.0], [3.0, 2.0]]),
        sdp_methods=("SDP1", "SDP2", "SDP4"), online_method="SDP2",
        sections=("online", "cost", "fig4")),
    BenchmarkSystem(
        name="pendulum_wall", make=pendulum_wall.make_system, Q=pendulum_wall.Q,
        R=pendulum_wall.R, state_bounds=None, input_bounds=([-30.0], [30.0]),
        full_states=grid([-0.35, -2.0], [0.35, 2.0], 4),
        quick_states=np.array([[0.3, 0.0], [-0.3, 0.5]]),
        sdp_methods=("SDP1*", "SDP2*", "SDP4*"), online_method="SDP2*",
        sections=("online", "cost"), terminal="dare"),
]


@dataclass(frozen=True)
class OnlineRecord:
    """Per-step time of one controller on one system (seconds)."""

    system: str
    controller: str
    horizon: int | None
    formulation: str | None
    num_binaries: int | None
    median_time: float
    max_time: float
    statuses: tuple
    ratio_to_sdp: float


@dataclass(frozen=True)
class CostRecord:
    """Closed-loop costs from each initial state of one system."""

    system: str
    initial_states: list
    controllers: tuple
    costs: list
    steps: list
    mpc_horizon: int
    mpc_terminal: str
    #: Per SDP controller: mean, min and max over the states of cost(MPC) / cost(SDP).
    mpc_over_sdp: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Fig4Record:
    system: str
    initial_states: list
    methods: tuple
    costs: list
    best: tuple
    wall_time: float
    executor: str


def default_solver(quick):
    """The full run uses SCIP when pyscipopt is installed (exact optimum); the quick run, and
    the full run without pyscipopt, Drake's branch and bound (1% gap, always available, and
    faster than SCIP at N = 5)."""
    return "scip" if not quick and importlib.util.find_spec("pyscipopt") else "bnb"


def time_law(law, states, repeats):
    """Median and max over states of the mean seconds of one ``law(x)`` call."""
    times = []
    for x in states:
        start = time.perf_counter()
        for _ in range(repeats):
            law(x)
        times.append((time.perf_counter() - start) / repeats)
    return float(np.median(times)), float(np.max(times))


def online_section(system, horizons, formulations, solver, quick):
    # Every third state of the full grid: the per-step times vary little across states.
    states = system.initial_states(quick)[::1 if quick else 3]
    pwa = system.make()
    law = synthesize_pl(pwa, system.Q, system.R, method=system.online_method).controller
    median, worst = time_law(law, states, repeats=200 if quick else 2000)
    records = [OnlineRecord(system.name, system.online_method, None, None, None, median, worst,
                            (), 1.0)]
    for horizon in horizons:
        for formulation in formulations:
            mpc = system.mpc(horizon, formulation, solver)
            solutions = [mpc.solve(x) for x in states]
            times = [s.solve_time for s in solutions]
            records.append(OnlineRecord(
                system.name, f"MPC-{solver}", horizon, formulation, mpc.num_binaries,
                float(np.median(times)), float(np.max(times)),
                tuple(s.status for s in solutions), float(np.median(times)) / median))
    return records


def mpc_closed_loop(system, horizon, formulation, solver, x0):
    """Closed-loop cost of receding-horizon MPC from ``x0`` (a picklable task)."""
    mpc = system.mpc(horizon, formulation, solver)
    try:
        return closed_loop_cost(mpc.pwa, mpc.control, x0, system.Q, system.R,
                                max_steps=system.max_steps, tol=system.tol)
    except MPCSolveError:
        return ClosedLoopCost(cost=np.nan, steps=0, converged=False)


def cost_section(system, horizon, solver, quick, executor):
    states = system.initial_states(quick)
    pwa = system.make()
    sdp = sdp_sweep(pwa, system.Q, system.R, states, methods=system.sdp_methods,
                    max_steps=system.max_steps, tol=system.tol, executor=executor,
                    progress=False)
    runs = run_tasks(mpc_closed_loop, [(system, horizon, "convex-hull", solver, x)
                                       for x in states], executor, progress=True,
                     description=f"MPC closed loop ({system.name})")
    mpc_costs = np.array([r.cost if r.converged else np.nan for r in runs])
    ratios = {}
    for j, method in enumerate(system.sdp_methods):
        ratio = mpc_costs / sdp.costs[:, j]
        ratio = ratio[np.isfinite(ratio)]
        ratios[method] = ({"mean": float(np.mean(ratio)), "min": float(np.min(ratio)),
                           "max": float(np.max(ratio)), "count": int(len(ratio))}
                          if len(ratio) else None)
    costs = np.column_stack([sdp.costs, mpc_costs])
    return CostRecord(system=system.name, initial_states=states.tolist(),
                      controllers=tuple(system.sdp_methods) + (f"MPC-{solver}-N{horizon}",),
                      costs=_nan_to_none(costs), steps=[r.steps for r in runs],
                      mpc_horizon=horizon, mpc_terminal=system.terminal, mpc_over_sdp=ratios)


def fig4_section(system, points, executor, executor_name):
    pwa = system.make()
    states = grid([-5, -5], [5, 5], points)
    start = time.perf_counter()
    result = sdp_sweep(pwa, system.Q, system.R, states, methods=FIG4_METHODS,
                       max_steps=system.max_steps, tol=system.tol, executor=executor,
                       progress=True)
    return Fig4Record(system=system.name, initial_states=states.tolist(), methods=FIG4_METHODS,
                      costs=_nan_to_none(result.costs), best=result.best_methods(),
                      wall_time=time.perf_counter() - start, executor=executor_name), result


def _nan_to_none(array):
    """A nested list with NaN as None (JSON has no NaN)."""
    return [[None if np.isnan(v) else float(v) for v in row] for row in np.atleast_2d(array)]


def make_executor(name, workers):
    """``(executor or None, closer)`` for ``"serial"``, ``"process"`` or ``"dask"``."""
    if name == "serial":
        return None, lambda: None
    if name == "process":
        executor = ProcessPoolExecutor(workers)
        return executor, executor.shutdown
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()

    return client, close


def comparison_systems(quick):
    """The systems of the side-by-side section (quick: two initial states each)."""
    count = 2 if quick else 6
    four = grid([-5, -5], [5, 5], 4)
    systems = [ComparisonSystem(
        name="four_cell", make=four_cell.make_system, Q=four_cell.Q, R=four_cell.R,
        input_bounds=([-20.0], [20.0]), state_bounds=([-10.0, -10.0], [10.0, 10.0]),
        pl_method="SDP2", terminal="none",
        states=np.array([[-4.0, -5.0], [3.0, 2.0]]) if quick else four[::2])]
    for name, module in (("pendulum_wall", pendulum_wall), ("spring_wall", spring_wall)):
        pwa = module.make_system()
        systems.append(ComparisonSystem(
            name=name, make=module.make_system, Q=module.Q, R=module.R,
            input_bounds=([-30.0], [30.0]), state_bounds=None, pl_method="SDP2*",
            states=initial_states_in_domain(pwa, 0.6, count, seed=7)))
    return systems


def side_by_side_section(quick):
    """:func:`compare` on every :func:`comparison_systems` entry."""
    records, checks = [], []
    for system in comparison_systems(quick):
        rows, decrease = compare(system, miqp_horizons=(10,) if quick else (5, 10, 20),
                                 certified_horizons=(1, 2, 3), max_steps=200, tol=1e-3,
                                 progress=None if quick else print)
        records += rows
        checks += [{"system": system.name, "horizon": h, **asdict(c), "passed": c.passed}
                   for h, c in decrease.items()]
    return records, checks


def backends_section(quick):
    """Seconds to proven optimality of every back end on the pendulum-and-wall problem."""
    pwa = pendulum_wall.make_system()
    system = comparison_systems(True)[1]
    states = initial_states_in_domain(pwa, 0.6, 2 if quick else 6, seed=7)
    solvers = [name for name, package in (("gurobi", "gurobipy"), ("scip", "pyscipopt"),
                                          ("bnb", None))
               if package is None or importlib.util.find_spec(package)]
    rows = []
    for horizon in (10,) if quick else (10, 20):
        for solver in solvers:
            try:
                mpc = miqp(system, horizon, solver)
                solutions = [mpc.solve(x) for x in states]
            except MethodError as error:
                rows.append({"horizon": horizon, "solver": solver, "error": str(error)})
                continue
            rows.append({"horizon": horizon, "solver": solver,
                         "seconds": [s.solve_time for s in solutions],
                         "optimal": [s.optimal for s in solutions],
                         "feasible": [s.success for s in solutions],
                         "statuses": [s.status for s in solutions],
                         "costs": [None if np.isnan(s.cost) else s.cost for s in solutions]})
    return rows


def plot_side_by_side(records, out, suffix):
    """Cost ratio to MIQP MPC(N = 10) against the median online seconds per step."""
    figure = Figure(figsize=(7, 4.5))
    ax = figure.subplots()
    markers = {"four_cell": "o", "pendulum_wall": "s", "spring_wall": "^"}
    methods = sorted({(r.method, r.horizon or 0) for r in records}, key=str)
    for index, (method, horizon) in enumerate(methods):
        rows = [r for r in records if r.method == method and (r.horizon or 0) == horizon
                and np.isfinite(r.cost_ratio)]
        for row in rows:
            ax.scatter(row.median_step_time, row.cost_ratio, color=f"C{index % 10}",
                       marker=markers.get(row.system, "x"),
                       label=f"{method}" + (f" N={horizon}" if horizon else "")
                       if row is rows[0] else None)
    ax.set_xscale("log")
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xlabel("median online seconds per step")
    ax.set_ylabel("closed-loop cost / MIQP MPC(N=10)")
    ax.set_title("o: 4-cell, s: pendulum wall, ^: spring wall")
    ax.legend(fontsize="x-small")
    figure.tight_layout()
    path = out / f"mpc_cost_vs_time{suffix}.png"
    figure.savefig(path, dpi=120)
    return path


def plot(online, costs, fig4_result, out, suffix):
    """Write the online-time, cost-ratio and Fig. 4 plots; return their paths."""
    paths = []
    figure = Figure(figsize=(6.5, 4))
    ax = figure.subplots()
    for index, name in enumerate(sorted({r.system for r in online})):
        sdp = [r for r in online if r.system == name and r.horizon is None][0]
        ax.axhline(sdp.median_time, color=f"C{index}", linestyle=":",
                   label=f"{name}: {sdp.controller} law")
        for marker, formulation in zip("os", ("big-M", "convex-hull")):
            rows = [r for r in online if r.system == name and r.formulation == formulation]
            if rows:
                ax.plot([r.horizon for r in rows], [r.median_time for r in rows],
                        marker=marker, color=f"C{index}", label=f"{name}: MPC {formulation}")
    ax.set_yscale("log")
    ax.set_xlabel("MPC horizon N")
    ax.set_ylabel("seconds per control step (median)")
    ax.legend(fontsize="x-small")
    figure.tight_layout()
    paths.append(out / f"mpc_online_time{suffix}.png")
    figure.savefig(paths[-1], dpi=120)

    figure = Figure(figsize=(6.5, 4))
    ax = figure.subplots()
    for offset, record in enumerate(costs):
        values = np.array(record.costs, dtype=float)
        for j, method in enumerate(record.controllers[:-1]):
            ax.scatter(np.full(len(values), offset * 4 + j), values[:, -1] / values[:, j], s=12,
                       color=f"C{j}", label=method if offset == 0 else None)
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xticks([offset * 4 + 1 for offset in range(len(costs))],
                  [record.system for record in costs])
    ax.set_ylabel("closed-loop cost MPC / SDP")
    ax.legend(fontsize="x-small")
    figure.tight_layout()
    paths.append(out / f"mpc_cost_ratio{suffix}.png")
    figure.savefig(paths[-1], dpi=120)

    if fig4_result is not None:
        figure = Figure(figsize=(5, 5))
        plot_best(fig4_result, figure.subplots())
        figure.tight_layout()
        paths.append(out / f"fig4{suffix}.png")
        figure.savefig(paths[-1], dpi=120)
    return paths


def run(quick=False, out=RESULTS, solver=None, executor_name="serial", workers=2,
        systems=None, side_by_side=True):
    """Run every section and write the JSON and plots; return the JSON document as a dict."""
    solver = solver or default_solver(quick)
    systems = SYSTEMS if systems is None else systems
    horizons = (5,) if quick else (5, 10, 20)
    formulations = ("convex-hull",) if quick else ("big-M", "convex-hull")
    cost_horizon = 5 if quick else 10
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    suffix = "_quick" if quick else ""
    executor, close = make_executor(executor_name, workers)
    start = time.perf_counter()
    try:
        online = [r for s in systems if "online" in s.sections
                  for r in online_section(s, horizons, formulations, solver, quick)]
        costs = [cost_section(s, cost_horizon, solver, quick, executor)
                 for s in systems if "cost" in s.sections]
        fig4 = [fig4_section(s, 3 if quick else 11, executor, executor_name)
                for s in systems if "fig4" in s.sections]
        side, checks = side_by_side_section(quick) if side_by_side else ([], [])
        backends = backends_section(quick) if side_by_side else []
    finally:
        close()
    document = {
        "benchmark": "mpc_vs_sdp", "quick": quick, "mpc_solver": solver,
        "executor": executor_name, "wall_time": time.perf_counter() - start,
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "online": [asdict(r) for r in online], "cost": [asdict(r) for r in costs],
        "fig4": [asdict(record) for record, _ in fig4],
        "side_by_side": [asdict(r) for r in side], "certificate_checks": checks,
        "backends": backends,
    }
    path = out / f"mpc_vs_sdp{suffix}.json"
    path.write_text(json.dumps(document, indent=1))
    document["plots"] = [str(p) for p in plot(online, costs, fig4[0][1] if fig4 else None,
                                                   out, suffix)]
    if side:
        document["plots"].append(str(plot_side_by_side(side, out, suffix)))
    document["json"] = str(path)
    return document


def summary(document):
    """Human-readable lines of the ratios."""
    lines = []
    for r in document["online"]:
        label = r["controller"] if r["horizon"] is None else (
            f"{r['controller']} N={r['horizon']} {r['formulation']}")
        lines.append(f"online {r['system']:14s} {label:32s} median {r['median_time']:.2e} s "
                     f"max {r['max_time']:.2e} s  x{r['ratio_to_sdp']:.3g}")
    for r in document["cost"]:
        for method, ratio in r["mpc_over_sdp"].items():
            if ratio is None:
                lines.append(f"cost   {r['system']:14s} MPC / {method}: no converged pair")
                continue
            lines.append(f"cost   {r['system']:14s} MPC(N={r['mpc_horizon']}) / {method:6s} "
                         f"mean {ratio['mean']:.4f} min {ratio['min']:.4f} max {ratio['max']:.4f} "
                         f"({ratio['count']} states)")
    for r in document.get("side_by_side", []):
        label = r["method"] + (f" N={r['horizon']}" if r["horizon"] else "")
        lines.append(f"side   {r['system']:14s} {label:20s} cost/MIQP(N=10) {r['cost_ratio']:.4f} "
                     f"median step {r['median_step_time']:.2e} s (max {r['max_step_time']:.2e})"
                     f" failures {r['failures']}" + (f" {r['solver']}" if r["solver"] else ""))
    for c in document.get("certificate_checks", []):
        lines.append(f"cert   {c['system']:14s} N={c['horizon']} passed {c['passed']} worst "
                     f"{c['worst']:.2e} J_N/V <= {c['worst_bound_ratio']:.3f} ({c['count']} states)")
    for r in document.get("backends", []):
        if "error" in r:
            lines.append(f"solver pendulum N={r['horizon']} {r['solver']}: {r['error'][:90]}")
            continue
        lines.append(f"solver pendulum N={r['horizon']} {r['solver']:6s} max "
                     f"{max(r['seconds']):.2f} s median {np.median(r['seconds']):.2f} s, "
                     f"proven {sum(r['optimal'])}/{len(r['optimal'])}, feasible "
                     f"{sum(r['feasible'])}")
    for r in document["fig4"]:
        counts = {m: r["best"].count(m) for m in r["methods"]}
        lines.append(f"fig4   {r['system']:14s} least-cost counts {counts} "
                     f"({r['wall_time']:.1f} s, {r['executor']})")
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small run (< 1 minute)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--mpc-solver", choices=("bnb", "scip", "gurobi", "mosek"),
                        default=None, help="default: scip if installed (bnb with --quick)")
    parser.add_argument("--executor", choices=("serial", "process", "dask"), default="serial")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    document = run(quick=args.quick, out=args.out, solver=args.mpc_solver,
                   executor_name=args.executor, workers=args.workers)
    print("\n".join(summary(document)))
    print(f"wrote {document['json']} and {', '.join(document['plots'])}")


if __name__ == "__main__":
    main()
