"""Hybrid MPC of a PWA system by mixed-integer QP: the baseline the paper argues against.

At every control step, from the measured state ``x_0``, :class:`HybridMPC` solves

    minimize   sum_{k<N} x_k' Q_{i(k)} x_k + u_k' R_{i(k)} u_k + x_N' P_N x_N
    subject to x_{k+1} = A_{i(k)} x_k + B_{i(k)} u_k + c_{i(k)},  x_k in X_{i(k)} (eq. (1)),
               x_k in X (state bounds), u_k in U (input bounds),

over the inputs *and* the mode sequence ``i(0..N-1)``: the finite-horizon truncation of the
cost (12) with the PWA dynamics (1). The mode of step ``k`` is a binary vector
``delta_k in {0, 1}^s`` with ``sum_i delta_ki = 1``; the state (and, when the modes' ``B_i``
or ``R_i`` differ, the input) is split into per-mode copies ``xi_ki`` (``upsilon_ki``) that
equal ``x_k`` (``u_k``) in the active mode and vanish in the others, so the dynamics
``x_{k+1} = sum_i A_i xi_ki + c_i delta_ki + B_i upsilon_ki`` and the costs
``sum_i xi_ki' Q_i xi_ki`` are linear and convex quadratic. Two formulations link the copies
to the binaries:

* ``"big-M"``: ``H_i x_k <= h_i + M_i (1 - delta_ki)`` and ``xi_ki = delta_ki x_k`` written
  with bounds; every constant is a linear program over the bounded state set ``X`` (and
  ``X ∩ X_i``), so the constants are as small as the bounds allow.
* ``"convex-hull"``: ``x_k = sum_i xi_ki`` with ``xi_ki`` in the homogenized cell
  ``{H_i xi <= h_i delta_ki, G xi <= g delta_ki}`` (Balas' disjunctive formulation). Its
  continuous relaxation is the convex hull of the union of the cells, which is at least as
  tight as big-M, at the price of ``s`` copies of every cell's inequalities.

Both need a *bounded* state set (``state_bounds``, or a bounded domain of the PWA system):
big-M needs it for the constants, the hull for ``delta_ki = 0`` to force ``xi_ki = 0``. The
inputs need bounds only when they are split per mode (mode-dependent ``B_i`` or ``R_i``).

Solvers are pluggable (:data:`SOLVERS`): the branch and bound of
:mod:`pwaqr_drake.mpc.branch_and_bound` (always available; one Drake QP per node with Clarabel
or OSQP), SCIP through ``pyscipopt`` (the optional ``mpc`` extra), Gurobi through ``gurobipy``
(the pip wheel carries a size-limited licence; a full licence is picked up as usual), and MOSEK
through Drake when licensed. The default ``"auto"`` takes the first of :data:`AUTO_ORDER`
that is installed and licensed for the model, and says which ran. Every back end gets a time
limit and a relative gap (:data:`DEFAULT_TIME_LIMIT`, :data:`DEFAULT_GAP`); a solve stopped
by a limit with a plan in hand returns it (``success=True``) with ``optimal=False`` and the
proven gap. The reported ``cost`` is re-evaluated from the returned plan (inputs and modes,
re-simulated from ``x_0``), not read from the solver's objective, which for SCIP is an
epigraph variable accurate only to its feasibility tolerance. In receding horizon
(:meth:`HybridMPC.control`) SCIP and Gurobi are warm started from the shifted previous plan.

An optional terminal set ``x_N in X_N`` (an HPolyhedron) makes the terminal cost a
certificate: with ``X_N`` invariant under a terminal controller whose cost-to-go is
``x'P_N x`` (e.g. :func:`maximal_invariant_set` of the LQR closed loop of the origin's mode,
with ``P_N`` its DARE solution), the MPC cost is a Lyapunov function (``docs/mpc_comparison.md``).
:func:`brute_force` is the reference: it enumerates every mode sequence and solves one QP
for each, which is the "enumerate all mode switch sequences" approach of Section I.
"""

import itertools
import time
from dataclasses import dataclass

import numpy as np
from pydrake.geometry.optimization import HPolyhedron
from pydrake.solvers import (ClarabelSolver, MathematicalProgram, MosekSolver, OsqpSolver,
                             SolverOptions)
from pydrake.symbolic import Variable

from ..errors import CostError, MethodError, ModelError, OptionError, OutsideDomainError, ShapeError
from ..model.cells import bounding_box, support
from ..model.polyhedra import contains, halfspaces
from ..model.pwa import PiecewiseAffineSystem
from ..records import CompactRepr
from ..validation import as_array, bound_pair, flag, integer, real
from .branch_and_bound import ModeBranchAndBound

#: The mixed-integer solvers :class:`HybridMPC` accepts; ``"auto"`` takes the first of
#: :data:`AUTO_ORDER` that is installed and licensed for the model.
SOLVERS = ("auto", "bnb", "scip", "gurobi", "mosek")
#: The order in which ``solver="auto"`` tries the back ends.
AUTO_ORDER = ("gurobi", "scip", "bnb")
#: The QP solvers that Drake's branch and bound may use for its relaxations.
RELAXATION_SOLVERS = {"clarabel": ClarabelSolver, "osqp": OsqpSolver}
#: The two mixed-integer formulations of the mode logic (module docstring).
FORMULATIONS = ("big-M", "convex-hull")
#: Seconds a solve may take before it returns its best plan.
DEFAULT_TIME_LIMIT = 30.0
#: Relative gap (upper - lower) / |upper| at which a back end stops and reports ``optimal``.
DEFAULT_GAP = 1e-6
#: Gurobi's error code for a model beyond its size-limited (pip wheel) licence.
_GUROBI_SIZE_LIMIT = 10010


class MPCSolveError(RuntimeError):
    """The MIQP of a control step returned no solution (infeasible, or a solver limit hit)."""


