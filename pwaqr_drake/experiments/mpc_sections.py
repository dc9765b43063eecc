"""The sections of :mod:`.mpc_vs_sdp`: hybrid MPC against the SDP controllers, one function each.

``online`` (:func:`online_section`), ``cost`` (:func:`cost_section`), ``fig4``
(:func:`fig4_section`), ``side_by_side`` (:func:`side_by_side_section`), ``backends``
(:func:`backends_section`) and ``box_valkyrie`` (:func:`box_valkyrie_section`), with the
records they return; :func:`.mpc_vs_sdp.run` runs them, writes the JSON and the plots.
"""

import importlib.util
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..mpc.solution import MPCSolveError
from ..synthesis.pl import synthesize_pl
from .comparison import (MethodRecord, backend_times, box_valkyrie_push_recovery, compare,
                         hybrid_mpc)
from .registry import BenchmarkSystem, benchmark_systems, grid
from .sweep import FIG4_METHODS, ClosedLoopCost, SweepResult, closed_loop_cost, run_tasks
from .sweep import sweep as sdp_sweep


#: Certified MPC horizons of the side-by-side section (N = 1..3, and 4, 5 in the full run to
#: see where the wall systems' cost gap closes).
CERTIFIED_HORIZONS = (1, 2, 3, 4, 5)


QUICK_CERTIFIED_HORIZONS = (1, 2, 3)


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
    faster than SCIP at N = 5).

    Parameters
    ----------
    quick : bool
    """
    return "scip" if not quick and importlib.util.find_spec("pyscipopt") else "bnb"


def time_law(law: Callable, states: ArrayLike, repeats: int) -> tuple[float, float]:
    """Median and max over states of the mean seconds of one ``law(x)`` call.

    Parameters
    ----------
    law : Callable
    states : array_like
    repeats : int
    """
    times = []
    for x in states:
        start = time.perf_counter()
        for _ in range(repeats):
            law(x)
        times.append((time.perf_counter() - start) / repeats)
    return float(np.median(times)), float(np.max(times))


def online_section(system: BenchmarkSystem, horizons: Sequence[int],
                   formulations: Sequence[str], solver: str, quick: bool) -> list[OnlineRecord]:
    """Seconds per step of the PL law and of one MIQP solve per horizon and formulation.

    Parameters
    ----------
    system : BenchmarkSystem
    horizons : Sequence[int]
    formulations : Sequence[str]
    solver : str
    quick : bool
    """
    # Every third state of the full grid: the per-step times vary little across states.
    states = system.grid_states[::1 if quick else 3]
    pwa = system.make()
    law = synthesize_pl(pwa, system.Q, system.R, method=system.pl_method).law
    median, worst = time_law(law, states, repeats=200 if quick else 2000)
    records = [OnlineRecord(system.name, system.pl_method, None, None, None, median, worst,
                            (), 1.0)]
    for horizon in horizons:
        for formulation in formulations:
            mpc = hybrid_mpc(system, horizon, solver, formulation, invariant_terminal=False)
            solutions = [mpc.solve(x) for x in states]
            times = [s.solve_time for s in solutions]
            records.append(OnlineRecord(
                system.name, f"MPC-{solver}", horizon, formulation, mpc.num_binaries,
                float(np.median(times)), float(np.max(times)),
                tuple(str(s.status) for s in solutions), float(np.median(times)) / median))
    return records


def mpc_closed_loop(system: BenchmarkSystem, horizon: int, formulation: str, solver: str,
                    x0: ArrayLike) -> ClosedLoopCost:
    """Closed-loop cost of receding-horizon MPC from ``x0`` (a picklable task).

    Parameters
    ----------
    system : BenchmarkSystem
    horizon : int
    formulation, solver : str
    x0 : array_like
    """
    mpc = hybrid_mpc(system, horizon, solver, formulation, invariant_terminal=False)
    try:
        return closed_loop_cost(mpc.pwa, mpc.control, x0, system.Q, system.R,
                                max_steps=system.max_steps, tol=system.tol)
    except MPCSolveError:
        return ClosedLoopCost(cost=np.nan, steps=0, converged=False)


def cost_section(system: BenchmarkSystem, horizon: int, solver: str, quick: bool,
                 executor: Executor | None) -> CostRecord:
    """Closed-loop costs of the SDP controllers and of receding-horizon MPC per state.

    Parameters
    ----------
    system : BenchmarkSystem
    horizon : int
    solver : str
    quick : bool
    executor : Executor
    """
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
    """The Fig. 4 sweep on a ``points x points`` grid: its record and the sweep result.

    Parameters
    ----------
    system : BenchmarkSystem
    points : int
    executor : Executor
    executor_name : str
    """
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


def side_by_side_section(quick: bool) -> tuple[list[MethodRecord], list[dict]]:
    """:func:`compare` on every :func:`benchmark_systems` entry.

    Parameters
    ----------
    quick : bool
    """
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
    pendulum-and-wall problem (N = 10, 20; quick: 10), from the benchmark's initial states.

    Parameters
    ----------
    quick : bool
    """
    four, pendulum = benchmark_systems(quick)[:2]
    records = backend_times(four, (5,) if quick else (5, 10, 20), four.states)
    records += backend_times(pendulum, (10,) if quick else (10, 20), pendulum.states)
    return [asdict(r) for r in records]


def box_valkyrie_section(quick: bool) -> list[dict]:
    """:func:`box_valkyrie_push_recovery` (MIQP MPC on a few pushes only: it is slow).

    Parameters
    ----------
    quick : bool
    """
    if quick:
        records = box_valkyrie_push_recovery([1.0], certified_horizons=(1,), miqp_horizon=2,
                                             steps=40)
    else:
        records = box_valkyrie_push_recovery(np.round(np.arange(0.2, 2.01, 0.2), 3),
                                             certified_horizons=(1, 2, 3), miqp_horizon=5,
                                             miqp_pushes=[0.6, 1.2], steps=100)
    return [asdict(r) for r in records]
