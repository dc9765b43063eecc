"""Side by side: the PL and PWA laws, certified short-horizon MPC and MIQP MPC.

For each :class:`~.registry.BenchmarkSystem`, :func:`compare` runs every controller in
closed loop from each initial state and records the closed-loop cost (12) (summed until
``|x| <= tol |x0|``) and the online seconds per control step. The reference is MIQP MPC at
:data:`REFERENCE_HORIZON`; each method's ``cost_ratio`` is the median over the states of its
cost over the reference's. Used by :mod:`.mpc_vs_sdp` and :mod:`.mpc_baseline`.

MIQP MPC gets the DARE cost of the origin's mode as terminal cost and, where the system has
input bounds, the maximal invariant set of that LQR as terminal set (then its cost is a
Lyapunov function too); on the 4-cell system, whose certified V holds on the whole plane,
it keeps the state box of the paper's comparison and no terminal cost.

:func:`box_valkyrie_push_recovery` runs the same controllers through the box Valkyrie's push
experiment on its contact plant (:mod:`pwaqr_drake.systems.box_valkyrie`), each MPC in an
:class:`~pwaqr_drake.drake.systems.MPCController`.
"""

import importlib.util
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MethodError, OutsideDomainError
from ..drake.systems import MPCController
from ..model.control import lqr
from ..model.pwa import PiecewiseAffineSystem
from ..mpc.certified import CertifiedMPC
from ..mpc.decrease import check_decrease
from ..mpc.hybrid import HybridMPC
from ..mpc.solution import MPCSolution, MPCSolveError
from ..mpc.terminal import lqr_terminal
from ..records import CompactRepr
from ..synthesis.pl import synthesize_pl
from ..synthesis.pwa_bmi import synthesize_pwa
from .progress import stage
from .registry import BenchmarkSystem

#: The MIQP horizon whose closed-loop cost is the reference of the ratios.
REFERENCE_HORIZON = 10


@dataclass(frozen=True, eq=False, repr=False)
class MethodRecord(CompactRepr):
    """Closed-loop cost and online time of one controller on one system.

    Attributes
    ----------
    system, method : str
    horizon : int or None
    costs : tuple of float
        Per initial state; NaN where the loop failed (infeasible MPC, left the domain, not
        converged).
    median_step_time, max_step_time : float
        Over all closed-loop steps of all states (seconds).
    cost_ratio : float
        Median over the states of cost / the reference MIQP's cost (NaN without pairs).
    failures : int
    proven_fraction : float or None
        MIQP: the fraction of steps whose plan the solver proved optimal.
    solver : str or None
    """

    system: str
    method: str
    horizon: int | None
    costs: tuple
    median_step_time: float
    max_step_time: float
    cost_ratio: float
    failures: int
    proven_fraction: float | None
    solver: str | None


def _dare(pwa, Q, R):
    i = pwa.origin_modes[0]
    return lqr(pwa.A[i], pwa.B[i], Q, R).P


def miqp(system: BenchmarkSystem, horizon: int, solver: str) -> HybridMPC:
    """The :class:`HybridMPC` of ``system`` (module docstring for its terminal ingredients)."""
    pwa = system.make()
    terminal_cost = terminal_set = None
    if system.terminal == "dare":
        terminal_cost = _dare(pwa, system.Q, system.R)
        if system.input_bounds is not None:
            terminal_set = lqr_terminal(pwa, system.Q, system.R, system.input_bounds).region
    return HybridMPC(pwa, horizon, system.Q, system.R, terminal_cost=terminal_cost,
                     terminal_set=terminal_set, input_bounds=system.input_bounds,
                     state_bounds=system.state_bounds, solver=solver)


def best_solver(system: BenchmarkSystem, horizon: int) -> str:
    """Gurobi when ``gurobipy`` is installed and its licence takes the model, else SCIP when
    installed, else Drake's branch and bound."""
    if importlib.util.find_spec("gurobipy"):
        try:
            mpc = miqp(system, horizon, "gurobi")
            mpc.solve(system.states[0])
            return "gurobi"
        except (MethodError, OutsideDomainError):
            pass
    return "scip" if importlib.util.find_spec("pyscipopt") else "bnb"


