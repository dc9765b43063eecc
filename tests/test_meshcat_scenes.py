"""The Meshcat scenes a person would show: the box Valkyrie's limb segments and force arrows
follow the simulated state in every frame of the recording, the cart-pole runs on a rail
above the ground (in a real browser, when ``chromium`` is on PATH), and the box Valkyrie
stills label their axes, the push, the controller and the force arrows' scale."""

import base64
import re

import msgpack
import numpy as np
import pytest
from browser_screenshot import CHROMIUM, screenshot
from matplotlib.patches import FancyArrow
from pydrake.geometry import Meshcat

from pwaqr_drake.drake.meshcat import draw_arrow, frame_xz_view, segment_pose
from pwaqr_drake.errors import ModelError, OptionError, ShapeError
from pwaqr_drake.experiments import cartpole as cartpole_experiment
from pwaqr_drake.experiments.box_valkyrie.recovery import no_contact_lqr, record_push, simulate_push
from pwaqr_drake.systems import box_valkyrie as bv
from pwaqr_drake.systems import cartpole
from pwaqr_drake.systems.box_valkyrie.meshcat import ARROW_HEAD, FORCE_SCALE, pose_sequence_figure

PARAMS = bv.BoxValkyrieParameters()
#: Onto the right wall within 20 steps under the no-contact LQR (hand forces in the recording).
PUSH, STEPS = 0.8, 20


def payloads(html):
    """The Meshcat commands inlined in a standalone HTML page, decoded."""
    return [msgpack.unpackb(base64.b64decode(blob), strict_map_key=False)
            for blob in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html)
            if b"set_" in base64.b64decode(blob)[:64]]


def tracks(animation, path):
    """``{track name: [values by key]}`` of the animation of ``path``."""
    clip = next(a["clip"] for a in animation["animations"] if a["path"] == path)
    return {t["name"]: [np.array(k["value"]) for k in t["keys"]] for t in clip["tracks"]}


def rotate(quaternion, vector):
    """``vector`` rotated by a three.js quaternion ``(x, y, z, w)``."""
    q, w = np.asarray(quaternion[:3]), quaternion[3]
    return vector + 2 * np.cross(q, np.cross(q, vector) + w * vector)


def test_segment_pose_maps_the_unit_cylinder_onto_the_segment():
    rng = np.random.default_rng(21)
    for _ in range(20):
        start, end = rng.normal(size=3), rng.normal(size=3)
        pose, length = segment_pose(start, end)
        assert length == pytest.approx(np.linalg.norm(end - start))
        np.testing.assert_allclose(pose.multiply([0, 0, -0.5 * length]), start, atol=1e-12)
        np.testing.assert_allclose(pose.multiply([0, 0, 0.5 * length]), end, atol=1e-12)
    pose, length = segment_pose(np.ones(3), np.ones(3))
    assert length == 0 and np.allclose(pose.GetAsMatrix4(), np.eye(4) + np.pad(
        np.ones((3, 1)), ((0, 1), (3, 0))))


@pytest.fixture(scope="module")
def box_valkyrie_recording(tmp_path_factory):
    law = no_contact_lqr(PARAMS)
    html = record_push(law, PUSH, tmp_path_factory.mktemp("bv") / "push.html", PARAMS,
                       steps=STEPS, meshcat=Meshcat()).read_text()
    run = simulate_push(law, PUSH, PARAMS, steps=STEPS)
    animation = next(p for p in payloads(html) if p["type"] == "set_animation")
    return animation, run.plant_states


def test_limb_segments_run_from_the_com_to_each_limb_end_in_every_frame(
        box_valkyrie_recording):
    animation, states = box_valkyrie_recording
    view = bv.PlantState(states.T)
    com = np.column_stack([view.com_x, view.com_z])
    for k, limb in enumerate(bv.LIMBS):
        segment = tracks(animation, f"/box_valkyrie/{limb}/segment")
        p2 = bv.limb_points(states)[:, k, 1]
        assert len(segment[".position"]) == len(states) == STEPS + 1
        for step, (position, quaternion, scale) in enumerate(zip(
                segment[".position"], segment[".quaternion"], segment[".scale"])):
            length = np.linalg.norm(p2[step] - com[step])
            # The unit cylinder's ends (0, 0, -+1/2) scaled and posed land on the CoM and p2.
            for end, target in ((-0.5, com[step]), (0.5, p2[step])):
                tip = position + rotate(quaternion, np.array([0, 0, end * scale[2]]))
                np.testing.assert_allclose(tip[[0, 2]], target, atol=1e-9)
            assert scale[2] == pytest.approx(length) and length > 0.3