@dataclass(frozen=True, eq=False, repr=False)
class MPCSolution(CompactRepr):
    """One solve of the hybrid MPC problem from ``x0``.

    Attributes
    ----------
    x0 : ndarray, shape (n,)
    inputs : ndarray, shape (N, m)
        The optimal input sequence; ``inputs[0]`` is the receding-horizon control.
    states : ndarray, shape (N + 1, n)
        The predicted states, ``states[0] = x0``.
    modes : ndarray of int, shape (N,)
        The predicted mode of ``x_0 .. x_{N-1}`` (on a shared boundary the solver may pick
        any adjacent cell, not the lowest index of :meth:`PiecewiseAffineSystem.mode_of`).
    cost : float
        The cost of the returned plan (the truncated cost (12) plus the terminal cost),
        re-evaluated from ``inputs`` and ``modes``; NaN without a plan.
    status : str
        The solver's status (Drake's ``SolutionResult`` name, SCIP's or Gurobi's status).
    success : bool
        True when the solver returned a feasible plan (possibly stopped by a limit).
    optimal : bool
        True when the solver proved the plan optimal (to its gap tolerance).
    gap : float
        The proven relative gap ``(cost - lower bound) / |cost|`` (0 when optimal, NaN when
        the back end reports no bound: Drake's branch and bound at its node limit).
    solve_time : float
        Wall-clock seconds of the whole online step (updating ``x0`` in the program and
        solving), i.e. what a controller would pay per control step.
    solver : str
        The back end that ran (with ``solver="auto"``, the one picked).
    solver_note : str
        Why that back end ran when it is not the one asked for (``solver="auto"``: which were
        skipped and why, e.g. Gurobi's size-limited licence); empty otherwise.
    """

    x0: np.ndarray
    inputs: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    cost: float
    status: str
    success: bool
    optimal: bool
    gap: float
    solve_time: float
    solver: str
    solver_note: str = ""


@dataclass(frozen=True, eq=False, repr=False)
class BruteForceSolution(CompactRepr):
    """The optimum of the MPC problem by enumerating every mode sequence (one QP each).

    Attributes
    ----------
    inputs, states, modes, cost
        As in :class:`MPCSolution`, for the best sequence.
    sequences : int
        Mode sequences enumerated (those whose first mode is not the plant's, ``mode_of(x0)``,
        are skipped without a QP).
    feasible : int
        Sequences whose QP was feasible.
    """

    inputs: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    cost: float
    sequences: int
    feasible: int


def bounds_polyhedron(bounds, dimension, name):
    """``bounds`` given as ``(lower, upper)`` (infinite entries: no bound) or as an
    HPolyhedron, as an HPolyhedron.

    Raises
    ------
    ShapeError
        Not a pair of size-``dimension`` vectors of numbers, or a polyhedron of another
        dimension.
    ModelError
        A NaN bound, ``lower > upper``, ``lower = +inf`` or ``upper = -inf``
        (:func:`~pwaqr_drake.validation.bound_pair`), or a polyhedron with non-finite data.
    """
    if isinstance(bounds, HPolyhedron):
        return checked_polyhedron(bounds, dimension, name)
    lower, upper = bound_pair(bounds, dimension, name)
    finite_lower, finite_upper = np.isfinite(lower), np.isfinite(upper)
    eye = np.eye(dimension)
    return HPolyhedron(np.vstack([eye[finite_upper], -eye[finite_lower]]),
                       np.concatenate([upper[finite_upper], -lower[finite_lower]]))


def checked_polyhedron(polyhedron, dimension, name):
    """``polyhedron`` if it is an HPolyhedron in ``R^dimension`` with finite data.

    Raises
    ------
    ShapeError
        Not an HPolyhedron, or another dimension.
    ModelError
        Non-finite ``A`` or ``b``.
    """
    if not isinstance(polyhedron, HPolyhedron):
        raise ShapeError(f"{name} must be an HPolyhedron; got {type(polyhedron).__name__}")
    if polyhedron.ambient_dimension() != dimension:
        raise ShapeError(f"{name} must live in R^{dimension}; got dimension "
                         f"{polyhedron.ambient_dimension()}")
    halfspaces(polyhedron.A(), polyhedron.b(), names=(f"{name}.A()", f"{name}.b()"))
    return polyhedron


def _psd(matrix, shape, name, strict=False):
    M = np.asarray(matrix, dtype=float)
    if M.shape != shape:
        raise ShapeError(f"{name} must have shape {shape}; got {M.shape}")
    if not np.all(np.isfinite(M)) or np.max(np.abs(M - M.T), initial=0.0) > 1e-12 * max(
            1.0, np.max(np.abs(M), initial=0.0)):
        raise CostError(f"{name} must be finite and symmetric")
    lowest = float(np.min(np.linalg.eigvalsh(M)))
    if lowest < -1e-12 * max(1.0, float(np.max(np.abs(M)))):
        raise CostError(f"{name} must be positive semidefinite; its smallest eigenvalue is "
                        f"{lowest:.3g}")
    return 0.5 * (M + M.T)


def maximal_invariant_set(A, H, h, max_iterations=200, tolerance=1e-9):
    """The maximal positively invariant set of ``x+ = A x`` in ``{x : H x <= h}``.

    ``O_inf = {x : H A^k x <= h for all k >= 0}`` is computed by adding the rows ``H A^k``
    until every new row is redundant (an LP each; Gilbert and Tan's algorithm), which
    happens after finitely many steps when ``A`` is Schur stable and the set is bounded with
    the origin in its interior. Use it with the LQR closed loop of the origin's mode and
    ``{x : x in X_i ∩ X, K x in U}`` for a terminal set of :class:`HybridMPC` whose DARE
    terminal cost is then the exact cost-to-go of the terminal controller.

    Returns
    -------
    HPolyhedron
        ``O_inf`` with redundant inequalities removed.

    Raises
    ------
    ShapeError
        ``H`` is not an (r, n) matrix of numbers, ``h`` not (r,), ``A`` not (n, n).
    ModelError
        A non-finite entry in ``A``, ``H`` or ``h``; ``A`` is not Schur stable, the set is
        empty, or no finite determination was found within ``max_iterations`` steps.
    OptionError
        ``max_iterations`` not a positive integer or ``tolerance`` not a number in [0, 1).
    """
    H, h = halfspaces(H, h)
    A = as_array(A, (H.shape[1], H.shape[1]), "A (n x n, n the columns of H)")
    max_iterations = integer(max_iterations, "max_iterations", minimum=1)
    tolerance = real(tolerance, "tolerance", lower=0.0, upper=1.0)
    radius = float(np.max(np.abs(np.linalg.eigvals(A))))
    if radius >= 1.0:
        raise ModelError(f"A must be Schur stable for a finite invariant set; its spectral "
                         f"radius is {radius:.6g}")
    if bounding_box(H, h) is None:
        raise ModelError("the constraint set {x : H x <= h} is empty")
    rows, bounds, power = [H], [h], H
    for _ in range(max_iterations):
        power = power @ A
        stacked, limits = np.vstack(rows), np.concatenate(bounds)
        if all(support(stacked, limits, row) <= bound + tolerance * (1.0 + abs(bound))
               for row, bound in zip(power, h)):
            return HPolyhedron(stacked, limits).ReduceInequalities()
        rows.append(power)
        bounds.append(h)
    raise ModelError(f"no finite determination of the invariant set within {max_iterations} "
                     "steps")


