"""Drake ``LeafSystem`` wrappers of PWA plants and PWA control laws, and a closed-loop builder.

* :class:`PiecewiseAffinePlant` is the discrete-time PWA system (1) as a Drake System: its
  state is updated every ``time_step`` seconds by ``x+ = A_i x + B_i u + c_i``.
* :class:`PiecewiseLinearController` evaluates a control law ``u = K_i x + b_i`` (the PL
  controller (2), or the PWA controller (26)), optionally about an :class:`OperatingPoint`
  ``(x*, u*)`` so that it can drive a nonlinear Drake plant, and optionally saturated.
* :func:`build_closed_loop` wires a plant and a controller into a ``Diagram`` (through a
  zero-order hold when the plant is continuous), with ``VectorLogSink`` loggers and an
  optional ``MeshcatVisualizer``; :meth:`ClosedLoop.simulate` returns a
  :class:`~pwaqr_drake.Trajectory` sampled at the controller's period.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import MeshcatVisualizer
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import (Diagram, DiagramBuilder, EventStatus, InputPort,
                                       LeafSystem, OutputPort, System)
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink, ZeroOrderHold

from ..errors import ModelError, ShapeError
from ..model.control import PiecewiseAffineControlLaw
from ..model.pwa import PiecewiseAffineSystem
from ..model.simulation import Trajectory
from ..records import CompactRepr
from ..validation import as_array, integer, real


def _vector(value, size, what):
    """A finite size-``size`` vector (a scalar when ``size`` is 1)."""
    return as_array([value] if size == 1 and np.ndim(value) == 0 else value, (size,), what)


def _limit(value, size, what):
    """An input limit: a scalar for every input, or a size-m vector; ``±inf`` allowed."""
    scalar = np.ndim(value) == 0 if not isinstance(value, (list, tuple)) else False
    array = as_array(value, () if scalar else (size,),
                     f"{what} (a scalar or a vector of size {size})", finite=False)
    array = np.full(size, float(array)) if scalar else array
    if np.any(np.isnan(array)):
        raise ModelError(f"{what} must not be NaN")
    return array


def _time_step(time_step):
    """A positive finite period (the Drake event period; a bad one aborts in Drake)."""
    return real(time_step, "time_step", lower=0.0, strict=True)


@dataclass(frozen=True, eq=False)
class OperatingPoint:
    """The point ``(x*, u*)`` about which a PWA model is expressed.

    The model's coordinates are the deviations ``x - x*`` and ``u - u*``; a controller on
    this operating point applies ``u = u* + K_i (x - x*) + b_i`` to the plant.

    Attributes
    ----------
    state : ndarray, shape (n,)
    input : ndarray, shape (m,)
    """

    state: np.ndarray
    input: np.ndarray

    def __post_init__(self):
        for name in ("state", "input"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim != 1:
                raise ShapeError(
                    f"operating point {name} must be a vector; got shape {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ModelError(f"operating point {name} has non-finite entries")
            object.__setattr__(self, name, value)

    def __eq__(self, other) -> bool:
        return (isinstance(other, OperatingPoint) and np.array_equal(self.state, other.state)
                and np.array_equal(self.input, other.input))

    __hash__ = None

    @classmethod
    def zero(cls, num_states: int, num_inputs: int) -> "OperatingPoint":
        """The origin ``(0, 0)``: model coordinates are the plant's own."""
        return cls(np.zeros(num_states), np.zeros(num_inputs))


