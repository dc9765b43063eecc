"""The PWA plant and controller LeafSystems and the closed-loop Diagram (drake.systems)."""

import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Integrator, Multiplexer

from pwaqr_drake import (ModelError, OptionError, PiecewiseAffineControlLaw, PiecewiseAffineSystem,
                         ShapeError, cell_from_geq, simulate_closed_loop, synthesize_pl)
from pwaqr_drake.drake.closed_loop import build_closed_loop
from pwaqr_drake.drake.systems import OperatingPoint, PiecewiseAffinePlant, PiecewiseLinearController
from pwaqr_drake.experiments.cartpole import synthesize_lqr
from pwaqr_drake.systems import cartpole, four_cell

DT = 0.1


@pytest.fixture(scope="module")
def four_cell_sdp2():
    pwa = four_cell.make_system()
    result = synthesize_pl(pwa, four_cell.Q, four_cell.R, method="SDP2")
    assert result.success
    return pwa, result


def test_plant_ports():
    plant = PiecewiseAffinePlant(four_cell.make_system(), DT)
    assert plant.num_input_ports() == 1 and plant.num_output_ports() == 2
    assert plant.get_input_port(0).get_name() == "u" and plant.get_input_port(0).size() == 1
    assert [plant.get_output_port(i).get_name() for i in range(2)] == ["x", "mode"]
    assert plant.get_output_port_x().size() == 2 and plant.get_output_port_mode().size() == 1
    assert plant.get_input_port_u() is plant.GetInputPort("u")
    context = plant.CreateDefaultContext()
    assert context.num_discrete_state_groups() == 1 and context.num_continuous_states() == 0
    # No direct feedthrough: the plant's outputs can close a loop through a controller.
    assert not plant.HasAnyDirectFeedthrough()


def test_controller_ports(four_cell_sdp2):
    _, result = four_cell_sdp2
    controller = PiecewiseLinearController(result.law)
    assert [controller.get_input_port(0).get_name()] == ["x"]
    assert controller.get_input_port_x().size() == 2
    assert [controller.get_output_port(i).get_name() for i in range(2)] == ["u", "mode"]
    assert controller.get_output_port_u().size() == 1
    assert controller.get_output_port_mode().size() == 1
    assert controller.CreateDefaultContext().num_total_states() == 0


def test_plant_update_is_pwa_step_in_every_mode():
    pwa = four_cell.make_system()
    plant = PiecewiseAffinePlant(pwa, DT)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    seen = set()
    for x in rng.normal(scale=3.0, size=(40, 2)):
        u = rng.normal(size=1)
        plant.SetState(context, x)
        plant.get_input_port_u().FixValue(context, u)
        next_state = plant.EvalUniquePeriodicDiscreteUpdate(context).get_vector().value()
        np.testing.assert_array_equal(next_state, pwa.step(x, u))
        assert plant.get_output_port_mode().Eval(context)[0] == pwa.mode_of(x)
        np.testing.assert_array_equal(plant.get_output_port_x().Eval(context), x)
        seen.add(pwa.mode_of(x))
    assert seen == {0, 1, 2, 3}


def test_plant_affine_terms_and_initial_state():
    # An affine mode away from the origin: x+ = 0.5 x + u + 1 for x >= 1.
    pwa = PiecewiseAffineSystem(
        [np.array([[0.5]]), np.array([[0.5]])], [np.eye(1), np.eye(1)],
        c=[np.zeros(1), np.ones(1)],
        cells=[cell_from_geq([[-1.0]], [-1.0]), cell_from_geq([[1.0]], [1.0])])
    plant = PiecewiseAffinePlant(pwa, DT, initial_state=[3.0])
    builder = DiagramBuilder()
    builder.AddSystem(plant)
    source = builder.AddSystem(ConstantVectorSource([0.25]))
    builder.Connect(source.get_output_port(), plant.get_input_port_u())
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(3 * DT)
    x = np.array([3.0])
    for _ in range(3):
        x = pwa.step(x, np.array([0.25]))
    state = plant.GetMyContextFromRoot(simulator.get_context()).get_discrete_state_vector()
    np.testing.assert_array_equal(state.value(), x)
    assert x[0] == pytest.approx(0.5 * (0.5 * (0.5 * 3 + 1.25) + 1.25) + 1.25)