class HybridMPC:
    """Receding-horizon hybrid MPC of a PWA system as a Drake ``MathematicalProgram`` MIQP.

    The program (module docstring) is built once; each :meth:`solve` fixes ``x_0`` and solves.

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
        ``X_N``: the constraint ``x_N in X_N`` (e.g. :func:`maximal_invariant_set`).
    input_bounds : (lower, upper) or HPolyhedron, optional
        The input set ``U``. Required when the modes' ``B_i`` or ``R_i`` differ.
    state_bounds : (lower, upper) or HPolyhedron, optional
        Intersected with the PWA domain to give ``X``; imposed on ``x_1 .. x_N``. ``X`` must be
        bounded, so this is required when the domain is unbounded.
    formulation : {"convex-hull", "big-M"}
        The hull is the default: its relaxation is at least as tight.
    solver : {"auto", "bnb", "scip", "gurobi", "mosek"}
        ``"auto"`` (the default) takes the first of :data:`AUTO_ORDER` (Gurobi, SCIP, the
        branch and bound) that is installed and licensed; when Gurobi's size-limited licence
        refuses the model at the first solve, the next one takes over. The back end that ran
        is :attr:`solver`, and each :class:`MPCSolution` names it (``solver``, and why in
        ``solver_note``). ``"bnb"`` is the branch and bound of
        :mod:`pwaqr_drake.mpc.branch_and_bound` over Drake QPs (always available);
        ``"scip"`` needs ``pyscipopt``, ``"gurobi"`` needs ``gurobipy``.
    relaxation_solver : {"clarabel", "osqp"}
        The QP solver of the branch-and-bound relaxations (``"bnb"`` only).
    time_limit : float
        Seconds per solve (every back end).
    gap : float
        Relative optimality gap at which the back end stops.
    warm_start : bool
        In :meth:`control`, start SCIP and Gurobi from the shifted previous plan.
    solver_options : dict, optional
        SCIP parameters (e.g. ``{"limits/nodes": 100}``), Gurobi parameters, Drake options
        for MOSEK, or the branch and bound's ``max_explored_nodes`` and
        ``integrality_tolerance``; they override the limits above. They need an explicit
        ``solver`` (their names are the back end's).

    Raises
    ------
    ShapeError
        Bad bounds or terminal cost shape, or non-numeric bounds.
    OptionError
        ``horizon`` not a positive integer, ``time_limit`` not a positive number, ``gap`` not
        in ``[0, 1)``, ``warm_start`` not a boolean.
    CostError
        ``Q``, ``R`` or ``terminal_cost`` not finite, symmetric PSD (``R`` PD).
    ModelError
        ``X`` is unbounded, or the inputs must be split per mode and ``U`` is missing or
        unbounded.
    MethodError
        Unknown formulation or solver, or the solver is not installed or not licensed
        (Gurobi's size-limited licence is reported when :meth:`solve` meets it).
    """

    def __init__(self, pwa, horizon, Q, R, terminal_cost=None, input_bounds=None,
                 state_bounds=None, formulation="convex-hull", solver="auto",
                 relaxation_solver="clarabel", solver_options=None, terminal_set=None,
                 time_limit=DEFAULT_TIME_LIMIT, gap=DEFAULT_GAP, warm_start=True):
        if not isinstance(pwa, PiecewiseAffineSystem):
            raise ModelError(f"pwa must be a PiecewiseAffineSystem; got {type(pwa).__name__}")
        horizon = integer(horizon, "horizon", minimum=1)
        if formulation not in FORMULATIONS:
            raise MethodError(f"unknown formulation {formulation!r}; choose one of "
                              f"{', '.join(FORMULATIONS)}")
        if solver not in SOLVERS:
            raise MethodError(f"unknown MPC solver {solver!r}; choose one of {', '.join(SOLVERS)}")
        if relaxation_solver not in RELAXATION_SOLVERS:
            raise MethodError(f"unknown relaxation solver {relaxation_solver!r}; choose one of "
                              f"{', '.join(RELAXATION_SOLVERS)}")
        n, m = pwa.num_states, pwa.num_inputs
        self.pwa, self.horizon, self.formulation = pwa, int(horizon), formulation
        self.requested_solver, self.solver = solver, solver
        self.relaxation_solver = relaxation_solver
        self.Q, self.R = pwa.per_mode_costs(Q, R)
        self.terminal_cost = (np.zeros((n, n)) if terminal_cost is None
                              else _psd(terminal_cost, (n, n), "terminal_cost"))
        self.terminal_set = (None if terminal_set is None
                             else checked_polyhedron(terminal_set, n, "terminal_set"))
        self.time_limit = real(time_limit, "time_limit", lower=0.0, strict=True)
        self.gap = real(gap, "gap", lower=0.0)
        if self.gap >= 1.0:
            raise OptionError(f"gap must be a real number >= 0 and < 1; got {gap!r}")
        self.warm_start = flag(warm_start, "warm_start")
        if solver == "auto" and solver_options:
            raise MethodError(f"solver_options {sorted(solver_options)} are named by one back "
                              f"end: give solver= (one of {', '.join(SOLVERS[1:])}) with them")
        self._previous = None

        domain = pwa.domain
        if state_bounds is not None:
            domain = domain.Intersection(bounds_polyhedron(state_bounds, n, "state_bounds"))
        self.G, self.g = domain.A(), domain.b()
        box = bounding_box(self.G, self.g)
        if box is None:
            raise ModelError("the state set (domain ∩ state_bounds) is empty")
        if not np.all(np.isfinite(box[0]) & np.isfinite(box[1])):
            free = [j for j in range(n) if not (np.isfinite(box[0][j]) and np.isfinite(box[1][j]))]
            raise ModelError(
                f"HybridMPC needs a bounded state set for its mixed-integer constraints, but the "
                f"domain ∩ state_bounds is unbounded in state coordinates {free}; give "
                "state_bounds=(lower, upper) (or a PWA system with a bounded domain)")
        self.state_box = box

        # Splitting u per mode is needed only when the mode changes how u acts or costs.
        self.split_inputs = (any(np.any(b != pwa.B[0]) for b in pwa.B)
                             or any(np.any(r != self.R[0]) for r in self.R))
        self.split_costs = any(np.any(q != self.Q[0]) for q in self.Q)
        if input_bounds is None:
            self.F, self.f = np.zeros((0, m)), np.zeros(0)
        else:
            U = bounds_polyhedron(input_bounds, m, "input_bounds")
            self.F, self.f = U.A(), U.b()
        self.input_box = bounding_box(self.F, self.f)
        if self.input_box is None:
            raise ModelError("input_bounds describe an empty set")
        if self.split_inputs and not np.all(np.isfinite(self.input_box[0])
                                            & np.isfinite(self.input_box[1])):
            raise ModelError(
                "the modes' B_i or R_i differ, so HybridMPC splits the input per mode and needs "
                "bounded inputs: give input_bounds=(lower, upper)")

        # Cells that miss X can never be active; they get no binaries.
        self.modes, self.mode_boxes, self.cell_big_m = [], [], []
        for i, cell in enumerate(pwa.cells):
            H, h = cell.A(), cell.b()
            cell_box = bounding_box(np.vstack([H, self.G]), np.concatenate([h, self.g]))
            if cell_box is None:
                continue
            self.modes.append(i)
            self.mode_boxes.append(cell_box)
            self.cell_big_m.append(np.array(
                [max(0.0, support(self.G, self.g, row) - hr) for row, hr in zip(H, h)]))
        self._build()
        self._candidates = list(AUTO_ORDER if solver == "auto" else (solver,))
        self._solver_options, self.solver_note = solver_options, ""
        self._backend = self._next_backend()

    def _next_backend(self, reason=None):
        """The first back end of the remaining candidates that starts (``solver="auto"``);
        ``reason`` says why the previous one was dropped. A single requested back end
        raises its MethodError."""
        notes = [self.solver_note] if self.solver_note else []
        if reason:
            notes.append(reason)
        while self._candidates:
            name = self._candidates.pop(0)
            try:
                backend = _make_backend(self, name, self._solver_options)
            except MethodError as error:
                if self.requested_solver != "auto":
                    raise
                notes.append(f"{name} skipped: {error}")
                continue
            self.solver = name
            self.solver_note = "; ".join(notes)
            return backend
        raise MethodError("no MIQP back end could start: " + "; ".join(notes))

    @property
    def num_binaries(self):
        """Number of binary variables, ``N`` times the number of modes that meet ``X``."""
        return self.horizon * len(self.modes)

    def _build(self):
        """Build the MIQP (module docstring) with ``x_0`` as variables fixed by a bounding box."""
        pwa, N = self.pwa, self.horizon
        n, m, modes = pwa.num_states, pwa.num_inputs, self.modes
        prog = MathematicalProgram()
        self.program = prog
        self.x = [prog.NewContinuousVariables(n, f"x{k}") for k in range(N + 1)]
        self.u = [prog.NewContinuousVariables(m, f"u{k}") for k in range(N)]
        self.delta = [prog.NewBinaryVariables(len(modes), f"delta{k}") for k in range(N)]
        self.xi = [[prog.NewContinuousVariables(n, f"xi{k}_{i}") for i in modes] for k in range(N)]
        self.upsilon = ([[prog.NewContinuousVariables(m, f"up{k}_{i}") for i in modes]
                         for k in range(N)] if self.split_inputs else None)
        self.initial = prog.AddBoundingBoxConstraint(np.zeros(n), np.zeros(n), self.x[0])
        # The first mode is the plant's (the lowest-index cell of x_0): on a boundary of a
        # discontinuous model another cell within the solver's tolerance would plan with
        # dynamics the plant does not apply.
        self.first_mode = prog.AddBoundingBoxConstraint(np.zeros(len(modes)),
                                                        np.ones(len(modes)), self.delta[0])
        low, high = self.state_box
        ulow, uhigh = self.input_box
        eye_n, eye_m = np.eye(n), np.eye(m)
        for k in range(N):
            delta = self.delta[k]
            prog.AddLinearEqualityConstraint(np.ones((1, len(modes))), [1.0], delta)
            if not self.split_inputs:
                _add_inequality(prog, [(self.F, self.u[k])], self.f)
            # Dynamics: x_{k+1} - sum_i (A_i xi_ki + c_i delta_ki + B_i upsilon_ki) [- B u_k] = 0.
            terms = [(eye_n, self.x[k + 1])]
            terms += [(-pwa.A[i], self.xi[k][a]) for a, i in enumerate(modes)]
            terms.append((-np.column_stack([pwa.c[i] for i in modes]), delta))
            if self.split_inputs:
                terms += [(-pwa.B[i], self.upsilon[k][a]) for a, i in enumerate(modes)]
            else:
                terms.append((-pwa.B[0], self.u[k]))
            _add_equality(prog, terms, np.zeros(n))
            for a, i in enumerate(modes):
                self._add_mode_link(k, a, i, self.xi[k][a], self.x[k], self.mode_boxes[a],
                                    (low, high), cell=True)
                if self.split_inputs:
                    self._add_mode_link(k, a, i, self.upsilon[k][a], self.u[k],
                                        self.input_box, (ulow, uhigh), cell=False)
            if self.formulation == "convex-hull":
                _add_equality(prog, [(eye_n, self.x[k])] + [(-eye_n, v) for v in self.xi[k]],
                              np.zeros(n))
                if self.split_inputs:
                    _add_equality(prog, [(eye_m, self.u[k])]
                                  + [(-eye_m, v) for v in self.upsilon[k]], np.zeros(m))
            # Stage cost of (12); per-mode matrices act on the per-mode copies.
            if self.split_costs:
                for a, i in enumerate(modes):
                    prog.AddQuadraticCost(2 * self.Q[i], np.zeros(n), self.xi[k][a], True)
            else:
                prog.AddQuadraticCost(2 * self.Q[0], np.zeros(n), self.x[k], True)
            if self.split_inputs:
                for a, i in enumerate(modes):
                    prog.AddQuadraticCost(2 * self.R[i], np.zeros(m), self.upsilon[k][a], True)
            else:
                prog.AddQuadraticCost(2 * self.R[0], np.zeros(m), self.u[k], True)
        for k in range(1, N + 1):
            if self.formulation == "big-M" or k == N:
                _add_inequality(prog, [(self.G, self.x[k])], self.g)
        if np.any(self.terminal_cost):
            prog.AddQuadraticCost(2 * self.terminal_cost, np.zeros(n), self.x[N], True)
        if self.terminal_set is not None:
            _add_inequality(prog, [(self.terminal_set.A(), self.x[N])], self.terminal_set.b())

    def _add_mode_link(self, k, a, i, copy, whole, copy_box, whole_box, cell):
        """Constrain ``copy`` to equal ``whole`` when mode ``i`` is active at step ``k``, else 0.

        With ``cell=True`` the copy is the state (and the cell ``X_i`` is imposed), otherwise
        the input (whose set ``U`` is imposed).
        """
        prog, delta = self.program, self.delta[k][a:a + 1]
        if cell:
            H = np.vstack([self.pwa.cells[i].A(), self.G])
            h = np.concatenate([self.pwa.cells[i].b(), self.g])
        else:
            H, h = self.F, self.f
        dim = len(copy)
        eye = np.eye(dim)
        if self.formulation == "convex-hull":
            # Homogenized set {H xi <= h delta}: delta = 0 forces xi = 0 because the set is bounded.
            _add_inequality(prog, [(H, copy), (-h[:, None], delta)], np.zeros(len(h)))
            return
        lower, upper = copy_box
        whole_lower, whole_upper = whole_box
        # lower delta <= copy <= upper delta (bounds over X ∩ X_i, or U).
        _add_inequality(prog, [(eye, copy), (-upper[:, None], delta)], np.zeros(dim))
        _add_inequality(prog, [(-eye, copy), (lower[:, None], delta)], np.zeros(dim))
        # (1 - delta) whole_lower <= whole - copy <= (1 - delta) whole_upper.
        _add_inequality(prog, [(eye, whole), (-eye, copy), (whole_upper[:, None], delta)],
                        whole_upper)
        _add_inequality(prog, [(-eye, whole), (eye, copy), (-whole_lower[:, None], delta)],
                        -whole_lower)
        if cell:
            # H_i x_k <= h_i + M_i (1 - delta_ki), M_i from LPs over X.
            M = self.cell_big_m[a]
            Hi, hi = self.pwa.cells[i].A(), self.pwa.cells[i].b()
            _add_inequality(prog, [(Hi, whole), (M[:, None], delta)], hi + M)
        else:
            _add_inequality(prog, [(H, whole)], h)

    def _check_x0(self, x0):
        x0 = as_array(x0, (self.pwa.num_states,), "x0", finite=False)
        if not np.all(np.isfinite(x0)):
            raise ShapeError(f"x0 must be a finite vector of shape ({self.pwa.num_states},); "
                             f"got {x0!r}")
        if not contains(self.G, self.g, x0):
            raise OutsideDomainError(f"x0 = {x0} lies outside the MPC state set "
                                     "(domain ∩ state_bounds)")
        return x0

    def solve(self, x0, initial_plan=None):
        """Solve the MIQP from ``x0`` and return the :class:`MPCSolution`.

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
        x0 = self._check_x0(x0)
        start = time.perf_counter()
        self.initial.evaluator().set_bounds(x0, x0)
        first = (np.array(self.modes) == self.pwa.mode_of(x0)).astype(float)
        self.first_mode.evaluator().set_bounds(first, first)
        guess = None if initial_plan is None else self._plan_values(
            x0, *self._check_plan(initial_plan))
        while True:
            try:
                status, optimal, gap, values = self._backend.solve(self, x0, guess)
                break
            except MethodError as error:
                # Gurobi's size-limited licence is only known at the first solve.
                if self.requested_solver != "auto" or not self._candidates:
                    raise
                self._backend = self._next_backend(f"{self.solver} refused: {error}")
        seconds = time.perf_counter() - start
        N, n, m = self.horizon, self.pwa.num_states, self.pwa.num_inputs
        if values is None:
            return MPCSolution(x0=x0, inputs=np.full((N, m), np.nan),
                               states=np.full((N + 1, n), np.nan), modes=np.full(N, -1),
                               cost=np.nan, status=status, success=False, optimal=False,
                               gap=np.nan, solve_time=seconds, solver=self.solver,
                               solver_note=self.solver_note)
        inputs = np.array([values(v) for v in self.u]).reshape(N, m)
        delta = np.array([values(d) for d in self.delta])
        modes = np.array(self.modes)[np.argmax(delta, axis=1)]
        states, cost = self.plan_cost(x0, inputs, modes)
        return MPCSolution(x0=x0, inputs=inputs, states=states, modes=modes, cost=cost,
                           status=status, success=True, optimal=optimal,
                           gap=0.0 if optimal else gap, solve_time=seconds, solver=self.solver,
                           solver_note=self.solver_note)

    def plan_cost(self, x0, inputs, modes):
        """The states of a plan re-simulated with its modes from ``x0``, and its cost.

        Returns
        -------
        states : ndarray, shape (N + 1, n)
        cost : float
            ``sum_k x_k'Q_{i(k)} x_k + u_k'R_{i(k)} u_k + x_N'P_N x_N``.
        """
        pwa = self.pwa
        states, cost = [np.asarray(x0, dtype=float)], 0.0
        for u, i in zip(inputs, modes):
            x = states[-1]
            cost += float(x @ self.Q[i] @ x + u @ self.R[i] @ u)
            states.append(pwa.A[i] @ x + pwa.B[i] @ u + pwa.c[i])
        cost += float(states[-1] @ self.terminal_cost @ states[-1])
        return np.array(states), cost

    def _check_plan(self, plan):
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
        if any(i not in self.modes for i in modes):
            raise OptionError(f"initial_plan modes {modes}: only modes {self.modes} meet the "
                              "MPC state set")
        return inputs, modes

    def _plan_values(self, x0, inputs, modes):
        """``{variable id: value}`` of every decision variable for the plan ``(inputs,
        modes)`` (checked by :meth:`_check_plan`) re-simulated from ``x0``."""
        N = self.horizon
        states, cost = self.plan_cost(x0, inputs, modes)
        values = {}

        def put(variables, numbers):
            values.update((v.get_id(), float(a)) for v, a in zip(variables, numbers))

        for k in range(N + 1):
            put(self.x[k], states[k])
        for k, i in enumerate(modes):
            active = self.modes.index(i)
            put(self.u[k], inputs[k])
            put(self.delta[k], np.eye(len(self.modes))[active])
            for a in range(len(self.modes)):
                put(self.xi[k][a], states[k] * (a == active))
                if self.split_inputs:
                    put(self.upsilon[k][a], inputs[k] * (a == active))
        values["cost"] = cost
        return values

    def solve_receding(self, x):
        """:meth:`solve` from ``x`` as one step of the receding horizon: with ``warm_start``,
        started from the previous plan shifted by one step (its last mode repeated with a
        zero input)."""
        guess = None
        if self.warm_start and self._previous is not None:
            inputs, modes = self._previous
            guess = (np.vstack([inputs[1:], np.zeros((1, inputs.shape[1]))]),
                     list(modes[1:]) + [modes[-1]])
        solution = self.solve(x, initial_plan=guess)
        self._previous = (solution.inputs, solution.modes) if solution.success else None
        return solution

    def control(self, x):
        """The receding-horizon control ``u_0`` at ``x`` (a controller for ``pwa.simulate``),
        by :meth:`solve_receding`.

        Raises
        ------
        MPCSolveError
            The solver returned no plan.
        """
        solution = self.solve_receding(x)
        if not solution.success:
            raise MPCSolveError(f"hybrid MPC from x = {solution.x0} failed: {solution.status}")
        return solution.inputs[0]


def _add_equality(prog, terms, rhs):
    """``sum_t M_t v_t = rhs`` for a list ``terms`` of ``(M_t, v_t)``."""
    prog.AddLinearEqualityConstraint(np.hstack([M for M, _ in terms]), rhs,
                                     np.concatenate([v for _, v in terms]))


def _add_inequality(prog, terms, rhs):
    """``sum_t M_t v_t <= rhs`` for a list ``terms`` of ``(M_t, v_t)`` (nothing if no rows)."""
    if len(rhs) == 0:
        return
    prog.AddLinearConstraint(np.hstack([M for M, _ in terms]), np.full(len(rhs), -np.inf), rhs,
                             np.concatenate([v for _, v in terms]))


class _Mosek:
    """MOSEK through Drake's ``Solve``."""

    def __init__(self, mpc, options):
        self.instance = MosekSolver()
        if not (self.instance.available() and self.instance.enabled()):
            raise MethodError(f"MPC solver {mpc.solver!r} is not available or not licensed here")
        self.options = SolverOptions()
        defaults = {"MSK_DPAR_OPTIMIZER_MAX_TIME": mpc.time_limit,
                    "MSK_DPAR_MIO_TOL_REL_GAP": mpc.gap}
        for key, value in {**defaults, **(options or {})}.items():
            self.options.SetOption(self.instance.id(), key, value)

    def solve(self, mpc, x0, guess):
        result = self.instance.Solve(mpc.program, None, self.options)
        outcome = result.get_solution_result()
        if not result.is_success():
            return outcome.name, False, np.nan, None
        return outcome.name, True, 0.0, result.GetSolution


