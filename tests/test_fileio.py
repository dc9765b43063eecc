"""System files and saved results: round trips, the CLI, and every error path."""

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pwaqr_drake import PiecewiseLinearController, synthesize_pl
from pwaqr_drake.cli import main
from pwaqr_drake.fileio import SystemFileError, load_system, save_system
from pwaqr_drake.result_file import load_result, save_result
from pwaqr_drake.systems import four_cell, spring_wall

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "four_cell.yaml"


def write(tmp_path, text, name="system.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_the_example_file_is_the_four_cell_system():
    system = load_system(EXAMPLE)
    reference = four_cell.make_system()
    assert system.name == "four_cell" and system.transitions == "all"
    for i in range(4):
        np.testing.assert_array_equal(system.pwa.A[i], reference.A[i])
        np.testing.assert_array_equal(system.pwa.cells[i].A(), reference.cells[i].A())
    np.testing.assert_array_equal(system.R[2], four_cell.R)


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_save_and_load_a_system_round_trip(tmp_path, suffix):
    pwa = spring_wall.make_system()
    path = tmp_path / f"wall{suffix}"
    save_system(path, pwa, spring_wall.Q, [np.eye(1), 2 * np.eye(1)], transitions=[(0, 0), (0, 1), (1, 0), (1, 1)])
    if suffix == ".json":
        json.loads(path.read_text())
    system = load_system(path)
    for i in range(2):
        np.testing.assert_array_equal(system.pwa.A[i], pwa.A[i])
        np.testing.assert_array_equal(system.pwa.c[i], pwa.c[i])
        np.testing.assert_array_equal(system.pwa.cells[i].b(), pwa.cells[i].b())
    np.testing.assert_array_equal(system.pwa.domain.A(), pwa.domain.A())
    np.testing.assert_array_equal(system.R[1], 2 * np.eye(1))
    assert system.transitions == ((0, 0), (0, 1), (1, 0), (1, 1))


def test_a_result_round_trips_into_the_controller_system(tmp_path):
    pwa = four_cell.make_system()
    result = synthesize_pl(pwa, four_cell.Q, four_cell.R, method="SDP4", x0=four_cell.PAPER_X0)
    save_result(tmp_path / "r.npz", result)
    saved = load_result(tmp_path / "r.npz")
    for name in ("K", "P", "W", "Y"):
        for a, b in zip(getattr(saved, name), getattr(result, name)):
            np.testing.assert_array_equal(a, b)
    assert saved.metadata["method"] == "SDP4" and saved.metadata["success"]
    assert saved.metadata["gamma"] == result.gamma
    assert saved.metadata["report"]["solver"] == "clarabel"
    assert saved.metadata["certificate"]["passed"]
    assert saved.cost_bound(pwa, four_cell.PAPER_X0) == result.cost_bound(four_cell.PAPER_X0)
    controller = PiecewiseLinearController(saved.control_law(pwa))
    context = controller.CreateDefaultContext()
    controller.get_input_port_x().FixValue(context, [-4.0, -5.0])
    np.testing.assert_allclose(controller.get_output_port_u().Eval(context),
                               result.K[2] @ [-4.0, -5.0], rtol=1e-15)


def test_an_uncertified_result_does_not_load_as_a_controller(tmp_path):
    pwa = spring_wall.make_system(spring_wall.SpringWallParameters(stiffness=1e4))
    result = synthesize_pl(pwa, spring_wall.Q, spring_wall.R, method="SDP2*")
    assert not result.success
    save_result(tmp_path / "bad.npz", result)
    with pytest.raises(SystemFileError, match="is not certified"):
        load_result(tmp_path / "bad.npz").control_law(pwa)


def test_not_a_result_file(tmp_path):
    (tmp_path / "x.npz").write_bytes(b"nonsense")
    with pytest.raises(SystemFileError, match="not a pwaqr-drake result file"):
        load_result(tmp_path / "x.npz")


@pytest.mark.parametrize("text, message", [
    ("modes: [\n", r":2: not valid YAML/JSON"),
    ("", "the file is empty"),
    ("name: x\n", r":1: top level: missing key 'modes'"),
    ("modes: []\n", r":1: modes: expected a non-empty list"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\n    colour: red\ncosts: {Q: [[1, 0], [0, 1]], R: [[1]]}\n",
     r":4: modes\[0\]\.colour: unknown key"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\n    cell: {lower: [-1, -1], upper: [0, 1]}\n  - A: [[1, 0, 0], [0, 1, 0]]\n    B: [[0], [1]]\n    cell: {lower: [0, -1], upper: [1, 1]}\n",
     r":5: modes\[1\]\.A: expected shape \(2, 2\), got \(2, 3\)"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\n",
     r":2: modes\[0\]: missing key 'cell'"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\n", r"costs: missing"),
    ("modes:\n  - A: [[1, 0], [0, x]]\n    B: [[0], [1]]\ncosts: {Q: [[1, 0], [0, 1]], R: [[1]]}\n",
     r":2: modes\[0\]\.A: row 1, column 1: 'x' is not a number"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\n    cell: {H: [[1, 0]]}\ncosts: {Q: [[1, 0], [0, 1]], R: [[1]]}\n",
     r":4: modes\[0\]\.cell: give both 'H' and 'h'"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\n    cell: {H: [[1, 0]], h: [1], lower: [0, 0], upper: [1, 1]}\ncosts: {Q: [[1, 0], [0, 1]], R: [[1]]}\n",
     r"give exactly one of H/h, E/e or lower/upper"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\ncosts: {Q: [[1, 0], [0, 1]], R: [[1]]}\ntransitions: some\n",
     r":5: transitions: expected 'all', 'reachable' or a list"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\ncosts: {Q: [[1, 0], [0, 1]], R: [[-1]]}\n",
     r"system.yaml: mode 0: R must be positive definite"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\n    c: [1, 0]\ncosts: {Q: [[1, 0], [0, 1]], R: [[1]]}\n",
     r"system.yaml: mode 0: c = .* contains the origin"),
    ("modes:\n  - A: [[1, 0], [0, 1]]\n    B: [[0], [1]]\ncosts: {Q: [[1, 0], [0, 1]], R: [[1]]}\ntransitions: [[0, 3]]\n",
     r"transition \(0, 3\) names a mode outside"),
])
def test_every_file_error_names_the_place(tmp_path, text, message):
    with pytest.raises(SystemFileError, match=message):
        load_system(write(tmp_path, text))


def test_json_errors_have_lines_too(tmp_path):
    text = '{\n  "modes": [\n    {"A": [[1, 0], [0, 1]], "B": [[0], [1]], "Q": 3}\n  ]\n}\n'
    with pytest.raises(SystemFileError, match=r"system.json:3: modes\[0\]\.Q: expected shape"):
        load_system(write(tmp_path, text, "system.json"))


def test_missing_file():
    with pytest.raises(SystemFileError, match="cannot read"):
        load_system("/nonexistent/system.yaml")


def test_cli_synthesize_and_simulate(tmp_path, capsys):
    out = tmp_path / "r.npz"
    assert main(["synthesize", str(EXAMPLE), "--method", "SDP1", "--x0=-4,-5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "certificate passed" in printed and "certified cost bound from x0: 151.71" in printed
    plot = tmp_path / "sim.png"
    assert main(["simulate", str(EXAMPLE), str(out), "--x0=-4,-5", "--steps", "300",
                 "--plot", str(plot)]) == 0
    printed = capsys.readouterr().out
    assert "cost over 300 steps: 145.35" in printed and "certified bound x0' P x0: 151.71" in printed
    assert plot.stat().st_size > 10_000
    with pytest.raises(SystemExit) as exit_info:
        main(["simulate", str(EXAMPLE), str(out), "--x0=-4,-5", "--steps=-3"])
    assert exit_info.value.code == 2
    assert "steps must be a non-negative integer; got -3" in capsys.readouterr().err


def test_cli_reports_bad_files_with_status_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["synthesize", str(write(tmp_path, "modes: []\n"))])
    assert exit_info.value.code == 2
    assert "modes: expected a non-empty list" in capsys.readouterr().err


def test_cli_synthesize_exits_1_when_not_certified(tmp_path):
    path = tmp_path / "stiff.yaml"
    save_system(path, spring_wall.make_system(spring_wall.SpringWallParameters(stiffness=1e4)),
                spring_wall.Q, spring_wall.R)
    assert main(["synthesize", str(path), "--method", "SDP2*", "--out", str(tmp_path / "r.npz")]) == 1


ONE_MODE = """
modes:
  - A: [[1, 0.1], [0, 1]]
    B: [[0], [0.1]]
costs: {Q: [[1, 0], [0, 1]], R: [[1]]}
"""


def test_state_and_input_names_come_from_the_file_or_default(tmp_path):
    named = load_system(write(tmp_path, ONE_MODE + "states: [p, v]\ninputs: [force]\n"))
    assert named.state_names == ("p", "v") and named.input_names == ("force",)
    plain = load_system(write(tmp_path, ONE_MODE, "plain.yaml"))
    assert plain.state_names == ("x1", "x2") and plain.input_names == ("u1",)


@pytest.mark.parametrize("names", ["[p]", "[p, p]", "p", "[p, 3]"])
def test_bad_state_names_are_refused_with_their_line(tmp_path, names):
    with pytest.raises(SystemFileError, match=r":6: states: expected a list of 2 distinct names"):
        load_system(write(tmp_path, ONE_MODE + f"states: {names}\n"))


def test_a_picture_given_as_the_result_file_gets_a_clear_error(tmp_path, capsys):
    picture = tmp_path / "run.png"
    picture.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    with pytest.raises(SystemExit) as exit_info:
        main(["simulate", str(EXAMPLE), str(picture), "--x0", "1,1"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "run.png: not a pwaqr-drake result file" in err
    assert "npz archive that 'pwaqr-drake synthesize --out' writes" in err
    assert "pickle" not in err


def test_an_uncertified_synthesis_writes_no_result_file(tmp_path, capsys):
    """SCS stops at "solved inaccurate" on the wall system; the check fails, exit status 1,
    and no file that a later simulate could take for a controller."""
    out = tmp_path / "wall.npz"
    assert main(["synthesize", str(EXAMPLE.with_name("wall_contact.yaml")), "--method", "SDP2*",
                 "--solver", "scs", "--out", str(out)]) == 1
    assert not out.exists()
    assert f"not certified: {out} not written" in capsys.readouterr().out
