"""synthesize_pl: the paper's numbers, Conjecture 1 against the DARE, and honest failures."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from conftest import dare_gain

from pwaqr_drake import (MethodError, PiecewiseAffineSystem, ShapeError, cell_from_geq,
                         simulate_closed_loop, synthesize_pl)
from pwaqr_drake.systems import cartpole, four_cell

X0S = [np.array([sx * 4.0, sy * 5.0]) for sx in (1, -1) for sy in (1, -1)]


def relative(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


@pytest.fixture(scope="module")
def four_cell_results():
    pwa = four_cell.make_system()
    return pwa, {method: synthesize_pl(pwa, four_cell.Q, four_cell.R, method=method,
                                       x0=four_cell.PAPER_X0 if method in ("SDP1", "SDP4") else None)
                 for method in ("SDP1", "SDP2", "SDP3", "SDP4")}


@pytest.mark.parametrize("method", ["SDP1", "SDP2", "SDP4"])
def test_four_cell_costs_reproduce_the_paper(four_cell_results, method):
    pwa, results = four_cell_results
    result = results[method]
    assert result.success, result.message
    trajectory = simulate_closed_loop(pwa, result.law, four_cell.PAPER_X0, 300, four_cell.Q,
                                      four_cell.R)
    assert trajectory.cost == pytest.approx(four_cell.PAPER_COSTS[method], abs=2e-3)
    assert np.linalg.norm(trajectory.states[-1]) < 1e-12


@pytest.mark.parametrize("method", ["SDP1", "SDP4"])
def test_four_cell_gamma_reproduces_the_paper_and_is_the_bound(four_cell_results, method):
    _, results = four_cell_results
    result = results[method]
    assert result.gamma == pytest.approx(four_cell.PAPER_GAMMA, abs=2e-3)
    assert result.cost_bound(four_cell.PAPER_X0) == pytest.approx(result.gamma, rel=1e-6)


@pytest.mark.parametrize("method", ["SDP1", "SDP2", "SDP3", "SDP4"])
def test_every_trajectory_cost_is_within_its_certified_bound(four_cell_results, method):
    pwa, results = four_cell_results
    result = results[method]
    assert result.success, result.message
    for x0 in X0S:
        cost = simulate_closed_loop(pwa, result.law, x0, 300, four_cell.Q, four_cell.R).cost
        assert cost <= result.cost_bound(x0) * (1 + 1e-9)


def test_sdp3_is_a_feasible_point_whose_cost_is_solver_dependent(four_cell_results):
    pwa, results = four_cell_results
    cost = simulate_closed_loop(pwa, results["SDP3"].law, four_cell.PAPER_X0, 300,
                        four_cell.Q, four_cell.R).cost
    # The paper's 144.4355 is one interior point among many; any certified point is at
    # least as costly as the best certified design at x0 and within the SDP3 bound.
    assert results["SDP2"].cost_bound(four_cell.PAPER_X0) > 0
    assert four_cell.PAPER_COSTS["SDP2"] - 1e-3 <= cost <= results["SDP3"].cost_bound(four_cell.PAPER_X0)


def test_cartpole_linearization_and_gain_match_the_paper():
    pwa = cartpole.make_system()
    np.testing.assert_allclose(pwa.A[0], cartpole.PAPER_A, rtol=0, atol=5.1e-5)
    np.testing.assert_allclose(pwa.B[0], cartpole.PAPER_B, rtol=0, atol=1e-15)
    result = synthesize_pl(pwa, cartpole.Q, cartpole.R)
    assert result.success, result.message
    np.testing.assert_allclose(result.K[0], cartpole.PAPER_K, rtol=0, atol=5e-4)


@pytest.mark.parametrize("matrices", ["printed", "linearized"])
def test_cartpole_sdp2_equals_the_dare_to_1e6(matrices):
    A, B = ((cartpole.PAPER_A, cartpole.PAPER_B) if matrices == "printed"
            else cartpole.linearize_upright())
    result = synthesize_pl(PiecewiseAffineSystem.from_linear(A, B), cartpole.Q, cartpole.R)
    K, P = dare_gain(A, B, cartpole.Q, cartpole.R)
    assert result.success
    assert relative(result.K[0], K) < 1e-6
    assert relative(result.P[0], P) < 1e-6
    if matrices == "printed":
        np.testing.assert_allclose(result.K[0], [[0.80266, -214.6731, 4.27649, -46.40300]], atol=1e-4)


@pytest.mark.parametrize("precondition", [True, False])
def test_conjecture1_on_50_random_systems(linear_systems, precondition):
    # Preconditioned, the first pass is posed in the DARE's coordinates; without it, the
    # first pass runs in the original coordinates and the recentred pass does the work.
    # Either way the SDP, not a Riccati solver, determines K and P.
    errors = []
    for A, B, Q, R in linear_systems:
        result = synthesize_pl(PiecewiseAffineSystem.from_linear(A, B), Q, R,
                               precondition=precondition)
        assert result.success, result.message
        K, P = dare_gain(A, B, Q, R)
        errors.append((relative(result.K[0], K), relative(result.P[0], P)))
    errors = np.array(errors)
    assert errors[:, 0].max() < 1e-8, errors.max(axis=0)
    assert errors[:, 1].max() < 5e-8, errors.max(axis=0)


def test_other_solvers_are_selectable():
    pwa = cartpole.make_system()
    K, _ = dare_gain(pwa.A[0], pwa.B[0], cartpole.Q, cartpole.R)
    result = synthesize_pl(pwa, cartpole.Q, cartpole.R, solver="csdp")
    assert result.report.solver == "csdp"
    assert result.success and relative(result.K[0], K) < 1e-3
    with pytest.raises(MethodError, match="unknown solver 'gurobi2'"):
        synthesize_pl(pwa, cartpole.Q, cartpole.R, solver="gurobi2")


def test_a_solved_but_inaccurate_result_is_not_a_success():
    # SCS at 1e-3 stops early and reports success; the P-space certificate must refuse it.
    # (Preconditioned by the DARE the problem is so well scaled that even SCS at 1e-3
    # certifies, so the badly scaled original coordinates are used here.)
    result = synthesize_pl(cartpole.make_system(), cartpole.Q, cartpole.R, solver="scs",
                           solver_options={"eps_abs": 1e-3, "eps_rel": 1e-3},
                           precondition=False)
    assert result.report.solved
    assert not result.success
    assert result.law is None
    assert "solver scs reported kSolutionFound" in result.message


def test_an_unstabilizable_system_is_reported_not_returned():
    pwa = PiecewiseAffineSystem.from_linear(2.0 * np.eye(2), np.zeros((2, 1)))
    result = synthesize_pl(pwa, np.eye(2), np.eye(1))
    assert not result.success
    assert result.law is None
    assert "clarabel" in result.message
    with pytest.raises(MethodError, match="returned no certified controller"):
        result.cost_bound(np.ones(2))


def test_transitions_excluded_from_s_but_taken_fail_the_certificate():
    pwa = four_cell.make_system()
    only_self = [(i, i) for i in range(4)]
    result = synthesize_pl(pwa, four_cell.Q, four_cell.R, transitions=only_self)
    assert not result.success
    assert "not in S" in result.message


def test_per_mode_costs_are_certified():
    pwa = four_cell.make_system()
    Q = [np.diag([1.0, 2.0]), np.eye(2), np.diag([3.0, 1.0]), np.zeros((2, 2))]
    R = [np.eye(1), 10 * np.eye(1), np.eye(1), 5 * np.eye(1)]
    result = synthesize_pl(pwa, Q, R)
    assert result.success, result.message
    for x0 in X0S:
        trajectory = simulate_closed_loop(pwa, result.law, x0, 300, Q, R)
        assert trajectory.cost <= result.cost_bound(x0) * (1 + 1e-9)


def test_method_errors_name_the_problem():
    pwa = four_cell.make_system()
    with pytest.raises(MethodError, match="unknown method 'SDP5'"):
        synthesize_pl(pwa, four_cell.Q, four_cell.R, method="SDP5")
    with pytest.raises(MethodError, match="SDP1 depends on the initial state"):
        synthesize_pl(pwa, four_cell.Q, four_cell.R, method="SDP1")
    with pytest.raises(MethodError, match="SDP2 does not depend on the initial state"):
        synthesize_pl(pwa, four_cell.Q, four_cell.R, x0=[1.0, 1.0])
    with pytest.raises(ShapeError, match=r"x0 must have shape \(2,\)"):
        synthesize_pl(pwa, four_cell.Q, four_cell.R, method="SDP4", x0=[1.0, 1.0, 1.0])
    right = cell_from_geq(np.array([[1.0]]), np.array([1.0]))
    left = cell_from_geq(np.array([[-1.0]]), np.array([-1.0]))
    affine = PiecewiseAffineSystem([np.eye(1)] * 2, [np.ones((1, 1))] * 2,
                                   c=[np.zeros(1), np.array([0.3])], cells=[left, right])
    with pytest.raises(MethodError, match=r"mode 1 has an affine term .*cell-bounded method .SDP2\*."):
        synthesize_pl(affine, np.eye(1), np.eye(1))


@pytest.mark.parametrize("method", ["SDP1", "SDP4", "SDP1*"])
def test_a_zero_x0_is_refused_before_any_solve(method):
    # On a decoupled system (two groups, x0 in neither) this was a bare StopIteration; on a
    # coupled one a "certified" bound of 0 that binds nothing.
    decoupled = PiecewiseAffineSystem([np.diag([1.1, 0.9])], [np.eye(2)], [np.zeros(2)])
    for pwa, Q, R in ((decoupled, np.eye(2), np.eye(2)),
                      (four_cell.make_system(), four_cell.Q, four_cell.R)):
        with pytest.raises(MethodError, match=f"{method[:4]}.* x0 = 0 bounds nothing"):
            synthesize_pl(pwa, Q, R, method, x0=[0, 0])
    # A nonzero x0 in one group only is the group of the start block (18).
    result = synthesize_pl(decoupled, np.eye(2), np.eye(2), "SDP1", x0=[0.0, 1.0])
    assert result.success
    dare = solve_discrete_are(np.diag([1.1, 0.9]), np.eye(2), np.eye(2), np.eye(2))
    assert result.gamma == pytest.approx(dare[1, 1], rel=1e-5)
