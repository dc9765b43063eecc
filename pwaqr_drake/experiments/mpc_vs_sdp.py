"""Hybrid MPC (MIQP) against the offline SDP controllers: online time and closed-loop cost.

The paper claims that MIQP hybrid MPC "scales badly with the number of time steps and is too
slow for online computation" while the SDP controllers are computed offline. This module
measures, for every system of :func:`~.registry.benchmark_systems` that takes part in a section:

* ``online``: seconds per control step of the PL controller (mode lookup + gain, the SDP2 or
  SDP2* law) and of one MIQP solve of :class:`pwaqr_drake.mpc.hybrid.HybridMPC` at each
  horizon, in both formulations, from each initial state; the ratio of the medians;
* ``cost``: closed-loop cost (12), summed until convergence, of SDP1/2/4 (or the starred
  methods) and of receding-horizon MPC from each initial state; the ratio MPC / SDP;
* ``fig4``: the Fig. 4 sweep (least-cost method of SDP1-SDP4 per initial state) of the 4-cell
  system, on the chosen executor;
* ``side_by_side``: :func:`pwaqr_drake.experiments.comparison.compare` on the 4-cell and the
  two wall systems: closed-loop cost and online seconds per step of the PL law, the PWA law,
  certified short-horizon MPC (N = 1..3) and MIQP MPC (N = 5, 10, 20, best back end), with
  the cost ratio to MIQP MPC(N = 10) and the sampled certificate of certified MPC;
* ``backends``: time to proven optimality of every MIQP back end on the 4-cell problem (N = 5,
  10, 20) and on the pendulum-and-wall problem at N = 10 and 20 with the DARE terminal cost
  and the LQR-invariant terminal set;
* ``box_valkyrie``: push recovery on the box Valkyrie's contact plant of the SDP2* law,
  certified MPC and MIQP MPC (recovered pushes, cost, seconds per step).

:func:`run` writes ``mpc_vs_sdp[_quick].json`` (``mpc_vs_sdp_<sections>[_quick].json`` for
a subset of the sections) and PNG plots to its folder; ``benchmarks/mpc_vs_sdp.py`` is its
command line. A system is one :class:`~.registry.BenchmarkSystem` of the registry.
"""

import importlib.util
import json
import platform
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from ..errors import OptionError
from ..model.control import lqr
from ..mpc.hybrid import HybridMPC
from ..mpc.solution import MPCSolveError
from ..plotting import legend_outside
from ..synthesis.pl import synthesize_pl
from .comparison import MethodRecord, backend_times, box_valkyrie_push_recovery, compare
from .registry import BenchmarkSystem, benchmark_systems, grid
from .sweep import (dask_client, FIG4_METHODS, ClosedLoopCost, SweepResult, closed_loop_cost, plot_best,
                    run_tasks, sweep as sdp_sweep)

#: The sections of :func:`run`, in order.
SECTIONS = ("online", "cost", "fig4", "side_by_side", "backends", "box_valkyrie")
#: Certified MPC horizons of the side-by-side section (N = 1..3, and 4, 5 in the full run to
#: see where the wall systems' cost gap closes).
CERTIFIED_HORIZONS = (1, 2, 3, 4, 5)
QUICK_CERTIFIED_HORIZONS = (1, 2, 3)


#: Per-solve limits, so that a hard instance is reported (status) instead of hanging.
MPC_LIMITS = {"scip": {"limits/time": 60.0}, "bnb": {"max_explored_nodes": 5000},
              "gurobi": {"TimeLimit": 60.0}, "mosek": {}}


def hybrid_mpc(system: BenchmarkSystem, horizon: int, formulation: str, solver: str
               ) -> HybridMPC:
    """The :class:`HybridMPC` of the online and cost sections: the system's bounds, the DARE
    terminal cost if ``system.terminal == "dare"``, no terminal set, :data:`MPC_LIMITS`."""
    pwa = system.make()
    terminal = None
    if system.terminal == "dare":
        i = pwa.origin_modes[0]
        terminal = lqr(pwa.A[i], pwa.B[i], system.Q, system.R).P
    return HybridMPC(pwa, horizon, system.Q, system.R, terminal_cost=terminal,
                     input_bounds=system.input_bounds, state_bounds=system.state_bounds,
                     formulation=formulation, solver=solver, solver_options=MPC_LIMITS[solver])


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
    """The least-cost SDP controller per initial state of the Fig. 4 grid."""

    system: str
    initial_states: list
    methods: tuple
    costs: list
    best: tuple
    wall_time: float
    executor: str


