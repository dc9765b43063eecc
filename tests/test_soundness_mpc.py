"""A back end's plan is re-checked before it is called feasible (issue 26, class 5).

Every plan of :class:`HybridMPC` is re-simulated with the system's own matrices and checked
against its cells, inputs and terminal set at a relative tolerance
(:mod:`pwaqr_drake.mpc.plan_check`); a plan that fails falls back to the built-in branch
and bound. The checks here step the plans themselves with the system's matrices.
"""

import importlib.util

import numpy as np
import pytest

from pwaqr_drake import PiecewiseAffineSystem, cell_from_geq
from pwaqr_drake.mpc import HybridMPC
from pwaqr_drake.mpc.brute_force import brute_force
from pwaqr_drake.mpc.options import MIQPSolver
from pwaqr_drake.mpc.plan_check import plan_violations
from pwaqr_drake.records import SolveStatus
from systems import four_cell

HAS_GUROBIPY = importlib.util.find_spec("gurobipy") is not None
HAS_SCIP = importlib.util.find_spec("pyscipopt") is not None


def scaled_four_cell(unit):
    """The 4-cell system in the unit ``x = unit * z`` (same dynamics, cells through the
    origin), with state bounds ``+-10 unit`` and input bounds ``+-20 unit``."""
    pwa = four_cell.make_system()
    return PiecewiseAffineSystem(pwa.A, pwa.B, cells=[cell_from_geq(e / unit, np.zeros(2))
                                                      for e in four_cell.E]), {
        "state_bounds": ([-10.0 * unit] * 2, [10.0 * unit] * 2),
        "input_bounds": ([-20.0 * unit], [20.0 * unit])}


def own_check(pwa, x0, solution, unit, tolerance=1e-6):
    """The plan stepped with the system's matrices; each state in its mode's cell (to a
    relative ``tolerance`` of the plan's scale) and within the bounds."""
    x = np.asarray(x0, float)
    scale = max(np.abs(x).max(), 1e-300)
    for u, i in zip(solution.inputs, solution.modes):
        E = four_cell.E[i]
        assert np.all(E @ x / np.linalg.norm(E, axis=1) >= -tolerance * scale), (x, i)
        assert np.all(np.abs(u) <= 20.0 * unit * (1 + tolerance))
        x = pwa.A[i] @ x + pwa.B[i] @ u
        assert np.all(np.abs(x) <= 10.0 * unit * (1 + tolerance))


class WrongPlan:
    """A back end that answers OPTIMAL with the branch and bound's plan, its inputs moved so
    that a planned state leaves its cell (what Gurobi did in micro-units)."""

    def __init__(self, backend, shift):
        self.backend, self.shift = backend, shift

    def solve(self, miqp, x0, guess):
        status, note, gap, values = self.backend.solve(miqp, x0, guess)
        inputs = {id(v) for v in miqp.u}
        # The program's inputs are in its normalized unit (mpc/miqp.py).
        shift = self.shift / miqp.input_scale

        def moved(variable):
            base = np.asarray(values(variable), dtype=float)
            return base + shift if id(variable) in inputs else base

        return SolveStatus.OPTIMAL, "fake", 0.0, moved


@pytest.mark.parametrize("unit", [1e-6, 1.0, 1e3])
def test_a_wrong_plan_from_a_back_end_falls_back_to_the_branch_and_bound(unit):
    pwa, bounds = scaled_four_cell(unit)
    mpc = HybridMPC(pwa, 3, four_cell.Q, four_cell.R, solver="bnb", **bounds)
    x0 = unit * np.array([-4.0, -5.0])
    # The optimal inputs shifted by 3 units: a planned state leaves its cell.
    optimum = mpc.solve(x0)
    assert plan_violations(mpc.problem, x0, optimum.inputs + 3.0 * unit, optimum.modes)
    mpc._backend = WrongPlan(mpc._backend, 3.0 * unit)
    mpc.solver = MIQPSolver.GUROBI          # posing as another back end
    solution = mpc.solve(x0)
    assert solution.success
    assert solution.solver is MIQPSolver.BNB and "failed the re-check" in solution.solver_note
    own_check(pwa, x0, solution, unit)
    # The optimum in the problem's own unit (the brute force's condensed QPs are right only
    # in units near 1, so the reference is the unit problem's, rescaled).
    unit_pwa, unit_bounds = scaled_four_cell(1.0)
    unit_mpc = HybridMPC(unit_pwa, 3, four_cell.Q, four_cell.R, solver="bnb", **unit_bounds)
    unit_reference = brute_force(unit_mpc.problem, np.array([-4.0, -5.0]))
    assert solution.cost == pytest.approx(unit_reference.cost * unit ** 2, rel=1e-6)


