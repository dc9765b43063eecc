"""Meshcat scene and matplotlib stills of the box Valkyrie (figs. 6 and 7).

The scene is drawn in the x-z plane (Meshcat's y is the depth), seen along +y by a camera that
frames the floor and the two walls: the body box around the CoM, one limb segment from the CoM
to each limb's p2 with a sphere at p2 (p1 drawn as a smaller black sphere; the two coincide
out of contact), and one arrow per limb in contact along its force ``k (p1 - p2)``, its length
logarithmic in the force (:func:`force_arrow`), so that a 2500 N wall push stays inside the
walls and a 50 N touch still shows. :class:`BoxValkyrieVisualizer` is a System that sets the scene
up in its initialization event and draws every time step; :func:`save_pose_sequence` draws the
poses at fixed time stamps like fig. 6.
"""

from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from pydrake.geometry import Box, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.systems.framework import InputPort, LeafSystem

from pwaqr_drake.drake.meshcat import (add_arrow, add_segment, draw_arrow, draw_segment,
                                       frame_xz_view)
from pwaqr_drake.errors import OptionError
from pwaqr_drake.validation import as_array, integer

from .layout import (LIMBS, NUM_PLANT_STATES, PLANT_COM, BoxValkyrieParameters, PlantState,
                     layout_name, limb_points)

#: Body box (width, height) around the CoM, and the limb sphere radius (m).
BODY_SIZE = (0.3, 0.5)
LIMB_RADIUS = 0.03
#: Radius of a limb segment (m).
SEGMENT_RADIUS = 0.015
#: A force arrow is ``FORCE_DECADE * log10(1 + |F| / FORCE_REFERENCE)`` long: metres per
#: decade of force, and the force (N) below which the length is nearly linear.
FORCE_DECADE, FORCE_REFERENCE = 0.15, 50.0
#: Shaft radius and head length of a force arrow (m).
ARROW_RADIUS, ARROW_HEAD = 0.012, 0.06
_FLOOR_Z = 0.0
# The body is red and the limbs blue (segments and p2 spheres), colours found nowhere else in
# the scene, so a screenshot can be searched for the robot.
_BODY = Rgba(0.85, 0.1, 0.1, 1.0)
_LIMB = Rgba(0.1, 0.2, 0.9, 1.0)
_P1 = Rgba(0.1, 0.1, 0.1, 1.0)
_SURFACE = Rgba(0.6, 0.6, 0.6, 1.0)
_FORCE = Rgba(0.1, 0.7, 0.1, 1.0)
# Depth (Meshcat y) of each part; the camera looks along +y, so smaller is in front. The
# segments run inside the body box (depth 0.2, centred at 0) and show outside it.
_SEGMENT_Y, _P2_Y, _P1_Y, _FORCE_Y = 0.0, -0.05, -0.1, -0.12


def force_arrow(force: np.ndarray) -> np.ndarray:
    """The arrow drawn for the contact force ``force`` (N, any length of vector): along it,
    ``FORCE_DECADE * log10(1 + |force| / FORCE_REFERENCE)`` metres long (zero for no force).

    Parameters
    ----------
    force : ndarray
    """
    force = np.asarray(force, dtype=float)
    magnitude = float(np.linalg.norm(force))
    if magnitude == 0:
        return np.zeros_like(force)
    return force / magnitude * FORCE_DECADE * np.log10(1.0 + magnitude / FORCE_REFERENCE)


def force_of_arrow(length: float) -> float:
    """The force (N) whose arrow is ``length`` metres long (the inverse of
    :func:`force_arrow`, for the legends).

    Parameters
    ----------
    length : float
    """
    return FORCE_REFERENCE * (10.0 ** (length / FORCE_DECADE) - 1.0)


def force_scale_text() -> str:
    """The arrows' scale in words, e.g. ``"log length: 5 cm = 58 N, 10 cm = 182 N, ..."``."""
    marks = ", ".join(f"{cm} cm = {force_of_arrow(cm / 100):.0f} N" for cm in (5, 10, 20))
    return f"contact force on the body (log length: {marks})"


def _xz(x, z, y=0.0):
    return np.array([x, y, z])


