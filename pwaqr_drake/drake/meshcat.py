"""Meshcat helpers: recordings as standalone HTML, a camera that frames a planar scene, and
segments and arrows that follow a state.

Meshcat keeps a recording as a ``MeshcatAnimation`` of the transforms and properties set while
recording. ``PublishRecording`` sends it to the viewer and ``StaticHtml`` serializes the whole
scene, the animation included, into one self-contained HTML page (the viewer inlined), which
plays offline in a browser.

A recording holds transforms and properties only, not geometry: a shape that moves with the
state is created once with unit size and then posed and scaled every frame. A segment is a
unit cylinder along its z axis (:func:`segment_pose`); an arrow is a shaft cylinder and a
cone head (:func:`add_arrow`, :func:`draw_arrow`).

A recording can carry a caption (what runs) above a clock that reads the simulated time as
the recording plays (:func:`record_to_html`), and play the moments around contact events in
slow motion (:class:`SlowMotion`: the frames keep their simulated time on the clock, their
time in the recording is stretched).

In a notebook, :func:`offline_meshcat` and :func:`inline_html` show a recording inline, with
no server to connect to and no file left behind.
"""

import html
import json
import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from pydrake.geometry import Cylinder, Meshcat, MeshcatCone, Rgba
from pydrake.math import RigidTransform, RotationMatrix

from ..errors import OptionError
from ..validation import as_array, integer, real

#: The vertical field of view (degrees) of :func:`frame_xz_view`'s camera: narrow, so that
#: the perspective barely distorts a planar scene.
VIEW_FOV = 20.0


class SlowMotion:
    """The recording's clock: simulated seconds within ``window`` of an event play
    ``factor`` times slower, the others at normal speed.

    Parameters
    ----------
    events : sequence of float
        Simulated times (s) of the events (e.g. a hand touching a wall).
    factor : float
        The slowdown near an event (>= 1).
    window : float
        Seconds either side of an event that are slowed (> 0).
    """

    def __init__(self, events: Sequence[float] = (), factor: float = 4.0,
                 window: float = 0.15) -> None:
        self.factor = real(factor, "factor", lower=1.0)
        self.window = real(window, "window", lower=0.0, strict=True)
        # The slowed intervals, merged where they overlap.
        spans = []
        for t in sorted(real(e, "event time") for e in events):
            low, high = max(t - self.window, 0.0), t + self.window
            if spans and low <= spans[-1][1]:
                spans[-1][1] = high
            else:
                spans.append([low, high])
        self.spans = [tuple(span) for span in spans]

    def __call__(self, t: float) -> float:
        """The recording time (s) of the simulated time ``t`` (>= 0).

        Parameters
        ----------
        t : float
            Simulated time (s).
        """
        extra = sum(max(0.0, min(t, high) - low) for low, high in self.spans)
        return t + (self.factor - 1.0) * extra

    def knots(self) -> list[list[float]]:
        """``[recording time, simulated time, slowed]`` at each end of a slowed interval
        (the clock of the caption interpolates between them)."""
        points = [[0.0, 0.0, 0]]
        for low, high in self.spans:
            points += [[self(low), low, 1], [self(high), high, 0]]
        return points


def caption_html(caption: str, clock: SlowMotion | None = None) -> str:
    """A caption in the top-left corner of a standalone Meshcat page, with a line below it
    that shows the simulated time while the recording plays (and "slow motion" where
    ``clock`` slows it), read from the viewer's animation time.

    Parameters
    ----------
    caption : str
        The caption text (HTML-escaped here).
    clock : SlowMotion, optional
        The recording's clock; None: no slow motion.
    """
    knots = (clock or SlowMotion()).knots()
    factor = 1.0 if clock is None else clock.factor
    return f"""
<div id="pwaqr-caption" style="position: fixed; left: 10px; top: 10px; z-index: 10;
     font: 15px sans-serif; color: #111; background: rgba(255, 255, 255, 0.85);
     padding: 4px 8px; max-width: 65%; pointer-events: none">{html.escape(caption)}<br>
<span id="pwaqr-clock">t = 0.00 s</span></div>
<script>
(function () {{
  var knots = {json.dumps(knots)}, factor = {factor};
  var clock = document.getElementById("pwaqr-clock");
  function simulated(tau) {{  // the inverse of the recording's clock
    var k = knots.length - 1;
    while (k > 0 && knots[k][0] > tau) k--;
    var rate = knots[k][2] ? factor : 1.0;
    return [knots[k][1] + (tau - knots[k][0]) / rate, knots[k][2]];
  }}
  function tick() {{
    if (typeof viewer !== "undefined" && viewer.animator) {{
      var t = simulated(viewer.animator.time);
      clock.textContent = "t = " + t[0].toFixed(2) + " s" +
          (t[1] ? "  (slow motion, " + factor + "x slower: contact)" : "");
    }}
    requestAnimationFrame(tick);
  }}
  tick();
}})();
</script>
"""


