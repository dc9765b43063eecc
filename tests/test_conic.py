"""The PyPI-Clarabel back end against Drake's own Clarabel on the same programs."""

import numpy as np
import pytest
from pydrake.solvers import (ClarabelSolver, MathematicalProgram, SolutionResult,
                             SolverOptions)

from pwaqr_drake import PiecewiseAffineSystem, synthesize_pl
from pwaqr_drake.errors import MethodError, OptionError
from pwaqr_drake.sdp.conic import UnsupportedProgramError, solve_conic, to_conic
from pwaqr_drake.sdp.lmi import AffineBlockMatrix, MatrixVariable, dual_matrix
from pwaqr_drake.sdp.solvers import make_solver
from pwaqr_drake.systems import cartpole, four_cell
from pwaqr_drake.testing import dare_gain

TIGHT = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}


def both(prog):
    options = SolverOptions()
    for key, value in TIGHT.items():
        options.SetOption(ClarabelSolver.id(), key, value)
    return ClarabelSolver().Solve(prog, None, options), solve_conic(prog, TIGHT)


def random_sdp(seed):
    """min <C, X> + linear terms s.t. X >= 0 (as an LMI), trace X = 1, a box and a linear
    inequality that bind, and a 2x2 LMI in two scalars that binds."""
    rng = np.random.default_rng(seed)
    prog = MathematicalProgram()
    X = MatrixVariable(prog, 4, 4, symmetric=True, name="X")
    block = AffineBlockMatrix([4])
    block.add(0, 0, X)
    lmi = block.bind(prog)
    C = rng.standard_normal((4, 4))
    prog.AddLinearCost(X.coefficients(C + C.T), 0.0, X.variables)
    equality = prog.AddLinearEqualityConstraint(X.coefficients(np.eye(4))[None, :], [1.0],
                                                X.variables)
    y = prog.NewContinuousVariables(2, "y")
    small = prog.AddLinearMatrixInequalityConstraint(
        [np.eye(2), np.array([[1.0, 0.0], [0.0, -1.0]]), np.array([[0.0, 1.0], [1.0, 0.0]])], y)
    prog.AddLinearCost(rng.standard_normal(2), 0.0, y)
    box = prog.AddBoundingBoxConstraint(-0.3, 0.3, y)
    linear = prog.AddLinearConstraint(np.array([[1.0, 1.0]]), [-np.inf], [0.2], y)
    prog.AddQuadraticCost(np.diag([0.5, 0.2]), np.zeros(2), 0.7, y)
    return prog, X, y, (lmi, equality, small, box, linear)


@pytest.mark.parametrize("seed", range(5))
def test_random_programs_match_drakes_clarabel_in_primal_cost_and_duals(seed):
    prog, X, y, bindings = random_sdp(seed)
    drake, ours = both(prog)
    assert drake.is_success() and ours.is_success()
    assert ours.get_solver_details().status == "Solved"
    np.testing.assert_allclose(X.value(ours), X.value(drake), atol=1e-7)
    np.testing.assert_allclose(ours.GetSolution(y), drake.GetSolution(y), atol=1e-7)
    assert ours.get_optimal_cost() == pytest.approx(drake.get_optimal_cost(), abs=1e-7)
    for binding in bindings:
        np.testing.assert_allclose(ours.GetDualSolution(binding), drake.GetDualSolution(binding),
                                   atol=1e-6)
    lmi = bindings[0]
    Z = dual_matrix(ours, lmi, 4)
    assert np.linalg.eigvalsh(Z)[0] > -1e-8            # the dual of an LMI is PSD
    assert abs(np.sum(Z * X.value(ours))) < 1e-7        # and complementary


def test_lorentz_cones_match_drakes_clarabel():
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(3, "x")
    prog.AddLorentzConeConstraint(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float),
                                  np.array([1.0, 0.0, 0.0]), x)  # |x_0, x_1| <= 1
    prog.AddRotatedLorentzConeConstraint(np.eye(3), np.array([0.0, 0.0, 0.0]), x)
    prog.AddLinearCost(np.array([-1.0, -2.0, 0.5]), 0.0, x)
    prog.AddBoundingBoxConstraint(-5, 5, x)
    drake, ours = both(prog)
    assert drake.is_success() and ours.is_success()
    # the optimum is nearly flat along the cones, so compare costs and feasibility
    assert ours.get_optimal_cost() == pytest.approx(drake.get_optimal_cost(), abs=1e-9)
    v = ours.GetSolution(x)
    assert np.hypot(v[0], v[1]) <= 1 + 1e-9 and v[0] * v[1] - v[2] ** 2 >= -1e-9


