"""The mixed-integer program of a hybrid MPC problem (an :class:`~pwaqr_drake.mpc.problem.
MPCProblem` built by :class:`~pwaqr_drake.mpc.hybrid.HybridMPC`).

The mode of step ``k`` is a binary vector
``delta_k in {0, 1}^s`` with ``sum_i delta_ki = 1``; the state (and, when the modes' ``B_i``
or ``R_i`` differ, the input) is split into per-mode copies ``xi_ki`` (``upsilon_ki``) that
equal ``x_k`` (``u_k``) in the active mode and vanish in the others, so the dynamics
``x_{k+1} = sum_i A_i xi_ki + c_i delta_ki + B_i upsilon_ki`` and the costs
``sum_i xi_ki' Q_i xi_ki`` are linear and convex quadratic. Two formulations link the copies
to the binaries:

* ``Formulation.BIG_M`` (``"big-M"``): ``H_i x_k <= h_i + M_i (1 - delta_ki)`` and
  ``xi_ki = delta_ki x_k`` written with bounds; every constant is a linear program over the
  bounded state set ``X`` (and ``X ∩ X_i``), so the constants are as small as the bounds allow.
* ``Formulation.CONVEX_HULL`` (``"convex-hull"``): ``x_k = sum_i xi_ki`` with ``xi_ki`` in the
  homogenized cell ``{H_i xi <= h_i delta_ki, G xi <= g delta_ki}`` (Balas' disjunctive
  formulation). Its
  continuous relaxation is the convex hull of the union of the cells, which is at least as
  tight as big-M, at the price of ``s`` copies of every cell's inequalities.

Both need a *bounded* state set (``state_bounds``, or a bounded domain of the PWA system):
big-M needs it for the constants, the hull for ``delta_ki = 0`` to force ``xi_ki = 0``. The
inputs need bounds only when they are split per mode (mode-dependent ``B_i`` or ``R_i``).

The program is built once; ``x_0`` and the first mode (the plant's) are variables fixed by
bounding boxes that :meth:`ModeMIQP.fix_start` moves at every solve.

It is posed in the normalized units of :mod:`pwaqr_drake.mpc.units` (one power of ten per
state and input coordinate and one for the cost, shared with the enumeration reference
:func:`~pwaqr_drake.mpc.brute_force.brute_force` and the plan check), because every back end
(Gurobi, SCIP, the branch and bound's QPs) has absolute tolerances (``1e-6`` to ``1e-9``): in
a system written in micro-units those are as large as the problem, in units of ``1e6`` they
are far below the rounding of its numbers. :meth:`ModeMIQP.fix_start`,
:meth:`ModeMIQP.read_plan` and :meth:`ModeMIQP.assignment` map between the units; the plan
is re-checked and its cost re-evaluated in the original units
(:mod:`pwaqr_drake.mpc.plan_check`), and :meth:`ModeMIQP.objective` gives a back end's
objective, from which its proven bound is mapped back to the original units.
"""

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike
from pydrake.solvers import MathematicalProgram

from ..errors import ModelError
from ..model.cells import bounding_box, support
from .options import Formulation
from .problem import MPCProblem
from .units import problem_units

__all__ = ["ModeMIQP", "add_equality", "add_inequality"]


