"""The cart-pole controllers on Drake's nonlinear MultibodyPlant, recovery regions and Meshcat."""

import base64
import re

import numpy as np
import pytest

from pwaqr_drake import OutsideDomainError, simulate_closed_loop
from pwaqr_drake.drake.systems import PiecewiseAffinePlant, PiecewiseLinearController
from pwaqr_drake.drake.closed_loop import build_closed_loop
from pwaqr_drake.drake.taylor import check_partition
from pwaqr_drake.experiments import cartpole as experiment
from pwaqr_drake.systems import cartpole

STEPS = int(round(experiment.RECOVERY_DURATION / cartpole.TIME_STEP))


@pytest.fixture(scope="module")
def lqr():
    return experiment.synthesize_lqr()


@pytest.fixture(scope="module")
def nonlinear_loop(lqr):
    return cartpole.build_nonlinear_closed_loop(lqr.law)


def test_sdp2_gain_is_the_papers(lqr):
    np.testing.assert_allclose(lqr.K[0], cartpole.PAPER_K, atol=2e-3)


@pytest.mark.parametrize("deviation", experiment.CONVERGENCE_STATES.tolist())
def test_nonlinear_closed_loop_converges(nonlinear_loop, deviation):
    trajectory = nonlinear_loop.simulate(cartpole.UPRIGHT_STATE + deviation, STEPS)
    final = trajectory.states[-1] - cartpole.UPRIGHT_STATE
    assert np.max(np.abs(final)) < experiment.RECOVERY_TOLERANCE
    assert np.max(np.abs(trajectory.states[:, 1] - np.pi)) <= abs(deviation[1]) + 0.3


def test_nonlinear_matches_zoh_linear_model_near_upright(lqr, nonlinear_loop):
    # For a small tilt the sampled nonlinear loop follows the exact (zero-order-hold)
    # discretization of its linearization; what is left is the nonlinearity, O(|x|^2), and the
    # accuracy of the Simulator's error-controlled integrator (relative 1e-4 by default).
    deviation = np.array([0.0, 0.01, 0.0, 0.0])
    steps = 60
    nonlinear = nonlinear_loop.simulate(cartpole.UPRIGHT_STATE + deviation, steps)
    model = cartpole.make_taylor_system(modes_per_side=0, discretization="zoh")
    linear = simulate_closed_loop(model, lqr.law, deviation, steps)
    error = np.max(np.abs(nonlinear.states - cartpole.UPRIGHT_STATE - linear.states))
    assert error < 2e-3 * np.max(np.abs(linear.states))
    np.testing.assert_allclose(nonlinear.inputs[0], lqr.K[0] @ deviation, rtol=1e-12)


def test_lqr_recovery_boundary(nonlinear_loop):
    # Measured (benchmarks/cartpole_recovery.py): the LQR recovers from rest for initial
    # tilts up to about 1.1-1.2 rad, at cart offsets -1, 0 and 1 m alike.
    region = experiment.recovery_region(nonlinear_loop, [-1.2, -1.1, 0.0, 1.1, 1.2], [-1.0, 1.0])
    np.testing.assert_array_equal(region.recovered, [[False, True, True, True, False]] * 2)
    assert region.interval(0) == (-1.1, 1.1)
    assert region.summary()["fraction_recovered"] == pytest.approx(0.6)


def test_recovery_region_interval_logic():
    region = experiment.RecoveryRegion(
        angles=np.array([-0.2, -0.1, 0.0, 0.1, 0.2]), offsets=np.array([0.0, 1.0]),
        recovered=np.array([[True, False, True, True, False], [True, True, False, True, True]]))
    assert region.interval(0) == (0.0, 0.1)
    assert region.interval(1) is None
    assert region.summary()["intervals"][1] == {"cart_offset": 1.0, "angle_interval": None}


def test_saturated_controller_respects_the_limit(lqr):
    closed_loop = cartpole.build_nonlinear_closed_loop(lqr.law, input_limits=(-20, 20))
    trajectory = closed_loop.simulate(cartpole.UPRIGHT_STATE + [0.0, 0.3, 0.0, 0.0], 100,
                                      stop_when=cartpole.has_fallen)
    assert np.max(np.abs(trajectory.inputs)) == 20.0  # the unsaturated law asks for 64 N


