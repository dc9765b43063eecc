"""Robust PL certificates and regions on a polytope of models with additive disturbances,
checked against brute-force sampling and closed-loop simulation of random and worst-case
model and disturbance sequences."""

import numpy as np
import pytest

from pwaqr_drake import (DisturbanceSet, MethodError, MismatchError, OptionError, certify_gains,
                         PiecewiseAffineSystem, UncertainPWA, box, certified_region,
                         robust_certified_region, synthesize_pl)
from pwaqr_drake.analysis.robust import largest_square, robust_certify
from pwaqr_drake.analysis.certificate import CertificateOptions

DT = 0.1
A = np.array([[1.0, DT], [0.0, 1.0]])
B = np.array([[0.5 * DT * DT], [DT]])
Q, R = np.eye(2), np.eye(1)
LIMIT = ([-2.0], [2.0])


def double_integrator(spread=0.2, disturbance=0.005, offset=0.0):
    """The double integrator with its velocity gain and input gain +-spread and a velocity
    disturbance; the second vertex has a constant velocity offset."""
    domain = box([-1.0, -1.0], [1.0, 1.0])
    pwa = PiecewiseAffineSystem([A], [B], cells=[domain], domain=domain)
    fast, slow = A.copy(), A.copy()
    fast[0, 1], slow[0, 1] = (1 + spread) * DT, (1 - spread) * DT
    W = DisturbanceSet.box([-disturbance], [disturbance], np.array([[0.0], [1.0]]))
    return UncertainPWA(pwa, (((fast, (1 - spread) * B, np.zeros(2)),
                               (slow, (1 + spread) * B, np.array([0.0, offset]))),), W)


@pytest.fixture(scope="module")
def robust():
    u = double_integrator(offset=0.002)
    result = synthesize_pl(u, Q, R, "SDP2", input_bounds=LIMIT, robust_rate=0.9)
    assert result.success, result.message
    return u, result


def random_model(u, generator):
    (A0, B0, c0), (A1, B1, c1) = u.vertices[0]
    t = generator.uniform()
    return (1 - t) * A0 + t * A1, (1 - t) * B0 + t * B1, (1 - t) * c0 + t * c1


def test_decrease_holds_on_sampled_models_and_states(robust):
    """Brute force: V(x+) - V(x) + x'Qx + u'Ru <= 0 for models drawn inside the polytope (no
    disturbance, no offset: the decrease certificate is about the linear part)."""
    u, result = robust
    P, K = result.P[0], result.K[0]
    generator = np.random.default_rng(3)
    worst = -np.inf
    for _ in range(2000):
        A_m, B_m, _ = random_model(u, generator)
        x = generator.uniform(-1, 1, 2)
        v = K @ x
        x_next = A_m @ x + B_m @ v
        change = x_next @ P @ x_next - x @ P @ x + x @ Q @ x + v @ R @ v
        worst = max(worst, change / (x @ P @ x))
    assert worst <= 1e-7


def test_cost_bound_holds_for_time_varying_models(robust):
    """Sum of stage costs <= V(x0) along any sequence of models of the set (docs/math.md)."""
    u, result = robust
    P, K = result.P[0], result.K[0]
    generator = np.random.default_rng(4)
    for _ in range(20):
        x = generator.uniform(-0.5, 0.5, 2)
        bound, cost = x @ P @ x, 0.0
        for _ in range(400):
            A_m, B_m, _ = random_model(u, generator)
            v = K @ x
            cost += x @ Q @ x + v @ R @ v
            x = A_m @ x + B_m @ v
        assert cost <= bound * (1 + 1e-9)


def test_a_nominal_design_is_not_certified_on_a_wide_set():
    """The robust check can fail: the nominal SDP2 gains with a nominal P are not certified
    on a set with the input gain +-60 %."""
    u = double_integrator(spread=0.6)
    nominal = synthesize_pl(u.nominal, Q, R, "SDP2")
    checked = robust_certify(u, (Q,), (R,), nominal.K, (np.zeros(1),), nominal.P, ((0, 0),),
                             None, CertificateOptions())
    assert not checked.passed
    assert any("vertex model" in failure for failure in checked.failures)


def test_robust_region_is_invariant_under_random_and_vertex_sequences(robust):
    u, result = robust
    region = result.region
    assert region.exists and 0 < region.rho_min < region.rho
    P, K = result.P[0], result.K[0]
    generator = np.random.default_rng(5)
    vertices = u.disturbance.vertices[:, 0]
    for run in range(40):
        direction = generator.normal(size=2)
        x = 0.999 * region.largest_scaling(direction) * direction
        assert x @ P @ x <= region.rho
        constant = generator.choice(vertices)      # a worst-case (vertex) disturbance
        for step in range(300):
            A_m, B_m, c_m = random_model(u, generator)
            v = K @ x
            assert LIMIT[0][0] - 1e-9 <= v[0] <= LIMIT[1][0] + 1e-9
            w = constant if run % 2 else generator.uniform(-1, 1) * vertices.max()
            x = A_m @ x + B_m @ v + c_m + np.array([0.0, w])
            assert np.all(np.abs(x) <= 1.0 + 1e-9)
            assert x @ P @ x <= region.rho * (1 + 1e-9)
        # It converges to {V <= rho_min}.
        assert x @ P @ x <= region.rho_min * (1 + 1e-6)
    assert np.all(region.ultimate_bounds < 1.0)