def test_a_wrong_plan_of_the_branch_and_bound_itself_is_not_called_feasible():
    pwa, bounds = scaled_four_cell(1.0)
    mpc = HybridMPC(pwa, 3, four_cell.Q, four_cell.R, solver="bnb", **bounds)
    mpc._backend = WrongPlan(mpc._backend, 3.0)
    solution = mpc.solve(np.array([-4.0, -5.0]))
    assert solution.status is SolveStatus.UNRESOLVED and not solution.success
    assert "fails the re-check" in solution.solver_note


def test_plan_violations_reads_the_rows_in_their_own_unit():
    for unit in (1e-6, 1.0, 1e3):
        pwa, bounds = scaled_four_cell(unit)
        mpc = HybridMPC(pwa, 2, four_cell.Q, four_cell.R, solver="bnb", **bounds)
        x0 = unit * np.array([1.0, 2.0])
        solution = mpc.solve(x0)
        assert plan_violations(mpc.problem, x0, solution.inputs, solution.modes) == []
        # The second state moved off its quadrant by 1e-4 of the unit (a relative 1e-5 of
        # the plan's scale): refused in every unit.
        A, B = pwa.A[solution.modes[0]], pwa.B[solution.modes[0]]
        x1 = A @ x0 + B @ solution.inputs[0]
        E = four_cell.E[solution.modes[1]]
        # The input that puts x_1 1e-4 * unit beyond the face of its first coordinate.
        target = x1[0] - np.sign(E[0, 0]) * (abs(x1[0]) + 1e-4 * unit)
        wrong = solution.inputs.copy()
        wrong[0, 0] += target - x1[0]
        found = plan_violations(mpc.problem, x0, wrong, solution.modes)
        assert found and found[0].startswith("x_1"), (unit, found)


#: The optima of the 4-cell MPC (N = 3) in unit 1, by brute force (the reference of every
#: unit: the cost scales with unit^2).
STARTS = ([-4.0, -5.0], [3.0, 2.0], [1.0, -3.0])


@pytest.fixture(scope="module")
def unit_optima():
    pwa, bounds = scaled_four_cell(1.0)
    mpc = HybridMPC(pwa, 3, four_cell.Q, four_cell.R, solver="bnb", **bounds)
    return [brute_force(mpc.problem, np.array(z)).cost for z in STARTS]


@pytest.mark.skipif(not (HAS_GUROBIPY or HAS_SCIP), reason="no Gurobi or SCIP")
@pytest.mark.parametrize("unit", [1e-6, 1e6])
def test_auto_back_end_plans_are_checked_in_small_and_large_units(unit, unit_optima):
    # Gurobi's plans in micro-units miss their cells by up to 7e-2 of the plan's scale; each
    # such plan is replaced by the branch and bound's. Every plan returned is feasible.
    pwa, bounds = scaled_four_cell(unit)
    mpc = HybridMPC(pwa, 3, four_cell.Q, four_cell.R, solver="auto", **bounds)
    for z0, optimum in zip(STARTS, unit_optima):
        x0 = unit * np.array(z0)
        solution = mpc.solve(x0)
        assert solution.success
        assert plan_violations(mpc.problem, x0, solution.inputs, solution.modes) == []
        own_check(pwa, x0, solution, unit)
        assert solution.cost >= optimum * unit ** 2 * (1 - 1e-6)
        if unit > 1:
            assert solution.cost == pytest.approx(optimum * unit ** 2, rel=1e-6)