def timed_closed_loop(pwa: PiecewiseAffineSystem, control: Callable, x0: ArrayLike, Q: ArrayLike,
                      R: ArrayLike, max_steps: int, tol: float
                      ) -> tuple[float, list[float], list[bool]]:
    """Run ``u = control(x)`` from ``x0``; return ``(cost or NaN, step seconds, proven)``.

    ``control`` returns ``(u, proven)``. The run fails (NaN) when the controller raises
    :class:`MPCSolveError`, the state leaves the domain, or ``max_steps`` pass first.
    """
    Qs, Rs = pwa.per_mode_costs(Q, R)
    x = np.asarray(x0, dtype=float)
    threshold = tol * max(1.0, float(np.linalg.norm(x)))
    cost, times, proven = 0.0, [], []
    for _ in range(max_steps):
        if np.linalg.norm(x) <= threshold:
            return cost, times, proven
        try:
            i = pwa.mode_of(x)
            start = time.perf_counter()
            u, optimal = control(x)
            times.append(time.perf_counter() - start)
        except (MPCSolveError, OutsideDomainError):
            return np.nan, times, proven
        proven.append(optimal)
        cost += float(x @ Qs[i] @ x + u @ Rs[i] @ u)
        x = pwa.step(x, u)
    return np.nan, times, proven


def _law(law):
    return lambda x: (law(x), True)


def _receding(solve: Callable[[np.ndarray], MPCSolution]) -> Callable:
    """``x -> (u_0, proven optimal)`` of ``solve`` (an MPC's ``solve_receding``, or its
    ``solve`` for the exact optimum at every step); raises MPCSolveError without a plan."""
    def control(x):
        solution = solve(x)
        if not solution.success:
            raise MPCSolveError(str(solution.status))
        return solution.inputs[0], solution.optimal
    return control


def controllers(system: BenchmarkSystem, miqp_horizons: Sequence[int] = (5, 10, 20),
                certified_horizons: Sequence[int] = (1, 2, 3)) -> list[tuple]:
    """``[(method, horizon, control, solver, certified MPC or None)]`` for :func:`compare`."""
    pwa = system.make()
    pl = synthesize_pl(pwa, system.Q, system.R, method=system.pl_method)
    pwa_law = synthesize_pwa(pwa, system.Q, system.R)
    entries = [(system.pl_method + " law", None, _law(pl.law) if pl.success else None,
                None, None),
               ("PWA law", None, _law(pwa_law.law) if pwa_law.success else None, None,
                None)]
    certified = [r for r in (pl, pwa_law) if r.success]
    local = None
    if system.input_bounds is not None and not np.any(pwa.c[pwa.origin_modes[0]]):
        local = lqr_terminal(pwa, system.Q, system.R, system.input_bounds)
    for horizon in certified_horizons:
        mpc = CertifiedMPC(pwa, certified, horizon, system.Q, system.R,
                           input_bounds=system.input_bounds, local_terminal=local)
        entries.append(("certified MPC", horizon, _receding(mpc.solve), None, mpc))
    for horizon in miqp_horizons:
        solver = best_solver(system, horizon)
        entries.append(("MIQP MPC", horizon, None, solver, horizon))
    return entries


def compare(system: BenchmarkSystem, miqp_horizons: Sequence[int] = (5, 10, 20),
            certified_horizons: Sequence[int] = (1, 2, 3), max_steps: int = 200,
            tol: float = 1e-3, progress: Callable[[str], object] | None = None
            ) -> tuple[tuple[MethodRecord, ...], dict]:
    """Closed-loop cost and online time of every controller (module docstring).

    Returns
    -------
    records : tuple of MethodRecord
    checks : dict
        ``{horizon: DecreaseCheck}`` of certified MPC on the initial states and their
        closed-loop successors.
    """
    pwa = system.make()
    rows, checks = [], {}
    stage(f"{system.name}: synthesis of the laws")
    for method, horizon, control, solver, extra in controllers(system, miqp_horizons,
                                                               certified_horizons):
        stage(f"{system.name}: {method}" + (f" N={horizon}" if horizon else ""))
        costs, times, proven = [], [], []
        for x0 in system.states:
            if method == "MIQP MPC":
                control = _receding(miqp(system, horizon, solver).solve_receding)
            if control is None:
                costs.append(np.nan)
                continue
            cost, step_times, step_proven = timed_closed_loop(pwa, control, x0, system.Q,
                                                              system.R, max_steps, tol)
            costs.append(cost)
            times += step_times
            proven += step_proven
            if progress:
                progress(f"{system.name} {method} N={horizon} x0={np.round(x0, 3)}: {cost:.4g}")
        if method == "certified MPC":
            checks[horizon] = check_decrease(extra, system.states)
        rows.append((method, horizon, costs, times, proven, solver))
    reference = next((np.array(r[2]) for r in rows
                      if r[0] == "MIQP MPC" and r[1] == REFERENCE_HORIZON), None)
    records = []
    for method, horizon, costs, times, proven, solver in rows:
        costs = np.array(costs, dtype=float)
        ratio = np.nan
        if reference is not None:
            pairs = costs / reference
            pairs = pairs[np.isfinite(pairs)]
            ratio = float(np.median(pairs)) if len(pairs) else np.nan
        records.append(MethodRecord(
            system=system.name, method=method, horizon=horizon, costs=tuple(costs.tolist()),
            median_step_time=float(np.median(times)) if times else np.nan,
            max_step_time=float(np.max(times)) if times else np.nan, cost_ratio=ratio,
            failures=int(np.sum(~np.isfinite(costs))),
            proven_fraction=float(np.mean(proven)) if method == "MIQP MPC" and proven else None,
            solver=solver))
    return tuple(records), checks


