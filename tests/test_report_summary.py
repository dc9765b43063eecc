"""The report's opening: the summary reads the experiments' own rows (the numbers of the
run), and the figure list describes every figure and recording the experiments write."""

import re
from pathlib import Path
from types import SimpleNamespace

from test_push_envelope_mpc import _fake_result

from pwaqr_drake.experiments.box_valkyrie import push_report
from pwaqr_drake.experiments.box_valkyrie import recovery
from pwaqr_drake.experiments.report import Row
from pwaqr_drake.report_summary import FIGURES, figures, summary

ROOT = Path(__file__).resolve().parents[1]


def _braced_rows(tmp_path):
    """recovery.rows of a made-up braced-floor result (its own quantity texts)."""
    result = SimpleNamespace(
        num_plant_states=20, num_inputs=8, num_states=12, num_modes=4, build_time=0.02,
        solve_time=3.7, solver="clarabel", largest_recovered_sdp2_star=1.6,
        largest_recovered_lqr=0.6, pushes=(0.2, 0.4, 2.0), shown_settle_steps=26,
        most_right_hand_contact_steps=2, meshcat_html=tmp_path / "box_valkyrie_meshcat.html",
        poses_png=tmp_path / "box_valkyrie_poses.png", layout="braced")
    return recovery.rows(result)


def test_summary_says_what_differs_between_the_two_floors_with_the_rows_numbers(tmp_path):
    rows = _braced_rows(tmp_path) + push_report.rows(_fake_result(tmp_path))
    assert {r.experiment for r in rows} == {"box_valkyrie (braced floor)",
                                           "push_envelope (slippery floor)", "push_envelope"}
    text = " ".join(summary(rows).split())
    assert ("on the braced floor (foot friction 0.7, rows \"box_valkyrie (braced floor)\") it "
            "recovers pushes up to 1.6 m/s on the plant (the no-contact LQR 0.6); on the "
            "slippery floor (foot friction 0.2, rows \"push_envelope (slippery floor)\") it is "
            "certified only up to 0.0123 m/s (measured 0.250)") in text
    assert "the feet alone cannot stop a push above 1.137 m/s" in text
    assert ("certifies pushes up to 1.9999 m/s to the right (measured on the plant: 2.000), "
            "all the model allows with the walls (2.0000") in text
    assert "against 0.8125 for the best controller without the walls" in text
    assert "SDP2* stops the shown push in 26 steps (paper: about 30)" in text
    assert ("(states / inputs / modes: 12/8/4; the paper's 20/8/4; the contact plant 20/8)"
            in text)
    # In order: matches, differs, new.
    assert (text.index("What matches the paper") < text.index("What differs, and why")
            < text.index("What is new beyond the paper"))


def test_summary_leaves_out_what_did_not_run():
    rows = [Row("four_cell", "SDP1 cost from [-4, -5]", 145.3563, 145.3563)]
    assert summary(rows) == "## Summary\n"


def test_every_figure_the_experiments_write_is_described():
    written = set()
    for path in (ROOT / "pwaqr_drake" / "experiments").rglob("*.py"):
        written |= set(re.findall(r'"(\w+\.(?:png|html))"', path.read_text()))
    assert written == set(FIGURES)


def test_figure_list_links_each_file_with_its_line_and_embeds_the_pictures(tmp_path):
    for name in ("four_cell_trajectories.png", "cartpole_meshcat.html", "other.png"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "results.json").write_text("{}")
    text = figures(tmp_path)
    assert (f"- [four_cell_trajectories.png](four_cell_trajectories.png): "
            f"{FIGURES['four_cell_trajectories.png']}.") in text
    assert f"- [cartpole_meshcat.html](cartpole_meshcat.html): {FIGURES['cartpole_meshcat.html']}." in text
    assert "- [other.png](other.png): written by an experiment (not described here)." in text
    assert "results.json" not in text
    assert text.count("![") == 2 and "(four_cell_trajectories.png)\n" in text
