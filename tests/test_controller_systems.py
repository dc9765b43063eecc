"""Controller Systems in closed loop: build_closed_loop and build_push_recovery take an
MPCController or any System with ports x and u, and an MPC without a plan stops the
simulation with its own MPCSolveError."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem

from pwaqr_drake import ModelError, OutsideDomainError, simulate_closed_loop, synthesize_pl
from pwaqr_drake.drake.closed_loop import build_closed_loop
from pwaqr_drake.drake.systems import MPCController, PiecewiseAffinePlant, PiecewiseLinearController
from pwaqr_drake.experiments.box_valkyrie import recovery as experiment
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.hybrid import HybridMPC, MPCSolveError
from pwaqr_drake.systems import box_valkyrie as bv
from pwaqr_drake.systems import four_cell

PARAMS = bv.BoxValkyrieParameters()


class _Gain(LeafSystem):
    """``u = K x`` with ports ``x`` and ``u`` only (no ``mode``): a user's own controller."""

    def __init__(self, K):
        super().__init__()
        self.K = np.asarray(K, dtype=float)
        self.x = self.DeclareVectorInputPort(name="x", size=self.K.shape[1])
        self.DeclareVectorOutputPort(name="u", size=self.K.shape[0],
                                     calc=lambda c, out: out.SetFromVector(self.K @ self.x.Eval(c)))


def test_closed_loop_of_an_mpc_controller_matches_the_mpc_policy():
    pwa = four_cell.make_system()
    mpc = CertifiedMPC(pwa, synthesize_pl(pwa, four_cell.Q, four_cell.R), 2, four_cell.Q,
                       four_cell.R)
    controller = MPCController(mpc)
    loop = build_closed_loop(PiecewiseAffinePlant(pwa, 1.0), controller, 1.0)
    x0 = np.array([-4.0, -5.0])
    run = loop.simulate(x0, 5)
    reference = simulate_closed_loop(pwa, mpc.control, x0, 5)
    assert run.states == pytest.approx(reference.states, abs=1e-9)
    assert run.inputs == pytest.approx(reference.inputs, abs=1e-9)
    assert list(run.modes) == list(reference.modes)
    # One solve per distinct state (Drake caches u between the update and the loggers).
    assert len(controller.solutions) == len(controller.step_times) == 6
    assert all(s.success for s in controller.solutions)
    # CPU seconds per solve beside the wall clock's: one each, non-negative, and at most what
    # the machine's two cores give in the wall time (plus the clocks' resolution).
    assert len(controller.cpu_times) == 6 and min(controller.cpu_times) >= 0.0
    assert sum(controller.cpu_times) <= 2 * sum(controller.step_times) + 6 * 1e-3


def test_closed_loop_of_a_system_with_ports_x_and_u():
    pwa = four_cell.make_system()
    law = synthesize_pl(pwa, four_cell.Q, four_cell.R).law
    K = law.K[pwa.mode_of(np.array([3.0, 2.0]))]
    loop = build_closed_loop(PiecewiseAffinePlant(pwa, 1.0), _Gain(K), 1.0)
    assert loop.mode_logger is None
    with pytest.raises(ModelError, match="no 'mode' output port"):
        loop.simulate([3.0, 2.0], 3)
    simulator = Simulator(loop.diagram)
    loop.set_initial_state(simulator.get_mutable_context(), [3.0, 2.0])
    simulator.AdvanceTo(2.5)
    x = np.array([3.0, 2.0])
    for _ in range(3):
        x = pwa.step(x, K @ x)
    plant_context = loop.plant.GetMyContextFromRoot(simulator.get_context())
    assert loop.state_port.Eval(plant_context) == pytest.approx(x, abs=1e-12)
    with pytest.raises(ModelError, match="needs an input port 'x'"):
        build_closed_loop(PiecewiseAffinePlant(pwa, 1.0), PiecewiseAffinePlant(pwa, 1.0), 1.0)


def test_push_recovery_takes_a_controller_system_or_a_law():
    law = experiment.no_contact_lqr(PARAMS)
    as_law = experiment.simulate_push(law, 0.3, PARAMS, steps=30)
    as_system = experiment.simulate_push(PiecewiseLinearController(law), 0.3, PARAMS, steps=30)
    assert np.array_equal(as_law.plant_states, as_system.plant_states)
    assert as_law.plant_states.shape == (31, bv.NUM_PLANT_STATES)
    with pytest.raises(ModelError, match="controller must be a Drake System"):
        bv.build_push_recovery(law.K[0], PARAMS)


def test_an_mpc_without_a_plan_stops_the_push_with_its_own_error():
    # |u| <= 0.01 m/s cannot catch a 1 m/s push: after a few steps no input keeps the next
    # state in the domain, and the MPC (not a law's cell lookup) reports it.
    pwa = bv.make_system(PARAMS)
    Q, R = bv.cost_matrices(PARAMS)
    limit = 0.01 * np.ones(bv.NUM_INPUTS)
    mpc = HybridMPC(pwa, 1, Q, R, input_bounds=(-limit, limit), solver="bnb")
    loop, plant, _, _ = bv.build_push_recovery(MPCController(mpc), PARAMS)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    x0, _ = bv.equilibrium(PARAMS)
    bv.PlantState(x0).com_vx = 1.0
    plant.SetState(plant.GetMyMutableContextFromRoot(context), x0)
    with pytest.raises(MPCSolveError, match="no plan") as raised:
        simulator.AdvanceTo(20 * PARAMS.time_step)
    assert not isinstance(raised.value, OutsideDomainError)
    controller = MPCController(mpc)
    run = experiment.simulate_push(controller, 1.0, PARAMS, steps=20)
    failed = [k for k, s in enumerate(controller.solutions) if not s.success]
    assert failed == [len(controller.solutions) - 1]
    assert not run.recovered and run.left_domain == len(controller.solutions)
