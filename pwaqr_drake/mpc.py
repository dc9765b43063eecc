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

Solvers are pluggable (:data:`SOLVERS`): Drake's ``MixedIntegerBranchAndBound`` (always
available; it solves one QP relaxation per node with Clarabel or OSQP), SCIP through
``pyscipopt`` (the optional ``mpc`` extra), and Gurobi or MOSEK through Drake when licensed.
:func:`brute_force` is the reference: it enumerates every mode sequence and solves one QP
for each, which is the "enumerate all mode switch sequences" approach of Section I.
"""

import itertools
import time
from dataclasses import dataclass

import numpy as np
from pydrake.geometry.optimization import HPolyhedron
from pydrake.solvers import (ClarabelSolver, GurobiSolver, MathematicalProgram,
                             MixedIntegerBranchAndBound, MosekSolver, OsqpSolver, SolutionResult,
                             SolverOptions)
from pydrake.symbolic import Variable
from pydrake.systems.framework import BasicVector, LeafSystem

from .cells import bounding_box, support
from .errors import CostError, MethodError, ModelError, OutsideDomainError, ShapeError
from .pwa import MEMBERSHIP_TOLERANCE

#: The mixed-integer solvers :class:`HybridMPC` accepts.
SOLVERS = ("bnb", "scip", "gurobi", "mosek")
#: The QP solvers that Drake's branch and bound may use for its relaxations.
RELAXATION_SOLVERS = {"clarabel": ClarabelSolver, "osqp": OsqpSolver}
#: The two mixed-integer formulations of the mode logic (module docstring).
FORMULATIONS = ("big-M", "convex-hull")


class MPCSolveError(RuntimeError):
    """The MIQP of a control step returned no solution (infeasible, or a solver limit hit)."""


@dataclass(frozen=True)
class MPCSolution:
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
        The optimal objective (the truncated cost (12) plus the terminal cost).
    status : str
        The solver's status (Drake's ``SolutionResult`` name, or SCIP's status).
    success : bool
        True when the solver proved optimality (to its gap tolerance).
    solve_time : float
        Wall-clock seconds of the whole online step (updating ``x0`` in the program and
        solving), i.e. what a controller would pay per control step.
    solver : str
    """

    x0: np.ndarray
    inputs: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    cost: float
    status: str
    success: bool
    solve_time: float
    solver: str