def _flat_rows(prog):
    """The linear constraints of ``prog`` as ``(coefficients, variables, lower, upper)`` rows."""
    for binding in prog.linear_constraints() + prog.linear_equality_constraints():
        A = binding.evaluator().GetDenseA()
        lower, upper = binding.evaluator().lower_bound(), binding.evaluator().upper_bound()
        for row, lo, hi in zip(A, lower, upper):
            if np.any(row):
                yield row, binding.variables(), lo, hi


class _CopiedModel:
    """Shared bookkeeping of the back ends that copy the Drake program into their own model."""

    def __init__(self, mpc):
        self.variables = mpc.program.decision_variables()
        self.index = {v.get_id(): k for k, v in enumerate(self.variables)}
        self.binary = [v.get_type() == Variable.Type.BINARY for v in self.variables]

    def columns_of(self, variables):
        return [self.columns[self.index[v.get_id()]] for v in variables]

    def values(self, flat):
        def values(variables):
            return flat[[self.index[v.get_id()] for v in np.ravel(variables)]]
        return values

    def start_values(self, guess):
        """``(column index, value)`` of a full start from :meth:`HybridMPC._plan_values`."""
        return [(k, guess[v.get_id()]) for k, v in enumerate(self.variables)
                if v.get_id() in guess]


