"""One normalization for the MIQP, the enumeration reference and the plan check, per
coordinate; "optimal" only when the back end's proven bound is within the gap of the checked
plan's cost (issue 26, class 5, second pass: mpc/units.py).

The references are the unit problem's optima (the 4-cell system, N = 3), by the enumeration
in unit scale; every plan is stepped here with the system's own matrices and read in each
coordinate's own unit.
"""

import importlib.util

import numpy as np
import pytest

from pwaqr_drake import PiecewiseAffineSystem, cell_from_geq
from pwaqr_drake.mpc import HybridMPC
from pwaqr_drake.mpc.brute_force import brute_force
from pwaqr_drake.mpc.plan_check import plan_violations
from pwaqr_drake.mpc.units import problem_units
from pwaqr_drake.records import SolveStatus
from systems import four_cell

HAS_GUROBIPY = importlib.util.find_spec("gurobipy") is not None
HAS_SCIP = importlib.util.find_spec("pyscipopt") is not None
SOLVERS = ["bnb", pytest.param("gurobi", marks=pytest.mark.skipif(not HAS_GUROBIPY,
                                                                   reason="no Gurobi")),
           pytest.param("scip", marks=pytest.mark.skipif(not HAS_SCIP, reason="no SCIP"))]
STARTS = ([-4.0, -5.0], [3.0, 2.0], [1.0, -3.0])


def rescaled(S, T, solver="bnb"):
    """The 4-cell MPC in the units ``x = S z``, ``u = T v`` (diagonal ``S``), bounds
    ``|z| <= 10``, ``|v| <= 20``: the same problem as the unit one."""
    base = four_cell.make_system()
    Si = np.linalg.inv(S)
    pwa = PiecewiseAffineSystem([S @ A @ Si for A in base.A], [S @ B / T for B in base.B],
                                cells=[cell_from_geq(e @ Si, np.zeros(2)) for e in four_cell.E])
    d = np.diag(S)
    return pwa, HybridMPC(pwa, 3, Si @ four_cell.Q @ Si, four_cell.R / T ** 2, solver=solver,
                          state_bounds=(list(-10 * d), list(10 * d)),
                          input_bounds=([-20.0 * T], [20.0 * T]))


@pytest.fixture(scope="module")
def unit_optima():
    _, mpc = rescaled(np.eye(2), 1.0)
    return [brute_force(mpc.problem, np.array(z)).cost for z in STARTS]


def stepped_in_own_units(pwa, S, T, x0, solution, tolerance=1e-6):
    """The plan stepped with ``pwa``'s matrices; every state in its mode's cell and the
    bounds, read in the unit problem's coordinates ``z = S^-1 x`` (each coordinate in its
    own unit)."""
    x = np.asarray(x0, float)
    for u, i in zip(solution.inputs, solution.modes):
        z = np.linalg.solve(S, x)
        E = four_cell.E[i]
        assert np.all(E @ z / np.linalg.norm(E, axis=1) >= -tolerance * max(1, np.abs(z).max()))
        assert np.all(np.abs(u / T) <= 20 * (1 + tolerance))
        x = pwa.A[i] @ x + pwa.B[i] @ u
        assert np.all(np.abs(np.linalg.solve(S, x)) <= 10 * (1 + tolerance))


@pytest.mark.parametrize("unit", [1e-6, 1e6])
def test_the_enumeration_reference_in_small_and_large_units(unit, unit_optima):
    # The cost is the unit problem's (Q, R rescaled with the units). Before: 77.64 for the
    # optimum 73.32 in micro-units, and "no mode
    # sequence feasible" in units of 1e6.
    S = unit * np.eye(2)
    pwa, mpc = rescaled(S, unit)
    for z0, optimum in zip(STARTS, unit_optima):
        x0 = S @ np.array(z0)
        reference = brute_force(mpc.problem, x0)
        assert reference.cost == pytest.approx(optimum, rel=1e-7)
        assert reference.rejected == 0
        stepped_in_own_units(pwa, S, unit, x0, reference)