class PiecewiseAffinePlant(LeafSystem):
    """The discrete-time PWA system (1), ``x[k+1] = A_i x[k] + B_i u[k] + c_i``, as a System.

    The state is one discrete group of size ``n``, updated by a periodic discrete update
    every ``time_step`` seconds (offset 0) with :meth:`PiecewiseAffineSystem.step`, so that
    after ``k`` periods the state equals the ``k``-th iterate of ``pwa.step``.

    Ports
    -----
    input ``u`` (size m)
        The input, sampled at each update.
    output ``x`` (size n)
        The state (no direct feedthrough).
    output ``mode`` (size 1)
        The index of the cell containing the state (tie rule of
        :meth:`PiecewiseAffineSystem.mode_of`), as a float.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    time_step : float
        The sampling period of the model (the ``Δt`` its matrices were discretized with).
    initial_state : array_like, shape (n,), optional
        Default state of new contexts; zero when omitted.

    Raises
    ------
    ModelError
        ``pwa`` is not a :class:`PiecewiseAffineSystem`.
    OptionError
        ``time_step`` is not a positive finite number.
    ShapeError
        ``initial_state`` has the wrong size.
    """

    def __init__(self, pwa: PiecewiseAffineSystem, time_step: float, initial_state=None) -> None:
        LeafSystem.__init__(self)
        if not isinstance(pwa, PiecewiseAffineSystem):
            raise ModelError(f"pwa must be a PiecewiseAffineSystem; got {type(pwa).__name__}")
        self._pwa = pwa
        self._time_step = _time_step(time_step)
        n, m = pwa.num_states, pwa.num_inputs
        x0 = np.zeros(n) if initial_state is None else _vector(initial_state, n, "initial_state")
        self._u_port = self.DeclareVectorInputPort(name="u", size=m)
        self._state_index = self.DeclareDiscreteState(x0)
        self._x_port = self.DeclareStateOutputPort("x", self._state_index)
        # The mode depends on the state only; declaring it keeps the port free of direct
        # feedthrough, so that a feedback loop through a controller is not algebraic.
        self._mode_port = self.DeclareVectorOutputPort(
            name="mode", size=1, calc=self._calc_mode,
            prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._time_step, offset_sec=0.0, update=self._update)

    @property
    def pwa(self) -> PiecewiseAffineSystem:
        """The wrapped :class:`PiecewiseAffineSystem`."""
        return self._pwa

    @property
    def time_step(self) -> float:
        """The update period in seconds."""
        return self._time_step

    def get_input_port_u(self) -> InputPort:
        """The input port ``u``."""
        return self._u_port

    def get_output_port_x(self) -> OutputPort:
        """The state output port ``x``."""
        return self._x_port

    def get_output_port_mode(self) -> OutputPort:
        """The mode output port ``mode``."""
        return self._mode_port

    def SetState(self, context, x) -> None:
        """Set the state of ``context`` (this System's own context) to ``x``."""
        context.SetDiscreteState(self._state_index, _vector(x, self._pwa.num_states, "state x"))

    def _calc_mode(self, context, output):
        x = context.get_discrete_state(self._state_index).value()
        output.SetAtIndex(0, float(self._pwa.mode_of(x)))

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state_index).value()
        u = self._u_port.Eval(context)
        discrete_state.set_value(self._state_index, self._pwa.step(x, u))


class PiecewiseLinearController(LeafSystem):
    """The state feedback ``u = u* + K_i (x - x*) + b_i`` of a PWA control law, as a System.

    With ``b_i = 0`` this is the PL controller (2); otherwise the PWA controller (26). The
    cell ``i`` is that of the model state ``x - x*`` (:meth:`PiecewiseAffineSystem.mode_of`,
    lowest index on shared boundaries). The output has direct feedthrough from ``x`` and no
    state: placed in front of a :class:`PiecewiseAffinePlant` it is sampled at the plant's
    updates; in front of a continuous plant, :func:`build_closed_loop` inserts a zero-order
    hold.

    Saturation. With ``input_limits = (lower, upper)`` each entry of ``u`` is clipped to
    ``[lower, upper]`` after the law is evaluated (``u*`` included). The certificate of the
    synthesized controller (Lemma 1/2) holds only where the clipping is inactive.

    Ports
    -----
    input ``x`` (size n)
        The plant state.
    output ``u`` (size m)
        The (saturated) input.
    output ``mode`` (size 1)
        The index of the cell whose gain is applied, as a float.

    Parameters
    ----------
    law : PiecewiseAffineControlLaw
        For example ``synthesize_pl(...).law``.
    operating_point : OperatingPoint, optional
        ``(x*, u*)`` about which the law's PWA model is expressed; the origin when omitted.
    input_limits : (array_like, array_like), optional
        Lower and upper bounds of ``u`` (scalars or size-m vectors; ``±inf`` allowed).

    Raises
    ------
    ModelError
        ``law`` is not a :class:`PiecewiseAffineControlLaw`; a lower limit exceeds
        its upper limit.
    ShapeError
        The operating point or the limits do not match the law's dimensions.
    """

    def __init__(self, law: PiecewiseAffineControlLaw,
                 operating_point: OperatingPoint | None = None, input_limits=None) -> None:
        LeafSystem.__init__(self)
        if not isinstance(law, PiecewiseAffineControlLaw):
            raise ModelError(
                f"law must be a PiecewiseAffineControlLaw; got {type(law).__name__}")
        n, m = law.pwa.num_states, law.pwa.num_inputs
        if operating_point is None:
            operating_point = OperatingPoint.zero(n, m)
        if not isinstance(operating_point, OperatingPoint):
            raise ModelError(
                f"operating_point must be an OperatingPoint; got {type(operating_point).__name__}")
        if operating_point.state.shape != (n,) or operating_point.input.shape != (m,):
            raise ShapeError(
                f"operating point has state size {operating_point.state.size} and input size "
                f"{operating_point.input.size}; the control law has n = {n}, m = {m}")
        self._law = law
        self._operating_point = operating_point
        if input_limits is None:
            self._limits = None
        else:
            try:
                lower, upper = input_limits
            except (TypeError, ValueError) as error:
                raise ShapeError("input_limits must be a pair (lower, upper)") from error
            lower = _limit(lower, m, "lower input limit")
            upper = _limit(upper, m, "upper input limit")
            bad = np.flatnonzero(lower > upper)
            if bad.size:
                raise ModelError(
                    f"input limits: lower > upper for input {int(bad[0])} "
                    f"({lower[bad[0]]} > {upper[bad[0]]})")
            self._limits = (lower, upper)
        self._x_port = self.DeclareVectorInputPort(name="x", size=n)
        self._u_port = self.DeclareVectorOutputPort(name="u", size=m, calc=self._calc_u)
        self._mode_port = self.DeclareVectorOutputPort(name="mode", size=1, calc=self._calc_mode)

    @property
    def law(self) -> PiecewiseAffineControlLaw:
        """The wrapped :class:`PiecewiseAffineControlLaw`."""
        return self._law


    @property
    def operating_point(self) -> OperatingPoint:
        """The :class:`OperatingPoint` ``(x*, u*)``."""
        return self._operating_point

    @property
    def input_limits(self) -> tuple | None:
        """``(lower, upper)`` arrays, or None without saturation."""
        return self._limits

    def get_input_port_x(self) -> InputPort:
        """The state input port ``x``."""
        return self._x_port

    def get_output_port_u(self) -> OutputPort:
        """The control output port ``u``."""
        return self._u_port

    def get_output_port_mode(self) -> OutputPort:
        """The mode output port ``mode``."""
        return self._mode_port

    def control(self, x) -> np.ndarray:
        """``u = u* + K_i (x - x*) + b_i``, clipped to the input limits, for a plant state ``x``."""
        u = self._operating_point.input + self._law(x - self._operating_point.state)
        return u if self._limits is None else np.clip(u, *self._limits)

    def _calc_u(self, context, output):
        output.SetFromVector(self.control(self._x_port.Eval(context)))

    def _calc_mode(self, context, output):
        deviation = self._x_port.Eval(context) - self._operating_point.state
        output.SetAtIndex(0, float(self._law.mode_of(deviation)))