def test_diagram_trajectory_equals_pwa_simulate(four_cell_sdp2):
    pwa, result = four_cell_sdp2
    closed_loop = build_closed_loop(PiecewiseAffinePlant(pwa, DT),
                                    PiecewiseLinearController(result.law), DT)
    assert closed_loop.zero_order_hold is None
    steps = 40
    x0 = np.array([4.0, 1.0])  # a run through all four cells
    reference = simulate_closed_loop(pwa, result.law, x0, steps)
    trajectory = closed_loop.simulate(x0, steps)
    np.testing.assert_array_equal(trajectory.states, reference.states)
    np.testing.assert_array_equal(trajectory.inputs, reference.inputs)
    np.testing.assert_array_equal(trajectory.modes, reference.modes)
    assert set(reference.modes) == {0, 1, 2, 3}
    # A reused Simulator gives the same run again.
    simulator = Simulator(closed_loop.diagram)
    for _ in range(2):
        again = closed_loop.simulate(x0, steps, simulator=simulator)
        np.testing.assert_array_equal(again.states, reference.states)


def test_diagram_on_linear_cartpole_equals_pwa_simulate():
    pwa = cartpole.make_system()
    result = synthesize_pl(pwa, cartpole.Q, cartpole.R, method="SDP2")
    closed_loop = build_closed_loop(PiecewiseAffinePlant(pwa, cartpole.TIME_STEP),
                                    PiecewiseLinearController(result.law),
                                    cartpole.TIME_STEP)
    x0 = np.array([0.3, 0.2, -0.1, 0.4])
    reference = simulate_closed_loop(pwa, result.law, x0, 100)
    np.testing.assert_array_equal(closed_loop.simulate(x0, 100).states, reference.states)


def test_operating_point_and_saturation():
    pwa = cartpole.make_system()
    K = np.array([[1.0, -20.0, 3.0, -4.0]])
    law = PiecewiseAffineControlLaw(pwa, [K])
    x_star, u_star = np.array([1.0, np.pi, 0.0, 0.0]), np.array([2.0])
    controller = PiecewiseLinearController(law, OperatingPoint(x_star, u_star))
    context = controller.CreateDefaultContext()
    x = np.array([1.5, np.pi + 0.1, -0.2, 0.3])
    controller.get_input_port_x().FixValue(context, x)
    expected = 2.0 + 0.5 - 20.0 * 0.1 - 0.6 - 1.2
    assert controller.get_output_port_u().Eval(context)[0] == pytest.approx(expected, abs=1e-12)
    assert controller.get_output_port_mode().Eval(context)[0] == 0.0

    saturated = PiecewiseLinearController(law, OperatingPoint(x_star, u_star),
                                          input_limits=(-0.5, 0.5))
    context = saturated.CreateDefaultContext()
    saturated.get_input_port_x().FixValue(context, x)
    assert saturated.get_output_port_u().Eval(context)[0] == -0.5  # expected = -1.3
    saturated.get_input_port_x().FixValue(context, x_star + np.array([0.1, 0, 0, 0]))
    assert saturated.get_output_port_u().Eval(context)[0] == 0.5  # 2.1 clipped
    np.testing.assert_array_equal(saturated.input_limits[0], [-0.5])
    one_sided = PiecewiseLinearController(law, input_limits=([-np.inf], 0.5))
    context = one_sided.CreateDefaultContext()
    one_sided.get_input_port_x().FixValue(context, np.array([0.0, 1.0, 0.0, 0.0]))
    assert one_sided.get_output_port_u().Eval(context)[0] == -20.0  # only the upper bound


def test_continuous_plant_gets_zero_order_hold():
    # xdot = u with u = -x held for DT: x_{k+1} = (1 - DT) x_k, exactly.
    pwa = PiecewiseAffineSystem.from_linear(np.eye(1), np.eye(1))
    law = PiecewiseAffineControlLaw(pwa, [-np.eye(1)])
    closed_loop = build_closed_loop(Integrator(1), PiecewiseLinearController(law), DT)
    assert closed_loop.zero_order_hold is not None
    trajectory = closed_loop.simulate([2.0], 10)
    np.testing.assert_allclose(trajectory.states[:, 0], 2.0 * (1 - DT) ** np.arange(11),
                               rtol=1e-12)
    np.testing.assert_allclose(trajectory.inputs[:, 0], -trajectory.states[:-1, 0], rtol=1e-12)