def test_infeasible_and_unbounded_programs_are_reported():
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(1, "x")
    prog.AddLinearConstraint(x[0] >= 1)
    prog.AddLinearConstraint(x[0] <= 0)
    assert solve_conic(prog).get_solution_result() == SolutionResult.kInfeasibleConstraints
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(1, "x")
    prog.AddLinearCost(x[0])
    prog.AddLinearConstraint(x[0] <= 0)
    assert solve_conic(prog).get_solution_result() == SolutionResult.kDualInfeasible


def test_unsupported_programs_and_settings_raise_our_errors():
    prog = MathematicalProgram()
    prog.NewBinaryVariables(1, "b")
    with pytest.raises(UnsupportedProgramError, match="BINARY"):
        to_conic(prog)
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(2, "x")
    prog.AddConstraint(x[0] * x[1] >= 1)
    with pytest.raises(UnsupportedProgramError, match="cannot hold"):
        to_conic(prog)
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(1, "x")
    prog.AddCost(x[0] ** 4)
    with pytest.raises(UnsupportedProgramError, match="costs of type"):
        to_conic(prog)
    assert issubclass(UnsupportedProgramError, ValueError)
    prog = MathematicalProgram()
    prog.NewContinuousVariables(1, "x")
    with pytest.raises(OptionError, match="unknown Clarabel setting .tolerance.; valid settings: "):
        solve_conic(prog, {"tolerance": 1e-3})


def test_progress_is_reported_every_iteration():
    prog, *_ = random_sdp(0)
    seen = []
    name, solver = make_solver("clarabel", progress=lambda k, t: seen.append((k, t)))
    result = solver.Solve(prog, None, None)
    assert name == "clarabel" and result.is_success()
    assert [k for k, _ in seen] == list(range(1, len(seen) + 1))
    assert len(seen) >= result.get_solver_details().iterations


@pytest.mark.parametrize("method", ["SDP1", "SDP2", "SDP4"])
def test_both_clarabel_routes_give_the_same_four_cell_controller(method):
    pwa = four_cell.make_system()
    x0 = four_cell.PAPER_X0 if method != "SDP2" else None
    ours = synthesize_pl(pwa, four_cell.Q, four_cell.R, method=method, x0=x0)
    drake = synthesize_pl(pwa, four_cell.Q, four_cell.R, method=method, x0=x0,
                          solver="drake-clarabel")
    assert ours.success and drake.success
    assert ours.report.solver == "clarabel" and drake.report.solver == "drake-clarabel"
    bound = ours.cost_bound(four_cell.PAPER_X0)
    assert bound == pytest.approx(drake.cost_bound(four_cell.PAPER_X0), rel=1e-7)
    if method == "SDP2":   # SDP1/SDP4 leave the gains off the optimal trajectory free
        for a, b in zip(ours.K, drake.K):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-7)
    else:
        assert ours.gamma == pytest.approx(drake.gamma, rel=1e-7)


def test_both_clarabel_routes_give_the_cartpole_lqr():
    pwa = PiecewiseAffineSystem.from_linear(cartpole.PAPER_A, cartpole.PAPER_B)
    ours = synthesize_pl(pwa, cartpole.Q, cartpole.R)
    drake = synthesize_pl(pwa, cartpole.Q, cartpole.R, solver="drake-clarabel")
    assert ours.success and drake.success
    # Each route against the DARE (the reference), to the accuracy docs/math.md states for the
    # cart-pole (7e-8 measured, 1e-6 the bound): the routes differ from each other by ~1e-7
    # depending on Drake's bundled Clarabel, so their mutual agreement is not the reference.
    K, _ = dare_gain(cartpole.PAPER_A, cartpole.PAPER_B, cartpole.Q, cartpole.R)
    for route in (ours, drake):
        np.testing.assert_allclose(route.K[0], K, rtol=1e-6)