def default_solver(quick: bool) -> str:
    """The full run uses SCIP when pyscipopt is installed (exact optimum); the quick run, and
    the full run without pyscipopt, Drake's branch and bound (1% gap, always available, and
    faster than SCIP at N = 5)."""
    return "scip" if not quick and importlib.util.find_spec("pyscipopt") else "bnb"


def time_law(law: Callable, states: ArrayLike, repeats: int) -> tuple[float, float]:
    """Median and max over states of the mean seconds of one ``law(x)`` call."""
    times = []
    for x in states:
        start = time.perf_counter()
        for _ in range(repeats):
            law(x)
        times.append((time.perf_counter() - start) / repeats)
    return float(np.median(times)), float(np.max(times))


def online_section(system: BenchmarkSystem, horizons: Sequence[int],
                   formulations: Sequence[str], solver: str, quick: bool) -> list[OnlineRecord]:
    """Seconds per step of the PL law and of one MIQP solve per horizon and formulation."""
    # Every third state of the full grid: the per-step times vary little across states.
    states = system.grid_states[::1 if quick else 3]
    pwa = system.make()
    law = synthesize_pl(pwa, system.Q, system.R, method=system.pl_method).law
    median, worst = time_law(law, states, repeats=200 if quick else 2000)
    records = [OnlineRecord(system.name, system.pl_method, None, None, None, median, worst,
                            (), 1.0)]
    for horizon in horizons:
        for formulation in formulations:
            mpc = hybrid_mpc(system, horizon, formulation, solver)
            solutions = [mpc.solve(x) for x in states]
            times = [s.solve_time for s in solutions]
            records.append(OnlineRecord(
                system.name, f"MPC-{solver}", horizon, formulation, mpc.num_binaries,
                float(np.median(times)), float(np.max(times)),
                tuple(str(s.status) for s in solutions), float(np.median(times)) / median))
    return records


def mpc_closed_loop(system: BenchmarkSystem, horizon: int, formulation: str, solver: str,
                    x0: ArrayLike) -> ClosedLoopCost:
    """Closed-loop cost of receding-horizon MPC from ``x0`` (a picklable task)."""
    mpc = hybrid_mpc(system, horizon, formulation, solver)
    try:
        return closed_loop_cost(mpc.pwa, mpc.control, x0, system.Q, system.R,
                                max_steps=system.max_steps, tol=system.tol)
    except MPCSolveError:
        return ClosedLoopCost(cost=np.nan, steps=0, converged=False)


def cost_section(system: BenchmarkSystem, horizon: int, solver: str, quick: bool,
                 executor: Executor | None) -> CostRecord:
    """Closed-loop costs of the SDP controllers and of receding-horizon MPC per state."""
    states = system.grid_states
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


def fig4_section(system: BenchmarkSystem, points: int, executor: Executor | None,
                 executor_name: str) -> tuple[Fig4Record, SweepResult]:
    """The Fig. 4 sweep on a ``points x points`` grid: its record and the sweep result."""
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


def _json_safe(value):
    """``value`` with every NaN float replaced by None, recursively (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and np.isnan(value):
        return None
    return value


def make_executor(name: str, workers: int) -> tuple[object, Callable[[], object]]:
    """``(executor or None, closer)`` for ``"serial"``, ``"process"`` or ``"dask"``."""
    if name == "serial":
        return None, lambda: None
    if name == "process":
        executor = ProcessPoolExecutor(workers)
        return executor, executor.shutdown
    return dask_client("local", workers)


def side_by_side_section(quick: bool) -> tuple[list[MethodRecord], list[dict]]:
    """:func:`compare` on every :func:`benchmark_systems` entry."""
    records, checks = [], []
    for system in benchmark_systems(quick):
        rows, decrease = compare(system, miqp_horizons=(10,) if quick else (5, 10, 20),
                                 certified_horizons=(QUICK_CERTIFIED_HORIZONS if quick
                                                     else CERTIFIED_HORIZONS),
                                 max_steps=200, tol=1e-3,
                                 progress=None if quick else print)
        records += rows
        checks += [{"system": system.name, "horizon": h, **asdict(c), "passed": c.passed}
                   for h, c in decrease.items()]
    return records, checks


def backends_section(quick: bool) -> list[dict]:
    """:func:`backend_times` on the 4-cell system (N = 5, 10, 20; quick: 5) and the
    pendulum-and-wall problem (N = 10, 20; quick: 10), from the benchmark's initial states."""
    four, pendulum = benchmark_systems(quick)[:2]
    records = backend_times(four, (5,) if quick else (5, 10, 20), four.states)
    records += backend_times(pendulum, (10,) if quick else (10, 20), pendulum.states)
    return [asdict(r) for r in records]