@dataclass(frozen=True)
class BruteForceSolution:
    """The optimum of the MPC problem by enumerating every mode sequence (one QP each).

    Attributes
    ----------
    inputs, states, modes, cost
        As in :class:`MPCSolution`, for the best sequence.
    sequences : int
        Mode sequences enumerated (those whose first mode's cell does not contain ``x0``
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


def _bounds_polyhedron(bounds, dimension, name):
    """``bounds`` given as ``(lower, upper)`` or as an HPolyhedron, as an HPolyhedron."""
    if isinstance(bounds, HPolyhedron):
        if bounds.ambient_dimension() != dimension:
            raise ShapeError(f"{name} must live in R^{dimension}; got dimension "
                             f"{bounds.ambient_dimension()}")
        return bounds
    try:
        lower, upper = (np.asarray(b, dtype=float) for b in bounds)
    except (TypeError, ValueError) as error:
        raise ShapeError(f"{name} must be (lower, upper) or an HPolyhedron") from error
    if lower.shape != (dimension,) or upper.shape != (dimension,):
        raise ShapeError(f"{name}: lower and upper must have shape ({dimension},); got "
                         f"{lower.shape} and {upper.shape}")
    if np.any(np.isnan(lower)) or np.any(np.isnan(upper)) or np.any(lower > upper):
        raise ShapeError(f"{name}: need lower <= upper elementwise; got {lower} and {upper}")
    finite_lower, finite_upper = np.isfinite(lower), np.isfinite(upper)
    eye = np.eye(dimension)
    return HPolyhedron(np.vstack([eye[finite_upper], -eye[finite_lower]]),
                       np.concatenate([upper[finite_upper], -lower[finite_lower]]))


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
    input_bounds : (lower, upper) or HPolyhedron, optional
        The input set ``U``. Required when the modes' ``B_i`` or ``R_i`` differ.
    state_bounds : (lower, upper) or HPolyhedron, optional
        Intersected with the PWA domain to give ``X``; imposed on ``x_1 .. x_N``. ``X`` must be
        bounded, so this is required when the domain is unbounded.
    formulation : {"big-M", "convex-hull"}
    solver : {"bnb", "scip", "gurobi", "mosek"}
        ``"bnb"`` is Drake's ``MixedIntegerBranchAndBound``; ``"scip"`` needs ``pyscipopt``.
    relaxation_solver : {"clarabel", "osqp"}
        The QP solver of the branch-and-bound relaxations (``solver="bnb"`` only).
    solver_options : dict, optional
        SCIP parameters (e.g. ``{"limits/time": 10.0}``), Drake options for Gurobi/MOSEK, or
        fields of ``MixedIntegerBranchAndBound.Options`` (``max_explored_nodes``).

    Raises
    ------
    ShapeError
        Bad horizon, bounds or terminal cost shape.
    CostError
        ``Q``, ``R`` or ``terminal_cost`` not symmetric PSD (``R`` PD).
    ModelError
        ``X`` is unbounded, or the inputs must be split per mode and ``U`` is missing or
        unbounded.
    MethodError
        Unknown formulation or solver, or the solver is not installed or not licensed.
    """

    def __init__(self, pwa, horizon, Q, R, terminal_cost=None, input_bounds=None,
                 state_bounds=None, formulation="big-M", solver="bnb",
                 relaxation_solver="clarabel", solver_options=None):
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ShapeError(f"horizon must be a positive integer; got {horizon!r}")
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
        self.solver, self.relaxation_solver = solver, relaxation_solver
        self.Q, self.R = pwa.per_mode_costs(Q, R)
        self.terminal_cost = (np.zeros((n, n)) if terminal_cost is None
                              else _psd(terminal_cost, (n, n), "terminal_cost"))

        domain = pwa.domain
        if state_bounds is not None:
            domain = domain.Intersection(_bounds_polyhedron(state_bounds, n, "state_bounds"))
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
            U = _bounds_polyhedron(input_bounds, m, "input_bounds")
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
        self._backend = _make_backend(self, solver, solver_options)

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
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.pwa.num_states,) or not np.all(np.isfinite(x0)):
            raise ShapeError(f"x0 must be a finite vector of shape ({self.pwa.num_states},); "
                             f"got {x0!r}")
        if np.any(self.G @ x0 > self.g + MEMBERSHIP_TOLERANCE * (1.0 + np.abs(self.g))):
            raise OutsideDomainError(f"x0 = {x0} lies outside the MPC state set "
                                     "(domain ∩ state_bounds)")
        return x0

    def solve(self, x0):
        """Solve the MIQP from ``x0`` and return the :class:`MPCSolution`.

        Raises
        ------
        ShapeError
            ``x0`` has the wrong shape or non-finite entries.
        OutsideDomainError
            ``x0`` lies outside ``X``.
        """
        x0 = self._check_x0(x0)
        start = time.perf_counter()
        self.initial.evaluator().set_bounds(x0, x0)
        status, success, cost, values = self._backend.solve(self, x0)
        seconds = time.perf_counter() - start
        N, n, m = self.horizon, self.pwa.num_states, self.pwa.num_inputs
        if values is None:
            return MPCSolution(x0=x0, inputs=np.full((N, m), np.nan),
                               states=np.full((N + 1, n), np.nan), modes=np.full(N, -1),
                               cost=np.nan, status=status, success=False, solve_time=seconds,
                               solver=self.solver)
        states = np.array([values(v) for v in self.x])
        states[0] = x0
        delta = np.array([values(d) for d in self.delta])
        return MPCSolution(x0=x0, inputs=np.array([values(v) for v in self.u]).reshape(N, m),
                           states=states, modes=np.array(self.modes)[np.argmax(delta, axis=1)],
                           cost=float(cost), status=status, success=success,
                           solve_time=seconds, solver=self.solver)

    def control(self, x):
        """The receding-horizon control ``u_0`` at ``x`` (a controller for ``pwa.simulate``).

        Raises
        ------
        MPCSolveError
            The solver returned no solution.
        """
        solution = self.solve(x)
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


