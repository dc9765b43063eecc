"""The comparison helpers: the MPC as a controller System and the timed closed loop."""

import numpy as np
import pytest

from pwaqr_drake import synthesize_pl
from pwaqr_drake.drake.systems import MPCController
from pwaqr_drake.experiments.comparison import timed_closed_loop
from pwaqr_drake.experiments.sweep import closed_loop_cost
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.hybrid import HybridMPC, MPCSolveError
from pwaqr_drake.systems import four_cell, pendulum_wall


def test_mpc_controller_applies_the_mpc_and_records_its_steps():
    pwa = four_cell.make_system()
    mpc = CertifiedMPC(pwa, synthesize_pl(pwa, four_cell.Q, four_cell.R), 2, four_cell.Q,
                       four_cell.R)
    controller = MPCController(mpc)
    x0 = np.array([-4.0, -5.0])
    assert controller.control(x0) == pytest.approx(mpc.control(x0))
    assert len(controller.step_times) == 1 and len(controller.solutions) == 1
    assert controller.solutions[0].success and controller.solutions[0].shift_feasible


def test_mpc_controller_raises_its_own_error_without_a_plan():
    # |u| <= 0.1 cannot keep the pendulum off the wall limit from a fast start: no plan.
    pwa = pendulum_wall.make_system()
    mpc = HybridMPC(pwa, 2, pendulum_wall.Q, pendulum_wall.R, input_bounds=([-0.1], [0.1]))
    with pytest.raises(MPCSolveError, match="no plan"):
        MPCController(mpc).control(np.array([0.35, 2.9]))


def test_timed_closed_loop_matches_closed_loop_cost_and_reports_failures():
    pwa = four_cell.make_system()
    law = synthesize_pl(pwa, four_cell.Q, four_cell.R).law
    x0 = np.array([3.0, 2.0])
    cost, times, proven = timed_closed_loop(pwa, lambda x: (law(x), True), x0, four_cell.Q,
                                            four_cell.R, 300, 1e-6)
    reference = closed_loop_cost(pwa, law, x0, four_cell.Q, four_cell.R, 300, 1e-6)
    assert cost == pytest.approx(reference.cost, rel=1e-12)
    assert len(times) == len(proven) == reference.steps
    # Too few steps to converge: a failure (NaN), not a partial sum.
    cost, _, _ = timed_closed_loop(pwa, lambda x: (law(x), True), x0, four_cell.Q, four_cell.R,
                                   2, 1e-6)
    assert np.isnan(cost)
