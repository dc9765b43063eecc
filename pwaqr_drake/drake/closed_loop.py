"""A closed loop of a plant and a controller System as a Drake ``Diagram``.

:func:`build_closed_loop` wires a plant and a controller (a
:class:`~pwaqr_drake.drake.systems.PiecewiseLinearController`, a
:class:`~pwaqr_drake.drake.systems.MPCController`, or any System with the same ports) into a
``Diagram``, through a zero-order hold when the plant is continuous, with ``VectorLogSink``
loggers and an optional ``MeshcatVisualizer``; :meth:`ClosedLoop.simulate` returns a
:class:`~pwaqr_drake.model.simulation.Trajectory` sampled at the controller's period.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import (Context, Diagram, DiagramBuilder, EventStatus, InputPort,
                                       OutputPort, PortDataType, System)
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink, ZeroOrderHold

from ..errors import ModelError, ShapeError
from ..model.simulation import Trajectory
from ..records import CompactRepr
from ..validation import integer
from .systems import PiecewiseAffinePlant, as_period, as_vector


def controller_ports(controller: System) -> tuple[InputPort, OutputPort, OutputPort | None]:
    """The ports of a controller System: input ``x``, output ``u`` and, when it has one, the
    output ``mode`` (the ports of :class:`~pwaqr_drake.drake.systems.PiecewiseLinearController`
    and :class:`~pwaqr_drake.drake.systems.MPCController`).

    Parameters
    ----------
    controller : System

    Raises
    ------
    ModelError
        ``controller`` is not a System, or lacks a vector input port ``x`` or a vector
        output port ``u``.
    """
    if not isinstance(controller, System):
        raise ModelError("controller must be a Drake System (a PiecewiseLinearController, an "
                         "MPCController, or one with ports 'x' and 'u'); got "
                         f"{type(controller).__name__}")
    if not controller.HasInputPort("x") or not controller.HasOutputPort("u"):
        raise ModelError(f"controller {controller.get_name()!r} needs an input port 'x' and an "
                         "output port 'u'")
    ports = (controller.GetInputPort("x"), controller.GetOutputPort("u"),
             controller.GetOutputPort("mode") if controller.HasOutputPort("mode") else None)
    for port in ports:
        if port is not None and port.get_data_type() != PortDataType.kVectorValued:
            raise ModelError(f"controller port {port.get_name()!r} must be vector-valued")
    return ports


@dataclass(frozen=True, eq=False, repr=False)
class ClosedLoop(CompactRepr):
    """A closed-loop ``Diagram`` returned by :func:`build_closed_loop`, with its parts.

    ``controller`` is the Drake System that computes the input (for a
    :class:`~pwaqr_drake.drake.systems.PiecewiseLinearController` the law itself is
    ``closed_loop.controller.law``).

    Attributes
    ----------
    diagram : Diagram
    plant : System
    controller : System
        Input port ``x``, output ports ``u`` and (optionally) ``mode``.
    zero_order_hold : ZeroOrderHold or None
        Present when the plant is continuous.
    time_step : float
        The controller's sampling period.
    state_port : OutputPort
        The plant port the controller reads.
    state_logger, input_logger, mode_logger : VectorLogSink or None
        Log the plant state, the controller output and its mode every ``time_step`` (no
        mode logger when the controller has no ``mode`` port).
    visualizer : MeshcatVisualizer or None
    """

    diagram: Diagram
    plant: System
    controller: System
    zero_order_hold: ZeroOrderHold | None
    time_step: float
    state_port: OutputPort
    state_logger: VectorLogSink | None
    input_logger: VectorLogSink | None
    mode_logger: VectorLogSink | None
    visualizer: MeshcatVisualizer | None

    def set_initial_state(self, context: Context, x0: np.ndarray) -> None:
        """Write the plant state ``x0`` into the Diagram's ``context``.

        Parameters
        ----------
        context : Context
        x0 : ndarray
        """
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        n = self.state_port.size()
        x0 = as_vector(x0, n, "initial state x0")
        if plant_context.num_continuous_states() == n:
            plant_context.SetContinuousState(x0)
        elif plant_context.num_discrete_state_groups() == 1:
            plant_context.SetDiscreteState(x0)
        else:
            raise ModelError("cannot tell which state of the plant the controller's x is")

    def simulate(self, x0: np.ndarray, steps: int, simulator: Simulator | None = None,
                 stop_when: Callable[[np.ndarray], bool] | None = None) -> Trajectory:
        """Simulate ``steps`` periods from the plant state ``x0`` and read the loggers.

        Parameters
        ----------
        x0 : array_like, shape (n,)
        steps : int
        simulator : Simulator, optional
            A Simulator of :attr:`diagram` to reuse (its context is reset to the defaults
            at time 0, which zeroes the hold, and the logs are cleared); new when omitted.
        stop_when : callable, optional
            ``stop_when(x) -> bool`` on the plant state, checked after every simulator
            step; True ends the simulation early (e.g. once a pendulum has fallen).

        Returns
        -------
        Trajectory
            ``states[k]``, ``inputs[k]`` and ``modes[k]`` at ``t = k * time_step`` (the input
            is the controller output sampled there); no stage costs. After an early stop
            it ends at the last sample logged.

        Raises
        ------
        ModelError
            The Diagram was built without loggers, or its controller has no ``mode`` port.
        OptionError
            ``steps`` is not an integer >= 0.
        """
        if self.state_logger is None:
            raise ModelError("this closed loop was built with log=False; nothing to read")
        if self.mode_logger is None:
            raise ModelError("the controller has no 'mode' output port; a Trajectory needs the "
                             "modes")
        steps = integer(steps, "steps", minimum=0)
        simulator = Simulator(self.diagram) if simulator is None else simulator
        context = simulator.get_mutable_context()
        context.SetTime(0.0)
        self.diagram.SetDefaultContext(context)
        self.set_initial_state(context, x0)
        loggers = (self.state_logger, self.input_logger, self.mode_logger)
        for logger in loggers:
            logger.FindMutableLog(context).Clear()
        if stop_when is None:
            simulator.clear_monitor()
        else:
            plant_context = self.plant.GetMyContextFromRoot(context)

            def monitor(root_context):
                if stop_when(self.state_port.Eval(plant_context)):
                    return EventStatus.ReachedTermination(self.diagram, "stop_when")
                return EventStatus.Succeeded()

            simulator.set_monitor(monitor)
        simulator.Initialize()
        simulator.AdvanceTo(steps * self.time_step)
        states, inputs, modes = (logger.FindLog(context).data().T for logger in loggers)
        if stop_when is None and states.shape[0] != steps + 1:
            raise ModelError(f"expected {steps + 1} logged samples, got {states.shape[0]}")
        count = states.shape[0]
        return Trajectory(states=states, inputs=inputs[:count - 1],
                          modes=modes[:count, 0].astype(int), stage_costs=None)


def _default_ports(plant: System) -> tuple[InputPort, OutputPort]:
    """The plant's input and state ports when the caller names neither."""
    if isinstance(plant, PiecewiseAffinePlant):
        return plant.get_input_port_u(), plant.get_output_port_x()
    if isinstance(plant, MultibodyPlant):
        return plant.get_actuation_input_port(), plant.get_state_output_port()
    if plant.num_input_ports() != 1 or plant.num_output_ports() != 1:
        raise ModelError(
            f"plant {plant.get_name()!r} has {plant.num_input_ports()} input and "
            f"{plant.num_output_ports()} output ports; name the input and state ports")
    return plant.get_input_port(), plant.get_output_port()


