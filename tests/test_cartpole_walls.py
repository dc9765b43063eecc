"""The LCS read off Drake's walled cart-pole against Drake's own contact dynamics."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from pwaqr_drake import PiecewiseAffineSystem, box
from pwaqr_drake.systems.cartpole.plant import UPRIGHT_STATE
from pwaqr_drake.systems.cartpole.walls import (TIP_STIFFNESS, WALL_GAP, WALL_STIFFNESS,
                                                add_walled_plant, lcs_from_plant)


@pytest.fixture(scope="module")
def plant_derivatives():
    builder = DiagramBuilder()
    plant, _ = add_walled_plant(builder)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.get_actuation_input_port().FixValue(plant_context, np.zeros(1))

    def derivatives(state):
        plant.SetPositionsAndVelocities(plant_context, state)
        return plant.EvalTimeDerivatives(plant_context).CopyToVector()
    return derivatives


def test_the_lcs_predicts_drakes_contact_dynamics(plant_derivatives):
    lcs = lcs_from_plant()
    np.testing.assert_allclose(lcs["c"], [WALL_GAP, WALL_GAP], atol=1e-12)
    k = TIP_STIFFNESS * WALL_STIFFNESS / (TIP_STIFFNESS + WALL_STIFFNESS)
    np.testing.assert_allclose(lcs["F"], np.eye(2) / k)
    pwa = PiecewiseAffineSystem.from_lcs(**lcs, domain=box(-np.ones(4), np.ones(4)))
    assert pwa.lcs.active_sets == ((), (0,), (1,))
    # The upright pole moved into each wall by 1 cm with the cart, and a tilted free state:
    # there the contact geometry is exact, so the LCS's force and acceleration are Drake's.
    touching = 0
    for offset in ([WALL_GAP + 0.01, 0, 0, 0], [-WALL_GAP - 0.01, 0, 0, 0],
                   [0.02, 0.01, 0.1, -0.2]):
        x = np.array(offset)
        i = pwa.mode_of(x)
        lam = pwa.lcs.forces(i, x)
        predicted = lcs["A"] @ x + lcs["D"] @ lam
        drake = plant_derivatives(UPRIGHT_STATE + x)
        scale = np.abs(predicted).max() + 1.0
        if np.any(lam):
            touching += 1
            assert lam.max() == pytest.approx(k * 0.01, rel=1e-9)
        # The tilt enters the gravity term nonlinearly (sin): first order in the 0.01 rad.
        np.testing.assert_allclose(drake, predicted, atol=2e-3 * scale)
    assert touching == 2