def test_force_arrows_show_the_contact_force_to_scale(box_valkyrie_recording):
    animation, states = box_valkyrie_recording
    hand_contacts = 0
    for k, limb in enumerate(bv.LIMBS):
        p1, p2 = np.moveaxis(bv.limb_points(states)[:, k], 1, 0)
        force = PARAMS.stiffness * (p1 - p2)
        visible = [bool(v) for v in tracks(animation, f"/box_valkyrie/{limb}/force")[".visible"]]
        in_contact = np.linalg.norm(force, axis=1) > 0
        assert visible == in_contact.tolist()
        shaft = tracks(animation, f"/box_valkyrie/{limb}/force/shaft")
        head = tracks(animation, f"/box_valkyrie/{limb}/force/head")
        # Keys are set in the frames in contact only, in order.
        for key, step in enumerate(np.flatnonzero(in_contact)):
            length = FORCE_SCALE * np.linalg.norm(force[step])
            drawn = shaft[".scale"][key][2] + ARROW_HEAD * head[".scale"][key][0]
            assert drawn == pytest.approx(length)
            # The head's point (the cone's origin) is at p1 + the scaled force.
            np.testing.assert_allclose(head[".position"][key][[0, 2]],
                                       p1[step] + FORCE_SCALE * force[step], atol=1e-9)
        hand_contacts += int(in_contact.sum()) if limb in bv.HANDS else 0
    assert hand_contacts > 0


def test_recording_frames_a_perspective_camera_on_the_walls(tmp_path):
    html = record_push(no_contact_lqr(PARAMS), PUSH, tmp_path / "push.html", PARAMS, steps=2,
                       meshcat=Meshcat()).read_text()
    commands = payloads(html)
    camera = next(p for p in commands if p.get("path") == "/Cameras/default/rotated")
    assert camera["object"]["object"]["type"] == "PerspectiveCamera"
    target = next(p for p in commands if p["type"] == "set_target")["value"]
    # The target is the middle of the walls (three.js is y-up: [x, z, -y]).
    assert target[0] == pytest.approx(0.0)
    assert 0.5 < target[1] < PARAMS.com_height


@pytest.fixture(scope="module")
def cartpole_recording(tmp_path_factory):
    law = cartpole_experiment.synthesize_lqr().law
    return cartpole.record_meshcat_html(law, cartpole_experiment.MESHCAT_STATE,
                                        tmp_path_factory.mktemp("cp") / "cartpole.html",
                                        duration=0.5, meshcat=Meshcat())


def test_cartpole_scene_has_a_rail_on_posts_and_the_ground(cartpole_recording):
    objects = {p["path"]: p for p in payloads(cartpole_recording.read_text())
               if p["type"] == "set_object"}
    for part in ("rail", "left_post", "right_post", "ground"):
        assert f"/cartpole/{part}" in objects
    rail = objects["/cartpole/rail"]["object"]["geometries"][0]
    xmin, xmax = cartpole.VIEW_BOX[:2]
    assert rail["type"] == "BoxGeometry" and rail["width"] == pytest.approx(xmax - xmin)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not on PATH (apt-get install chromium)")
def test_cartpole_rail_and_ground_render_centred_in_chromium(cartpole_recording, tmp_path):
    image = screenshot(cartpole_recording, tmp_path / "cartpole.png", tmp_path)[30:]
    height, width, _ = image.shape      # the top rows (Meshcat's control button) cut off
    r, g, b = np.moveaxis(image, 2, 0)
    rail = image.max(axis=2) < 90                       # the dark rail and posts
    ground = (r > 120) & (r - b > 25)                   # the sand-coloured ground
    row = int(np.argmax(rail.sum(axis=1)))
    cols = np.flatnonzero(rail[row])
    # One row of rail across most of the view, centred; the ground below it.
    assert cols.size > 0.8 * width and abs(cols.mean() - width / 2) < 0.05 * width
    ground_rows = np.flatnonzero(ground.sum(axis=1) > 0.8 * width)
    assert ground_rows.size > 0 and ground_rows.min() > row + 20