class _DrakeBranchAndBound:
    """Drake's ``MixedIntegerBranchAndBound`` with a QP solver for the node relaxations."""

    def __init__(self, mpc, options):
        self.solver_id = RELAXATION_SOLVERS[mpc.relaxation_solver]().solver_id()
        self.options = MixedIntegerBranchAndBound.Options()
        for key, value in (options or {}).items():
            if not hasattr(self.options, key):
                raise MethodError(f"unknown MixedIntegerBranchAndBound option {key!r}")
            setattr(self.options, key, value)

    def solve(self, mpc, x0):
        # The tree copies the program, so it is built anew for every x0.
        bnb = MixedIntegerBranchAndBound(mpc.program, self.solver_id, self.options)
        try:
            outcome = bnb.Solve()
        except RuntimeError as error:
            # Raised when a node's relaxation ends neither optimal, infeasible nor unbounded
            # (e.g. a numerical error of the QP solver).
            return f"error: {error}", False, np.nan, None
        if outcome != SolutionResult.kSolutionFound:
            return outcome.name, False, np.nan, None
        return outcome.name, True, bnb.GetOptimalCost(), bnb.GetSolution


class _DrakeSolver:
    """Gurobi or MOSEK through Drake's ``Solve``."""

    def __init__(self, mpc, options):
        self.instance = {"gurobi": GurobiSolver, "mosek": MosekSolver}[mpc.solver]()
        if not (self.instance.available() and self.instance.enabled()):
            raise MethodError(f"MPC solver {mpc.solver!r} is not available or not licensed here")
        self.options = SolverOptions()
        for key, value in (options or {}).items():
            self.options.SetOption(self.instance.id(), key, value)

    def solve(self, mpc, x0):
        result = self.instance.Solve(mpc.program, None, self.options)
        outcome = result.get_solution_result()
        if not result.is_success():
            return outcome.name, False, np.nan, None
        return outcome.name, True, result.get_optimal_cost(), result.GetSolution