class _Scip(_CopiedModel):
    """SCIP through ``pyscipopt``: the Drake program is copied into a SCIP model once.

    SCIP's objective is linear, so the quadratic costs become one epigraph variable
    ``t >= sum 0.5 v' H v + b' v``; ``x_0`` is changed through its variable bounds. SCIP has
    no time limit of its own and reports a gap stop as ``"gaplimit"``: both are set here
    and a stopped solve with a plan is returned as usable.
    """

    def __init__(self, mpc, options):
        try:
            import pyscipopt
        except ImportError as error:
            raise MethodError("MPC solver 'scip' needs pyscipopt: pip install "
                              "'pwaqr-drake[mpc]'") from error
        super().__init__(mpc)
        prog = mpc.program
        model = pyscipopt.Model()
        model.hideOutput()
        defaults = {"limits/time": mpc.time_limit, "limits/gap": mpc.gap}
        for key, value in {**defaults, **(options or {})}.items():
            try:
                model.setParam(key, value)
            except KeyError as error:
                raise MethodError(f"unknown SCIP parameter {key!r}") from error
        self.columns = [model.addVar(name=f"v{k}", lb=None, ub=None,
                                     vtype="B" if binary else "C")
                        for k, binary in enumerate(self.binary)]
        for row, variables, lo, hi in _flat_rows(prog):
            expression = pyscipopt.quicksum(a * c for a, c in zip(row, self.columns_of(variables))
                                            if a != 0.0)
            if lo == hi:
                model.addCons(expression == lo)
                continue
            if np.isfinite(lo):
                model.addCons(expression >= lo)
            if np.isfinite(hi):
                model.addCons(expression <= hi)
        epigraph = model.addVar(name="t", lb=None, ub=None)
        quadratic = pyscipopt.Expr()
        for binding in prog.quadratic_costs():
            H, b = binding.evaluator().Q(), binding.evaluator().b()
            cols = self.columns_of(binding.variables())
            for r, c in itertools.product(range(len(cols)), repeat=2):
                if H[r, c] != 0.0:
                    quadratic += 0.5 * H[r, c] * cols[r] * cols[c]
            quadratic += pyscipopt.quicksum(bi * c for bi, c in zip(b, cols) if bi != 0.0)
            quadratic += binding.evaluator().c()
        model.addCons(quadratic <= epigraph)
        model.setObjective(epigraph, "minimize")
        self.model, self.epigraph = model, epigraph
        self.initial = self.columns_of(mpc.x[0])
        self.first = self.columns_of(mpc.delta[0])

    def solve(self, mpc, x0, guess):
        model = self.model
        model.freeTransform()
        first = mpc.first_mode.evaluator().lower_bound()
        for column, value in zip(self.initial + self.first, np.concatenate([x0, first])):
            model.chgVarLb(column, value)
            model.chgVarUb(column, value)
        if guess is not None:
            # A complete solution (SCIP keeps only feasible ones, and partial ones pile up in
            # a bounded storage across solves). The epigraph takes the plan's cost.
            start = model.createSol()
            for k, value in self.start_values(guess):
                model.setSolVal(start, self.columns[k], value)
            model.setSolVal(start, self.epigraph, guess["cost"] * (1 + 1e-9) + 1e-9)
            model.addSol(start, free=True)
        try:
            model.optimize()
        except Exception as error:  # pyscipopt raises a bare Exception for SCIP errors
            # SoPlex occasionally fails on an LP relaxation ("error in LP solver"); the solve
            # is then repeated once from the untransformed model without the warm start, and
            # a second failure is reported as a status (no plan), not raised.
            if "LP solver" not in str(error):
                raise
            model.freeTransform()
            try:
                model.optimize()
            except Exception as again:
                if "LP solver" not in str(again):
                    raise
                return "lperror", False, np.nan, None
        status = model.getStatus()
        if model.getNSols() == 0:
            return status, False, np.nan, None
        best = model.getBestSol()
        flat = np.array([best[c] for c in self.columns])
        # "gaplimit" is the requested proof: optimal to within limits/gap.
        return (status, status in ("optimal", "gaplimit"), float(model.getGap()),
                self.values(flat))