def build_closed_loop(plant: System, controller: System, time_step: float, *,
                      builder: DiagramBuilder | None = None, input_port: InputPort | None = None,
                      state_port: OutputPort | None = None, log: bool = True,
                      scene_graph: SceneGraph | None = None, meshcat: Meshcat | None = None,
                      visualizer_params: MeshcatVisualizerParams | None = None) -> ClosedLoop:
    """Wire ``plant`` and ``controller`` into a closed-loop ``Diagram``.

    The controller reads the plant's state port and drives the plant's input port. A plant
    with continuous state is driven through a ``ZeroOrderHold`` of period ``time_step``
    (the controller's sampling period); a discrete plant (such as
    :class:`~pwaqr_drake.drake.systems.PiecewiseAffinePlant` with the same period) samples the
    controller itself.

    Parameters
    ----------
    plant : System
        A :class:`~pwaqr_drake.drake.systems.PiecewiseAffinePlant`, a ``MultibodyPlant``
        (actuation input, state output), or any System; add it to ``builder`` first if it is
        already part of one.
    controller : System
        A :class:`~pwaqr_drake.drake.systems.PiecewiseLinearController`, a
        :class:`~pwaqr_drake.drake.systems.MPCController`, or any System with a vector input
        port ``x`` and a vector output port ``u`` (and optionally ``mode``, which is logged):
        :func:`controller_ports`.
    time_step : float
        Controller period: zero-order hold period and logging period.
    builder : DiagramBuilder, optional
        A builder that already holds ``plant`` (and ``scene_graph``); a new one when omitted.
    input_port, state_port : InputPort, OutputPort, optional
        The plant ports to use; see above for the defaults.
    log : bool
        Add ``VectorLogSink`` loggers of the plant state, the controller output and mode
        (where the controller has a ``mode`` port).
    scene_graph : SceneGraph, optional
        Required together with ``meshcat`` for visualization.
    meshcat : Meshcat, optional
        Add a ``MeshcatVisualizer`` of ``scene_graph`` on it.
    visualizer_params : MeshcatVisualizerParams, optional

    Returns
    -------
    ClosedLoop

    Raises
    ------
    ShapeError
        The port sizes do not match the controller's.
    ModelError
        ``controller`` lacks the ports above; ``meshcat`` without ``scene_graph``; a plant
        with several ports and none named; the plant's discrete period differs from
        ``time_step``.
    OptionError
        ``time_step`` is not a positive finite number.
    """
    time_step = as_period(time_step)
    x_port, u_port, mode_port = controller_ports(controller)
    if meshcat is not None and scene_graph is None:
        raise ModelError("a Meshcat visualizer needs the plant's scene_graph")
    if isinstance(plant, PiecewiseAffinePlant) and plant.time_step != time_step:
        raise ModelError(
            f"the PiecewiseAffinePlant updates every {plant.time_step} s but the controller "
            f"period is {time_step} s")
    builder = DiagramBuilder() if builder is None else builder
    if plant not in builder.GetSystems():
        builder.AddSystem(plant)
    if input_port is None or state_port is None:
        default_input, default_state = _default_ports(plant)
        input_port = default_input if input_port is None else input_port
        state_port = default_state if state_port is None else state_port
    x_size, u_size = x_port.size(), u_port.size()
    if state_port.size() != x_size:
        raise ShapeError(f"plant port {state_port.get_name()!r} has size {state_port.size()}; "
                         f"the controller expects x of size {x_size}")
    if input_port.size() != u_size:
        raise ShapeError(f"plant port {input_port.get_name()!r} has size {input_port.size()}; "
                         f"the controller outputs u of size {u_size}")
    builder.AddSystem(controller)
    builder.Connect(state_port, x_port)
    hold = None
    if plant.num_continuous_states() > 0:
        hold = builder.AddSystem(ZeroOrderHold(period_sec=time_step, vector_size=u_size))
        builder.Connect(u_port, hold.get_input_port())
        builder.Connect(hold.get_output_port(), input_port)
    else:
        builder.Connect(u_port, input_port)
    loggers = (None, None, None)
    if log:
        loggers = tuple(None if port is None else
                        LogVectorOutput(port, builder, publish_period=time_step)
                        for port in (state_port, u_port, mode_port))
    visualizer = None
    if meshcat is not None:
        visualizer = (MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
                      if visualizer_params is None else
                      MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                                     visualizer_params))
    return ClosedLoop(diagram=builder.Build(), plant=plant, controller=controller,
                      zero_order_hold=hold, time_step=time_step, state_port=state_port,
                      state_logger=loggers[0],
                      input_logger=loggers[1], mode_logger=loggers[2], visualizer=visualizer)
