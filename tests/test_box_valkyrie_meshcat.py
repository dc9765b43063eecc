"""The box Valkyrie Meshcat recording renders in a real browser (headless Chromium): the
robot in the middle of the view, its limbs drawn as segments.

The browser tests are skipped when ``chromium`` is not on PATH (CI: ``apt-get install -y
chromium``).
"""

import base64
import re

import numpy as np
import pytest
from browser_screenshot import CHROMIUM, screenshot
from PIL import Image
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator

from pwaqr_drake.drake.meshcat import record_to_html
from pwaqr_drake.experiments.box_valkyrie.recovery import no_contact_lqr, record_push, simulate_push
from pwaqr_drake.systems import box_valkyrie as bv
from pwaqr_drake.systems.box_valkyrie.meshcat import add_static_scene, save_pose_sequence

PARAMS = bv.BoxValkyrieParameters()
#: A push the no-contact LQR takes onto the right wall within the recording's 20 steps.
PUSH = 0.8
needs_chromium = pytest.mark.skipif(CHROMIUM is None,
                                    reason="chromium not on PATH (apt-get install chromium)")


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


def test_pose_sequence_png(tmp_path):
    run = simulate_push(no_contact_lqr(PARAMS), 0.3, PARAMS, steps=30)
    path = save_pose_sequence(PARAMS, run.plant_states, tmp_path / "poses.png")
    assert Image.open(path).size[0] > 600


def test_visualizer_draws_in_its_initialization_event():
    meshcat = Meshcat()
    loop, plant, _, visualizer = bv.build_push_recovery(no_contact_lqr(PARAMS), PARAMS, meshcat)
    assert visualizer is not None
    # Building the Diagram draws nothing; initializing the Simulator draws the scene.
    assert not meshcat.HasPath("/box_valkyrie/body")
    Simulator(loop.diagram).Initialize()
    assert meshcat.HasPath("/box_valkyrie/body") and meshcat.HasPath("/box_valkyrie/right_wall")


def test_recording_holds_the_scene_and_the_animation(meshcat, tmp_path):
    # The scene is set up by the visualizer's initialization event, inside the recording.
    html = record_push(no_contact_lqr(PARAMS), 0.3, tmp_path / "push.html", PARAMS, steps=20,
                       meshcat=meshcat).read_text()
    payloads = [base64.b64decode(blob) for blob in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html)]
    animations = [p for p in payloads if b"set_animation" in p]
    assert len(animations) == 1
    for path in (b"/box_valkyrie/body", b"/box_valkyrie/rhand/p2", b"/box_valkyrie/rhand/force"):
        assert path in animations[0]
        assert any(b"set_object" in p and path in p for p in payloads)
    meshcat.Delete()


@pytest.fixture(scope="module")
def screenshots(tmp_path_factory):
    """Screenshots of the recording of a push and of the scene without the robot."""
    tmp_path = tmp_path_factory.mktemp("chromium")
    meshcat = Meshcat()
    html = record_push(no_contact_lqr(PARAMS), PUSH, tmp_path / "push.html", PARAMS,
                       steps=20, meshcat=meshcat)
    robot = screenshot(html, tmp_path / "robot.png", tmp_path)
    # A relative path (the default "") would delete only /drake: name the scene's root.
    meshcat.Delete("/box_valkyrie")
    add_static_scene(meshcat, PARAMS)
    empty_html = record_to_html(meshcat, lambda: None, tmp_path / "empty.html")
    return html, robot, screenshot(empty_html, tmp_path / "empty.png", tmp_path)


def robot_pixels(image):
    """Masks of the body's red and the limbs' blue, colours found nowhere else in the scene
    (found in screenshots: shading keeps one channel far above the two others)."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return (r > 150) & (r - np.maximum(g, b) > 100), (b > 120) & (b - np.maximum(r, g) > 80)


@needs_chromium
def test_recording_renders_in_chromium(screenshots):
    html, robot, empty = screenshots
    assert html.stat().st_size > 100_000
    assert robot.std() > 1.0                       # not a blank page
    # The red body box is drawn: many pixels differ from the scene without the robot.
    assert np.mean(np.abs(robot - empty).max(axis=2) > 30) > 0.002
    assert not any(mask.any() for mask in robot_pixels(empty))


@needs_chromium
def test_recording_shows_the_robot_centred_with_limb_segments(screenshots):
    _, robot, _ = screenshots
    body, limbs = robot_pixels(robot)
    height, width = body.shape
    rows, cols = np.nonzero(body | limbs)
    # The robot is in the middle third of the view, and nothing of it is cut off.
    assert width / 3 < cols.mean() < 2 * width / 3
    assert rows.min() > 0 and cols.min() > 0
    assert rows.max() < height - 1 and cols.max() < width - 1
    body_rows, body_cols = np.nonzero(body)
    top, bottom = body_rows.min(), body_rows.max()
    left, right = body_cols.min(), body_cols.max()
    # The limb ends (spheres of LIMB_RADIUS, under 10 px here) are the outermost limb pixels:
    # between them and the body only the segments are limb-coloured. Each leg and each arm
    # is a segment over 100 px long and several px wide; the legs run to either side of the
    # body's centre line, down to the feet.
    margin, centre = 25, (left + right) // 2
    legs = limbs[bottom + 5:rows.max() - margin]
    arms = limbs[top:bottom, cols.min() + margin:left - 5], limbs[top:bottom,
                                                                    right + 5:cols.max() - margin]
    assert legs[:, :centre].sum() > 500 and legs[:, centre:].sum() > 500
    assert arms[0].sum() > 300 and arms[1].sum() > 300
