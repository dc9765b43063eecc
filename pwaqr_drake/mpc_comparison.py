"""Side by side: the PL and PWA laws, certified short-horizon MPC and MIQP MPC.

For each :class:`ComparisonSystem`, :func:`compare` runs every controller in closed loop from
each initial state and records the closed-loop cost (12) (summed until ``|x| <= tol |x0|``)
and the online seconds per control step. The reference is MIQP MPC at
:data:`REFERENCE_HORIZON`; each method's ``cost_ratio`` is the median over the states of its
cost over the reference's. Used by ``benchmarks/mpc_vs_sdp.py`` and ``pwaqr-drake reproduce``.

MIQP MPC gets the DARE cost of the origin's mode as terminal cost and, where the system has
input bounds, the maximal invariant set of that LQR as terminal set (then its cost is a
Lyapunov function too); on the 4-cell system, whose certified V holds on the whole plane,
it keeps the state box of the paper's comparison and no terminal cost.
"""

import importlib.util
import time
from dataclasses import dataclass

import numpy as np
from pydrake.math import DiscreteAlgebraicRiccatiEquation

from .bmi import synthesize_pwa
from .certified_mpc import CertifiedMPC, check_decrease, lqr_terminal
from .errors import MethodError, OutsideDomainError
from .mpc import HybridMPC, MPCSolveError
from .synthesis import synthesize_pl

#: The MIQP horizon whose closed-loop cost is the reference of the ratios.
REFERENCE_HORIZON = 10


@dataclass(frozen=True)
class ComparisonSystem:
    """One system of the comparison.

    Attributes
    ----------
    name : str
    make : callable
        ``make() -> PiecewiseAffineSystem``.
    Q, R : ndarray
    input_bounds, state_bounds : (lower, upper) or None
    pl_method : str
        ``"SDP2"`` or ``"SDP2*"`` (affine modes).
    states : ndarray, shape (k, n)
        Initial states.
    terminal : {"dare", "none"}
        The MIQP terminal cost (module docstring).
    """

    name: str
    make: object
    Q: np.ndarray
    R: np.ndarray
    input_bounds: tuple | None
    state_bounds: tuple | None
    pl_method: str
    states: np.ndarray
    terminal: str = "dare"


@dataclass(frozen=True)
class MethodRecord:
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
    return DiscreteAlgebraicRiccatiEquation(pwa.A[i], pwa.B[i], Q, R)


def miqp(system, horizon, solver):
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


def best_solver(system, horizon):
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


def timed_closed_loop(pwa, control, x0, Q, R, max_steps, tol):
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


def _receding(mpc):
    solve = mpc.solve_receding if isinstance(mpc, HybridMPC) else mpc.solve

    def control(x):
        solution = solve(x)
        if not solution.success:
            raise MPCSolveError(solution.status)
        return solution.inputs[0], bool(getattr(solution, "optimal", True))
    return control


def controllers(system, miqp_horizons=(5, 10, 20), certified_horizons=(1, 2, 3)):
    """``[(method, horizon, control, solver, certified MPC or None)]`` for :func:`compare`."""
    pwa = system.make()
    pl = synthesize_pl(pwa, system.Q, system.R, method=system.pl_method)
    pwa_law = synthesize_pwa(pwa, system.Q, system.R)
    entries = [(system.pl_method + " law", None, _law(pl.controller) if pl.success else None,
                None, None),
               ("PWA law", None, _law(pwa_law.controller) if pwa_law.success else None, None,
                None)]
    certified = [r for r in (pl, pwa_law) if r.success]
    local = None
    if system.input_bounds is not None and not np.any(pwa.c[pwa.origin_modes[0]]):
        local = lqr_terminal(pwa, system.Q, system.R, system.input_bounds)
    for horizon in certified_horizons:
        mpc = CertifiedMPC(pwa, certified, horizon, system.Q, system.R,
                           input_bounds=system.input_bounds, local_terminal=local)
        entries.append(("certified MPC", horizon, _receding(mpc), None, mpc))
    for horizon in miqp_horizons:
        solver = best_solver(system, horizon)
        entries.append(("MIQP MPC", horizon, None, solver, horizon))
    return entries


def compare(system, miqp_horizons=(5, 10, 20), certified_horizons=(1, 2, 3), max_steps=200,
            tol=1e-3, progress=None):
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
    for method, horizon, control, solver, extra in controllers(system, miqp_horizons,
                                                               certified_horizons):
        costs, times, proven = [], [], []
        for x0 in system.states:
            if method == "MIQP MPC":
                control = _receding(miqp(system, horizon, solver))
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