class _Gurobi(_CopiedModel):
    """Gurobi through ``gurobipy``: the Drake program is copied into a Gurobi model once
    (quadratic objective, linear constraints); ``x_0`` is changed through variable bounds.

    In the convex hull ``x_k = sum_i xi_ki`` (``0 < k < N``) and, with split inputs,
    ``u_k = sum_i upsilon_ki``: Gurobi gets these as expressions instead of variables, which
    keeps more models within the pip wheel's size-limited licence (the pendulum and wall at
    N = 20: 164 variables instead of 222).
    """

    def __init__(self, mpc, options):
        try:
            import gurobipy
        except ImportError as error:
            raise MethodError("MPC solver 'gurobi' needs gurobipy: pip install gurobipy (its "
                              "wheel carries a size-limited licence)") from error
        super().__init__(mpc)
        self.gurobipy = gurobipy
        try:
            environment = gurobipy.Env(empty=True)
            environment.setParam("OutputFlag", 0)
            environment.start()
            model = gurobipy.Model(env=environment)
        except gurobipy.GurobiError as error:
            raise MethodError(f"Gurobi refused to start (licence?): {error}") from error
        defaults = {"TimeLimit": mpc.time_limit, "MIPGap": mpc.gap}
        for key, value in {**defaults, **(options or {})}.items():
            try:
                model.setParam(key, value)
            except gurobipy.GurobiError as error:
                raise MethodError(f"unknown or bad Gurobi parameter {key!r}: {error}") from error
        infinity = gurobipy.GRB.INFINITY
        aliases = self._aliases(mpc)
        self.columns = [None if k in aliases else
                        model.addVar(lb=-infinity, ub=infinity,
                                     vtype=gurobipy.GRB.BINARY if binary
                                     else gurobipy.GRB.CONTINUOUS)
                        for k, binary in enumerate(self.binary)]
        for k, parts in aliases.items():
            self.columns[k] = gurobipy.quicksum(self.columns[p] for p in parts)
        self.variables_only = [c for c in self.columns if isinstance(c, gurobipy.Var)]
        for row, variables, lo, hi in _flat_rows(mpc.program):
            nonzero = np.flatnonzero(row)
            cols = self.columns_of(variables)
            expression = gurobipy.quicksum(row[k] * cols[k] for k in nonzero)
            if lo == hi:
                model.addLConstr(expression, gurobipy.GRB.EQUAL, lo)
                continue
            if np.isfinite(lo):
                model.addLConstr(expression, gurobipy.GRB.GREATER_EQUAL, lo)
            if np.isfinite(hi):
                model.addLConstr(expression, gurobipy.GRB.LESS_EQUAL, hi)
        objective = gurobipy.QuadExpr()
        for binding in mpc.program.quadratic_costs():
            H, b = binding.evaluator().Q(), binding.evaluator().b()
            cols = self.columns_of(binding.variables())
            objective += gurobipy.quicksum(0.5 * H[r, c] * cols[r] * cols[c]
                                           for r, c in zip(*np.nonzero(H)))
            objective += gurobipy.quicksum(b[k] * cols[k] for k in np.flatnonzero(b))
            objective += binding.evaluator().c()
        model.setObjective(objective, gurobipy.GRB.MINIMIZE)
        self.model = model
        self.initial = self.columns_of(mpc.x[0])
        self.first = self.columns_of(mpc.delta[0])

    def _aliases(self, mpc):
        """``{index of x_k or u_k: indices of its per-mode copies}`` (class docstring)."""
        if mpc.formulation != "convex-hull":
            return {}
        pairs = [(mpc.x[k], mpc.xi[k]) for k in range(1, mpc.horizon)]
        if mpc.split_inputs:
            pairs += [(mpc.u[k], mpc.upsilon[k]) for k in range(mpc.horizon)]
        return {self.index[whole[d].get_id()]: [self.index[copy[d].get_id()] for copy in copies]
                for whole, copies in pairs for d in range(len(whole))}

    def solve(self, mpc, x0, guess):
        GRB = self.gurobipy.GRB
        first = mpc.first_mode.evaluator().lower_bound()
        for column, value in zip(self.initial + self.first, np.concatenate([x0, first])):
            column.LB = column.UB = value
        for column in self.variables_only:
            column.Start = GRB.UNDEFINED
        if guess is not None:
            for k, value in self.start_values(guess):
                if isinstance(self.columns[k], self.gurobipy.Var):
                    self.columns[k].Start = value
        try:
            self.model.optimize()
        except self.gurobipy.GurobiError as error:
            if error.errno == _GUROBI_SIZE_LIMIT:
                raise MethodError(
                    f"Gurobi's size-limited licence (the pip wheel's) refuses this MIQP "
                    f"({len(self.variables_only)} variables, horizon {mpc.horizon}): {error}. "
                    "Use a full Gurobi licence or another solver ('scip', 'bnb')") from error
            raise
        names = {getattr(GRB, name): name for name in ("OPTIMAL", "TIME_LIMIT", "INFEASIBLE",
                                                       "INF_OR_UNBD", "NODE_LIMIT",
                                                       "SUBOPTIMAL", "INTERRUPTED", "NUMERIC")}
        status = names.get(self.model.Status, str(self.model.Status)).lower()
        if self.model.SolCount == 0:
            return status, False, np.nan, None
        flat = np.array([column.X if isinstance(column, self.gurobipy.Var) else column.getValue()
                         for column in self.columns])
        return status, self.model.Status == GRB.OPTIMAL, float(self.model.MIPGap), \
            self.values(flat)