def box_valkyrie_section(quick: bool) -> list[dict]:
    """:func:`box_valkyrie_push_recovery` (MIQP MPC on a few pushes only: it is slow)."""
    if quick:
        records = box_valkyrie_push_recovery([1.0], certified_horizons=(1,), miqp_horizon=2,
                                             steps=40)
    else:
        records = box_valkyrie_push_recovery(np.round(np.arange(0.2, 2.01, 0.2), 3),
                                             certified_horizons=(1, 2, 3), miqp_horizon=5,
                                             miqp_pushes=[0.6, 1.2], steps=100)
    return [asdict(r) for r in records]


def plot_side_by_side(records: Sequence[MethodRecord], out: Path, suffix: str) -> Path:
    """Cost ratio to MIQP MPC(N = 10) against the median online seconds per step."""
    figure = Figure(figsize=(8.5, 4.5), layout="constrained")
    ax = figure.subplots()
    markers = {"four_cell": "o", "pendulum_wall": "s", "spring_wall": "^"}
    methods = sorted({(r.method, r.horizon or 0) for r in records}, key=str)
    for index, (method, horizon) in enumerate(methods):
        rows = [r for r in records if r.method == method and (r.horizon or 0) == horizon
                and np.isfinite(r.cost_ratio)]
        for row in rows:
            ax.scatter(row.median_step_time, row.cost_ratio, color=colormaps["tab20"](index % 20),
                       marker=markers.get(row.system, "x"),
                       label=f"{method}" + (f" N={horizon}" if horizon else "")
                       if row is rows[0] else None)
    ax.set_xscale("log")
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xlabel("online time per step, median (s)")
    ax.set_ylabel("closed-loop cost / MIQP MPC(N=10)")
    ax.set_title("Cost against online time (o: 4-cell, s: pendulum wall, ^: spring wall)")
    legend_outside(ax, fontsize="x-small")
    path = out / f"mpc_cost_vs_time{suffix}.png"
    figure.savefig(path, dpi=120)
    return path


def plot(online: Sequence[OnlineRecord], costs: Sequence[CostRecord],
         fig4_result: SweepResult | None, out: Path, suffix: str) -> list[Path]:
    """Write the online-time, cost-ratio and Fig. 4 plots; return their paths."""
    paths = []
    figure = Figure(figsize=(8.5, 4), layout="constrained")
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
    ax.set_xlabel("MPC horizon N (steps)")
    ax.set_ylabel("online time per control step, median (s)")
    ax.set_title("SDP laws (dotted) vs hybrid MPC: online time")
    legend_outside(ax, fontsize="x-small")
    paths.append(out / f"mpc_online_time{suffix}.png")
    figure.savefig(paths[-1], dpi=120)

    if costs:
        paths.append(plot_cost_ratios(costs, out / f"mpc_cost_ratio{suffix}.png"))
    if fig4_result is not None:
        figure = Figure(figsize=(5, 5))
        plot_best(fig4_result, figure.subplots())
        figure.tight_layout()
        paths.append(out / f"fig4{suffix}.png")
        figure.savefig(paths[-1], dpi=120)
    return paths


def plot_cost_ratios(costs: Sequence[CostRecord], path: Path) -> Path:
    """Closed-loop cost of MPC over each SDP controller's, per initial state and system."""
    figure = Figure(figsize=(7.5, 4), layout="constrained")
    ax = figure.subplots()
    for offset, record in enumerate(costs):
        values = np.array(record.costs, dtype=float)
        for j, method in enumerate(record.controllers[:-1]):
            ax.scatter(np.full(len(values), offset * 4 + j), values[:, -1] / values[:, j], s=12,
                       color=f"C{j}", label=method if offset == 0 else None)
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xticks([offset * 4 + 1 for offset in range(len(costs))],
                  [record.system for record in costs])
    ax.set_ylabel("closed-loop cost MPC / SDP (one dot per initial state)")
    ax.set_title(f"Hybrid MPC (N = {costs[0].mpc_horizon}) against the SDP controllers")
    legend_outside(ax, title="SDP controller", fontsize="x-small")
    figure.savefig(path, dpi=120)
    return path