def test_multimode_taylor_system():
    pwa = cartpole.make_taylor_system()
    k = cartpole.TAYLOR_MODES_PER_SIDE
    assert pwa.num_modes == 2 * k + 1 and pwa.origin_modes == (k,)
    check_partition(pwa.cells, pwa.domain)
    upright = cartpole.linearize_upright()
    np.testing.assert_allclose(pwa.A[k], upright[0], atol=1e-14)
    np.testing.assert_allclose(pwa.B[k], upright[1], atol=1e-14)
    # Off the upright gravity pulls the pole further: c points away from the upright.
    for i in range(pwa.num_modes):
        angle = (i - k) * cartpole.TAYLOR_SPACING
        assert np.sign(pwa.c[i][3]) == np.sign(angle)
        assert pwa.mode_of(np.array([0.0, angle, 0.0, 0.0])) == i
    with pytest.raises(OutsideDomainError):
        pwa.mode_of(np.array([0.0, (k + 0.6) * cartpole.TAYLOR_SPACING, 0.0, 0.0]))
    # The PWA model as a Drake plant follows pwa.step.
    plant = PiecewiseAffinePlant(pwa, cartpole.TIME_STEP)
    context = plant.CreateDefaultContext()
    x = np.array([0.1, 0.7, -0.2, 0.1])
    plant.SetState(context, x)
    plant.get_input_port_u().FixValue(context, [1.5])
    np.testing.assert_array_equal(
        plant.EvalUniquePeriodicDiscreteUpdate(context).get_vector().value(),
        pwa.step(x, np.array([1.5])))


def test_meshcat_html_contains_the_recording(lqr, tmp_path):
    duration = 2.0
    path = cartpole.record_meshcat_html(lqr.law, experiment.MESHCAT_STATE,
                                        tmp_path / "sub" / "cartpole.html", duration=duration)
    html = path.read_text()
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:200]
    payloads = [base64.b64decode(blob)
                for blob in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html)]
    animations = [p for p in payloads if b"set_animation" in p]
    assert len(animations) == 1
    animation = animations[0]
    for body in (b"/drake/visualizer/CartPole/Cart", b"/drake/visualizer/CartPole/Pole"):
        assert body in animation
    # One key per frame at 64 frames per second for each track (position and quaternion of
    # both bodies): at least duration * 64 keys per track.
    assert animation.count(b"time") >= 4 * duration * 64
    assert any(b"set_object" in p and b"pole_rod" in p for p in payloads)


def test_multimode_sdp2_star_recovers_at_least_the_upright_region(nonlinear_loop):
    result = experiment.synthesize_taylor(method="SDP2*")
    assert result.success, result.message
    multi_loop = cartpole.build_nonlinear_closed_loop(result.law)
    angles = [-0.6, -0.3, 0.0, 0.3, 0.6]
    multi = experiment.recovery_region(multi_loop, angles, [0.0])
    assert multi.recovered.all()
    # The certified PWA controller follows the PWA model on its own plant exactly.
    pwa = result.law.pwa
    model_loop = build_closed_loop(PiecewiseAffinePlant(pwa, cartpole.TIME_STEP),
                                   PiecewiseLinearController(result.law),
                                   cartpole.TIME_STEP)
    x0 = np.array([0.0, 0.5, 0.0, 0.0])
    np.testing.assert_array_equal(model_loop.simulate(x0, 50).states,
                                  simulate_closed_loop(pwa, result.law, x0, 50).states)


def test_lqr_baseline_is_drakes_and_equals_sdp2(lqr):
    # free_mode_lqr uses Drake's DiscreteTimeLinearQuadraticRegulator (u = -K x there).
    from pwaqr_drake.experiments import free_mode_lqr

    pwa = cartpole.make_system()
    law = free_mode_lqr(pwa, cartpole.Q, cartpole.R)
    np.testing.assert_allclose(law.K[0], lqr.K[0], rtol=1e-6)
    np.testing.assert_allclose(law.K[0], cartpole.PAPER_K, atol=2e-3)