def record_to_html(meshcat: Meshcat, run: Callable[[], object], path: str | Path,
                   frames_per_second: float = 64.0, caption: str | None = None,
                   clock: SlowMotion | None = None) -> Path:
    """Record what ``run()`` draws on ``meshcat`` and write the recording as standalone HTML.

    Parameters
    ----------
    meshcat : pydrake.geometry.Meshcat
    run : callable
        Draws the scene with time stamps, e.g. advances a Simulator of a Diagram that holds a
        ``MeshcatVisualizer`` of ``meshcat`` (the visualizer stamps its frames with the
        simulation time while ``meshcat`` records).
    path : str or Path
        The HTML file to write; missing parent directories are created.
    frames_per_second : float
        Frame rate of the recording.
    caption : str, optional
        What the recording shows (e.g. the push, the controller, the floor), written in
        the page's corner above the simulated time (:func:`caption_html`).
    clock : SlowMotion, optional
        The clock ``run`` stamped its frames with, so that the caption's time reads the
        simulated seconds.

    Returns
    -------
    Path
        ``path``.
    """
    meshcat.DeleteRecording()
    meshcat.StartRecording(frames_per_second=frames_per_second,
                           set_visualizations_while_recording=False)
    run()
    meshcat.StopRecording()
    meshcat.PublishRecording()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    page = meshcat.StaticHtml()
    if caption is not None:
        page = page.replace("</body>", caption_html(caption, clock) + "</body>", 1)
    path.write_text(page, encoding="utf-8")
    return path


