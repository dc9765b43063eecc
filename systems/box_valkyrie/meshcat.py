"""Meshcat scene and matplotlib stills of the box Valkyrie (figs. 6 and 7).

The scene is drawn in the x-z plane (Meshcat's y is the depth): the body box around the CoM,
one sphere per limb point (p1 and p2 both shown; they coincide out of contact), the floor and
the two walls, and one cylinder per limb in contact along its force ``k (p1 - p2)``, scaled
to the force. :class:`BoxValkyrieVisualizer` is a System that sets the scene up in its
initialization event and draws every time step; :func:`save_pose_sequence` draws the poses
at fixed time stamps like fig. 6.
"""

import matplotlib.pyplot as plt
import numpy as np
from pydrake.geometry import Box, Cylinder, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from .layout import (LIMBS, NUM_PLANT_STATES, PLANT_COM, BoxValkyrieParameters, PlantState,
                     limb_points)

#: Body box (width, height) around the CoM, and the limb sphere radius (m).
BODY_SIZE = (0.3, 0.5)
LIMB_RADIUS = 0.03
#: Metres of arrow per newton of contact force.
FORCE_SCALE = 0.5e-3
_FLOOR_Z = 0.0
_BODY = Rgba(0.85, 0.2, 0.2, 1.0)
_LIMB = Rgba(0.2, 0.3, 0.9, 1.0)
_P1 = Rgba(0.1, 0.1, 0.1, 1.0)
_SURFACE = Rgba(0.6, 0.6, 0.6, 1.0)
_FORCE = Rgba(0.1, 0.7, 0.1, 1.0)


def _xz(x, z, y=0.0):
    return np.array([x, y, z])


def add_static_scene(meshcat, params: BoxValkyrieParameters) -> None:
    """Floor and walls (the box the robot stands in)."""
    height = params.com_height + 0.8
    meshcat.SetObject("/box_valkyrie/floor", Box(2 * params.wall_x + 0.2, 0.4, 0.02), _SURFACE)
    meshcat.SetTransform("/box_valkyrie/floor", RigidTransform(_xz(0.0, _FLOOR_Z - 0.01)))
    for side, name in ((-1.0, "left_wall"), (1.0, "right_wall")):
        meshcat.SetObject(f"/box_valkyrie/{name}", Box(0.02, 0.4, height), _SURFACE)
        meshcat.SetTransform(f"/box_valkyrie/{name}", RigidTransform(
            _xz(side * (params.wall_x + 0.01), 0.5 * height)))


class BoxValkyrieVisualizer(LeafSystem):
    """Draws the plant state on Meshcat at every time step (stamped with the time, so that
    a recording replays it).

    The scene (walls, body, limb points, force arrows) is created in the initialization
    event, so building a Diagram draws nothing until a Simulator initializes it.

    Ports
    -----
    input ``x`` (20)
        The :class:`~.plant.BoxValkyriePlant` state.
    """

    def __init__(self, meshcat, params: BoxValkyrieParameters = BoxValkyrieParameters()):
        LeafSystem.__init__(self)
        self._meshcat, self._params = meshcat, params
        self._x_port = self.DeclareVectorInputPort(name="x", size=NUM_PLANT_STATES)
        self.DeclareInitializationPublishEvent(publish=self._initialize)
        self.DeclarePeriodicPublishEvent(period_sec=params.time_step, offset_sec=0.0,
                                         publish=self._publish)

    def get_input_port_x(self):
        """The input port ``x``."""
        return self._x_port

    def add_scene(self) -> None:
        """Create the scene's objects on Meshcat (done by the initialization event)."""
        meshcat = self._meshcat
        add_static_scene(meshcat, self._params)
        meshcat.SetObject("/box_valkyrie/body", Box(BODY_SIZE[0], 0.2, BODY_SIZE[1]), _BODY)
        for limb in LIMBS:
            meshcat.SetObject(f"/box_valkyrie/{limb}/p2", Sphere(LIMB_RADIUS), _LIMB)
            meshcat.SetObject(f"/box_valkyrie/{limb}/p1", Sphere(0.6 * LIMB_RADIUS), _P1)
            # A unit-length cylinder along z, scaled to the force in draw().
            meshcat.SetObject(f"/box_valkyrie/{limb}/force", Cylinder(0.01, 1.0), _FORCE)

    def draw(self, x: np.ndarray, time: float | None = None) -> None:
        """Set every transform for the plant state ``x`` (at recording ``time``)."""
        meshcat, k = self._meshcat, self._params.stiffness
        stamp = {} if time is None else {"time_in_recording": time}
        state = PlantState(x)
        meshcat.SetTransform("/box_valkyrie/body", RigidTransform(_xz(state.com_x, state.com_z)),
                             **stamp)
        for limb, (p1, p2) in zip(LIMBS, limb_points(x)):
            meshcat.SetTransform(f"/box_valkyrie/{limb}/p2", RigidTransform(_xz(*p2, -0.05)),
                                 **stamp)
            meshcat.SetTransform(f"/box_valkyrie/{limb}/p1", RigidTransform(_xz(*p1, -0.1)),
                                 **stamp)
            force = k * (p1 - p2)
            length = FORCE_SCALE * np.linalg.norm(force)
            # The force arrow starts at p1 and points along the force on the body.
            # Out of contact the force is zero; any direction does for a zero-length arrow.
            direction = _xz(*force) / np.linalg.norm(force) if length > 0 else _xz(0.0, 1.0)
            rotation = RotationMatrix.MakeFromOneVector(direction, 2)
            pose = RigidTransform(rotation, _xz(*p1, -0.1) + 0.5 * length * direction)
            meshcat.SetTransform(f"/box_valkyrie/{limb}/force", pose, **stamp)
            meshcat.SetProperty(f"/box_valkyrie/{limb}/force", "scale",
                                [1.0, 1.0, max(length, 1e-6)], **stamp)

    def _initialize(self, context):
        self.add_scene()
        self._publish(context)

    def _publish(self, context):
        self.draw(self._x_port.Eval(context), context.get_time())


def save_pose_sequence(params: BoxValkyrieParameters, states: np.ndarray, path,
                       stamps=(0, 5, 10, 15, 20, 25)):
    """Draw the poses of the plant states ``states`` (T, 20) at the given steps side by side
    (fig. 6) and save a PNG at ``path``; returns ``path``."""
    fig, axes = plt.subplots(1, len(stamps), figsize=(2.2 * len(stamps), 3.2), sharey=True)
    for ax, step in zip(np.atleast_1d(axes), stamps):
        x = states[min(step, len(states) - 1)]
        com = x[PLANT_COM]
        ax.axhline(_FLOOR_Z, color="0.5")
        for side in (-1, 1):
            ax.axvline(side * params.wall_x, color="0.5")
        ax.add_patch(plt.Rectangle((com[0] - BODY_SIZE[0] / 2, com[1] - BODY_SIZE[1] / 2),
                                   *BODY_SIZE, color="tab:red", alpha=0.6))
        for p1, p2 in limb_points(x):
            ax.plot(*zip(com, p2), color="tab:blue", lw=1)
            ax.plot(*p2, "o", color="tab:blue")
            ax.plot(*p1, ".", color="k")
            force = FORCE_SCALE * params.stiffness * (p1 - p2)
            if np.linalg.norm(force) > 0:
                ax.arrow(*p1, *force, color="tab:green", width=0.005)
        ax.set_title(f"step {step}")
        ax.set_aspect("equal")
        ax.set_xlim(-params.wall_x - 0.1, params.wall_x + 0.1)
        ax.set_ylim(-0.1, params.com_height + 0.6)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