@pytest.mark.parametrize("solver", SOLVERS)
def test_mixed_units_in_one_state_vector(solver, unit_optima):
    # One coordinate in 1e-5, the other in 1e3, the input in 1e-4: the units are per
    # coordinate, so every back end and the reference find the unit optimum.
    S, T = np.diag([1e-5, 1e3]), 1e-4
    pwa, mpc = rescaled(S, T, solver)
    units = problem_units(mpc.problem)
    assert np.allclose(units.state, [1e-4, 1e4]) and np.allclose(units.input, [1e-3])
    for z0, optimum in zip(STARTS, unit_optima):
        x0 = S @ np.array(z0)
        solution = mpc.solve(x0)
        assert solution.success, solution.solver_note
        assert plan_violations(mpc.problem, x0, solution.inputs, solution.modes) == []
        stepped_in_own_units(pwa, S, T, x0, solution)
        assert solution.cost >= optimum * (1 - 1e-7)
        if solution.optimal:
            assert solution.cost <= optimum * (1 + 1e-6)
        assert brute_force(mpc.problem, x0).cost == pytest.approx(optimum, rel=1e-7)


def test_a_plan_missing_a_small_coordinate_row_is_refused():
    # In a vector mixing 1e-5 and 1e3, a plan whose state misses its cell by 1e-2 of the
    # small coordinate's unit is refused (the plan's largest state, 5e3, no longer sets the
    # slack of every row).
    S, T = np.diag([1e-5, 1e3]), 1e-4
    pwa, mpc = rescaled(S, T)
    x0 = S @ np.array([-4.0, -5.0])
    solution = mpc.solve(x0)
    modes = solution.modes
    assert plan_violations(mpc.problem, x0, solution.inputs, modes) == []
    # x_1 = A x0 + B u0: move u0 so that x_1's small coordinate leaves its cell by 1e-7.
    B = pwa.B[modes[0]]
    E = four_cell.E[modes[1]] @ np.linalg.inv(S)
    x1 = pwa.A[modes[0]] @ x0 + B @ solution.inputs[0]
    worst = int(np.argmin(E @ x1 / np.linalg.norm(E, axis=1)))
    step = -(1e-7 + (E[worst] @ x1) / np.linalg.norm(E[worst])) / (
        E[worst] @ B[:, 0] / np.linalg.norm(E[worst]))
    moved = solution.inputs.copy()
    moved[0] += step
    x1_moved = x1 + B[:, 0] * step
    assert E[worst] @ x1_moved / np.linalg.norm(E[worst]) < 0      # outside, by the data
    assert plan_violations(mpc.problem, x0, moved, modes) != []


class ClaimsOptimal:
    """A back end that returns the branch and bound's plan, called optimal, with a proven
    bound ``drop`` (relative) below its objective: what SCIP did in scaled units."""

    def __init__(self, backend, drop):
        self.backend, self.drop = backend, drop

    def solve(self, miqp, x0, guess):
        status, note, gap, values = self.backend.solve(miqp, x0, guess)
        return SolveStatus.OPTIMAL, "claimed", self.drop, values


@pytest.mark.parametrize("drop, optimal", [(0.0, True), (1e-5, False), (0.5, False)])
def test_optimal_only_when_the_bound_is_within_the_gap(drop, optimal, unit_optima):
    pwa, mpc = rescaled(1e-6 * np.eye(2), 1e-6)
    mpc._backend = ClaimsOptimal(mpc._backend, drop)
    solution = mpc.solve(1e-6 * np.array(STARTS[0]))
    assert solution.success and solution.optimal is optimal
    assert solution.gap == pytest.approx(drop, rel=1e-3, abs=1e-9)
    if not optimal:
        assert solution.status is SolveStatus.SUBOPTIMAL and "proven bound" in solution.solver_note


@pytest.mark.skipif(not HAS_SCIP, reason="no SCIP")
@pytest.mark.parametrize("unit", [1e-6, 1e6])
def test_scip_optimal_claims_are_verified(unit, unit_optima):
    # SCIP's plans in scaled units cost a relative 1e-5 above the optimum (its epigraph
    # variable meets its row only to its tolerance): called optimal only when its dual
    # bound, in the original units, is within the gap (1e-6) of the checked cost.
    S = unit * np.eye(2)
    _, mpc = rescaled(S, unit, "scip")
    for z0, optimum in zip(STARTS, unit_optima):
        solution = mpc.solve(S @ np.array(z0))
        assert solution.success
        truth = optimum
        assert solution.cost >= truth * (1 - 1e-7)
        # What "optimal" and the gap claim is true of the real optimum.
        assert solution.cost - solution.gap * solution.cost <= truth * (1 + 1e-9)
        if solution.optimal:
            assert solution.cost <= truth * (1 + mpc.options.gap + 1e-9)