def test_stop_when_ends_early():
    pwa = PiecewiseAffineSystem.from_linear(np.eye(1), np.eye(1))
    law = PiecewiseAffineControlLaw(pwa, [np.eye(1)])  # unstable: x_{k+1} = (1 + DT) x_k
    closed_loop = build_closed_loop(Integrator(1), PiecewiseLinearController(law), DT)
    trajectory = closed_loop.simulate([1.0], 100, stop_when=lambda x: x[0] > 2.0)
    assert trajectory.states.shape[0] < 20 and trajectory.states[-1, 0] <= 2.0 * (1 + DT)
    assert trajectory.inputs.shape[0] == trajectory.states.shape[0] - 1


def test_meshcat_visualizer_is_added():
    closed_loop = cartpole.build_nonlinear_closed_loop(synthesize_lqr().law,
                                                       meshcat=Meshcat())
    assert closed_loop.visualizer is not None and closed_loop.zero_order_hold is not None


def test_bad_input_raises_named_errors(four_cell_sdp2):
    pwa, result = four_cell_sdp2
    with pytest.raises(ModelError, match="PiecewiseAffineSystem"):
        PiecewiseAffinePlant("not a pwa", DT)
    with pytest.raises(OptionError, match="time_step"):
        PiecewiseAffinePlant(pwa, 0.0)
    with pytest.raises(ShapeError, match="initial_state"):
        PiecewiseAffinePlant(pwa, DT, initial_state=[1.0, 2.0, 3.0])
    with pytest.raises(ModelError, match="PiecewiseAffineControlLaw"):
        PiecewiseLinearController(lambda x: x)
    with pytest.raises(ShapeError, match="state size 3"):
        PiecewiseLinearController(result.law, OperatingPoint(np.zeros(3), np.zeros(1)))
    with pytest.raises(ModelError, match="OperatingPoint"):
        PiecewiseLinearController(result.law, (np.zeros(2), np.zeros(1)))
    with pytest.raises(ModelError, match="lower > upper for input 0"):
        PiecewiseLinearController(result.law, input_limits=(1.0, -1.0))
    with pytest.raises(ShapeError, match="upper input limit"):
        PiecewiseLinearController(result.law, input_limits=(-1.0, [1.0, 2.0]))
    with pytest.raises(ModelError, match="lower input limit must not be NaN"):
        PiecewiseLinearController(result.law, input_limits=(np.nan, 1.0))
    with pytest.raises(ShapeError, match="pair"):
        PiecewiseLinearController(result.law, input_limits=1.0)
    with pytest.raises(ShapeError, match="operating point state"):
        OperatingPoint(np.zeros((2, 2)), np.zeros(1))
    with pytest.raises(ModelError, match="non-finite"):
        OperatingPoint(np.array([np.nan, 0.0]), np.zeros(1))

    controller = PiecewiseLinearController(result.law)
    with pytest.raises(ModelError, match="updates every 0.1 s but the controller period is 0.2"):
        build_closed_loop(PiecewiseAffinePlant(pwa, DT), controller, 0.2)
    with pytest.raises(ModelError, match="scene_graph"):
        build_closed_loop(PiecewiseAffinePlant(pwa, DT), controller, DT, meshcat=object())
    with pytest.raises(ModelError, match="PiecewiseLinearController"):
        build_closed_loop(PiecewiseAffinePlant(pwa, DT), result.law, DT)
    with pytest.raises(ShapeError, match="has size 4; the controller expects x of size 2"):
        build_closed_loop(cartpole.make_plant(), controller, DT)
    with pytest.raises(ModelError, match="name the input and state ports"):
        build_closed_loop(Multiplexer([1, 1]), controller, DT)
    closed_loop = build_closed_loop(PiecewiseAffinePlant(pwa, DT), controller, DT, log=False)
    with pytest.raises(ModelError, match="log=False"):
        closed_loop.simulate(four_cell.PAPER_X0, 3)
    logged = build_closed_loop(PiecewiseAffinePlant(pwa, DT),
                               PiecewiseLinearController(result.law), DT)
    with pytest.raises(ShapeError, match="initial state x0"):
        logged.simulate([1.0, 2.0, 3.0], 3)