class MPCController(LeafSystem):
    """The receding-horizon control of an MPC object as a System: ``u_k = MPC(x_k)``.

    Wraps a :class:`~pwaqr_drake.mpc.hybrid.HybridMPC` or a
    :class:`~pwaqr_drake.mpc.certified.CertifiedMPC` (anything with ``pwa`` and
    ``control(x)``). Input port ``x`` (size ``n``), output port ``u`` (size ``m``), the ports of
    :class:`PiecewiseLinearController` (the former ``HybridMPCController`` had ``"state"`` and
    ``"control"``). Direct feedthrough: wired to a discrete-time plant it closes the loop with
    no delay; Drake caches the output, so one problem is solved per distinct state.
    """

    def __init__(self, mpc):
        super().__init__()
        self.mpc = mpc
        self._x_port = self.DeclareVectorInputPort(name="x", size=mpc.pwa.num_states)
        self._u_port = self.DeclareVectorOutputPort(name="u", size=mpc.pwa.num_inputs,
                                                    calc=self._calc_u)

    def get_input_port_x(self) -> InputPort:
        """The state input port ``x``."""
        return self._x_port

    def get_output_port_u(self) -> OutputPort:
        """The control output port ``u``."""
        return self._u_port

    def _calc_u(self, context, output):
        output.SetFromVector(self.mpc.control(self._x_port.Eval(context)))