@pytest.mark.skipif(not HAS_GUROBIPY, reason="no Gurobi")
def test_optimality_in_micro_units(unit_optima):
    pwa, bounds = scaled_four_cell(1e-6)
    mpc = HybridMPC(pwa, 3, four_cell.Q, four_cell.R, solver="auto", **bounds)
    for z0, optimum in zip(STARTS, unit_optima):
        solution = mpc.solve(1e-6 * np.array(z0))
        assert solution.optimal
        assert solution.cost == pytest.approx(optimum * 1e-12, rel=1e-5)


# --- terminal levels and certified combinations (issue 26, classes 3 and 4) ------------------


def _gap_system():
    """``x+ = 0.5 x`` on cells ``x_0 <= 1`` and ``x_0 >= 1.2`` of the box ``+-4``: the strip
    ``1 < x_0 < 1.2`` lies in no cell, and the states with ``2 < x_0 < 2.4`` step into it."""
    from pydrake.geometry.optimization import HPolyhedron

    from pwaqr_drake.model.polyhedra import box
    cells = [HPolyhedron(np.array([[1.0, 0.0]]), np.array([1.0])),
             HPolyhedron(np.array([[-1.0, 0.0]]), np.array([-1.2]))]
    return PiecewiseAffineSystem([0.5 * np.eye(2)] * 2, [np.zeros((2, 1))] * 2, cells=cells,
                                 domain=box([-4.0, -4.0], [4.0, 4.0]))


def test_the_terminal_level_keeps_successors_out_of_the_cover_gaps():
    from pwaqr_drake.mpc.terminal import invariant_level
    pwa = _gap_system()
    P, zero = [np.eye(2)] * 2, [np.zeros(2)] * 2
    level = invariant_level(pwa, P, zero, [0.0] * 2, [np.zeros((1, 2))] * 2, [np.zeros(1)] * 2)
    # The least |x|^2 over the states whose successor is in the strip: x_0 = 2.
    # Lowered by the relative OPEN_MARGIN (1e-6): the states at the level are excluded.
    assert level == pytest.approx(4.0, rel=2e-6) and level < 4.0
    rng = np.random.default_rng(0)
    states = rng.uniform(-4, 4, size=(20000, 2))
    inside = states[(np.sum(states ** 2, axis=1) <= level)
                    & ((states[:, 0] <= 1.0) | (states[:, 0] >= 1.2))]
    successors = 0.5 * inside
    assert not np.any((successors[:, 0] > 1.0) & (successors[:, 0] < 1.2))


@pytest.fixture(scope="module")
def four_cell_result():
    from pwaqr_drake import synthesize_pl
    result = synthesize_pl(four_cell.make_system(), four_cell.Q, four_cell.R, method="SDP2")
    assert result.success
    return result


def test_a_margin_with_pieces_not_invariant_in_the_tightened_cells_is_refused(four_cell_result):
    from pwaqr_drake.errors import MethodError
    from pwaqr_drake.mpc import CertifiedMPC
    from pwaqr_drake.mpc.terminal import lqr_terminal
    pwa = four_cell.make_system()
    from pwaqr_drake.model.tighten import planning_cells
    # The four cells meet at the origin: tightened, they leave a cross of strips around it
    # into which terminal states step; the level is recomputed on the tightened cells.
    from pwaqr_drake.errors import ModelError
    from pwaqr_drake.mpc.terminal import certified_terminal
    margin = 1e-3
    cells = planning_cells(pwa, margin)
    plain = CertifiedMPC(pwa, four_cell_result, 2, four_cell.Q, four_cell.R)
    level = certified_terminal(pwa, four_cell_result, None, "invariant", cells).level
    assert 0 < level < 1e-3 * plain.terminals[0].level
    # The least V of each tightened cell is at its corner nearest the origin, whose successor
    # enters the strips: every piece is empty (or a point within the acceptance slack, which
    # `contains` once accepted), and the certified MPC says so.
    with pytest.raises(ModelError, match="no terminal piece holds a state below its level"):
        CertifiedMPC(pwa, four_cell_result, 2, four_cell.Q, four_cell.R, margin=margin)
    rng = np.random.default_rng(1)
    result = four_cell_result
    for i, (H, h) in enumerate(cells):
        states = rng.uniform(-0.05, 0.05, size=(20000, 2))
        states = states[np.all(states @ H.T <= h, axis=1)]
        values = np.einsum("ki,ij,kj->k", states, result.P[i], states)
        kept = states[values <= level]
        for x in kept:
            y = (pwa.A[i] + pwa.B[i] @ result.K[i]) @ x
            # The successor is in a tightened cell (a terminal piece), by an independent test.
            assert any(np.all(Hc @ y <= hc + 1e-12) for Hc, hc in cells), (i, x, y)
    # The LQR region is invariant in the plant's cell, not in the tightened one.
    local = lqr_terminal(pwa, four_cell.Q, four_cell.R, input_bounds=([-20.0], [20.0]))
    with pytest.raises(MethodError, match="planning cell"):
        CertifiedMPC(pwa, four_cell_result, 2, four_cell.Q, four_cell.R, local_terminal=local,
                     margin=1e-3, level=None)
    # Tightened, the cell no longer holds the origin: no LQR region, a named error.
    with pytest.raises(ModelError, match="origin is not in the planning cell"):
        lqr_terminal(pwa, four_cell.Q, four_cell.R, margin=1e-3)