def add_static_scene(meshcat: Meshcat, params: BoxValkyrieParameters) -> None:
    """Floor and walls (the box the robot stands in), and a camera that frames them.

    Parameters
    ----------
    meshcat : Meshcat
    params : BoxValkyrieParameters
    """
    height = params.com_height + 0.8
    meshcat.SetObject("/box_valkyrie/floor", Box(2 * params.wall_x + 0.2, 0.4, 0.02), _SURFACE)
    meshcat.SetTransform("/box_valkyrie/floor", RigidTransform(_xz(0.0, _FLOOR_Z - 0.01)))
    for side, name in ((-1.0, "left_wall"), (1.0, "right_wall")):
        meshcat.SetObject(f"/box_valkyrie/{name}", Box(0.02, 0.4, height), _SURFACE)
        meshcat.SetTransform(f"/box_valkyrie/{name}", RigidTransform(
            _xz(side * (params.wall_x + 0.01), 0.5 * height)))
    margin = 0.15
    frame_xz_view(meshcat, -params.wall_x - margin, params.wall_x + margin,
                  _FLOOR_Z - margin, height + margin)


class BoxValkyrieVisualizer(LeafSystem):
    """Draws the plant state on Meshcat at every time step (stamped with the time, so that
    a recording replays it).

    The scene (walls, camera, body, limb segments and points, force arrows) is created in the
    initialization event, so building a Diagram draws nothing until a Simulator initializes
    it.

    Parameters
    ----------
    meshcat : Meshcat
    params : BoxValkyrieParameters, default BoxValkyrieParameters()

    Ports
    -----
    input ``x`` (20)
        The :class:`~.plant.BoxValkyriePlant` state.
    """

    def __init__(self, meshcat: Meshcat,
                 params: BoxValkyrieParameters = BoxValkyrieParameters()) -> None:
        LeafSystem.__init__(self)
        self._meshcat, self._params = meshcat, params
        self._x_port = self.DeclareVectorInputPort(name="x", size=NUM_PLANT_STATES)
        self.DeclareInitializationPublishEvent(publish=self._initialize)
        self.DeclarePeriodicPublishEvent(period_sec=params.time_step, offset_sec=0.0,
                                         publish=self._publish)

    def get_input_port_x(self) -> InputPort:
        """The input port ``x``."""
        return self._x_port

    def add_scene(self) -> None:
        """Create the scene's objects on Meshcat (done by the initialization event)."""
        meshcat = self._meshcat
        add_static_scene(meshcat, self._params)
        meshcat.SetObject("/box_valkyrie/body", Box(BODY_SIZE[0], 0.2, BODY_SIZE[1]), _BODY)
        for limb in LIMBS:
            add_segment(meshcat, f"/box_valkyrie/{limb}/segment", SEGMENT_RADIUS, _LIMB)
            meshcat.SetObject(f"/box_valkyrie/{limb}/p2", Sphere(LIMB_RADIUS), _LIMB)
            meshcat.SetObject(f"/box_valkyrie/{limb}/p1", Sphere(0.6 * LIMB_RADIUS), _P1)
            add_arrow(meshcat, f"/box_valkyrie/{limb}/force", ARROW_RADIUS, ARROW_HEAD, _FORCE)

    def draw(self, x: np.ndarray, time: float | None = None) -> None:
        """Set every transform for the plant state ``x`` (at recording ``time``).

        Parameters
        ----------
        x : ndarray
        time : float, optional
        """
        meshcat, k = self._meshcat, self._params.stiffness
        stamp = {} if time is None else {"time_in_recording": time}
        state = PlantState(x)
        meshcat.SetTransform("/box_valkyrie/body", RigidTransform(_xz(state.com_x, state.com_z)),
                             **stamp)
        for limb, (p1, p2) in zip(LIMBS, limb_points(x)):
            draw_segment(meshcat, f"/box_valkyrie/{limb}/segment",
                         _xz(state.com_x, state.com_z, _SEGMENT_Y), _xz(*p2, _SEGMENT_Y), time)
            meshcat.SetTransform(f"/box_valkyrie/{limb}/p2", RigidTransform(_xz(*p2, _P2_Y)),
                                 **stamp)
            meshcat.SetTransform(f"/box_valkyrie/{limb}/p1", RigidTransform(_xz(*p1, _P1_Y)),
                                 **stamp)
            # The force on the body, drawn from p1 (zero, hence hidden, out of contact).
            draw_arrow(meshcat, f"/box_valkyrie/{limb}/force", _xz(*p1, _FORCE_Y),
                       force_arrow(k * _xz(*(p1 - p2))), ARROW_HEAD, time)

    def _initialize(self, context):
        self.add_scene()
        self._publish(context)

    def _publish(self, context):
        self.draw(self._x_port.Eval(context), context.get_time())