def test_stills_label_axes_push_controller_and_force_scale():
    run = simulate_push(no_contact_lqr(PARAMS), PUSH, PARAMS, steps=30)
    stamps = (0, 5, 10)
    fig = pose_sequence_figure(PARAMS, run.plant_states, stamps, controller="no-contact LQR")
    fig.canvas.draw()
    assert fig._suptitle.get_text() == ("Box Valkyrie: push 0.80 m/s to the right, "
                                        "controller no-contact LQR")
    axes = fig.axes
    assert [ax.get_xlabel() for ax in axes] == ["x (m)"] * len(stamps)
    assert axes[0].get_ylabel() == "z (m)"
    (legend,) = fig.legends
    assert f"contact force on the body, 1 cm = {0.01 / FORCE_SCALE:.0f} N" in [
        t.get_text() for t in legend.get_texts()]
    # The legend sits below every panel (tick labels and axis labels included).
    renderer = fig.canvas.get_renderer()
    assert legend.get_window_extent().y1 <= min(ax.get_tightbbox(renderer).y0 for ax in axes)
    # Every arrow is to the legend's scale: its tip lies at p1 + FORCE_SCALE k (p1 - p2).
    for ax, step in zip(axes, stamps):
        arrows = [p for p in ax.patches if isinstance(p, FancyArrow)]
        points = bv.limb_points(run.plant_states[step])
        forces = [(p1, FORCE_SCALE * PARAMS.stiffness * (p1 - p2)) for p1, p2 in points
                  if np.any(p1 != p2)]
        assert len(arrows) == len(forces) > 0
        for arrow, (p1, force) in zip(arrows, forces):
            reach = (arrow.get_xy() - p1) @ force / np.linalg.norm(force)
            assert reach.max() == pytest.approx(np.linalg.norm(force), abs=1e-9)


@pytest.mark.parametrize("velocity, words", [((0.5, 0.0), "0.50 m/s to the right"),
                                             ((-0.25, 0.0), "0.25 m/s to the left"),
                                             ((0.0, 0.0), "no push"),
                                             ((0.3, 0.3), "0.42 m/s at 45 deg from +x")])
def test_describe_push(velocity, words):
    x0, _ = bv.equilibrium(PARAMS)
    bv.PlantState(x0).com_vx, bv.PlantState(x0).com_vz = velocity
    assert bv.meshcat.describe_push(x0) == words


@pytest.mark.parametrize("call, error, words", [
    (lambda m: frame_xz_view(m, 1.0, 1.0, 0.0, 1.0), OptionError, "xmax"),
    (lambda m: frame_xz_view(m, -1.0, 1.0, 0.0, float("nan")), OptionError, "zmax"),
    (lambda m: frame_xz_view(m, -1.0, 1.0, 0.0, 1.0, min_aspect=0.0), OptionError,
     "min_aspect"),
    (lambda m: segment_pose([0.0, 0.0], [1.0, 0.0, 0.0]), ShapeError, "segment start"),
    (lambda m: draw_arrow(m, "/a", np.zeros(3), [0, np.inf, 0], 0.1), ModelError,
     "arrow vector"),
    (lambda m: draw_arrow(m, "/a", np.zeros(3), np.ones(3), 0.1, time=-1.0), OptionError,
     "time"),
    (lambda m: pose_sequence_figure(PARAMS, np.zeros((3, 19))), ShapeError, "plant states"),
    (lambda m: pose_sequence_figure(PARAMS, np.zeros((3, 20)), stamps=(0, -1)), OptionError,
     "pose stamp"),
    (lambda m: bv.meshcat.describe_push(np.zeros(12)), ShapeError, "x0"),
])
def test_bad_input_raises_a_typed_error_naming_the_argument(meshcat, call, error, words):
    with pytest.raises(error, match=words):
        call(meshcat)


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()