def run(out_dir: Path | str, quick: bool = False, solver: str | None = None,
        executor_name: str = "serial", workers: int = 2,
        systems: Sequence[BenchmarkSystem] | None = None,
        sections: Sequence[str] = SECTIONS) -> dict:
    """Run the sections and write the JSON and plots into ``out_dir``; return the JSON
    document as a dict (with ``"json"``, its path, and ``"plots"``).

    Raises
    ------
    OptionError
        An unknown section.
    """
    solver = solver or default_solver(quick)
    systems = benchmark_systems(quick) if systems is None else systems
    horizons = (5,) if quick else (5, 10, 20)
    formulations = ("convex-hull",) if quick else ("big-M", "convex-hull")
    cost_horizon = 5 if quick else 10
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise OptionError(f"unknown sections {sorted(unknown)}; choose from {SECTIONS}")
    suffix = ("" if tuple(sections) == SECTIONS else "_" + "_".join(sections)) \
        + ("_quick" if quick else "")
    executor, close = make_executor(executor_name, workers)
    start = time.perf_counter()
    try:
        online = [r for s in systems if "online" in s.sections and "online" in sections
                  for r in online_section(s, horizons, formulations, solver, quick)]
        costs = [cost_section(s, cost_horizon, solver, quick, executor)
                 for s in systems if "cost" in s.sections and "cost" in sections]
        fig4 = [fig4_section(s, 3 if quick else 11, executor, executor_name)
                for s in systems if "fig4" in s.sections and "fig4" in sections]
        side, checks = (side_by_side_section(quick) if "side_by_side" in sections
                        else ([], []))
        backends = backends_section(quick) if "backends" in sections else []
        valkyrie = box_valkyrie_section(quick) if "box_valkyrie" in sections else []
    finally:
        close()
    document = {
        "benchmark": "mpc_vs_sdp", "quick": quick, "mpc_solver": solver,
        "executor": executor_name, "wall_time": time.perf_counter() - start,
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "online": [asdict(r) for r in online], "cost": [asdict(r) for r in costs],
        "fig4": [asdict(record) for record, _ in fig4],
        "side_by_side": [asdict(r) for r in side], "certificate_checks": checks,
        "backends": backends, "box_valkyrie": valkyrie,
    }
    path = out / f"mpc_vs_sdp{suffix}.json"
    path.write_text(json.dumps(_json_safe(document), indent=1))
    document["plots"] = ([str(p) for p in plot(online, costs, fig4[0][1] if fig4 else None,
                                                    out, suffix)] if online else [])
    if side:
        document["plots"].append(str(plot_side_by_side(side, out, suffix)))
    document["json"] = str(path)
    return document


def _f(value, spec):
    """``value`` formatted with ``spec``; "nan" for None or NaN (JSON round trips)."""
    return "nan" if value is None or (isinstance(value, float) and np.isnan(value)) \
        else format(value, spec)


def summary(document: dict) -> list[str]:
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
        lines.append(f"side   {r['system']:14s} {label:20s} cost/MIQP(N=10) "
                     f"{_f(r['cost_ratio'], '.4f')} median step "
                     f"{_f(r['median_step_time'], '.2e')} s (max {_f(r['max_step_time'], '.2e')})"
                     f" failures {r['failures']}" + (f" {r['solver']}" if r["solver"] else ""))
    for c in document.get("certificate_checks", []):
        lines.append(f"cert   {c['system']:14s} N={c['horizon']} passed {c['passed']} worst "
                     f"{_f(c['worst'], '.2e')} J_N/V <= {_f(c['worst_bound_ratio'], '.3f')} "
                     f"({c['count']} states)")
    for r in document.get("backends", []):
        if r["error"]:
            lines.append(f"solver {r['system']:14s} N={r['horizon']} {r['solver']}: "
                         f"{r['error'][:80]}")
            continue
        lines.append(f"solver {r['system']:14s} N={r['horizon']} {r['solver']:6s} max "
                     f"{_f(max(r['seconds']), '.2f')} s median "
                     f"{_f(float(np.median(r['seconds'])), '.2f')} s, "
                     f"proven {sum(r['optimal'])}/{len(r['optimal'])}, feasible "
                     f"{sum(r['feasible'])}")
    for r in document.get("box_valkyrie", []):
        label = r["controller"] + (f" N={r['horizon']}" if r["horizon"] else "")
        lines.append(f"valk   {label:20s} recovered {sum(r['recovered'])}/{len(r['recovered'])} "
                     f"(largest {r['largest_recovered']:g} m/s) cost "
                     f"{[_f(v, '.2f') for v in r['costs']]} median step "
                     f"{_f(r['median_step_time'], '.2e')} s (max {_f(r['max_step_time'], '.2e')})")
    for r in document["fig4"]:
        counts = {m: r["best"].count(m) for m in r["methods"]}
        lines.append(f"fig4   {r['system']:14s} least-cost counts {counts} "
                     f"({r['wall_time']:.1f} s, {r['executor']})")
    return lines