def test_level_none_is_not_offered_as_a_certified_region(four_cell_result):
    from pwaqr_drake.errors import MethodError
    from pwaqr_drake.mpc import CertifiedMPC
    mpc = CertifiedMPC(four_cell.make_system(), four_cell_result, 2, four_cell.Q, four_cell.R,
                       level=None)
    assert not mpc.certified
    with pytest.raises(MethodError, match="level=None"):
        mpc.feasible_set()
    certified = CertifiedMPC(four_cell.make_system(), four_cell_result, 2, four_cell.Q,
                             four_cell.R)
    assert certified.certified and certified.feasible_set().contains(np.array([0.5, -0.3]))


# --- the feasible set along rays from the vertex where the cells meet (class 1) -------------


def _independent_plan_exists(pwa, result, level, x0, R_u=20.0):
    """A plan of the N = 2 certified MPC from ``x0`` by scipy alone: for every sequence
    (mode of x0 by the lowest-index rule, any middle mode, any terminal cell j), minimize
    ``V_j(x_2)`` over the inputs with x_1 in its cell and x_2 in cell j (SLSQP), feasible when
    the least value is within the level."""
    from scipy.optimize import minimize
    E = four_cell.E
    first = next(i for i in range(4) if np.all(E[i] @ x0 >= -1e-12 * max(1, np.abs(x0).max())))
    B = pwa.B[0][:, 0]
    for middle in range(4):
        for j in range(4):
            def states(u):
                x1 = pwa.A[first] @ x0 + B * u[0]
                return x1, pwa.A[middle] @ x1 + B * u[1]
            cons = [{"type": "ineq", "fun": lambda u: E[middle] @ states(u)[0]},
                    {"type": "ineq", "fun": lambda u: E[j] @ states(u)[1]}]
            best = None
            for start in ([0.0, 0.0], [R_u / 2, -R_u / 2]):
                out = minimize(lambda u: states(u)[1] @ result.P[j] @ states(u)[1], start,
                               bounds=[(-R_u, R_u)] * 2, constraints=cons, method="SLSQP",
                               options={"ftol": 1e-12, "maxiter": 200})
                feasible = all(np.all(c["fun"](out.x) >= -1e-9) for c in cons)
                if feasible and (best is None or out.fun < best):
                    best = out.fun
            if best is not None and best <= level * (1 + 1e-6):
                return True
    return False


