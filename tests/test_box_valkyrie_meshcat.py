"""The box Valkyrie Meshcat recording renders in a real browser (headless Chromium).

Skipped when ``chromium`` is not on PATH (CI: ``apt-get install -y chromium``).
"""

import base64
import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image
from pydrake.geometry import Meshcat

from pydrake.systems.analysis import Simulator

from pwaqr_drake.experiments.box_valkyrie import no_contact_lqr, record_push, simulate_push
from pwaqr_drake.meshcat_tools import record_to_html
from pwaqr_drake.systems import box_valkyrie as bv
from pwaqr_drake.systems.box_valkyrie.meshcat import add_static_scene, save_pose_sequence

PARAMS = bv.BoxValkyrieParameters()
CHROMIUM = shutil.which("chromium")


def screenshot(html, png, tmp_path):
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync",
                    f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,600",
                    "--virtual-time-budget=8000", f"--screenshot={png}", f"file://{html}"],
                   check=True, capture_output=True, timeout=120)
    return np.asarray(Image.open(png).convert("RGB"), dtype=float)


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


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not on PATH (apt-get install chromium)")
def test_recording_renders_in_chromium(meshcat, tmp_path):
    html = record_push(no_contact_lqr(PARAMS), 0.3, tmp_path / "push.html", PARAMS,
                       steps=20, meshcat=meshcat)
    assert html.stat().st_size > 100_000
    robot = screenshot(html, tmp_path / "robot.png", tmp_path)
    meshcat.Delete()
    add_static_scene(meshcat, PARAMS)
    empty_html = record_to_html(meshcat, lambda: None, tmp_path / "empty.html")
    empty = screenshot(empty_html, tmp_path / "empty.png", tmp_path)
    assert robot.std() > 1.0                       # not a blank page
    # The red body box is drawn: many pixels differ from the scene without the robot.
    assert np.mean(np.abs(robot - empty).max(axis=2) > 30) > 0.002
