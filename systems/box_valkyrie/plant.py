"""The physical box Valkyrie: its contact rules as a Drake discrete ``LeafSystem``.

A limb out of contact is one point p; in contact it splits into a non-penetrating point p1
on the surface and a penetrating point p2, and the surface pushes the body with
``k (p1 - p2)`` (fig. 8). p2 is kept in the "reflected friction cone"
``|(p2 - p1)_t| <= mu * penetration``; where p2 would leave it, p1 slides along the surface.
The plant counts the events the PWA model (:mod:`.model`) does not cover.
"""

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import (Context, DiagramBuilder, DiscreteValues, InputPort,
                                       LeafSystem, OutputPort, System)
from pydrake.systems.primitives import AffineSystem, LogVectorOutput, PassThrough, VectorLogSink

from pwaqr_drake.drake.closed_loop import ClosedLoop, build_closed_loop
from pwaqr_drake.drake.systems import PiecewiseLinearController
from pwaqr_drake.errors import ShapeError
from pwaqr_drake.model.control import PiecewiseAffineControlLaw

from .layout import (EVENT_NAMES, HANDS, INPUT, LIMBS, NUM_INPUTS, NUM_PLANT_STATES,
                     PLANT_COM, PLANT_VEL, POINTS, BoxValkyrieParameters, equilibrium,
                     limb_points, nominal_offsets, plant_state, state_map, surfaces)
from .meshcat import BoxValkyrieVisualizer

_P2 = POINTS.index("p2")

#: Relative tolerance of the ``"limb_speed"`` event: a command is flagged when
#: ``|u_i| > max_limb_speed * (1 + LIMB_SPEED_TOLERANCE)``. A controller that imposes the
#: bound returns inputs on it up to its solver's tolerance (1e-9 .. 1e-8 for the QP and LP
#: solvers used here); 1e-6 of 2 m/s is 2 um/s, far below any physical meaning.
LIMB_SPEED_TOLERANCE = 1e-6


