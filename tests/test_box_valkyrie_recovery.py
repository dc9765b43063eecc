"""Push recovery of the box Valkyrie: SDP2* (16 pairs) vs. the no-contact LQR on the plant."""

import numpy as np
import pytest

from pwaqr_drake.experiments.box_valkyrie import recovery as experiment
from pwaqr_drake.systems import box_valkyrie as bv

PARAMS = bv.BoxValkyrieParameters()


@pytest.fixture(scope="module")
def sdp2_star():
    return experiment.synthesize(PARAMS)


def _settled_and_clean(run):
    final = bv.PlantState(run.plant_states[-1])
    assert abs(final.com_x) < experiment.SETTLE_POSITION
    assert np.hypot(final.com_vx, final.com_vz) < experiment.SETTLE_SPEED
    # Friction cones (feet and hands) never violated, feet never off the floor.
    assert all(run.events[name] == 0 for name in bv.UNCOVERED_EVENTS)
    assert run.left_domain is None


def test_sdp2_star_is_certified_over_all_16_pairs(sdp2_star):
    assert sdp2_star.success, sdp2_star.message
    assert len(sdp2_star.transitions) == 16
    # The x/z split makes it a matter of seconds (about 120 s per pass as one problem).
    assert sdp2_star.report.solve_time < 90


def test_recovers_a_push_and_settles(sdp2_star):
    # Foot shear is expensive (FOOT_SHEAR_WEIGHT), so a small push is absorbed slowly by the
    # feet: about 37 steps at 0.3 m/s (12 with the former foot weight 1, which slid at 0.4).
    run = experiment.simulate_push(sdp2_star.law, 0.3, PARAMS)
    assert run.recovered, run.first_uncovered
    assert run.settle_steps <= 40
    _settled_and_clean(run)


def test_right_hand_pushes_on_the_wall_where_the_lqr_fails(sdp2_star):
    push = 1.0
    lqr = experiment.simulate_push(experiment.no_contact_lqr(PARAMS), push, PARAMS)
    assert not lqr.recovered
    run = experiment.simulate_push(sdp2_star.law, push, PARAMS)
    assert run.recovered, run.first_uncovered
    assert run.right_hand_contact_steps >= 1
    assert run.events["hand_contact_made"] >= 1
    # CoM within 1 cm of the origin and slower than 1 cm/s from step 21 on (paper: about 30).
    assert run.settle_steps <= 25
    _settled_and_clean(run)
    assert run.cost < lqr.cost


def test_sliding_is_detected_beyond_the_friction_budget(sdp2_star):
    run = experiment.simulate_push(sdp2_star.law, 1.8, PARAMS, steps=40)
    assert not run.recovered and run.events["sliding"] > 0


@pytest.mark.slow
def test_push_sweep_against_the_lqr(sdp2_star):
    pushes = [0.2, 0.4, 0.6, 0.8, 1.2, 1.6]
    ours = experiment.push_sweep(sdp2_star.law, pushes, PARAMS)
    lqr = experiment.push_sweep(experiment.no_contact_lqr(PARAMS), pushes, PARAMS)
    assert experiment.largest_recovered(ours) >= 1.6
    assert experiment.largest_recovered(lqr) <= 0.6
    # Wherever both recover, the wall makes ours no more expensive (beyond 0.2 m/s, cheaper).
    for a, b in zip(ours, lqr):
        if b.recovered and a.push > 0.2:
            assert a.cost < b.cost