def describe_push(x0: np.ndarray) -> str:
    """The push of a run from its initial plant state ``x0`` (the CoM velocity right after
    the push) in words: speed and direction, e.g. ``"0.60 m/s to the right"``.

    Parameters
    ----------
    x0 : ndarray

    Raises
    ------
    ShapeError, ModelError
        ``x0`` is not a finite plant state (20,).
    """
    state = PlantState(as_array(x0, (NUM_PLANT_STATES,), "initial plant state x0"))
    vx, vz = float(state.com_vx), float(state.com_vz)
    speed = float(np.hypot(vx, vz))
    if speed == 0:
        return "no push"
    if vz == 0:
        return f"{speed:.2f} m/s to the {'right' if vx > 0 else 'left'}"
    return f"{speed:.2f} m/s at {np.degrees(np.arctan2(vz, vx)):.0f} deg from +x"


def describe_floor(params: BoxValkyrieParameters) -> str:
    """The layout in words: its name in ``LAYOUTS`` and the foot friction, e.g.
    ``"slippery floor (foot friction 0.2)"``.

    Parameters
    ----------
    params : BoxValkyrieParameters
    """
    return f"{layout_name(params)} floor (foot friction {params.foot_friction:g})"


def contact_events(states: np.ndarray, time_step: float) -> list[float]:
    """The times (s) at which a limb touches or leaves a surface in the plant states
    ``states`` (T, 20), one every ``time_step``: where the set of limbs in contact (``p1 !=
    p2``, a spring force) changes.

    Parameters
    ----------
    states : ndarray, shape (T, 20)
    time_step : float
    """
    touching = [tuple(bool(np.linalg.norm(p1 - p2) > 1e-9) for p1, p2 in limb_points(x))
                for x in states]
    return [k * time_step for k in range(1, len(touching)) if touching[k] != touching[k - 1]]


