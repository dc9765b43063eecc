"""The README's example runs, and the command line reproduces the paper's numbers."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pwaqr_drake.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def test_readme_example_runs_and_prints_what_it_says(capsys):
    readme = (ROOT / "README.md").read_text()
    code = next(block for block in re.findall(r"```python\n(.*?)```", readme, re.S)
                if "cell_from_geq" in block)                 # "A first controller"
    exec(compile(code, "README.md", "exec"), {})
    printed = capsys.readouterr().out.split()
    assert float(printed[0]) == pytest.approx(143.5464, abs=1e-4)
    assert float(printed[2]) == pytest.approx(154.9974, abs=1e-4)


def test_readme_test_command_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text()
    command = 'python3 -m pip install -q -e ".[test]" && python3 -m pytest -q'
    assert command in readme
    assert command in (ROOT / ".ci" / "run").read_text()


def test_reproduce_writes_the_report(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path),
                 "--only", "four_cell", "contact_walls"]) == 0
    table = capsys.readouterr().out
    assert "| four_cell | quick | SDP2 cost from [-4, -5] | 143.546" in table
    results = json.loads((tmp_path / "results.json").read_text())
    rows = {(r["experiment"], r["quantity"]): r for r in results["rows"]}
    assert rows[("four_cell", "SDP4 certified bound from [-4, -5]")]["ours"] == pytest.approx(151.7155, abs=2e-3)
    assert rows[("pendulum_wall", "SDP2* certificate")]["ours"] == "passed"
    report = (tmp_path / "report.md").read_text()
    assert report.startswith("# pwaqr-drake")
    # The opening: the summary with this run's numbers, the figures, then the table.
    headings = re.findall(r"^## (.*)$", report, re.M)
    assert headings == ["Summary", "Figures and recordings", "What ran", "All numbers"]
    sdp1 = rows[("four_cell", "SDP1 cost from [-4, -5]")]
    assert f"SDP1 {sdp1['ours']:.4f} (paper {sdp1['paper']:.4f})" in report
    assert "**Contact modes with offsets**" in report          # contact_walls ran
    assert "box Valkyrie" not in report.split("## Figures")[0]  # it did not
    assert "- [four_cell_trajectories.png](four_cell_trajectories.png): the 4-cell" in report
    assert (tmp_path / "four_cell_trajectories.png").stat().st_size > 10_000


def test_cli_help_lists_the_commands_and_rejects_unknown_experiments(tmp_path):
    help_text = build_parser().format_help()
    assert "reproduce" in help_text
    completed = subprocess.run([sys.executable, "-m", "pwaqr_drake.cli", "reproduce", "--out",
                                str(tmp_path), "--only", "nonsense"], capture_output=True, text=True)
    assert completed.returncode == 2
    assert "unknown experiment 'nonsense'" in completed.stderr


def test_synthesize_shows_solver_progress_and_every_pass(tmp_path, capsys, monkeypatch):
    import pwaqr_drake.cli as cli
    monkeypatch.setattr(cli, "PROGRESS_AFTER", 0.0)   # as if every pass were slow
    out = tmp_path / "result.npz"
    assert main(["synthesize", str(ROOT / "examples" / "four_cell.yaml"), "--method", "SDP2",
                 "--out", str(out)]) == 0
    captured = capsys.readouterr()
    iterations = re.findall(r"SDP2 first pass: iteration (\d+), [\d.]+ s", captured.err)
    assert iterations and int(iterations[-1]) >= 5
    assert re.search(r"first pass: status=Solved, \d+ iterations, [\d.]+ s", captured.out)
    assert out.exists()


def test_top_level_help_gives_each_commands_summary_whole():
    help_text = " ".join(build_parser().format_help().split())
    assert "reproduce run every experiment and print our numbers beside the paper's" in help_text
    for action in build_parser()._subparsers._group_actions[0]._choices_actions:
        assert not re.search(r"\b(its|the|a|of|beside|and)$", action.help), action.help


def test_reproduce_says_where_the_work_ran(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    import pwaqr_drake.reproduce as reproduce_module

    used = []

    def fake_reproduce(out_dir, full, experiments, executor):
        if executor is not None:     # the work goes to the cluster
            used.append(executor.submit(sum, [1, 2]).result())
        return []

    monkeypatch.setattr(reproduce_module, "reproduce", fake_reproduce)
    monkeypatch.setattr(reproduce_module, "markdown_table", lambda rows: "")
    monkeypatch.setattr("os.cpu_count", lambda: 1)
    assert main(["reproduce", "--out", str(tmp_path), "--dask", "local"]) == 0
    out = capsys.readouterr().out
    assert used == [3]
    assert re.search(r"ran the independent parts on a local Dask cluster of this machine: "
                     r"scheduler tcp://127\.0\.0\.1:\d+, 1 worker process\(es\)", out), out
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    assert "ran serially in this process" in capsys.readouterr().out


def test_readme_box_valkyrie_section_states_the_limits_of_plant_and_headline():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Box Valkyrie"):readme.index("## Run times")]
    assert "it is **not** an independent physics check" in section
    assert "next\nstate to 1e-12" in section or "next state to 1e-12" in " ".join(section.split())
    # The 4 m/s numbers are those of docs/box_valkyrie.md's slippery_fast table.
    docs = (ROOT / "docs" / "box_valkyrie.md").read_text()
    fast = docs[docs.index("**4 m/s speed range**"):]
    limit = re.search(r"\| model limit, contact \| ([\d.]+)", fast).group(1)
    mpc = re.search(r"\| certified MPC N = 3 \| ([\d.]+)", fast).group(1)
    flat = " ".join(section.split())
    assert f"allows {float(limit):.2f} m/s" in flat and f"certifies {float(mpc):.2f} m/s" in flat
    for choice in ("2 cm gap", "R = 0.1 I", "1e5 on each foot's shear"):
        assert choice in flat


def test_readme_says_how_to_open_the_notebooks_with_the_extra_that_installs_jupyter():
    import tomllib

    readme = (ROOT / "README.md").read_text()
    assert 'python3 -m pip install ".[notebooks]" && jupyter lab notebooks/' in readme
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    names = {re.match(r"[\w-]+", spec).group(0) for spec in extras["notebooks"]}
    assert names == {"jupyterlab", "nbconvert", "ipywidgets"}
    assert 'python3 -m pip install ".[dask]"' in readme and "--dask local" in readme
