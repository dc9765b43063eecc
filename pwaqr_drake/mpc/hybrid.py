"""Hybrid MPC of a PWA system by mixed-integer QP: the baseline the paper argues against.

At every control step, from the measured state ``x_0``, :class:`HybridMPC` solves

    minimize   sum_{k<N} x_k' Q_{i(k)} x_k + u_k' R_{i(k)} u_k + x_N' P_N x_N
    subject to x_{k+1} = A_{i(k)} x_k + B_{i(k)} u_k + c_{i(k)},  x_k in X_{i(k)} (eq. (1)),
               x_k in X (state bounds), u_k in U (input bounds),

over the inputs *and* the mode sequence ``i(0..N-1)``: the finite-horizon truncation of the
cost (12) with the PWA dynamics (1), as a mixed-integer QP in one of two formulations
(:class:`~pwaqr_drake.mpc.options.Formulation`, the program in :mod:`pwaqr_drake.mpc.miqp`).
Both need a *bounded* state set (``state_bounds``, or a bounded domain of the PWA system);
the inputs need bounds only when they are split per mode (mode-dependent ``B_i`` or ``R_i``).

The back ends (:mod:`pwaqr_drake.mpc.backends`: Gurobi, SCIP, MOSEK and the branch and bound
of :mod:`pwaqr_drake.mpc.branch_and_bound`) and their limits are the settings
(:class:`~pwaqr_drake.mpc.options.MPCOptions`, given as ``options=`` or as keywords). The
reported ``cost`` is re-evaluated from the returned plan (inputs and modes, re-simulated from
``x_0``), not read from the solver's objective, which for SCIP is an epigraph variable
accurate only to its feasibility tolerance. In receding horizon (:meth:`HybridMPC.control`)
SCIP and Gurobi are warm started from the shifted previous plan.

An optional terminal set ``x_N in X_N`` (an HPolyhedron) makes the terminal cost a
certificate: with ``X_N`` invariant under a terminal controller whose cost-to-go is
``x'P_N x`` (e.g. :func:`~pwaqr_drake.model.invariant.maximal_invariant_set` of the LQR closed
loop of the origin's mode, with ``P_N`` its DARE solution), the MPC cost is a Lyapunov
function (``docs/mpc_comparison.md``). :func:`pwaqr_drake.mpc.brute_force.brute_force` is the
reference.

:class:`HybridMPC` is a thin online shell (it meets :class:`~pwaqr_drake.mpc.solution.
RecedingHorizon`): its problem is an :class:`~pwaqr_drake.mpc.problem.MPCProblem`
(:func:`hybrid_problem`), which the MIQP and the brute force read.
"""

import dataclasses
import time

import numpy as np
from numpy.typing import ArrayLike
from pydrake.geometry.optimization import HPolyhedron

from ..errors import CostError, MethodError, ModelError, OptionError, ShapeError
from ..model.cells import bounding_box
from ..model.invariant import bounds_polyhedron, checked_polyhedron
from ..model.pwa import PiecewiseAffineSystem
from ..model.quadratic import PiecewiseQuadratic
from ..records import SolveStatus
from ..validation import as_array, integer
from .backends import AUTO_ORDER, make_backend, start_backend
from .miqp import ModeMIQP
from .options import Formulation, MIQPSolver, MPCOptions, choice, mpc_options
from .plan_check import plan_violations
from .problem import MPCProblem, TerminalKind, TerminalPiece, input_rows
from .solution import MPCSolution, MPCSolveError, no_plan

__all__ = ["BACKEND_GAP_SHARE", "HybridMPC", "hybrid_problem"]

#: The share of the stated gap a back end is asked to prove: "optimal" is reported only when
#: its bound, in the original units, is within the stated gap of the re-evaluated cost.
BACKEND_GAP_SHARE = 0.5