def _make_backend(mpc, solver, options):
    if solver == "bnb":
        return ModeBranchAndBound(mpc, RELAXATION_SOLVERS[mpc.relaxation_solver](), options)
    return {"scip": _Scip, "gurobi": _Gurobi, "mosek": _Mosek}[solver](mpc, options)


def brute_force(mpc, x0, max_sequences=100000):
    """Solve the MPC problem of ``mpc`` from ``x0`` by enumerating all mode sequences.

    For each sequence ``i(0..N-1)`` whose first mode is the plant's (``mode_of(x0)``), one
    convex QP with the dynamics and cells of that sequence is solved (Clarabel); the best is
    returned (with the terminal set, when given, imposed on ``x_N``). This uses
    only the problem data of ``mpc`` (system, costs, bounds), not its mixed-integer program,
    so it is an independent reference for :meth:`HybridMPC.solve`.

    Raises
    ------
    MethodError
        More than ``max_sequences`` sequences (``s^N``) would be enumerated, or none is feasible.
    """
    pwa, N = mpc.pwa, mpc.horizon
    x0 = mpc._check_x0(x0)
    max_sequences = integer(max_sequences, "max_sequences", minimum=1)
    count = len(mpc.modes) ** N
    if count > max_sequences:
        raise MethodError(f"brute force would enumerate {count} mode sequences "
                          f"(> max_sequences={max_sequences})")
    n, m = pwa.num_states, pwa.num_inputs
    solver = ClarabelSolver()
    best, enumerated, feasible = None, 0, 0
    for sequence in itertools.product(mpc.modes, repeat=N):
        enumerated += 1
        if sequence[0] != pwa.mode_of(x0):
            continue
        prog = MathematicalProgram()
        x = [x0] + [prog.NewContinuousVariables(n) for _ in range(N)]
        u = [prog.NewContinuousVariables(m) for _ in range(N)]
        constant = float(x0 @ mpc.Q[sequence[0]] @ x0)
        for k, i in enumerate(sequence):
            if k == 0:
                _add_equality(prog, [(np.eye(n), x[1]), (-pwa.B[i], u[0])],
                              pwa.A[i] @ x0 + pwa.c[i])
            else:
                _add_equality(prog, [(np.eye(n), x[k + 1]), (-pwa.A[i], x[k]),
                                     (-pwa.B[i], u[k])], pwa.c[i])
            if k > 0:
                _add_inequality(prog, [(pwa.cells[i].A(), x[k])], pwa.cells[i].b())
                prog.AddQuadraticCost(2 * mpc.Q[i], np.zeros(n), x[k], True)
            _add_inequality(prog, [(mpc.F, u[k])], mpc.f)
            prog.AddQuadraticCost(2 * mpc.R[i], np.zeros(m), u[k], True)
        for k in range(1, N + 1):
            _add_inequality(prog, [(mpc.G, x[k])], mpc.g)
        prog.AddQuadraticCost(2 * mpc.terminal_cost, np.zeros(n), x[N], True)
        if mpc.terminal_set is not None:
            _add_inequality(prog, [(mpc.terminal_set.A(), x[N])], mpc.terminal_set.b())
        result = solver.Solve(prog)
        if not result.is_success():
            continue
        feasible += 1
        cost = result.get_optimal_cost() + constant
        if best is None or cost < best[0]:
            states = np.array([x0] + [result.GetSolution(v) for v in x[1:]])
            inputs = np.array([result.GetSolution(v) for v in u]).reshape(N, m)
            best = (cost, states, inputs, np.array(sequence))
    if best is None:
        raise MethodError(f"no mode sequence is feasible from x0 = {x0}")
    return BruteForceSolution(inputs=best[2], states=best[1], modes=best[3], cost=best[0],
                              sequences=enumerated, feasible=feasible)