@dataclass(frozen=True, eq=False, repr=False)
class BackendRecord(CompactRepr):
    """Single MIQP solves of one back end on one system's problem.

    Attributes
    ----------
    system : str
    horizon : int
    solver : str
    seconds, optimal, feasible, statuses, costs : tuple
        Per initial state (cost NaN without a plan).
    error : str
        Why the back end refused the problem ("" if it did not).
    """

    system: str
    horizon: int
    solver: str
    seconds: tuple
    optimal: tuple
    feasible: tuple
    statuses: tuple
    costs: tuple
    error: str


def backend_times(system: BenchmarkSystem, horizons: Sequence[int], states: ArrayLike
                  ) -> tuple[BackendRecord, ...]:
    """Time to proven optimality of every installed back end on the MIQP of ``system``
    (:func:`miqp`: on the wall systems the DARE terminal cost and the LQR-invariant terminal
    set) from each of ``states``, one cold solve each."""
    solvers = [name for name, package in (("gurobi", "gurobipy"), ("scip", "pyscipopt"),
                                          ("bnb", None))
               if package is None or importlib.util.find_spec(package)]
    records = []
    for horizon in horizons:
        for solver in solvers:
            try:
                mpc = miqp(system, horizon, solver)
                solutions = [mpc.solve(x) for x in states]
            except MethodError as error:
                records.append(BackendRecord(system.name, horizon, solver, (), (), (), (), (),
                                             str(error)))
                continue
            records.append(BackendRecord(
                system=system.name, horizon=horizon, solver=solver,
                seconds=tuple(s.solve_time for s in solutions),
                optimal=tuple(s.optimal for s in solutions),
                feasible=tuple(s.success for s in solutions),
                statuses=tuple(str(s.status) for s in solutions),
                costs=tuple(float(s.cost) for s in solutions), error=""))
    return tuple(records)


@dataclass(frozen=True, eq=False, repr=False)
class PushRecord(CompactRepr):
    """Push recovery of one controller on the box Valkyrie's contact plant.

    Attributes
    ----------
    controller : str
    horizon : int or None
    pushes : tuple of float
        Initial CoM x-velocities [m/s].
    recovered : tuple of bool
    costs : tuple of float
        The cost (12) in PWA coordinates of each run (over the steps it lasted).
    largest_recovered : float
        The largest push below which every push was recovered.
    median_step_time, max_step_time : float
        Seconds per control step over all runs.
    proven_fraction : float or None
        MIQP: fraction of the steps proven optimal.
    shift_feasible_fraction : float or None
        Certified MPC: fraction of the steps whose shifted plan was feasible (where it is,
        ``J_N`` decreases by the stage cost).
    solver : str or None
    """

    controller: str
    horizon: int | None
    pushes: tuple
    recovered: tuple
    costs: tuple
    largest_recovered: float
    median_step_time: float
    max_step_time: float
    proven_fraction: float | None
    shift_feasible_fraction: float | None
    solver: str | None


