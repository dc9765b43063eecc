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


def record_meshcat_html(law: PiecewiseAffineControlLaw, x0: np.ndarray, path: str | Path,
                        duration: float = 5.0, meshcat: Meshcat | None = None) -> Path:
    """Simulate the nonlinear closed loop from ``x0`` in Meshcat, on its rail seen from the
    side (:func:`~.meshcat.add_track_scene`), and save it as HTML.

    Parameters
    ----------
    law : PiecewiseAffineControlLaw
    x0 : array_like, shape (4,)
        Initial plant state (``theta = pi`` upright).
    path : str or Path
        The standalone HTML file to write (:func:`~pwaqr_drake.drake.meshcat.record_to_html`).
    duration : float
        Simulated seconds.
    meshcat : Meshcat, optional
        A new one (a local server) when omitted.
    """
    meshcat = Meshcat() if meshcat is None else meshcat
    add_track_scene(meshcat)
    closed_loop = build_nonlinear_closed_loop(law, meshcat=meshcat)
    simulator = Simulator(closed_loop.diagram)
    closed_loop.set_initial_state(simulator.get_mutable_context(), x0)

    def run():
        simulator.Initialize()
        simulator.AdvanceTo(duration)

    return record_to_html(meshcat, run, path)