@dataclass(eq=False, repr=False)
class ClosedLoop(CompactRepr):
    """A closed-loop ``Diagram`` returned by :func:`build_closed_loop`, with its parts.

    ``controller`` is the Drake System that evaluates the control law (the law itself is
    ``closed_loop.controller.law``, a :class:`PiecewiseAffineControlLaw`).

    Attributes
    ----------
    diagram : Diagram
    plant : System
    controller : PiecewiseLinearController
    zero_order_hold : ZeroOrderHold or None
        Present when the plant is continuous.
    time_step : float
        The controller's sampling period.
    state_port : OutputPort
        The plant port the controller reads.
    state_logger, input_logger, mode_logger : VectorLogSink or None
        Log the plant state, the controller output and its mode every ``time_step``.
    visualizer : MeshcatVisualizer or None
    """

    diagram: Diagram
    plant: System
    controller: "PiecewiseLinearController"
    zero_order_hold: ZeroOrderHold | None
    time_step: float
    state_port: OutputPort
    state_logger: VectorLogSink | None
    input_logger: VectorLogSink | None
    mode_logger: VectorLogSink | None
    visualizer: MeshcatVisualizer | None

    def set_initial_state(self, context, x0) -> None:
        """Write the plant state ``x0`` into the Diagram's ``context``."""
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        n = self.controller.get_input_port_x().size()
        x0 = _vector(x0, n, "initial state x0")
        if plant_context.num_continuous_states() == n:
            plant_context.SetContinuousState(x0)
        elif plant_context.num_discrete_state_groups() == 1:
            plant_context.SetDiscreteState(x0)
        else:
            raise ModelError("cannot tell which state of the plant the controller's x is")

    def simulate(self, x0, steps: int, simulator: Simulator | None = None,
                 stop_when=None) -> Trajectory:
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
            The Diagram was built without loggers.
        OptionError
            ``steps`` is not an integer >= 0.
        """
        if self.state_logger is None:
            raise ModelError("this closed loop was built with log=False; nothing to read")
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


def _default_ports(plant):
    if isinstance(plant, PiecewiseAffinePlant):
        return plant.get_input_port_u(), plant.get_output_port_x()
    if isinstance(plant, MultibodyPlant):
        return plant.get_actuation_input_port(), plant.get_state_output_port()
    if plant.num_input_ports() != 1 or plant.num_output_ports() != 1:
        raise ModelError(
            f"plant {plant.get_name()!r} has {plant.num_input_ports()} input and "
            f"{plant.num_output_ports()} output ports; name the input and state ports")
    return plant.get_input_port(), plant.get_output_port()


def build_closed_loop(plant: System, controller: "PiecewiseLinearController", time_step: float, *,
                      builder: DiagramBuilder | None = None, input_port=None, state_port=None,
                      log: bool = True, scene_graph=None, meshcat=None,
                      visualizer_params=None) -> ClosedLoop:
    """Wire ``plant`` and ``controller`` into a closed-loop ``Diagram``.

    The controller reads the plant's state port and drives the plant's input port. A plant
    with continuous state is driven through a ``ZeroOrderHold`` of period ``time_step``
    (the controller's sampling period); a discrete plant (such as
    :class:`PiecewiseAffinePlant` with the same period) samples the controller itself.

    Parameters
    ----------
    plant : System
        A :class:`PiecewiseAffinePlant`, a ``MultibodyPlant`` (actuation input, state
        output), or any System; add it to ``builder`` first if it is already part of one.
    controller : PiecewiseLinearController
    time_step : float
        Controller period: zero-order hold period and logging period.
    builder : DiagramBuilder, optional
        A builder that already holds ``plant`` (and ``scene_graph``); a new one when omitted.
    input_port, state_port : InputPort, OutputPort, optional
        The plant ports to use; see above for the defaults.
    log : bool
        Add ``VectorLogSink`` loggers of the plant state, the controller output and mode.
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
        ``meshcat`` without ``scene_graph``; a plant with several ports and none named;
        the plant's discrete period differs from ``time_step``.
    OptionError
        ``time_step`` is not a positive finite number.
    """
    time_step = _time_step(time_step)
    if not isinstance(controller, PiecewiseLinearController):
        raise ModelError(
            f"controller must be a PiecewiseLinearController; got {type(controller).__name__}")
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
    x_size = controller.get_input_port_x().size()
    u_size = controller.get_output_port_u().size()
    if state_port.size() != x_size:
        raise ShapeError(f"plant port {state_port.get_name()!r} has size {state_port.size()}; "
                         f"the controller expects x of size {x_size}")
    if input_port.size() != u_size:
        raise ShapeError(f"plant port {input_port.get_name()!r} has size {input_port.size()}; "
                         f"the controller outputs u of size {u_size}")
    builder.AddSystem(controller)
    builder.Connect(state_port, controller.get_input_port_x())
    hold = None
    if plant.num_continuous_states() > 0:
        hold = builder.AddSystem(ZeroOrderHold(period_sec=time_step, vector_size=u_size))
        builder.Connect(controller.get_output_port_u(), hold.get_input_port())
        builder.Connect(hold.get_output_port(), input_port)
    else:
        builder.Connect(controller.get_output_port_u(), input_port)
    loggers = (None, None, None)
    if log:
        loggers = tuple(LogVectorOutput(port, builder, publish_period=time_step) for port in (
            state_port, controller.get_output_port_u(), controller.get_output_port_mode()))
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