def plant_step(params: BoxValkyrieParameters, x: np.ndarray, u: np.ndarray,
               disturbance: np.ndarray | None = None, body: BoxValkyrieParameters | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """One step of the physical box Valkyrie with its contact rules.

    Parameters
    ----------
    params : BoxValkyrieParameters
    x : array_like, shape (20,)
        Absolute state (:func:`~.layout.plant_state_names`).
    u : array_like, shape (8,)
        Commanded velocity of each limb's p2.
    disturbance : array_like, shape (2,), optional
        Added to the CoM velocity (x, z) at the end of the step (m/s): an outside impulse
        (:func:`~.model.disturbance_set`); zero when omitted.
    body : BoxValkyrieParameters, optional
        The body that moves: its mass, stiffness, frictions and force limit replace those of
        ``params`` (the geometry and the other limits stay those of ``params``); ``params``
        itself when omitted.

    Returns
    -------
    x_next : ndarray, shape (20,)
    events : ndarray, shape (len(EVENT_NAMES),)
        1.0 for each event that happened in the step.

    Notes
    -----
    A limb is in contact when its p2 is at or past its surface; the force of the step is
    ``k (p1 - p2)`` of the limbs in contact at its start. After the limbs move: a limb that
    reaches its surface splits, p1 being the projection of p2 (the projection, not the
    crossing point, keeps the first contact step affine); a limb whose p2 leaves the surface
    recombines (p1 = p2; for a foot a ``foot_lift``); a limb in contact whose p2 leaves the
    reflected cone slides: p1 is dragged along the surface until p2 is on the cone. A
    command with a component above ``params.max_limb_speed`` (beyond the rounding tolerance
    :data:`LIMB_SPEED_TOLERANCE`) is a ``limb_speed`` event; the plant still moves the limb
    as commanded, so the event marks a run outside the limits, not a saturated one.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.shape != (NUM_PLANT_STATES,) or u.shape != (NUM_INPUTS,):
        raise ShapeError(f"plant_step needs x of shape ({NUM_PLANT_STATES},) and u of shape "
                         f"({NUM_INPUTS},); got {x.shape} and {u.shape}")
    body = params if body is None else body
    k, m, dt = body.stiffness, body.mass, params.time_step
    walls = surfaces(params)
    com, vel = x[PLANT_COM], x[PLANT_VEL]
    limbs = limb_points(x)
    in_contact = [s.penetration(p2) >= 0.0 for s, (_, p2) in zip(walls, limbs)]
    force = np.array([0.0, -m * body.gravity])
    for (p1, p2), contact in zip(limbs, in_contact):
        if contact:
            force += k * (p1 - p2)
    vel_next = vel + dt * force / m
    com_next = com + dt * vel_next

    events = dict.fromkeys(EVENT_NAMES, False)
    offsets = nominal_offsets(params)
    for index, (limb, surface) in enumerate(zip(LIMBS, walls)):
        is_hand = limb in HANDS
        reach = params.hand_reach if is_hand else params.foot_reach
        friction = body.friction if is_hand else body.foot_friction
        p1 = limbs[index, 0]
        p2 = limbs[index, 1] + dt * u[INPUT[limb]]
        penetration = surface.penetration(p2)
        if penetration < 0.0:
            p1 = p2
            if in_contact[index]:
                events["hand_contact_broken" if is_hand else "foot_lift"] = True
        elif not in_contact[index]:
            p1 = surface.project(p2)
            events["hand_contact_made"] = True
        else:
            shear = p2[surface.tangent] - p1[surface.tangent]
            limit = friction * penetration
            if abs(shear) > limit:
                p1 = p1.copy()
                p1[surface.tangent] = p2[surface.tangent] - np.sign(shear) * limit
                events["sliding"] = True
        if penetration > body.max_penetration:
            events["overload"] = True
        if np.any(np.abs(p2 - com_next - offsets[index]) > np.asarray(reach)):
            events["reach"] = True
        limbs[index] = (p1, p2)
    if disturbance is not None:
        w = np.asarray(disturbance, dtype=float)
        if w.shape != (2,):
            raise ShapeError(f"disturbance must have shape (2,) (CoM velocity x, z); got "
                             f"{w.shape}")
        vel_next = vel_next + w
    if np.any(np.abs(vel_next) > params.max_speed):
        events["speed"] = True
    if params.max_limb_speed is not None and np.any(
            np.abs(u) > params.max_limb_speed * (1.0 + LIMB_SPEED_TOLERANCE)):
        events["limb_speed"] = True
    return (plant_state(com_next, vel_next, limbs),
            np.array([float(events[name]) for name in EVENT_NAMES]))


def implied_inputs(params: BoxValkyrieParameters, states: np.ndarray) -> np.ndarray:
    """The limb velocities, shape (T - 1, 8), that moved every p2 between consecutive plant
    states of ``states`` (T, 20): the inverse of the plant's limb motion.

    Parameters
    ----------
    params : BoxValkyrieParameters
    states : ndarray
    """
    p2 = limb_points(states)[:, :, _P2]
    moved = np.diff(p2, axis=0) / params.time_step
    inputs = np.zeros((len(states) - 1, NUM_INPUTS))
    for k, limb in enumerate(LIMBS):
        inputs[:, INPUT[limb]] = moved[:, k]
    return inputs


class BoxValkyriePlant(LeafSystem):
    """The box Valkyrie with its contact rules (:func:`plant_step`) as a discrete-time
    Drake System.

    Ports
    -----
    input ``u`` (8)
        Commanded velocity of each limb's p2 (:func:`~.layout.input_names`).
    input ``disturbance`` (2)
        Added to the CoM velocity (x, z) at the end of each step (:func:`plant_step`); zero
        when unconnected (e.g. fed by a
        :class:`~pwaqr_drake.drake.disturbance.DisturbanceSource`).
    output ``x`` (20)
        The absolute state (:func:`~.layout.plant_state_names`); no direct feedthrough.
    output ``events`` (len(EVENT_NAMES))
        Per event, the number of steps in which it happened since the initial state.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The update period is ``params.time_step``, the one :func:`~.model.make_system`
        assumes; the initial state is its equilibrium.
    body : BoxValkyrieParameters, optional
        The body that moves (:func:`plant_step`), e.g. one drawn from an uncertainty set
        (:meth:`~.uncertainty.UncertaintyIntervals.sample`); ``params`` when omitted.
    """

    def __init__(self, params: BoxValkyrieParameters = BoxValkyrieParameters(),
                 body: BoxValkyrieParameters | None = None) -> None:
        LeafSystem.__init__(self)
        self._params = params
        self._body = params if body is None else body
        if not isinstance(self._body, BoxValkyrieParameters):
            raise ShapeError(f"body must be BoxValkyrieParameters or None; got "
                             f"{type(body).__name__}")
        x_star, _ = equilibrium(params)
        self._u_port = self.DeclareVectorInputPort(name="u", size=NUM_INPUTS)
        self._w_port = self.DeclareVectorInputPort(name="disturbance", size=2)
        self._x_index = self.DeclareDiscreteState(x_star)
        self._events_index = self.DeclareDiscreteState(len(EVENT_NAMES))
        self._x_port = self.DeclareStateOutputPort(name="x", state_index=self._x_index)
        self._events_port = self.DeclareStateOutputPort(name="events",
                                                        state_index=self._events_index)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=params.time_step, offset_sec=0.0,
                                                update=self._update)

    @property
    def params(self) -> BoxValkyrieParameters:
        """The :class:`~.layout.BoxValkyrieParameters`."""
        return self._params

    @property
    def body(self) -> BoxValkyrieParameters:
        """The body that moves (``params`` unless another was given)."""
        return self._body

    def get_input_port_u(self) -> InputPort:
        """The input port ``u``."""
        return self._u_port

    def get_disturbance_input_port(self) -> InputPort:
        """The input port ``disturbance`` (optional: zero when unconnected)."""
        return self._w_port

    def get_output_port_x(self) -> OutputPort:
        """The state output port ``x``."""
        return self._x_port

    def get_output_port_events(self) -> OutputPort:
        """The event-count output port ``events``."""
        return self._events_port

    def SetState(self, context: Context, x: np.ndarray) -> None:
        """Set the absolute state of ``context`` (this System's own) and zero the counts.

        Parameters
        ----------
        context : Context
        x : ndarray
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (NUM_PLANT_STATES,):
            raise ShapeError(f"x must have shape ({NUM_PLANT_STATES},); got {x.shape}")
        context.SetDiscreteState(self._x_index, x)
        context.SetDiscreteState(self._events_index, np.zeros(len(EVENT_NAMES)))

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = context.get_discrete_state(self._x_index).get_value()
        counts = context.get_discrete_state(self._events_index).get_value()
        w = self._w_port.Eval(context) if self._w_port.HasValue(context) else None
        x_next, events = plant_step(self._params, x, self._u_port.Eval(context), w,
                                    self._body)
        discrete_state.set_value(self._x_index, x_next)
        discrete_state.set_value(self._events_index, counts + events)


def build_push_recovery(controller: System | PiecewiseAffineControlLaw,
                        params: BoxValkyrieParameters = BoxValkyrieParameters(),
                        meshcat: Meshcat | None = None, *,
                        body: BoxValkyrieParameters | None = None,
                        disturbance: System | None = None
                        ) -> tuple[ClosedLoop, BoxValkyriePlant, VectorLogSink,
                                   BoxValkyrieVisualizer | None]:
    """The :class:`BoxValkyriePlant` in closed loop with a controller of the PWA model.

    The controller acts on the PWA state, an affine function of the plant state
    (:func:`~.layout.state_map`), computed by an ``AffineSystem`` between the plant and the
    controller.

    Parameters
    ----------
    controller : System or PiecewiseAffineControlLaw
        A controller System with input port ``x`` (the 12 PWA states) and output port ``u``
        (the 8 limb velocities), such as a
        :class:`~pwaqr_drake.drake.systems.PiecewiseLinearController` or a
        :class:`~pwaqr_drake.drake.systems.MPCController`
        (:func:`~pwaqr_drake.drake.closed_loop.controller_ports`); or, for convenience, a
        control law, which is wrapped in a ``PiecewiseLinearController``.
    params : BoxValkyrieParameters
        The model's parameters: the controller's state map and the plant's initial state.
    meshcat : Meshcat, optional
    body : BoxValkyrieParameters, optional
        The plant's body (:class:`BoxValkyriePlant`); ``params`` when omitted.
    disturbance : System, optional
        A System whose output port 0 (size 2) feeds the plant's disturbance port, e.g. a
        :class:`~pwaqr_drake.drake.disturbance.DisturbanceSource`; none when omitted. Its
        input ports named ``x`` and ``u``, if any, are fed the PWA state and the controller's
        input (an :class:`~pwaqr_drake.drake.disturbance.AdversarialDisturbance`).

    Returns
    -------
    (ClosedLoop, BoxValkyriePlant, VectorLogSink, BoxValkyrieVisualizer or None)
        The loop, its plant, the logger of the plant state (one sample per step), and the
        visualizer on ``meshcat`` (None without one).

    Raises
    ------
    ModelError
        ``controller`` is neither a law nor a System with those ports.
    ShapeError
        Its ports do not have the sizes of the PWA model.
    """
    if isinstance(controller, PiecewiseAffineControlLaw):
        controller = PiecewiseLinearController(controller)
    T, t = state_map(params)
    builder = DiagramBuilder()
    plant = builder.AddSystem(BoxValkyriePlant(params, body))
    to_pwa = builder.AddSystem(AffineSystem(D=T, y0=t))
    builder.Connect(plant.get_output_port_x(), to_pwa.get_input_port())
    input_port = plant.get_input_port_u()
    if disturbance is not None:
        builder.AddSystem(disturbance)
        builder.Connect(disturbance.get_output_port(0), plant.get_disturbance_input_port())
        # An adversary of the plan reads the PWA state and the controller's input (routed
        # through a pass-through, which the loop's controller drives).
        if disturbance.HasInputPort("x"):
            builder.Connect(to_pwa.get_output_port(), disturbance.GetInputPort("x"))
        if disturbance.HasInputPort("u"):
            split = builder.AddSystem(PassThrough(NUM_INPUTS))
            builder.Connect(split.get_output_port(), plant.get_input_port_u())
            builder.Connect(split.get_output_port(), disturbance.GetInputPort("u"))
            input_port = split.get_input_port()
    plant_logger = LogVectorOutput(plant.get_output_port_x(), builder,
                                   publish_period=params.time_step)
    visualizer = None
    if meshcat is not None:
        visualizer = builder.AddSystem(BoxValkyrieVisualizer(meshcat, params))
        builder.Connect(plant.get_output_port_x(), visualizer.get_input_port_x())
    loop = build_closed_loop(plant, controller, params.time_step,
                             builder=builder, input_port=input_port,
                             state_port=to_pwa.get_output_port())
    return loop, plant, plant_logger, visualizer
