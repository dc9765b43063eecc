"""certify_gains and the local P/K alternation, against the DARE and the joint SDPs."""

import numpy as np
import pytest
from conftest import dare_gain, random_linear_systems

from pwaqr_drake import (MethodError, ModelError, PiecewiseAffineSystem, ShapeError, cell_from_geq,
                         certify_gains, lqr_gains, simulate_closed_loop, synthesize_local,
                         synthesize_pl)
from pwaqr_drake.systems import four_cell, spring_wall

SPRING_X0 = np.array([2.0, 0.0])


def relative(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


@pytest.mark.parametrize("index", range(6))
def test_certify_gains_of_the_lqr_gain_returns_the_dare_solution(index):
    A, B, Q, R = random_linear_systems(6, seed=31)[index]
    K, P = dare_gain(A, B, Q, R)
    pwa = PiecewiseAffineSystem.from_linear(A, B)
    result = certify_gains(pwa, [K], Q, R)
    assert result.success, result.message
    # With K fixed, min trace P subject to (16) is the Lyapunov solution, i.e. the DARE's P.
    assert relative(result.P[0], P) < 1e-7
    assert result.bound == pytest.approx(np.trace(P), rel=1e-7)
    x0 = np.ones(A.shape[0])
    at_x0 = certify_gains(pwa, [K], Q, R, x0=x0)
    assert at_x0.objective == "x0" and at_x0.cost_bound(x0) == pytest.approx(x0 @ P @ x0, rel=1e-7)
    assert result.law.K[0] is result.K[0]


def test_certify_gains_refuses_gains_that_do_not_stabilize():
    A = np.array([[1.2, 1.0], [0.0, 0.9]])
    B = np.array([[0.0], [1.0]])
    pwa = PiecewiseAffineSystem.from_linear(A, B)
    result = certify_gains(pwa, [np.zeros((1, 2))], np.eye(2), np.eye(1))
    assert not result.success and result.law is None and result.P == ()
    assert "no PWQ certificate" in result.message and "Infeasible" in result.message
    with pytest.raises(MethodError, match="not certified"):
        result.cost_bound(np.ones(2))


def test_certify_gains_refuses_per_mode_stable_gains_that_switching_destabilizes():
    # Both closed loops are nilpotent, yet from x = (0, -1) the state alternates between the
    # cells and grows like 2^k (x -> (-2, 0) -> (0, -4) -> ...): no certificate may exist.
    pwa = PiecewiseAffineSystem(
        [np.array([[0.0, 2.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [2.0, 0.0]])],
        [np.zeros((2, 1))] * 2,
        cells=[cell_from_geq(np.array([[1.0, 0.0]]), np.zeros(1)),
               cell_from_geq(np.array([[-1.0, 0.0]]), np.zeros(1))])
    run = simulate_closed_loop(pwa, lambda x: np.zeros(1), np.array([0.0, -1.0]), 10)
    assert np.linalg.norm(run.states[-1]) > 1e3
    result = certify_gains(pwa, [np.zeros((1, 2))] * 2, np.eye(2), np.eye(1))
    assert not result.success and result.report.solution_result == "kInfeasibleConstraints"


def test_bad_gains_and_arguments_raise_errors_naming_mode_and_matrix():
    pwa = four_cell.make_system()
    good = [np.zeros((1, 2))] * 4
    with pytest.raises(ShapeError, match=r"mode 2: K must have shape \(1, 2\); got \(2, 2\)"):
        certify_gains(pwa, good[:2] + [np.zeros((2, 2))] + good[3:], four_cell.Q, four_cell.R)
    with pytest.raises(ShapeError, match="K lists 3 gains but the system has 4 modes"):
        certify_gains(pwa, good[:3], four_cell.Q, four_cell.R)
    with pytest.raises(ShapeError, match=r"mode 1: b must have shape \(1,\)"):
        certify_gains(pwa, good, four_cell.Q, four_cell.R, b=[np.zeros(1), np.zeros(2)] * 2)
    with pytest.raises(ShapeError, match=r"mode 0: R must have shape \(1, 1\); got \(2, 2\)"):
        certify_gains(pwa, good, four_cell.Q, np.eye(2))
    with pytest.raises(ShapeError, match=r"x0 must have shape \(2,\)"):
        certify_gains(pwa, good, four_cell.Q, four_cell.R, x0=np.ones(3))
    with pytest.raises(ModelError, match="mode 0: the gain K or offset b has non-finite"):
        certify_gains(pwa, [np.full((1, 2), np.nan)] + good[1:], four_cell.Q, four_cell.R)
    with pytest.raises(MethodError, match="mode 0: b = .* cell 0 contains the origin"):
        certify_gains(pwa, good, four_cell.Q, four_cell.R, b=[np.ones(1)] * 4)
    with pytest.raises(MethodError, match="unknown solver"):
        certify_gains(pwa, good, four_cell.Q, four_cell.R, solver="nope")


def test_lqr_gains_are_the_per_mode_dare_gains_and_affine_modes_take_the_origin_gain():
    pwa = four_cell.make_system()
    for i, K in enumerate(lqr_gains(pwa, four_cell.Q, four_cell.R)):
        assert relative(K, dare_gain(pwa.A[i], pwa.B[i], four_cell.Q, four_cell.R)[0]) < 1e-10
    wall = spring_wall.make_system()
    home, contact = lqr_gains(wall, spring_wall.Q, spring_wall.R)
    np.testing.assert_array_equal(home, contact)
    assert relative(home, dare_gain(wall.A[0], wall.B[0], spring_wall.Q, spring_wall.R)[0]) < 1e-10


def test_local_method_on_a_linear_system_is_policy_iteration_and_reaches_the_dare():
    A, B, Q, R = random_linear_systems(1, seed=5)[0]
    K, P = dare_gain(A, B, Q, R)
    pwa = PiecewiseAffineSystem.from_linear(A, B)
    result = synthesize_local(pwa, Q, R, initial_gains=[0.8 * K], rtol=1e-12)
    assert result.success and result.local, result.message
    assert relative(result.P[0], P) < 1e-7 and relative(result.K[0], K) < 1e-4
    assert np.all(np.diff(result.history) <= 1e-9 * result.history[0])


@pytest.fixture(scope="module")
def joint():
    """The joint optima: SDP1 gamma at x0 and SDP2's sum trace W (four-cell: unstarred;
    spring wall: starred, its contact mode is affine)."""
    cases = {}
    for name, module, pwa, x0, star in (
            ("four_cell", four_cell, four_cell.make_system(), four_cell.PAPER_X0, ""),
            ("spring_wall", spring_wall, spring_wall.make_system(), SPRING_X0, "*")):
        sdp1 = synthesize_pl(pwa, module.Q, module.R, method="SDP1" + star, x0=x0)
        sdp2 = synthesize_pl(pwa, module.Q, module.R, method="SDP2" + star)
        assert sdp1.success and sdp2.success
        cases[name] = (module, pwa, x0, sdp1, sdp2)
    return cases


# (name, SDP1's gamma at x0 as measured, the local bound as measured)
LOCAL_AT_X0 = [("four_cell", 151.71547, 151.71547), ("spring_wall", 601.16497, 601.16503)]


@pytest.mark.parametrize("name, gamma, local", LOCAL_AT_X0)
def test_local_bound_at_x0_is_certified_and_not_below_the_joint_optimum(joint, name, gamma, local):
    module, pwa, x0, sdp1, sdp2 = joint[name]
    assert sdp1.gamma == pytest.approx(gamma, rel=1e-6)
    result = synthesize_local(pwa, module.Q, module.R, x0=x0)
    assert result.success and result.local and result.converged, result.message
    assert result.certificate.passed
    # A restriction of SDP1's (P, K) search: never below it, here within 1e-6 of it.
    assert result.cost_bound(x0) >= sdp1.gamma * (1 - 1e-8)
    assert result.cost_bound(x0) == pytest.approx(local, rel=1e-6)
    assert np.all(np.diff(result.history) <= 1e-9 * result.history[0])
    cost = simulate_closed_loop(pwa, result.law, x0, 400, module.Q, module.R).cost
    assert cost <= result.cost_bound(x0) * (1 + 1e-9)


# (name, SDP2's optimum sum trace W, the local sum trace P^-1 with the trace objective)
LOCAL_TRACE = [("four_cell", 3.17810, 3.13950), ("spring_wall", 0.096773, 0.085280)]


@pytest.mark.parametrize("name, sdp2_trace, local_trace", LOCAL_TRACE)
def test_local_law_is_feasible_for_sdp2_so_its_trace_w_is_not_above_sdp2(
        joint, name, sdp2_trace, local_trace):
    module, pwa, _, _, sdp2 = joint[name]
    optimum = sum(np.trace(w) for w in sdp2.W)
    assert optimum == pytest.approx(sdp2_trace, rel=1e-4)
    result = synthesize_local(pwa, module.Q, module.R)
    assert result.success, result.message
    # (W, Y) = (P^-1, K P^-1) is feasible for (17)/(19)/(20), so SDP2's objective is at least ours.
    ours = sum(np.trace(np.linalg.inv(p)) for p in result.P)
    assert ours <= optimum * (1 + 1e-8)
    assert ours == pytest.approx(local_trace, rel=1e-4)
    again = certify_gains(pwa, result.K, module.Q, module.R)
    assert again.success and again.bound == pytest.approx(result.bound, rel=1e-7)


def test_local_method_anneals_the_discount_from_a_destabilizing_start():
    A = np.array([[1.2, 1.0], [0.0, 0.9]])
    B = np.array([[0.0], [1.0]])
    pwa = PiecewiseAffineSystem.from_linear(A, B)
    zero = [np.zeros((1, 2))]
    plain = synthesize_local(pwa, np.eye(2), np.eye(1), initial_gains=zero, anneal=False)
    assert not plain.success and plain.law is None and plain.iterations == 0
    assert plain.message.startswith("the initial gains") and plain.discounts == ()
    # 0.5 * rho(A)^2 < 1, so u = 0 certifies at discount 0.5, and the annealing climbs to 1.
    result = synthesize_local(pwa, np.eye(2), np.eye(1), initial_gains=zero, rtol=1e-12)
    assert result.success, result.message
    assert result.discounts[0] == 0.5 and result.discounts[-1] == 1.0
    K, P = dare_gain(A, B, np.eye(2), np.eye(1))
    assert relative(result.P[0], P) < 1e-7 and relative(result.K[0], K) < 1e-4