def offline_meshcat() -> Meshcat:
    """A Meshcat whose recordings are shown offline (:func:`record_to_html`,
    :func:`inline_html`): Drake's "listening for connections at http://localhost:..." line is
    not logged, since that live viewer is not what the reader is meant to open."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        return Meshcat()
    finally:
        logger.setLevel(level)


def inline_html(page: str, height: int = 420) -> str:
    """HTML that shows the standalone page ``page`` (e.g. ``Meshcat.StaticHtml()`` or a file
    of :func:`record_to_html`) inline, for ``IPython.display.HTML``: the page is the iframe's
    ``srcdoc``, so it needs no server and no file; the iframe sits in a ``div`` (IPython warns
    about a bare iframe, meant for a URL).

    Parameters
    ----------
    page : str
    height : int, default 420
    """
    if not isinstance(page, str):
        raise OptionError(f"page must be the HTML text (str); got {type(page).__name__}")
    height = integer(height, "height", minimum=1)
    return (f'<div><iframe srcdoc="{html.escape(page, quote=True)}" width="100%" '
            f'height="{height}" style="border: none"></iframe></div>')


def frame_xz_view(meshcat: Meshcat, xmin: float, xmax: float, zmin: float, zmax: float,
                  min_aspect: float = 4.0 / 3.0) -> None:
    """Point Meshcat's camera along +y at the rectangle ``[xmin, xmax] x [zmin, zmax]`` of the
    x-z plane, centred in the view, and hide the background, grid and axes.

    Meshcat's 2-D mode (``Set2dRenderMode``) is an orthographic camera whose left edge stays
    put when the viewer's window is resized, so in a window wider than the box the scene sits
    on the left. A perspective camera keeps its target in the centre for any window; with a
    narrow field of view (:data:`VIEW_FOV`) it looks nearly orthographic.

    Parameters
    ----------
    meshcat : pydrake.geometry.Meshcat
    xmin, xmax, zmin, zmax : float
        The rectangle to show (m).
    min_aspect : float
        The narrowest window (width / height) in which the whole width still shows.

    Raises
    ------
    OptionError
        A bound is not a finite number, ``xmax <= xmin``, ``zmax <= zmin`` or
        ``min_aspect <= 0``.
    """
    xmin, zmin = real(xmin, "xmin"), real(zmin, "zmin")
    xmax = real(xmax, "xmax", lower=xmin, strict=True)
    zmax = real(zmax, "zmax", lower=zmin, strict=True)
    min_aspect = real(min_aspect, "min_aspect", lower=0.0, strict=True)
    height = max(zmax - zmin, (xmax - xmin) / min_aspect)
    distance = 0.5 * height / np.tan(np.radians(0.5 * VIEW_FOV))
    centre = np.array([0.5 * (xmin + xmax), 0.0, 0.5 * (zmin + zmax)])
    meshcat.SetCamera(Meshcat.PerspectiveCamera(fov=VIEW_FOV, near=0.1 * distance,
                                                far=10.0 * distance))
    meshcat.SetCameraPose(centre - [0.0, distance, 0.0], centre)
    for path in ("/Background", "/Grid", "/Axes"):
        meshcat.SetProperty(path, "visible", False)


def segment_pose(start: np.ndarray, end: np.ndarray) -> tuple[RigidTransform, float]:
    """The pose and length that turn a unit cylinder along z, centred at its origin, into the
    segment from ``start`` to ``end`` (3-vectors): its z axis along the segment, its origin at
    the midpoint. A zero-length segment gets the identity rotation.

    Parameters
    ----------
    start, end : ndarray

    Raises
    ------
    ShapeError, ModelError
        ``start`` or ``end`` is not a finite 3-vector.
    """
    start, end = as_array(start, (3,), "segment start"), as_array(end, (3,), "segment end")
    length = float(np.linalg.norm(end - start))
    rotation = (RotationMatrix.MakeFromOneVector((end - start) / length, 2) if length > 0
                else RotationMatrix())
    return RigidTransform(rotation, 0.5 * (start + end)), length


def _stamp(time):
    # The keyword that puts a frame in Meshcat's recording at ``time`` (none: set now).
    return {} if time is None else {"time_in_recording": real(time, "time", lower=0.0)}


def add_segment(meshcat: Meshcat, path: str, radius: float, rgba: Rgba) -> None:
    """A unit-length cylinder of ``radius`` (> 0) at ``path`` for :func:`draw_segment` to
    pose.

    Parameters
    ----------
    meshcat : Meshcat
    path : str
    radius : float
    rgba : Rgba
    """
    meshcat.SetObject(path, Cylinder(real(radius, "radius", lower=0.0, strict=True), 1.0), rgba)


def draw_segment(meshcat: Meshcat, path: str, start: np.ndarray, end: np.ndarray,
                 time: float | None = None) -> None:
    """Pose the unit cylinder of :func:`add_segment` from ``start`` to ``end`` (at recording
    ``time`` >= 0).

    Parameters
    ----------
    meshcat : Meshcat
    path : str
    start, end : ndarray
    time : float, optional
    """
    stamp = _stamp(time)
    pose, length = segment_pose(start, end)
    meshcat.SetTransform(path, pose, **stamp)
    # A zero scale makes a singular matrix in three.js; a micrometre stands for zero.
    meshcat.SetProperty(path, "scale", [1.0, 1.0, max(length, 1e-6)], **stamp)


def add_arrow(meshcat: Meshcat, path: str, radius: float, head_length: float,
              rgba: Rgba) -> None:
    """An arrow at ``path`` (a shaft and a cone head of ``head_length`` and twice the shaft's
    ``radius``, both > 0) for :func:`draw_arrow` to pose.

    Parameters
    ----------
    meshcat : Meshcat
    path : str
    radius, head_length : float
    rgba : Rgba
    """
    add_segment(meshcat, f"{path}/shaft", radius, rgba)
    head_length = real(head_length, "head_length", lower=0.0, strict=True)
    meshcat.SetObject(f"{path}/head", MeshcatCone(head_length, 2 * radius, 2 * radius), rgba)


def draw_arrow(meshcat: Meshcat, path: str, start: np.ndarray, vector: np.ndarray,
               head_length: float, time: float | None = None) -> None:
    """Pose the arrow of :func:`add_arrow` from ``start`` along ``vector`` (3-vectors; the
    arrow's length is ``|vector|``), at recording ``time``; a zero vector hides it.

    ``head_length`` is the one given to :func:`add_arrow`: an arrow shorter than twice it
    gets a head scaled down to half its length.

    Parameters
    ----------
    meshcat : Meshcat
    path : str
    start, vector : ndarray
    head_length : float
    time : float, optional
    """
    stamp = _stamp(time)
    start, vector = as_array(start, (3,), "arrow start"), as_array(vector, (3,), "arrow vector")
    head_length = real(head_length, "head_length", lower=0.0, strict=True)
    length = float(np.linalg.norm(vector))
    meshcat.SetProperty(path, "visible", length > 0, **stamp)
    if length == 0:
        return
    direction = vector / length
    head = min(head_length, 0.5 * length)
    tip = start + vector
    draw_segment(meshcat, f"{path}/shaft", start, tip - head * direction, time)
    # The cone's point is at its origin and it opens along +z: point +z back along the arrow.
    meshcat.SetTransform(f"{path}/head", RigidTransform(
        RotationMatrix.MakeFromOneVector(-direction, 2), tip), **stamp)
    meshcat.SetProperty(f"{path}/head", "scale", [head / head_length] * 3, **stamp)
