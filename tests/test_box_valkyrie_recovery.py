"""Push recovery of the box Valkyrie: SDP2* (16 pairs) vs. the no-contact LQR on the plant."""

import numpy as np
import pytest

from pwaqr_drake.systems import box_valkyrie as bv

PARAMS = bv.BoxValkyrieParameters()


@pytest.fixture(scope="module")
def sdp2_star():
    return bv.synthesize(PARAMS)


def test_sdp2_star_is_certified_over_all_16_pairs(sdp2_star):
    assert sdp2_star.success, sdp2_star.message
    assert len(sdp2_star.transitions) == 16
    # The x/z split makes it a matter of seconds (about 120 s per pass as one problem).
    assert sdp2_star.report.solve_time < 90


def test_recovers_a_push_and_settles(sdp2_star):
    run = bv.simulate_push(sdp2_star.controller, 0.3, PARAMS)
    assert run["recovered"], run["first_uncovered"]
    assert run["settle_steps"] <= 30
    final = run["plant_states"][-1]
    assert abs(final[0]) < 0.01 and np.hypot(final[2], final[3]) < 0.01
    assert all(run["events"][name] == 0 for name in bv.UNCOVERED_EVENTS)


def test_sliding_is_detected_beyond_the_friction_budget(sdp2_star):
    run = bv.simulate_push(sdp2_star.controller, 0.6, PARAMS, steps=40)
    assert not run["recovered"] and run["events"]["sliding"] > 0


@pytest.mark.slow
def test_push_sweep_against_the_lqr(sdp2_star):
    pushes = [0.1, 0.2, 0.3, 0.4]
    ours = bv.push_sweep(sdp2_star.controller, pushes, PARAMS)
    lqr = bv.push_sweep(bv.no_contact_lqr(PARAMS), pushes, PARAMS)
    assert bv.largest_recovered(ours) >= 0.3 and bv.largest_recovered(lqr) >= 0.3