class HybridMPC:
    """Receding-horizon hybrid MPC of a PWA system as a Drake ``MathematicalProgram`` MIQP.

    The program (:class:`~pwaqr_drake.mpc.miqp.ModeMIQP`) is built once; each :meth:`solve`
    fixes ``x_0`` and solves.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    horizon : int
        Number of steps ``N`` (``N`` inputs, ``N`` binary mode vectors).
    Q, R : array_like or sequence of array_like
        Stage costs of (12), shared or one per mode.
    terminal_cost : (n, n) array_like, optional
        ``P_N`` of the terminal cost ``x_N' P_N x_N``; zero when omitted.
    terminal_set : HPolyhedron, optional
        ``X_N``: the constraint ``x_N in X_N`` (e.g.
        :func:`~pwaqr_drake.model.invariant.maximal_invariant_set`).
    input_bounds : (lower, upper) or HPolyhedron, optional
        The input set ``U``. Required when the modes' ``B_i`` or ``R_i`` differ.
    state_bounds : (lower, upper) or HPolyhedron, optional
        Intersected with the PWA domain to give ``X``; imposed on ``x_1 .. x_N``. ``X`` must be
        bounded, so this is required when the domain is unbounded.
    formulation : Formulation or {"convex-hull", "big-M"}
        The hull is the default: its relaxation is at least as tight. A string is converted
        to the :class:`~pwaqr_drake.mpc.options.Formulation` member.
    options : MPCOptions, optional
        How the MIQP is solved: back end (``solver``, ``"auto"`` by default), relaxation
        solver, ``time_limit``, ``gap``, ``warm_start``, ``solver_options``
        (:class:`~pwaqr_drake.mpc.options.MPCOptions`).
    **overrides
        Fields of :class:`~pwaqr_drake.mpc.options.MPCOptions` given as keywords
        (``solver="scip"``), applied over ``options``.

    Attributes
    ----------
    problem : MPCProblem
        The problem (:func:`hybrid_problem`): what the MIQP and
        :func:`~pwaqr_drake.mpc.brute_force.brute_force` read.
    options : MPCOptions
        The settings in force (``options`` with the ``overrides``).
    miqp : ModeMIQP
        The mixed-integer program, its variables and the modes that meet ``X``.
    solver : MIQPSolver
        The back end that runs (with ``"auto"``, the one picked; it changes when Gurobi's
        size-limited licence refuses the model at the first solve); each
        :class:`MPCSolution` names it, and why in ``solver_note``.
    requested_solver : MIQPSolver
        ``options.solver``.

    Raises
    ------
    ShapeError
        Bad bounds or terminal cost shape, or non-numeric bounds.
    OptionError
        ``horizon`` not a positive integer; an unknown option keyword, or a bad option value
        (:class:`~pwaqr_drake.mpc.options.MPCOptions`).
    CostError
        ``Q``, ``R`` or ``terminal_cost`` not finite, symmetric PSD (``R`` PD).
    ModelError
        ``X`` is unbounded, or the inputs must be split per mode and ``U`` is missing or
        unbounded.
    MethodError
        Unknown formulation or solver, or the solver is not installed or not licensed
        (Gurobi's size-limited licence is reported when :meth:`solve` meets it).
    """

    def __init__(self, pwa: PiecewiseAffineSystem, horizon: int, Q: ArrayLike, R: ArrayLike,
                 terminal_cost: ArrayLike | None = None,
                 input_bounds: tuple | HPolyhedron | None = None,
                 state_bounds: tuple | HPolyhedron | None = None, *,
                 terminal_set: HPolyhedron | None = None,
                 formulation: Formulation | str = Formulation.CONVEX_HULL,
                 options: MPCOptions | None = None, **overrides) -> None:
        if not isinstance(pwa, PiecewiseAffineSystem):
            raise ModelError(f"pwa must be a PiecewiseAffineSystem; got {type(pwa).__name__}")
        horizon = integer(horizon, "horizon", minimum=1)
        self.formulation = choice(Formulation, formulation, "formulation")
        self.options = mpc_options(options, **overrides)
        self.pwa, self.horizon = pwa, int(horizon)
        self.requested_solver = self.options.solver
        self.problem = hybrid_problem(pwa, self.horizon, *pwa.per_mode_costs(Q, R),
                                      terminal_cost, input_bounds, state_bounds, terminal_set)
        self._previous = None
        self.miqp = ModeMIQP(self.problem, self.formulation)
        self._candidates = list(AUTO_ORDER if self.requested_solver is MIQPSolver.AUTO
                                else (self.requested_solver,))
        self.solver_note = ""
        self._fallback = None
        self._next_backend()

    def _next_backend(self, reason: str | None = None) -> None:
        """Start the first remaining candidate back end (:func:`~pwaqr_drake.mpc.backends.
        start_backend`); ``reason`` says why the previous one was dropped."""
        notes = [self.solver_note] if self.solver_note else []
        if reason:
            notes.append(reason)
        self.solver, self._backend, self.solver_note = start_backend(
            self.miqp, self._backend_options(self.options), self._candidates, notes)

    @staticmethod
    def _backend_options(options: MPCOptions) -> MPCOptions:
        """The options a back end gets: the stated gap times :data:`BACKEND_GAP_SHARE`, so
        that its proof leaves room for the re-evaluation of the plan's cost in the original
        units (its objective is accurate only to its own tolerances)."""
        return dataclasses.replace(options, gap=options.gap * BACKEND_GAP_SHARE)

    @property
    def num_binaries(self) -> int:
        """Number of binary variables, ``N`` times the number of modes that meet ``X``."""
        return self.miqp.num_binaries

    def solve(self, x0: ArrayLike, initial_plan: tuple | None = None) -> MPCSolution:
        """Solve the MIQP from ``x0`` and return the :class:`~pwaqr_drake.mpc.solution.
        MPCSolution`.

        Parameters
        ----------
        x0 : (n,) array_like
        initial_plan : (inputs, modes), optional
            A guessed plan, ``(N, m)`` inputs and ``N`` modes: SCIP and Gurobi start from it
            (re-simulated from ``x0``; a start that violates a constraint is discarded by
            the solver); the other back ends ignore it.

        Raises
        ------
        ShapeError
            ``x0`` has the wrong shape or non-finite entries; ``initial_plan`` is not a pair
            of ``(N, m)`` inputs and ``N`` modes.
        ModelError
            ``initial_plan`` has non-finite inputs.
        OptionError
            A mode of ``initial_plan`` is not an integer or cannot be active in ``X``.
        OutsideDomainError
            ``x0`` lies outside ``X``.
        MethodError
            Gurobi refused the model (its licence).
        """
        x0 = self.problem.check_state(x0)
        start = time.perf_counter()
        self.miqp.fix_start(x0, self.pwa.mode_of(x0))
        guess = None
        if initial_plan is not None:
            inputs, modes = self._check_plan(initial_plan)
            states, cost = self.plan_cost(x0, inputs, modes)
            guess = self.miqp.assignment(states, inputs, modes, cost)
        while True:
            try:
                status, note, gap, values = self._backend.solve(self.miqp, x0, guess)
                break
            except MethodError as error:
                # Gurobi's size-limited licence is only known at the first solve.
                if self.requested_solver is not MIQPSolver.AUTO or not self._candidates:
                    raise
                self._next_backend(f"{self.solver} refused: {error}")
        solver, solver_note = self.solver, self.solver_note
        plan = None if values is None else self.miqp.read_plan(values)
        refused = [] if plan is None else plan_violations(self.problem, x0, *plan)
        if refused and self.solver is not MIQPSolver.BNB:
            # A back end's plan is a candidate only (mpc/plan_check.py): one that fails the
            # re-check is replaced by the built-in branch and bound's.
            if self._fallback is None:
                # The back end's own options (a Gurobi TimeLimit) mean nothing to it.
                self._fallback = make_backend(
                    self.miqp, self._backend_options(
                        dataclasses.replace(self.options, solver_options=None)),
                    MIQPSolver.BNB)
            status, note, gap, values = self._fallback.solve(self.miqp, x0, None)
            solver = MIQPSolver.BNB
            solver_note = (f"{self.solver}'s plan failed the re-check ({refused[0]}); the "
                           "branch and bound's plan is used")
            plan = None if values is None else self.miqp.read_plan(values)
            refused = [] if plan is None else plan_violations(self.problem, x0, *plan)
        seconds = time.perf_counter() - start
        record = dict(solver=solver, solver_note=solver_note, solver_status=note)
        if refused:
            record["solver_note"] = f"{solver_note}; the plan fails the re-check: {refused[0]}"
            return no_plan(x0, self.horizon, self.pwa.num_inputs, SolveStatus.UNRESOLVED,
                           seconds, **record)
        if plan is None:
            return no_plan(x0, self.horizon, self.pwa.num_inputs, status, seconds, **record)
        inputs, modes = plan
        states, cost = self.plan_cost(x0, inputs, modes)
        gap = self._verified_gap(cost, values, gap)
        if status is SolveStatus.OPTIMAL and not gap <= self.options.gap:
            # "Optimal" is the back end's word in its units; it stands only when its proven
            # bound, in the original units, is within the stated gap of the checked cost.
            status = SolveStatus.SUBOPTIMAL
            record["solver_note"] = "; ".join(filter(None, [record["solver_note"], (
                f"{solver} called the plan optimal, but its proven bound is {gap:.3g} "
                f"(relative) below the re-evaluated cost (> gap {self.options.gap:g})")]))
        return MPCSolution(x0=x0, inputs=inputs, states=states, modes=modes, cost=cost,
                           status=status, solve_time=seconds, terminal_piece=0, gap=gap,
                           **record)

    def _verified_gap(self, cost: float, values, gap: float) -> float:
        """The proven relative gap of a checked plan of cost ``cost`` (original units): the
        back end's lower bound (its ``gap`` below its own objective at ``values``, in the
        program's normalized units) mapped to the original units, against ``cost``. NaN
        without a bound; 0 for a plan of cost 0 (the costs are nonnegative)."""
        if cost == 0.0:
            return 0.0
        objective = self.miqp.objective(values)
        bound = (objective - gap * abs(objective)) * self.miqp.cost_scale
        if not np.isfinite(bound):
            return np.nan
        return max(0.0, cost - bound) / abs(cost)

    def plan_cost(self, x0: ArrayLike, inputs: ArrayLike,
                  modes: ArrayLike) -> tuple[np.ndarray, float]:
        """The states of a plan re-simulated with its modes from ``x0``, and its cost.

        Parameters
        ----------
        x0 : (n,) array_like
        inputs : (N, m) array_like
        modes : (N,) array_like of int

        Returns
        -------
        states : ndarray, shape (N + 1, n)
        cost : float
            ``sum_k x_k'Q_{i(k)} x_k + u_k'R_{i(k)} u_k + x_N'P_N x_N``.
        """
        pwa, problem = self.pwa, self.problem
        states, cost = [np.asarray(x0, dtype=float)], 0.0
        for u, i in zip(inputs, modes):
            x = states[-1]
            cost += float(x @ problem.Q[i] @ x + u @ problem.R[i] @ u)
            states.append(pwa.A[i] @ x + pwa.B[i] @ u + pwa.c[i])
        cost += problem.pieces[0].value(states[-1])
        return np.array(states), cost

    def _check_plan(self, plan: tuple) -> tuple[np.ndarray, list]:
        """``plan = (inputs, modes)`` checked: ``(N, m)`` finite inputs, ``N`` modes that
        have binaries here."""
        try:
            inputs, modes = plan
            modes = list(modes)
        except (TypeError, ValueError) as error:
            raise ShapeError("initial_plan must be a pair (inputs, modes)") from error
        N = self.horizon
        inputs = as_array(inputs, (N, self.pwa.num_inputs), "initial_plan inputs")
        if len(modes) != N:
            raise ShapeError(f"initial_plan needs {N} modes; got {len(modes)}")
        modes = [integer(i, "initial_plan mode") for i in modes]
        if any(i not in self.miqp.modes for i in modes):
            raise OptionError(f"initial_plan modes {modes}: only modes {self.miqp.modes} meet the "
                              "MPC state set")
        return inputs, modes

    def reset(self) -> None:
        """Forget the previous plan (the next :meth:`solve_receding` starts cold)."""
        self._previous = None

    def solve_receding(self, x: ArrayLike) -> MPCSolution:
        """:meth:`solve` from ``x`` as one step of the receding horizon: with ``warm_start``,
        started from the previous plan shifted by one step (its last mode repeated with a
        zero input).

        Parameters
        ----------
        x : (n,) array_like
            The measured state.
        """
        guess = None
        if self.options.warm_start and self._previous is not None:
            inputs, modes = self._previous
            guess = (np.vstack([inputs[1:], np.zeros((1, inputs.shape[1]))]),
                     list(modes[1:]) + [modes[-1]])
        solution = self.solve(x, initial_plan=guess)
        self._previous = (solution.inputs, solution.modes) if solution.success else None
        return solution

    def control(self, x: ArrayLike) -> np.ndarray:
        """The receding-horizon control ``u_0`` at ``x`` (a controller for ``pwa.simulate``),
        by :meth:`solve_receding`.

        Parameters
        ----------
        x : (n,) array_like
            The measured state.

        Raises
        ------
        MPCSolveError
            The solver returned no plan.
        """
        solution = self.solve_receding(x)
        if not solution.success:
            raise MPCSolveError(f"hybrid MPC from x = {solution.x0} failed: {solution.status}")
        return solution.inputs[0]