def test_rays_of_the_feasible_set_from_the_vertex_of_the_four_cells(four_cell_result):
    from pwaqr_drake.mpc import CertifiedMPC
    pwa = four_cell.make_system()
    mpc = CertifiedMPC(pwa, four_cell_result, 2, four_cell.Q, four_cell.R,
                       input_bounds=([-20.0], [20.0]))
    feasible = mpc.feasible_set()
    level = mpc.terminals[0].level
    # Along each face (lowest-index rule) and inside each quadrant.
    for d in ([1.0, 0.0], [0.0, -1.0], [-1.0, 2.0], [-2.0, -1.0]):
        d = np.array(d) / np.linalg.norm(d)
        t = feasible.largest_scaling(d)
        assert 0 < t < np.inf, d
        # Certified: plans found by scipy at points before t ...
        for s in (0.5 * t, 0.999 * t):
            assert _independent_plan_exists(pwa, four_cell_result, level, s * d), (d, s)
        # ... and near-tight: none a little beyond.
        assert not _independent_plan_exists(pwa, four_cell_result, level, 1.01 * t * d), (d, t)



@pytest.mark.parametrize("solver", ["bnb", pytest.param("gurobi", marks=pytest.mark.skipif(
    not HAS_GUROBIPY, reason="no Gurobi"))])
@pytest.mark.parametrize("state, inp, cost", [(1e-6, 1e3, 1.0), (1e5, 1e-4, 1e-3),
                                              (1e-9, 1e-9, 1e6), (1.0, 1.0, 1.0)])
def test_the_optimum_in_any_units(state, inp, cost, solver, unit_optima):
    # x = state z, u = inp v, the cost times `cost`: the MIQP is posed in normalized units
    # (mpc/miqp.py), so the plan is the unit problem's, rescaled.
    base = four_cell.make_system()
    pwa = PiecewiseAffineSystem(base.A, [B * (state / inp) for B in base.B],
                                cells=[cell_from_geq(e / state, np.zeros(2)) for e in four_cell.E])
    mpc = HybridMPC(pwa, 3, four_cell.Q * (cost / state ** 2), four_cell.R * (cost / inp ** 2),
                    state_bounds=([-10.0 * state] * 2, [10.0 * state] * 2),
                    input_bounds=([-20.0 * inp], [20.0 * inp]), solver=solver)
    if state == inp == cost == 1.0:
        # A unit-scale problem is solved as written.
        assert np.all(mpc.miqp.state_scale == 1) and np.all(mpc.miqp.input_scale == 1)
        assert mpc.miqp.cost_scale == 1
    for z0, optimum in zip(STARTS, unit_optima):
        x0 = state * np.array(z0)
        solution = mpc.solve(x0)
        assert solution.optimal and solution.solver.value == solver
        assert plan_violations(mpc.problem, x0, solution.inputs, solution.modes) == []
        assert solution.cost == pytest.approx(optimum * cost, rel=1e-6)


def test_a_margin_with_input_bounds_on_the_four_cells(four_cell_result):
    # The level's QP of cell 1 beyond the input bound (margin rows at 1e-3, the input row at
    # distance 49) was called infeasible by Clarabel in the median facet distance's unit: a
    # SolverFailure. Posed again in the unit of a point of the set it has its answer: a level
    # below every piece's least V (checked here by sampling each tightened cell), so the
    # certified terminal set is empty and CertifiedMPC refuses, where before `contains` said
    # True along d = (0.69, -0.72) (plans ending at a corner within the acceptance slack).
    from pwaqr_drake.errors import ModelError
    from pwaqr_drake.model.tighten import planning_cells
    from pwaqr_drake.mpc import CertifiedMPC
    from pwaqr_drake.mpc.terminal import certified_terminal
    pwa = four_cell.make_system()
    cells = planning_cells(pwa, 1e-3)
    level = certified_terminal(pwa, four_cell_result, ([-20.0], [20.0]), "invariant",
                               cells).level
    assert 0 < level < np.inf
    rng = np.random.default_rng(3)
    for i, (H, h) in enumerate(cells):
        states = rng.uniform(-0.01, 0.01, size=(20000, 2))
        states = states[np.all(states @ H.T <= h, axis=1)]
        values = np.einsum("ki,ij,kj->k", states, four_cell_result.P[i], states)
        assert np.all(values > level), i
    with pytest.raises(ModelError, match="no terminal piece"):
        CertifiedMPC(pwa, four_cell_result, 2, four_cell.Q, four_cell.R,
                     input_bounds=([-20.0], [20.0]), margin=1e-3)