def pose_sequence_figure(params: BoxValkyrieParameters, states: np.ndarray,
                         stamps: Sequence[int] = (0, 5, 10, 15, 20, 25),
                         controller: str | None = None) -> Figure:
    """The poses of the plant states ``states`` (T, 20) at the given steps side by side
    (fig. 6), above a strip of the CoM's motion against time, as a matplotlib Figure.

    The motion of a recovered push is a few centimetres, too small to tell one pose from the
    next at the scale of the walls: each panel marks the CoM's starting x (dashed) and names
    its displacement, and the strip below draws the CoM's displacement (cm) over the whole
    run with the panels' times marked. The title names the push (read from ``states[0]``,
    the state right after it) and the ``controller`` when given; the legend below gives the
    force arrows' logarithmic scale (:func:`force_arrow`). A stamp past the last state shows
    the last state.

    Parameters
    ----------
    params : BoxValkyrieParameters
    states : ndarray
    stamps : Sequence[int], default (0, 5, 10, 15, 20, 25)
    controller : str, optional

    Raises
    ------
    ShapeError, ModelError
        ``states`` is not a finite (T, 20) array with T >= 1.
    OptionError
        A stamp is not an integer >= 0, there is none, or ``controller`` is not a string.
    """
    states = as_array(states, (max(len(states), 1), NUM_PLANT_STATES), "plant states")
    stamps = [integer(step, "pose stamp", minimum=0) for step in stamps]
    if not stamps:
        raise OptionError("stamps must name at least one step; got none")
    if controller is not None and not isinstance(controller, str):
        raise OptionError(f"controller must be a name (str) or None; got {controller!r}")
    fig = plt.figure(figsize=(2.2 * len(stamps), 6.4), layout="constrained")
    grid = fig.add_gridspec(2, len(stamps), height_ratios=(3.9, 1.4))
    axes = [fig.add_subplot(grid[0, 0])]
    axes += [fig.add_subplot(grid[0, i], sharey=axes[0]) for i in range(1, len(stamps))]
    start = states[0, PLANT_COM]
    for ax, step in zip(axes, stamps):
        x = states[min(step, len(states) - 1)]
        com = x[PLANT_COM]
        ax.axhline(_FLOOR_Z, color="0.5")
        for side in (-1, 1):
            ax.axvline(side * params.wall_x, color="0.5")
        ax.axvline(start[0], color="tab:red", ls="--", lw=0.8)
        ax.add_patch(plt.Rectangle((com[0] - BODY_SIZE[0] / 2, com[1] - BODY_SIZE[1] / 2),
                                   *BODY_SIZE, color="tab:red", alpha=0.6))
        for p1, p2 in limb_points(x):
            ax.plot(*zip(com, p2), color="tab:blue", lw=1)
            ax.plot(*p2, "o", color="tab:blue")
            ax.plot(*p1, ".", color="k")
            arrow = force_arrow(params.stiffness * (p1 - p2))
            if np.linalg.norm(arrow) > 0:
                # The head is part of the length, so that the arrow is to scale.
                ax.arrow(*p1, *arrow, color="tab:green", width=0.005,
                         length_includes_head=True)
        # Rounded first, + 0.0: a displacement of -0.04 cm reads "+0.0", not "-0.0".
        shift = round(100 * (com[0] - start[0]), 1) + 0.0
        ax.set_title(f"t = {step * params.time_step:.2f} s (step {step})\nCoM {shift:+.1f} cm",
                     fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(-params.wall_x - 0.1, params.wall_x + 0.1)
        ax.set_ylim(-0.1, params.com_height + 0.6)
        ax.set_xlabel("x (m)")
    for ax in axes[1:]:
        ax.tick_params(labelleft=False)
    axes[0].set_ylabel("z (m)")
    strip = fig.add_subplot(grid[1, :])
    times = params.time_step * np.arange(len(states))
    strip.plot(times, 100 * (states[:, PLANT_COM[0]] - start[0]), color="tab:red",
               label="CoM x")
    strip.plot(times, 100 * (states[:, PLANT_COM[1]] - start[1]), color="tab:red", ls=":",
               label="CoM z")
    for step in stamps:
        strip.axvline(step * params.time_step, color="0.6", lw=0.8)
    strip.axhline(0.0, color="0.8", lw=0.6)
    # Up to a little after the last panel: the motion of interest is there.
    shown = 1.15 * params.time_step * max(max(stamps), 1)
    strip.set(xlabel="t (s); grey lines: the times of the panels above",
              ylabel="CoM from start (cm)", xlim=(-0.02 * shown, shown))
    strip.legend(loc="upper right", fontsize=8)
    handles = [plt.Rectangle((0, 0), 1, 1, color="tab:red", alpha=0.6),
               Line2D([], [], color="tab:red", ls="--", lw=0.8),
               Line2D([], [], color="tab:blue", marker="o", lw=1),
               Line2D([], [], color="k", marker=".", lw=0),
               Line2D([], [], color="tab:green", lw=2), Line2D([], [], color="0.5")]
    labels = ["body", "CoM at the start", "limb (to p2)", "p1 (on the surface)",
              force_scale_text(), "floor and walls"]
    # Below the panels, outside them: the constrained layout makes room for it.
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8,
               frameon=False)
    by = "" if controller is None else f", controller {controller}"
    fig.suptitle(f"Box Valkyrie: push {describe_push(states[0])}{by}")
    return fig


def save_pose_sequence(params: BoxValkyrieParameters, states: np.ndarray, path: str | Path,
                       stamps: Sequence[int] = (0, 5, 10, 15, 20, 25),
                       controller: str | None = None) -> str | Path:
    """Save :func:`pose_sequence_figure` as a PNG at ``path``; returns ``path``.

    Parameters
    ----------
    params : BoxValkyrieParameters
    states : ndarray
    path : str or Path
    stamps : Sequence[int], default (0, 5, 10, 15, 20, 25)
    controller : str, optional
    """
    fig = pose_sequence_figure(params, states, stamps, controller)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