# --- the membership rule per coordinate (class 2 in mixed units) -----------------------------


def test_a_large_coordinate_does_not_loosen_a_small_coordinate_row():
    # In units (1e-6, 1e3) the cell x_0 >= 0 "contained" (-4e-6, -5e3) when the slack grew
    # with |x| (5e-6): the state is 4 units of x_0 outside. Per coordinate it is not.
    from pydrake.geometry.optimization import HPolyhedron

    from pwaqr_drake.model.polyhedra import PolyhedronStack, contains
    from pwaqr_drake.model.rays import ray_interval
    H, h = np.array([[-1e6, 0.0]]), np.zeros(1)
    x = np.array([-4e-6, -5e3])
    assert not contains(H, h, x)
    assert not PolyhedronStack([HPolyhedron(H, h)]).contains(x)[0]
    assert not PolyhedronStack([HPolyhedron(H, h)]).contains_many(x[None, :])[0, 0]
    assert contains(H, h, np.array([0.0, -5e3])) and contains(H, h, np.array([1e-12, -5e3]))
    # A ray parallel to the face, 4e-6 outside it, meets the cell nowhere.
    assert ray_interval(H, h, np.array([0.0, 1.0]), np.array([-4e-6, 0.0])) == ()
    S, T = np.diag([1e-6, 1e3]), 1e-4
    pwa, _ = rescaled(S, T)
    z = np.array([-4.0, -5.0])
    assert pwa.mode_of(S @ z) == four_cell.make_system().mode_of(z)


def test_a_strip_along_a_small_coordinate_is_a_gap():
    # Cells x_0 <= 0 and x_0 >= 1e-8 in a domain (1e-5, 1e3): the strip is 1e-3 of x_0's unit
    # wide, 1e-11 of the domain's scale (below the cover's resolution in raw units).
    from pydrake.geometry.optimization import HPolyhedron

    from pwaqr_drake.model.cover import uncovered_pieces
    from pwaqr_drake.model.polyhedra import box, contains
    cells = [HPolyhedron(np.array([[1.0, 0.0]]), [0.0]),
             HPolyhedron(np.array([[-1e6, 0.0]]), [-1e-2])]
    domain = box([-1e-5, -1e3], [1e-5, 1e3])
    pieces = uncovered_pieces(domain, cells)
    for x in (np.array([5e-9, 0.0]), np.array([5e-9, 900.0])):
        assert not any(contains(c.A(), c.b(), x) for c in cells)
        assert any(contains(H, h, x) for H, h in pieces)


def test_certified_mpc_plans_pass_the_relative_rule_in_micro_units():
    # The certified MPC's acceptance (qp.feasible) was 1e-7 (1 + |rhs|) in raw row units: a
    # state bound of 1e-5 could be passed by 5e-8 (0.5% of its unit). Now the rows are read
    # relative to normalized rows and the sequence's unit.
    from pwaqr_drake.mpc.condense import condense
    from pwaqr_drake.mpc.qp import feasible
    S = 1e-6 * np.eye(2)
    pwa, mpc = rescaled(S, 1e-6)
    x0 = S @ np.array([-4.0, -5.0])
    solution = mpc.solve(x0)
    rows = mpc.problem.rows(tuple(int(i) for i in solution.modes) + (0,))
    data = condense(rows)
    U = solution.inputs.ravel()
    assert feasible(data, U, x0, rows.piece)
    B = rows.dynamics[0][1][:, 0]
    H, h = rows.stages[0]
    norms = np.linalg.norm(H, axis=1)
    k = int(np.argmax(np.abs(H @ B) / norms))
    x1 = solution.states[1]
    moved = U.copy()
    moved[0] += ((h[k] - H[k] @ x1) + 5e-8 * norms[k]) / (H[k] @ B)
    x1_moved = x1 + B * (moved[0] - U[0])
    assert (H[k] @ x1_moved - h[k]) / norms[k] == pytest.approx(5e-8, rel=1e-3)
    assert not feasible(data, moved, x0, rows.piece)
