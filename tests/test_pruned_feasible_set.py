"""The feasible set through prefixes (mpc/pruned_feasible_set.py) against the enumeration of
every sequence (mpc/feasible_set.py): the same membership and the same certified reach."""

import numpy as np
import pytest

from pwaqr_drake import OptionError
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.feasible_set import MPCFeasibleSet
from pwaqr_drake.mpc.pruned_feasible_set import PrunedFeasibleSet
from pwaqr_drake.systems import four_cell, pendulum_wall


@pytest.mark.parametrize("horizon, states, rays, box", [(2, 30, 6, 15.0), (3, 8, 1, 35.0)])
def test_four_cell_agrees_with_the_enumeration(four_cell_sdp2, horizon, states, rays, box):
    pwa, sdp2 = four_cell_sdp2
    problem = CertifiedMPC(pwa, sdp2, horizon, four_cell.Q, four_cell.R,
                           input_bounds=([-1.0], [1.0])).problem
    full, pruned = MPCFeasibleSet(problem), PrunedFeasibleSet(problem)
    rng = np.random.default_rng(horizon)
    inside = 0
    for x in rng.uniform(-box, box, size=(states, 2)):
        verdict = full.contains(x)
        assert pruned.contains(x) == verdict
        inside += verdict
    assert 2 <= inside <= states - 2            # both verdicts are exercised
    for angle in np.linspace(0, 2 * np.pi, rays + 1)[:-1] + 0.3:
        d = np.array([np.cos(angle), np.sin(angle)])
        assert pruned.largest_scaling(d) == pytest.approx(full.largest_scaling(d), rel=1e-6)
        assert ({(iv.sequence, round(iv.low, 6), round(iv.high, 6))
                 for iv in pruned.ray_intervals(d)}
                == {(iv.sequence, round(iv.low, 6), round(iv.high, 6))
                    for iv in full.ray_intervals(d)})
    # Membership stops at the first sequence with a plan: fewer programs than one first
    # mode's sequences.
    fresh = PrunedFeasibleSet(problem)
    assert fresh.contains([1.0, 1.0]) and fresh.programs < len(problem.sequences(0))


def test_pendulum_with_inputs_agrees(pendulum):
    pwa, *results = pendulum
    mpc = CertifiedMPC(pwa, results, 3, pendulum_wall.Q, pendulum_wall.R,
                       input_bounds=([-30.0], [30.0]))
    full, pruned = MPCFeasibleSet(mpc.problem), PrunedFeasibleSet(mpc.problem)
    for d in ([1.0, 0.0], [0.0, 1.0], [-1.0, 2.0], [1.0, -3.0]):
        assert pruned.largest_scaling(d) == pytest.approx(full.largest_scaling(d), rel=1e-6)
    rng = np.random.default_rng(7)
    for x in rng.uniform([-0.6, -3.0], [0.6, 3.0], size=(15, 2)):
        assert pruned.contains(x) == full.contains(x)


def test_bad_slack(four_cell_sdp2):
    pwa, sdp2 = four_cell_sdp2
    problem = CertifiedMPC(pwa, sdp2, 2, four_cell.Q, four_cell.R).problem
    with pytest.raises(OptionError, match="slack"):
        PrunedFeasibleSet(problem, slack=-1.0)
