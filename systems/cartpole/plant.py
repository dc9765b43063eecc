"""Drake's nonlinear cart-pole (``cart_pole.sdf``) and its closed loop with a PWA law.

The state is ``[x, theta, xdot, thetadot]`` with ``theta = pi`` upright; the input is the
horizontal force on the cart. The continuous ``MultibodyPlant`` runs under a PWA control law
through a zero-order hold (:func:`build_nonlinear_closed_loop`), optionally drawn by Drake's
``MeshcatVisualizer`` and recorded to HTML (:func:`record_meshcat_html`) on the rail of
:mod:`.meshcat`.
"""

from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, SceneGraph
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from pwaqr_drake.drake.closed_loop import ClosedLoop, build_closed_loop
from pwaqr_drake.drake.meshcat import record_to_html
from pwaqr_drake.drake.systems import OperatingPoint, PiecewiseLinearController
from pwaqr_drake.model.control import PiecewiseAffineControlLaw

from .meshcat import add_track_scene

#: Drake's bundled cart-pole, with exactly the parameters of Table I.
SDF_URL = "package://drake/examples/multibody/cart_pole/cart_pole.sdf"
#: The zero-order-hold period of the paper (Table I).
TIME_STEP = 0.05

#: The upright equilibrium (state, input).
UPRIGHT_STATE = np.array([0.0, np.pi, 0.0, 0.0])
UPRIGHT_INPUT = np.zeros(1)

#: A pole beyond this angle from the upright has fallen (a simulation may stop there).
FALLEN_ANGLE = np.pi / 2


def make_plant() -> MultibodyPlant:
    """Drake's continuous-time cart-pole ``MultibodyPlant`` (finalized), from the bundled SDF."""
    plant = MultibodyPlant(time_step=0.0)
    Parser(plant).AddModelsFromUrl(SDF_URL)
    plant.Finalize()
    return plant


def add_plant(builder: DiagramBuilder) -> tuple[MultibodyPlant, SceneGraph]:
    """Add the continuous cart-pole ``MultibodyPlant`` and its ``SceneGraph`` to ``builder``;
    returns both.

    Parameters
    ----------
    builder : DiagramBuilder
    """
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    Parser(plant).AddModelsFromUrl(SDF_URL)
    plant.Finalize()
    return plant, scene_graph


def upright_operating_point() -> OperatingPoint:
    """The upright equilibrium as an :class:`~pwaqr_drake.drake.systems.OperatingPoint`."""
    return OperatingPoint(UPRIGHT_STATE, UPRIGHT_INPUT)


def build_nonlinear_closed_loop(law: PiecewiseAffineControlLaw,
                                time_step: float = TIME_STEP,
                                input_limits: tuple[object, object] | None = None,
                                meshcat: Meshcat | None = None) -> ClosedLoop:
    """Drake's continuous cart-pole driven by ``u = u* + K_i (x - x*)`` through a ZOH.

    Parameters
    ----------
    law : PiecewiseAffineControlLaw
        A law on a PWA model in deviations from :data:`UPRIGHT_STATE`, :data:`UPRIGHT_INPUT`.
    time_step : float
        Zero-order-hold period.
    input_limits : (lower, upper), optional
        Force saturation (see :class:`~pwaqr_drake.drake.systems.PiecewiseLinearController`).
    meshcat : Meshcat, optional
        Add a ``MeshcatVisualizer`` on it.
    """
    builder = DiagramBuilder()
    plant, scene_graph = add_plant(builder)
    controller = PiecewiseLinearController(law, upright_operating_point(), input_limits)
    return build_closed_loop(plant, controller, time_step, builder=builder,
                             scene_graph=scene_graph, meshcat=meshcat)


def has_fallen(x: np.ndarray) -> bool:
    """True when the pole is more than :data:`FALLEN_ANGLE` from the upright.

    Parameters
    ----------
    x : ndarray
    """
    return abs(x[1] - UPRIGHT_STATE[1]) > FALLEN_ANGLE


#: A run has settled once every later state is within this of the upright (m, rad, m/s,
#: rad/s); the recording runs until then and :data:`SETTLED_HOLD` seconds more.
SETTLE_TOLERANCE = 0.01
SETTLED_HOLD = 1.0


def settling_time(law: PiecewiseAffineControlLaw, x0: np.ndarray, max_duration: float,
                  tolerance: float = SETTLE_TOLERANCE) -> float | None:
    """The first time (s) after which the nonlinear closed loop from ``x0`` stays within
    ``tolerance`` of the upright until ``max_duration``; None if it has not by then.

    Parameters
    ----------
    law : PiecewiseAffineControlLaw
    x0 : ndarray
        The initial plant state ``[x, theta, xdot, thetadot]``.
    max_duration : float
        Seconds simulated.
    tolerance : float, default SETTLE_TOLERANCE
        On the largest ``|x - x*|`` entry.
    """
    steps = int(np.ceil(max_duration / TIME_STEP))
    states = build_nonlinear_closed_loop(law).simulate(x0, steps).states
    away = np.flatnonzero(np.abs(states - UPRIGHT_STATE).max(axis=1) > tolerance)
    if len(away) and away[-1] == len(states) - 1:
        return None
    return 0.0 if not len(away) else float((away[-1] + 1) * TIME_STEP)


def record_meshcat_html(law: PiecewiseAffineControlLaw, x0: np.ndarray, path: str | Path,
                        duration: float | None = None, meshcat: Meshcat | None = None,
                        name: str = "PL law", max_duration: float = 60.0) -> Path:
    """Simulate the nonlinear closed loop from ``x0`` in Meshcat, on its rail seen from the
    side (:func:`~.meshcat.add_track_scene`), and save it as HTML with a caption (the start,
    the controller ``name``, the simulated time).

    Parameters
    ----------
    law : PiecewiseAffineControlLaw
    x0 : array_like, shape (4,)
        Initial plant state (``theta = pi`` upright).
    path : str or Path
        The standalone HTML file to write (:func:`~pwaqr_drake.drake.meshcat.record_to_html`).
    duration : float, optional
        Simulated seconds; by default until the cart and pole have settled
        (:func:`settling_time`) and :data:`SETTLED_HOLD` more, at most ``max_duration``.
    meshcat : Meshcat, optional
        A new one (a local server) when omitted.
    name : str
        The controller, for the caption.
    max_duration : float
        The longest recording when ``duration`` is omitted (s).
    """
    x0 = np.asarray(x0, dtype=float)
    settled = None
    if duration is None:
        settled = settling_time(law, x0, max_duration)
        duration = max_duration if settled is None else min(settled + SETTLED_HOLD,
                                                            max_duration)
    meshcat = Meshcat() if meshcat is None else meshcat
    add_track_scene(meshcat)
    closed_loop = build_nonlinear_closed_loop(law, meshcat=meshcat)
    simulator = Simulator(closed_loop.diagram)
    closed_loop.set_initial_state(simulator.get_mutable_context(), x0)

    def run():
        simulator.Initialize()
        simulator.AdvanceTo(duration)

    offset = x0 - UPRIGHT_STATE
    end = ("" if settled is None else
           f"; settled (within {SETTLE_TOLERANCE:g} of upright) at {settled:.1f} s")
    caption = (f"cart-pole: cart {offset[0]:+.2f} m from the centre, pole {offset[1]:+.2f} rad "
               f"from upright; controller {name}{end}")
    return record_to_html(meshcat, run, path, caption=caption)
