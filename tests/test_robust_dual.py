"""The box Valkyrie's robust certified MPC with the plant-side terminal set on issue 27's whole
stated set (experiments.box_valkyrie.robust_dual): its closed loops on the 20-state contact
plant at the extreme bodies of the set under the adversarial disturbance, the choice of the
terminal set, and the refusals."""

import numpy as np
import pytest

from pwaqr_drake.drake.disturbance import AdversarialDisturbance
from pwaqr_drake.drake.systems import MPCController
from pwaqr_drake.errors import MethodError, OptionError
from pwaqr_drake.experiments.box_valkyrie import robust_dual as rd
from pwaqr_drake.experiments.box_valkyrie.push_runs import perturbed_run
from pwaqr_drake.experiments.box_valkyrie.robust_contenders import robust_certified_mpc
from pwaqr_drake.experiments.box_valkyrie.robust_mpc import envelope
from pwaqr_drake.mpc.dual_mode import DualModeMPC
from pwaqr_drake.systems import box_valkyrie as bv
from pwaqr_drake.systems.box_valkyrie.layout import (EVENT_NAMES, UNCOVERED_EVENTS,
                                                     from_pwa_state, push_state, state_map)
from pwaqr_drake.systems.box_valkyrie.model import (disturbance_set, make_system,
                                                    planning_parameters)
from pwaqr_drake.systems.box_valkyrie.plant import plant_step

PARAMS = bv.LAYOUTS["slippery"]
SET = bv.SLIPPERY_UNCERTAINTY
ANGLES = (0.0, 180.0)


@pytest.fixture(scope="module")
def dual():
    """The plant-terminal MPC on the whole set and its horizontal envelope."""
    mpc = rd.dual_mode_mpc(PARAMS, SET)
    return mpc, envelope(mpc, ANGLES)


def extreme_bodies():
    """The corners of the least and the largest ``k / m`` at the least friction: the bodies
    whose equilibria lie furthest below and above the model's."""
    corners = SET.corners(PARAMS)
    ratio = [b.stiffness / b.mass for b in corners]
    least = [b for b in corners if b.foot_friction == SET.foot_friction[0]
             and b.friction == SET.friction[0]]
    return (min(least, key=lambda b: b.stiffness / b.mass),
            max(least, key=lambda b: b.stiffness / b.mass)), (min(ratio), max(ratio))


def test_pushes_at_the_envelope_recover_on_the_extreme_plants(dual):
    """From 0.999 of the envelope to either side, on the two extreme bodies with the adversary
    of the plan's binding row: a plan at every step, no uncovered plant event, the plant in
    the terminal set within the horizon, and once there the law u = K x with the plant never
    leaving it (robust invariance, checked on the 20-state plant, not on the model)."""
    mpc, speeds = dual
    assert isinstance(mpc, DualModeMPC) and mpc.horizon == rd.PLANT_HORIZON
    (low, high), (least, largest) = extreme_bodies()
    assert low.stiffness / low.mass == least and high.stiffness / high.mass == largest
    K = mpc.terminal.piece.K
    adversary = AdversarialDisturbance(disturbance_set(SET),
                                       make_system(planning_parameters(PARAMS, SET)))
    T, t = state_map(PARAMS)
    for angle, speed in zip(ANGLES, speeds):
        assert speed >= 1.5   # issue 27: 1.5 m/s horizontally on the whole set
        for body in (low, high):
            x = from_pwa_state(PARAMS, push_state(angle, 0.999 * speed))
            mpc.reset()
            entered = None
            for k in range(25):
                z = T @ x + t
                solution = mpc.solve_receding(z)
                assert solution.success, (angle, body.stiffness, k)
                if entered is None and mpc.remaining == 0:
                    entered = k
                if entered is not None:
                    # The terminal phase holds: the plant state in T by the membership rule.
                    assert mpc.remaining == 0 and mpc.in_terminal(z), (angle, k)
                    np.testing.assert_allclose(solution.inputs[0], K @ z, atol=1e-9)
                u = solution.inputs[0]
                x, events = plant_step(PARAMS, x, u, adversary.value(z, u), body)
                fired = [n for n, e in zip(EVENT_NAMES, events) if e and n in UNCOVERED_EVENTS]
                assert not fired, (angle, body.stiffness, k, fired)
            assert entered is not None and 1 <= entered <= mpc.horizon, (angle, entered)
    # The envelope is the feasible set's: just beyond it the horizon-N problem has no plan.
    mpc.reset()
    assert not mpc.solve(push_state(0.0, 1.01 * speeds[0])).success


def test_a_diagram_run_counts_the_planning_steps(dual):
    """One push through the Drake Diagram (MPCController, the plant with a drawn body and the
    adversary): the run recovers, it planned at most the horizon's steps, and every step has
    a wall and a CPU time."""
    mpc, speeds = dual
    body = SET.sample(PARAMS, np.random.default_rng(5))
    adversary = AdversarialDisturbance(disturbance_set(SET),
                                       make_system(planning_parameters(PARAMS, SET)))
    run = perturbed_run(MPCController(mpc), PARAMS, 180.0, 0.75 * speeds[1], body, adversary,
                        40, 0.01 + np.sqrt(2.0) * SET.disturbance)
    assert run.recovered and not run.uncovered and run.no_plan is None
    # It planned at the first steps only (then the terminal law), at most the horizon's.
    assert 1 <= len(run.planned_steps) <= mpc.horizon
    assert run.planned_steps == tuple(range(len(run.planned_steps)))
    # A solve per step and one at the end state (the logger reads the last input).
    assert len(run.step_times) == len(run.cpu_times) == 41


def test_the_terminal_choice_and_the_refusals():
    part = bv.UncertaintyIntervals.relative(PARAMS, (0.9, 1.0), (0.9, 1.0))   # friction only
    auto = robust_certified_mpc(PARAMS, part, ANGLES)
    assert not isinstance(auto.controller, DualModeMPC) and auto.name == "robust certified MPC N=3"
    with pytest.raises(MethodError, match="robust_terminal"):
        rd.robust_controller(PARAMS, SET, "nominal")
    with pytest.raises(OptionError, match="terminal must be one of auto, nominal, plant"):
        rd.robust_controller(PARAMS, SET, "cell")
    with pytest.raises(OptionError, match="error_split or error_bound"):
        rd.dual_mode_mpc(PARAMS, SET, error_split=(0.5, 0.05), error_bound=0.5)


def test_the_error_fractions_follow_the_error_coordinates():
    """On the stated set the error subspace's coordinates are, in order, the CoM's horizontal
    velocity, its vertical velocity, the hands relative to the CoM and its height: the
    measured table as it is. Without model error (friction alone) there is no bound."""
    np.testing.assert_array_equal(rd.plant_fractions(PARAMS, SET), rd.PLANT_FRACTIONS)
    assert rd.plant_fractions(PARAMS, bv.UncertaintyIntervals.relative(PARAMS, (0.9, 1.0))) is None
