"""Cell-bounded synthesis on the spring wall and the pendulum-and-wall systems."""

import numpy as np
import pytest
from conftest import dare_gain

from pwaqr_drake import MethodError, PiecewiseAffineControlLaw, simulate_closed_loop, synthesize_pl
from pwaqr_drake.analysis.evaluation import initial_states_in_box, run_closed_loop
from pwaqr_drake.systems import four_cell, pendulum_wall, spring_wall

SYSTEMS = {"spring_wall": spring_wall, "pendulum_wall": pendulum_wall}
X0 = {"spring_wall": np.array([2.0, 0.0]), "pendulum_wall": np.array([0.2, 0.5])}


def box_of(pwa, fraction):
    half = len(pwa.domain.b()) // 2
    return -fraction * pwa.domain.b()[half:], fraction * pwa.domain.b()[:half]


@pytest.fixture(scope="module", params=sorted(SYSTEMS))
def system(request):
    module = SYSTEMS[request.param]
    return request.param, module, module.make_system()


@pytest.mark.parametrize("method", ["SDP1*", "SDP2*", "SDP3*", "SDP4*", "stabilize"])
def test_every_cell_bounded_method_is_certified(system, method):
    name, module, pwa = system
    x0 = X0[name] if method in ("SDP1*", "SDP4*") else None
    result = synthesize_pl(pwa, module.Q, module.R, method=method, x0=x0)
    assert result.success, result.message
    assert result.certificate.worst_pair_margin <= 1e-6
    assert set(result.multipliers) == {(1, 0, 0), (1, 1, 0)}
    assert all(value > 0 for value in result.multipliers.values())
    if method == "stabilize":
        assert result.margin > 1e-3
        assert result.certificate.worst_pair_margin < 0     # strict decrease, as claimed
        with pytest.raises(MethodError, match="bounds no cost"):
            result.cost_bound(np.ones(2))
    elif x0 is not None:
        assert result.cost_bound(x0) == pytest.approx(result.gamma, rel=1e-5)
        cost = simulate_closed_loop(pwa, result.law, x0, 400, module.Q, module.R).cost
        assert cost <= result.cost_bound(x0)


def test_sdp2_star_closed_loop_from_100_states_converges_within_its_bound(system):
    name, module, pwa = system
    result = synthesize_pl(pwa, module.Q, module.R, method="SDP2*")
    assert result.success, result.message
    states = initial_states_in_box(*box_of(pwa, 0.6), 100, seed=7)
    runs = run_closed_loop(pwa, result.law, states, 400, module.Q, module.R)
    assert np.all(runs.converged(1e-6))
    bounds = np.array([result.cost_bound(x0) for x0 in states])
    assert np.all(runs.costs <= bounds * (1 + 1e-9))
    assert runs.visiting(1).sum() >= 25          # a quarter of the runs hit the wall


def test_the_controller_is_not_the_no_contact_lqr(system):
    _, module, pwa = system
    result = synthesize_pl(pwa, module.Q, module.R, method="SDP2*")
    K_lqr, _ = dare_gain(pwa.A[0], pwa.B[0], module.Q, module.R)
    for K in result.K:
        assert np.linalg.norm(K - K_lqr) > 0.1 * np.linalg.norm(K_lqr)


def test_with_a_contact_cost_sdp2_star_beats_the_lqr_on_wall_hits():
    # Being on the wall costs 100 x the free-flight state cost (12); the no-contact LQR
    # ignores that, SDP2* does not. Measured: SDP2* is cheaper on 17 of the 29 wall hits.
    pwa = spring_wall.make_system()
    Q = [np.eye(2), 100 * np.eye(2)]
    result = synthesize_pl(pwa, Q, spring_wall.R, method="SDP2*")
    assert result.success, result.message
    K_lqr, _ = dare_gain(pwa.A[0], pwa.B[0], Q[0], spring_wall.R)
    lqr = PiecewiseAffineControlLaw(pwa, [K_lqr, K_lqr])
    states = initial_states_in_box(*box_of(pwa, 0.6), 100, seed=0)
    ours = run_closed_loop(pwa, result.law, states, 400, Q, spring_wall.R)
    theirs = run_closed_loop(pwa, lqr, states, 400, Q, spring_wall.R)
    hits = ours.visiting(1)
    ratio = ours.costs[hits] / theirs.costs[hits]
    assert hits.sum() >= 25
    assert np.sum(ratio < 1) >= hits.sum() // 3
    assert np.median(ratio) < 1


def test_a_stiff_wall_solved_by_the_solver_is_refused_by_the_certificate():
    pwa = spring_wall.make_system(spring_wall.SpringWallParameters(stiffness=1e4))
    # The default pipeline fails outright here (NumericalError at every scale); Drake's
    # Clarabel in the original coordinates returns a point it calls solved.
    default = synthesize_pl(pwa, spring_wall.Q, spring_wall.R, method="SDP2*")
    assert not default.success and default.law is None
    result = synthesize_pl(pwa, spring_wall.Q, spring_wall.R, method="SDP2*",
                           solver="drake-clarabel", precondition=False)
    assert result.report.solved
    assert not result.success and result.law is None
    assert "certificate FAILED" in result.message
    assert result.certificate.worst_pair_margin > 1e-2


def test_unstarred_methods_refuse_the_affine_wall_mode(system):
    _, module, pwa = system
    with pytest.raises(MethodError, match=r"mode 1 has an affine term .*'SDP2\*'"):
        synthesize_pl(pwa, module.Q, module.R, method="SDP2")
    with pytest.raises(MethodError, match="SDP2 does not use cell bounds"):
        synthesize_pl(four_cell.make_system(), four_cell.Q, four_cell.R, method="SDP2",
                      slabs={1: [(np.array([[-1.0, 0.0]]), 2.0)]})


def test_initial_states_in_domain_match_the_box_and_refuse_unbounded_domains():
    from pwaqr_drake import ModelError
    from pwaqr_drake.analysis.evaluation import initial_states_in_domain
    pwa = spring_wall.make_system()
    lower, upper = box_of(pwa, 0.6)
    np.testing.assert_array_equal(initial_states_in_domain(pwa, 0.6, 5, seed=7),
                                  initial_states_in_box(lower, upper, 5, seed=7))
    with pytest.raises(ModelError, match="domain is unbounded"):
        initial_states_in_domain(four_cell.make_system(), 0.6, 5, seed=0)