def box_valkyrie_push_recovery(pushes, certified_horizons=(1, 2), miqp_horizon=5,
                               miqp_pushes=None, miqp_solver="bnb", steps=100,
                               input_limit=5.0):
    """SDP2*, certified MPC and MIQP MPC on the box Valkyrie's push-recovery experiment.

    Certified MPC uses the SDP2* ``V`` as terminal cost *without* the sublevel constraint
    (``level=None``): the invariant level of the 12-D domain (friction cones, reach) is
    tiny (``c ~ 0.03`` against ``V ~ 200`` after a 1 m/s push), so the constraint would make
    every push infeasible; each step still reports whether its shifted plan is feasible.
    MIQP MPC gets the DARE terminal cost of the no-contact mode and the input bounds
    ``|u| <= input_limit`` it needs (the modes' ``B_i`` differ; SDP2*'s inputs stay below
    1.5 m/s at a 1 m/s push).

    Parameters
    ----------
    pushes : sequence of float
    certified_horizons : sequence of int
    miqp_horizon : int or None
        None skips MIQP MPC.
    miqp_pushes : sequence of float, optional
        The pushes MIQP MPC is run on (it is slow); all when omitted.
    miqp_solver : str
    steps : int
        Control steps per push.
    input_limit : float

    Returns
    -------
    tuple of PushRecord
    """
    from . import box_valkyrie as experiment
    from ..systems import box_valkyrie as robot

    params = robot.BoxValkyrieParameters()
    pwa = robot.make_system(params)
    Q, R = robot.cost_matrices(params)
    sdp = experiment.synthesize(params)
    if not sdp.success:
        raise MethodError(f"SDP2* on the box Valkyrie failed: {sdp.message}")
    entries = [("SDP2* law", None, lambda: sdp.law, pushes, None)]
    for horizon in certified_horizons:
        mpc = CertifiedMPC(pwa, sdp, horizon, Q, R, level=None)
        entries.append(("certified MPC", horizon, lambda mpc=mpc: MPCController(mpc), pushes,
                        None))
    if miqp_horizon is not None:
        bounds = (-input_limit * np.ones(pwa.num_inputs), input_limit * np.ones(pwa.num_inputs))
        terminal = _dare(pwa, Q, R)

        def make_miqp():
            return MPCController(HybridMPC(pwa, miqp_horizon, Q, R, terminal_cost=terminal,
                                           input_bounds=bounds, solver=miqp_solver))
        entries.append(("MIQP MPC", miqp_horizon, make_miqp,
                        pushes if miqp_pushes is None else miqp_pushes, miqp_solver))
    records = []
    for name, horizon, make, chosen, solver in entries:
        recovered, costs, times, proven, shifted = [], [], [], [], []
        for push in chosen:
            stage(f"box_valkyrie: {name}" + (f" N={horizon}" if horizon else "")
                  + f", push {push:g} m/s")
            controller = make()
            run = experiment.simulate_push(controller, push, params, steps=steps)
            recovered.append(run.recovered)
            costs.append(run.cost)
            if isinstance(controller, MPCController):
                times += controller.step_times
                solved = [s for s in controller.solutions if s.success]
                # Reported only where they apply: proofs for the MIQP, shifts for certified MPC.
                proven += [s.optimal for s in solved]
                shifted += [s.shift_feasible for s in solved]
            else:
                # The law is timed per call on the PWA states of the run.
                T, t = robot.state_map(params)
                times += _law_times(controller, run.plant_states @ T.T + t)
        best = 0.0
        for push, ok in sorted(zip(chosen, recovered)):
            if not ok:
                break
            best = push
        records.append(PushRecord(
            controller=name, horizon=horizon, pushes=tuple(float(p) for p in chosen),
            recovered=tuple(bool(r) for r in recovered), costs=tuple(costs),
            largest_recovered=float(best),
            median_step_time=float(np.median(times)) if times else np.nan,
            max_step_time=float(np.max(times)) if times else np.nan,
            proven_fraction=float(np.mean(proven)) if solver and proven else None,
            shift_feasible_fraction=(float(np.mean(shifted))
                                     if name == "certified MPC" and shifted else None),
            solver=solver))
    return tuple(records)


def _law_times(law, states):
    """Seconds of one call of ``law`` at each of ``states`` that lies in a cell."""
    times = []
    for x in states:
        try:
            start = time.perf_counter()
            law(x)
            times.append(time.perf_counter() - start)
        except OutsideDomainError:
            continue
    return times
