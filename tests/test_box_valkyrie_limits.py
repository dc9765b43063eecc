"""Limb speed limits of the box Valkyrie: the parameter, its layouts, the input bounds of the
controllers and the plant's ``limb_speed`` event."""

import math
from dataclasses import replace

import numpy as np
import pytest

from pwaqr_drake import OptionError
from pwaqr_drake.systems import box_valkyrie as bv

SLIPPERY = bv.LAYOUTS["slippery"]


def test_layouts_add_the_limb_limit_and_the_fast_speed_range():
    limbs, fast = bv.LAYOUTS["slippery_limbs"], bv.LAYOUTS["slippery_fast"]
    assert (limbs.foot_friction, limbs.max_speed, limbs.max_limb_speed) == (0.2, 2.0, 2.0)
    assert (fast.foot_friction, fast.max_speed, fast.max_limb_speed) == (0.2, 4.0, None)
    # Everything else is the slippery body, and the existing layouts set no limb limit.
    assert bv.BoxValkyrieParameters(foot_friction=0.2, max_limb_speed=2.0) == limbs
    assert SLIPPERY.max_limb_speed is None and bv.LAYOUTS["braced"].max_limb_speed is None
    # The fast layout's domain admits 4 m/s pushes, the slippery one's stops at 2 m/s.
    H, h = bv.domain_inequalities(fast)
    x = np.zeros(bv.NUM_STATES)
    x[bv.state_names().index("com_vx")] = 3.9
    assert np.all(H @ x <= h)
    H, h = bv.domain_inequalities(SLIPPERY)
    assert not np.all(H @ x <= h)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan, "2", True])
def test_bad_limb_speed_is_refused(bad):
    with pytest.raises(OptionError, match="max_limb_speed"):
        bv.BoxValkyrieParameters(max_limb_speed=bad)


def test_input_bounds_are_the_limb_limit_on_every_input():
    assert bv.input_bounds(SLIPPERY) is None
    lower, upper = bv.input_bounds(bv.LAYOUTS["slippery_limbs"])
    assert lower.shape == upper.shape == (bv.NUM_INPUTS,)
    np.testing.assert_array_equal(upper, np.full(8, 2.0))
    np.testing.assert_array_equal(lower, np.full(8, -2.0))
    # Every input is a limb velocity component, so every one is bounded.
    assert all(name.split("_")[1] in ("vx", "vz") for name in bv.input_names())


def limb_speed_flagged(params, u):
    x_star, _ = bv.equilibrium(params)
    _, events = bv.plant_step(params, x_star, u)
    return events[bv.EVENT_NAMES.index("limb_speed")] == 1.0


@pytest.mark.parametrize("limb", bv.input_names())
def test_plant_flags_a_limb_command_above_the_limit(limb):
    limited = bv.LAYOUTS["slippery_limbs"]
    assert "limb_speed" in bv.UNCOVERED_EVENTS
    u = np.zeros(bv.NUM_INPUTS)
    index = bv.input_names().index(limb)
    for speed, flagged in ((2.5, True), (-2.5, True), (2.0, False), (-2.0, False),
                           (2.0 * (1 + 1e-9), False)):
        u[index] = speed
        assert limb_speed_flagged(limited, u) == flagged, (limb, speed)
        assert not limb_speed_flagged(SLIPPERY, u)  # no limit, no event


def test_corridor_is_the_slippery_floor_with_the_palms_20_cm_from_the_walls():
    corridor = bv.LAYOUTS["corridor"]
    assert corridor.hand_gap == pytest.approx(0.2)
    assert replace(corridor, hand_x=SLIPPERY.hand_x) == SLIPPERY