class _Scip:
    """SCIP through ``pyscipopt``: the Drake program is copied into a SCIP model once.

    SCIP's objective is linear, so the quadratic costs become one epigraph variable
    ``t >= sum 0.5 v' H v + b' v``; ``x_0`` is changed through its variable bounds.
    """

    def __init__(self, mpc, options):
        try:
            import pyscipopt
        except ImportError as error:
            raise MethodError("MPC solver 'scip' needs pyscipopt: pip install "
                              "'pwaqr-drake[mpc]'") from error
        prog = mpc.program
        model = pyscipopt.Model()
        model.hideOutput()
        for key, value in (options or {}).items():
            model.setParam(key, value)
        self.variables = prog.decision_variables()
        self.index = {v.get_id(): k for k, v in enumerate(self.variables)}
        columns = [model.addVar(name=f"v{k}", lb=None, ub=None,
                                vtype="B" if v.get_type() == Variable.Type.BINARY else "C")
                   for k, v in enumerate(self.variables)]
        for binding in prog.linear_constraints() + prog.linear_equality_constraints():
            A = binding.evaluator().GetDenseA()
            lower, upper = binding.evaluator().lower_bound(), binding.evaluator().upper_bound()
            cols = [columns[self.index[v.get_id()]] for v in binding.variables()]
            for row, lo, hi in zip(A, lower, upper):
                if not np.any(row):
                    continue
                expression = pyscipopt.quicksum(a * c for a, c in zip(row, cols) if a != 0.0)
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
            cols = [columns[self.index[v.get_id()]] for v in binding.variables()]
            for r, c in itertools.product(range(len(cols)), repeat=2):
                if H[r, c] != 0.0:
                    quadratic += 0.5 * H[r, c] * cols[r] * cols[c]
            quadratic += pyscipopt.quicksum(bi * c for bi, c in zip(b, cols) if bi != 0.0)
            quadratic += binding.evaluator().c()
        model.addCons(quadratic <= epigraph)
        model.setObjective(epigraph, "minimize")
        self.model, self.columns, self.epigraph = model, columns, epigraph
        self.initial = [columns[self.index[v.get_id()]] for v in mpc.x[0]]

    def solve(self, mpc, x0):
        model = self.model
        model.freeTransform()
        for column, value in zip(self.initial, x0):
            model.chgVarLb(column, value)
            model.chgVarUb(column, value)
        model.optimize()
        status = model.getStatus()
        if model.getNSols() == 0:
            return status, False, np.nan, None
        best = model.getBestSol()
        flat = np.array([best[c] for c in self.columns])

        def values(variables):
            return flat[[self.index[v.get_id()] for v in np.ravel(variables)]]

        return status, status == "optimal", model.getObjVal(), values


def _make_backend(mpc, solver, options):
    if solver == "bnb":
        return _DrakeBranchAndBound(mpc, options)
    if solver == "scip":
        return _Scip(mpc, options)
    return _DrakeSolver(mpc, options)


def brute_force(mpc, x0, max_sequences=100000):
    """Solve the MPC problem of ``mpc`` from ``x0`` by enumerating all mode sequences.

    For each sequence ``i(0..N-1)`` whose first cell contains ``x0``, one convex QP with the
    dynamics and cells of that sequence is solved (Clarabel); the best is returned. This uses
    only the problem data of ``mpc`` (system, costs, bounds), not its mixed-integer program,
    so it is an independent reference for :meth:`HybridMPC.solve`.

    Raises
    ------
    MethodError
        More than ``max_sequences`` sequences (``s^N``) would be enumerated, or none is feasible.
    """
    pwa, N = mpc.pwa, mpc.horizon
    x0 = mpc._check_x0(x0)
    count = len(mpc.modes) ** N
    if count > max_sequences:
        raise MethodError(f"brute force would enumerate {count} mode sequences "
                          f"(> max_sequences={max_sequences})")
    n, m = pwa.num_states, pwa.num_inputs
    solver = ClarabelSolver()
    best, enumerated, feasible = None, 0, 0
    for sequence in itertools.product(mpc.modes, repeat=N):
        enumerated += 1
        first = pwa.cells[sequence[0]]
        if np.any(first.A() @ x0 > first.b() + MEMBERSHIP_TOLERANCE * (1 + np.abs(first.b()))):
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


class HybridMPCController(LeafSystem):
    """A Drake ``LeafSystem`` that applies the receding-horizon control of a :class:`HybridMPC`.

    Input port ``"state"`` (size ``n``), output port ``"control"`` (size ``m``), direct
    feedthrough: the output is :meth:`HybridMPC.control` of the input, so wired to a
    discrete-time plant it closes the loop ``u_k = MPC(x_k)`` with no delay. Drake caches the
    output, so one MIQP is solved per distinct state.
    """

    def __init__(self, mpc):
        super().__init__()
        self.mpc = mpc
        self.DeclareVectorInputPort("state", BasicVector(mpc.pwa.num_states))
        self.DeclareVectorOutputPort("control", BasicVector(mpc.pwa.num_inputs), self._calc)

    def _calc(self, context, output):
        output.SetFromVector(self.mpc.control(self.get_input_port(0).Eval(context)))