def test_robust_region_refuses_nominal_results_and_the_nominal_system(robust):
    u, result = robust
    nominal = synthesize_pl(u.nominal, Q, R, "SDP2")
    with pytest.raises(MismatchError, match="nominal-only"):
        robust_certified_region(nominal, u)
    with pytest.raises(MismatchError, match="robust"):
        certified_region(result, u.nominal)
    again = robust_certified_region(result, u, input_bounds=LIMIT)
    assert again.rho == pytest.approx(result.region.rho)


def test_largest_square_against_brute_force():
    generator = np.random.default_rng(6)
    angles = np.linspace(0, 2 * np.pi, 20001)
    circle = np.stack([np.cos(angles), np.sin(angles)])
    for _ in range(30):
        M, g = generator.normal(size=(2, 2)), generator.normal(size=2)
        sampled = np.max(np.sum((M @ circle + g[:, None]) ** 2, axis=0))
        bound = largest_square(M, g)
        assert sampled <= bound <= sampled * (1 + 1e-6)
    # The hard case: g orthogonal to the top singular direction.
    bound = largest_square(np.diag([2.0, 1.0]), np.array([0.0, 0.1]))
    sampled = np.max(np.sum((np.diag([2.0, 1.0]) @ circle + [[0.0], [0.1]]) ** 2, axis=0))
    assert sampled <= bound <= sampled * (1 + 1e-6)


def test_starred_robust_synthesis_with_an_affine_cell(two_cell_pwa):
    """SDP2* on two cells, the right one affine: the slab multipliers are shared by the
    models, and the certificate holds at the vertices and sampled models."""
    pwa = two_cell_pwa
    slow = A.copy()
    slow[0, 1] = 1.1 * DT
    u = UncertainPWA(pwa, (((A, B, np.zeros(2)), (slow, B, np.zeros(2))),
                           ((A, B, pwa.c[1]), (slow, 0.9 * B, np.array([0.0, -0.012])))))
    result = synthesize_pl(u, Q, R, "SDP2*")
    assert result.success, result.message
    assert result.certificate.passed
    with pytest.raises(MethodError, match="linear modes"):
        robust_certified_region(result, u)


def test_bad_robust_arguments():
    u = double_integrator()
    with pytest.raises(MethodError, match="reachable"):
        synthesize_pl(u, Q, R, "SDP2", transitions="reachable")
    with pytest.raises(OptionError, match="robust_rate"):
        synthesize_pl(u, Q, R, "SDP2", robust_rate=1.0)
    with pytest.raises(OptionError, match="robust_rate"):
        synthesize_pl(u, Q, R, "SDP2", robust_rate=-0.5)
    with pytest.raises(MethodError, match="robust_rate goes with an uncertainty set"):
        synthesize_pl(u.nominal, Q, R, "SDP2", robust_rate=0.9)


def test_certify_gains_on_the_set(robust):
    """The P-only certificate of the robust gains on the set: feasible, no cheaper than the
    nominal-only one for the same gains (more conditions), and the decrease holds at sampled
    interior models (brute force)."""
    u, result = robust
    on_set = certify_gains(u, result.K, Q, R)
    nominal = certify_gains(u.nominal, result.K, Q, R)
    assert on_set.success and nominal.success, on_set.message
    assert on_set.bound >= nominal.bound * (1 - 1e-6)
    assert on_set.fingerprint.uncertainty == u.digest() and nominal.fingerprint.uncertainty is None
    P, K = on_set.P[0], on_set.K[0]
    generator = np.random.default_rng(8)
    for _ in range(500):
        A_m, B_m, _ = random_model(u, generator)
        closed = A_m + B_m @ K
        decrease = closed.T @ P @ closed - P + Q + K.T @ R @ K
        assert np.max(np.linalg.eigvalsh(decrease)) <= 1e-7 * np.linalg.norm(P, 2)
    # Gains that only the nominal model admits: the set's LMIs are infeasible.
    wide = double_integrator(spread=0.9)
    aggressive = synthesize_pl(wide.nominal, 1e3 * Q, 1e-3 * R, "SDP2")
    assert not certify_gains(wide, aggressive.K, Q, R).success
    with pytest.raises(MethodError, match="reachable"):
        certify_gains(u, result.K, Q, R, transitions="reachable")