class ModeMIQP:
    """The MIQP (module docstring) of one hybrid MPC problem.

    Parameters
    ----------
    problem : MPCProblem
        The problem (:func:`~pwaqr_drake.mpc.hybrid.hybrid_problem`): ``system``,
        ``horizon``, per-mode ``Q`` and ``R``, the modes that meet the state set
        ``X = {G x <= g}`` with their cells ∩ ``X`` (``stage_cells``), the input set
        ``F u <= f`` and one ``COST`` terminal piece (``x_N'P_N x_N`` on ``X ∩ X_N``).
    formulation : Formulation
        How the copies are linked to the binaries.

    Attributes
    ----------
    program : MathematicalProgram
    x, u, delta : list of arrays of Variables
        ``x_0 .. x_N``, ``u_0 .. u_{N-1}``, the binaries ``delta_0 .. delta_{N-1}``.
    xi, upsilon : list of lists of arrays of Variables
        The per-mode copies of the states and (when split) of the inputs; ``upsilon`` is None
        when the inputs are not split.
    modes : list of int
        The modes whose cell meets the state set (``problem.modes``; the others get no
        binaries).
    split_inputs, split_costs : bool
        Whether the inputs (mode-dependent ``B_i`` or ``R_i``) and the state costs
        (mode-dependent ``Q_i``) act on per-mode copies.
    units : ProblemUnits
        The normalization (:func:`~pwaqr_drake.mpc.units.problem_units`).
    state_scale, input_scale : ndarray
        ``diag(S_x)``, ``diag(S_u)``: the program's variables are ``x / state_scale`` and
        ``u / input_scale``.
    cost_scale : float
        The cost's unit: the program's objective is the cost over it.

    Raises
    ------
    ModelError
        The state set is empty or unbounded, or the inputs must be split per mode and their
        set is empty or unbounded.
    """

    def __init__(self, problem: MPCProblem, formulation: Formulation) -> None:
        pwa, n = problem.system, problem.system.num_states
        self.pwa, self.horizon, self.formulation = pwa, problem.horizon, formulation
        # The program is posed in normalized units (mpc/units.py): x = S_x z, u = S_u v
        # (diagonal powers of ten), the cost over its own unit, every row of unit norm.
        units = problem_units(problem)
        self.units = units
        self.state_scale, self.input_scale, self.cost_scale = units.state, units.input, units.cost
        self.dynamics = [units.dynamics(pwa.A[i], pwa.B[i], pwa.c[i])
                         for i in range(pwa.num_modes)]
        (piece,) = problem.pieces
        self.Q = tuple(units.state_cost(q) for q in problem.Q)
        self.R = tuple(units.input_cost(r) for r in problem.R)
        self.terminal_cost = units.state_cost(piece.P)
        self.terminal = units.state_rows(piece.H, piece.h)
        self.cells = tuple(units.state_rows(H, h) for H, h in problem.stage_cells)
        self.G, self.g = units.state_rows(*problem.state_set)
        self.F, self.f = units.input_rows(*problem.inputs)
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
        self.input_box = bounding_box(self.F, self.f)
        if self.input_box is None:
            raise ModelError("input_bounds describe an empty set")
        if self.split_inputs and not np.all(np.isfinite(self.input_box[0])
                                            & np.isfinite(self.input_box[1])):
            raise ModelError(
                "the modes' B_i or R_i differ, so HybridMPC splits the input per mode and needs "
                "bounded inputs: give input_bounds=(lower, upper)")

        # Cells that miss X can never be active; they get no binaries.
        self.modes, self.mode_boxes, self.cell_big_m = list(problem.modes), [], []
        self.own_cells = []
        for i in self.modes:
            H, h = units.state_rows(pwa.cells[i].A(), pwa.cells[i].b())
            self.own_cells.append((H, h))
            self.mode_boxes.append(bounding_box(*self.cells[i]))
            self.cell_big_m.append(np.array(
                [max(0.0, support(self.G, self.g, row) - hr) for row, hr in zip(H, h)]))
        self._build()

    @property
    def num_binaries(self) -> int:
        """Number of binary variables, ``N`` times the number of modes that meet ``X``."""
        return self.horizon * len(self.modes)

    def fix_start(self, x0: np.ndarray, mode: int) -> None:
        """Fix ``x_0`` and the first mode (the plant's, ``mode``) by their bounding boxes.

        Parameters
        ----------
        x0 : (n,) ndarray
        mode : int
        """
        z0 = np.asarray(x0, dtype=float) / self.state_scale
        self.initial.evaluator().set_bounds(z0, z0)
        first = (np.array(self.modes) == mode).astype(float)
        self.first_mode.evaluator().set_bounds(first, first)

    def read_plan(self, values: Callable) -> tuple[np.ndarray, np.ndarray]:
        """``(inputs, modes)`` of a back end's solution ``values`` (a function from an array of
        decision variables to their values).

        Parameters
        ----------
        values : callable
        """
        inputs = np.array([values(v) for v in self.u]).reshape(self.horizon, self.pwa.num_inputs)
        inputs = inputs * self.input_scale
        delta = np.array([values(d) for d in self.delta])
        return inputs, np.array(self.modes)[np.argmax(delta, axis=1)]

    def objective(self, values: Callable) -> float:
        """The program's objective (normalized units: the cost over :attr:`cost_scale`) at a
        back end's solution ``values``, from the back end's own variable values.

        Parameters
        ----------
        values : callable
            As for :meth:`read_plan`.
        """
        total = 0.0
        for binding in self.program.quadratic_costs():
            evaluator, v = binding.evaluator(), np.asarray(values(binding.variables()), float)
            total += float(0.5 * v @ evaluator.Q() @ v + evaluator.b() @ v + evaluator.c())
        return total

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
                add_inequality(prog, [(self.F, self.u[k])], self.f)
            # Dynamics: x_{k+1} - sum_i (A_i xi_ki + c_i delta_ki + B_i upsilon_ki) [- B u_k] = 0.
            terms = [(eye_n, self.x[k + 1])]
            terms += [(-self.dynamics[i][0], self.xi[k][a]) for a, i in enumerate(modes)]
            terms.append((-np.column_stack([self.dynamics[i][2] for i in modes]), delta))
            if self.split_inputs:
                terms += [(-self.dynamics[i][1], self.upsilon[k][a]) for a, i in enumerate(modes)]
            else:
                terms.append((-self.dynamics[0][1], self.u[k]))
            add_equality(prog, terms, np.zeros(n))
            for a, i in enumerate(modes):
                self._add_mode_link(k, a, i, self.xi[k][a], self.x[k], self.mode_boxes[a],
                                    (low, high), cell=True)
                if self.split_inputs:
                    self._add_mode_link(k, a, i, self.upsilon[k][a], self.u[k],
                                        self.input_box, (ulow, uhigh), cell=False)
            if self.formulation is Formulation.CONVEX_HULL:
                add_equality(prog, [(eye_n, self.x[k])] + [(-eye_n, v) for v in self.xi[k]],
                              np.zeros(n))
                if self.split_inputs:
                    add_equality(prog, [(eye_m, self.u[k])]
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
        if self.formulation is Formulation.BIG_M:
            for k in range(1, N):
                add_inequality(prog, [(self.G, self.x[k])], self.g)
        # x_N in X ∩ X_N, the terminal piece's rows, with its cost x_N'P_N x_N.
        add_inequality(prog, [(self.terminal[0], self.x[N])], self.terminal[1])
        if np.any(self.terminal_cost):
            prog.AddQuadraticCost(2 * self.terminal_cost, np.zeros(n), self.x[N], True)

    def _add_mode_link(self, k, a, i, copy, whole, copy_box, whole_box, cell):
        """Constrain ``copy`` to equal ``whole`` when mode ``i`` is active at step ``k``, else 0.

        With ``cell=True`` the copy is the state (and the cell ``X_i`` is imposed), otherwise
        the input (whose set ``U`` is imposed).
        """
        prog, delta = self.program, self.delta[k][a:a + 1]
        if cell:
            H, h = self.cells[i]
        else:
            H, h = self.F, self.f
        dim = len(copy)
        eye = np.eye(dim)
        if self.formulation is Formulation.CONVEX_HULL:
            # Homogenized set {H xi <= h delta}: delta = 0 forces xi = 0 (the set is bounded).
            add_inequality(prog, [(H, copy), (-h[:, None], delta)], np.zeros(len(h)))
            return
        lower, upper = copy_box
        whole_lower, whole_upper = whole_box
        # lower delta <= copy <= upper delta (bounds over X ∩ X_i, or U).
        add_inequality(prog, [(eye, copy), (-upper[:, None], delta)], np.zeros(dim))
        add_inequality(prog, [(-eye, copy), (lower[:, None], delta)], np.zeros(dim))
        # (1 - delta) whole_lower <= whole - copy <= (1 - delta) whole_upper.
        add_inequality(prog, [(eye, whole), (-eye, copy), (whole_upper[:, None], delta)],
                        whole_upper)
        add_inequality(prog, [(-eye, whole), (eye, copy), (-whole_lower[:, None], delta)],
                        -whole_lower)
        if cell:
            # H_i x_k <= h_i + M_i (1 - delta_ki), M_i from LPs over X.
            M = self.cell_big_m[a]
            Hi, hi = self.own_cells[a]
            add_inequality(prog, [(Hi, whole), (M[:, None], delta)], hi + M)
        else:
            add_inequality(prog, [(H, whole)], h)

    def assignment(self, states: np.ndarray, inputs: np.ndarray, modes: list,
                   cost: float) -> dict:
        """``{variable id: value}`` of every decision variable for the plan ``(inputs,
        modes)`` with its ``states`` (``N + 1`` of them), and ``"cost"``: a back end's warm
        start.

        Parameters
        ----------
        states : (N + 1, n) ndarray
        inputs : (N, m) ndarray
        modes : list of int
            The plan's mode per step.
        cost : float
        """
        N = self.horizon
        values = {}

        def put(variables, numbers):
            values.update((v.get_id(), float(a)) for v, a in zip(variables, numbers))

        states = np.asarray(states, dtype=float) / self.state_scale
        inputs = np.asarray(inputs, dtype=float) / self.input_scale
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
        values["cost"] = cost / self.cost_scale
        return values


def add_equality(prog: MathematicalProgram, terms: list, rhs: ArrayLike) -> None:
    """``sum_t M_t v_t = rhs`` for a list ``terms`` of ``(M_t, v_t)``.

    Parameters
    ----------
    prog : MathematicalProgram
    terms : list of (ndarray, ndarray of Variable)
    rhs : array_like
    """
    prog.AddLinearEqualityConstraint(np.hstack([M for M, _ in terms]), rhs,
                                     np.concatenate([v for _, v in terms]))


def add_inequality(prog: MathematicalProgram, terms: list, rhs: ArrayLike) -> None:
    """``sum_t M_t v_t <= rhs`` for a list ``terms`` of ``(M_t, v_t)`` (nothing if no rows).

    Parameters
    ----------
    prog : MathematicalProgram
    terms : list of (ndarray, ndarray of Variable)
    rhs : array_like
    """
    if len(rhs) == 0:
        return
    prog.AddLinearConstraint(np.hstack([M for M, _ in terms]), np.full(len(rhs), -np.inf), rhs,
                             np.concatenate([v for _, v in terms]))