def hybrid_problem(pwa: PiecewiseAffineSystem, horizon: int, Q: tuple, R: tuple,
                   terminal_cost: ArrayLike | None, input_bounds: tuple | HPolyhedron | None,
                   state_bounds: tuple | HPolyhedron | None,
                   terminal_set: HPolyhedron | None) -> MPCProblem:
    """The problem of a hybrid MPC: every planned state in its cell ∩ ``X`` (``X`` the
    domain ∩ ``state_bounds``), ``x_N`` in ``X ∩ X_N`` with the cost ``x_N'P_N x_N`` (one
    ``COST`` piece), the modes whose cell meets ``X``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    horizon : int
    Q, R : tuple of ndarray
        Per-mode costs (checked).
    terminal_cost : (n, n) array_like or None
        ``P_N``; zero when None.
    input_bounds, state_bounds : (lower, upper) or HPolyhedron or None
    terminal_set : HPolyhedron or None

    Raises
    ------
    ShapeError
        Bad shapes of the bounds or the terminal cost.
    CostError
        ``terminal_cost`` not finite, symmetric PSD.
    """
    n, m = pwa.num_states, pwa.num_inputs
    P = np.zeros((n, n)) if terminal_cost is None else _terminal_cost(terminal_cost, n)
    domain = pwa.domain
    if state_bounds is not None:
        domain = domain.Intersection(bounds_polyhedron(state_bounds, n, "state_bounds"))
    G, g = domain.A(), domain.b()
    H, h = G, g
    if terminal_set is not None:
        X_N = checked_polyhedron(terminal_set, n, "terminal_set")
        H, h = np.vstack([G, X_N.A()]), np.concatenate([g, X_N.b()])
    cells = tuple((np.vstack([cell.A(), G]), np.concatenate([cell.b(), g])) for cell in pwa.cells)
    # Cells that miss X can never be active: no plan uses them.
    modes = tuple(i for i, (Hc, hc) in enumerate(cells) if bounding_box(Hc, hc) is not None)
    piece = TerminalPiece(PiecewiseQuadratic((P,), (np.zeros(n),), (0.0,)), H, h, None, None,
                          None, None, "terminal cost", TerminalKind.COST)
    return MPCProblem(system=pwa, horizon=horizon, Q=tuple(Q), R=tuple(R), margin=0.0,
                      modes=modes, start_cells=cells, stage_cells=cells,
                      inputs=input_rows(input_bounds, m), state_set=(G, g), pieces=(piece,))


def _terminal_cost(matrix, n):
    """``P_N`` checked: shape ``(n, n)``, finite, symmetric, PSD (relative ``1e-12``)."""
    M = np.asarray(matrix, dtype=float)
    if M.shape != (n, n):
        raise ShapeError(f"terminal_cost must have shape {(n, n)}; got {M.shape}")
    if not np.all(np.isfinite(M)) or np.max(np.abs(M - M.T), initial=0.0) > 1e-12 * max(
            1.0, np.max(np.abs(M), initial=0.0)):
        raise CostError("terminal_cost must be finite and symmetric")
    V = PiecewiseQuadratic.of(M, what="terminal_cost")
    if not V.is_convex(0, tolerance=1e-12):
        raise CostError(f"terminal_cost must be positive semidefinite; its smallest eigenvalue "
                        f"is {V.lowest_eigenvalue(0):.3g}")
    return V.P[0]
