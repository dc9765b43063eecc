"""The command line under user mistakes: exit codes, output paths checked before the work,
one-line errors, negative --x0, Ctrl-C in reproduce, and file errors that point at the entry."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from pwaqr_drake import synthesize_pl
from pwaqr_drake.cli import build_parser, main
from pwaqr_drake.errors import MethodError, OptionError
from pwaqr_drake.fileio import (FileAccessError, SystemFileError, check_writable,
                                check_writable_folder, load_system)
from pwaqr_drake.reproduce import EXPERIMENTS, reproduce
from pwaqr_drake.synthesis.methods import METHODS
from pwaqr_drake.systems import four_cell

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "four_cell.yaml"


def run_cli(*args, **kwargs):
    """The CLI in its own process, as a user runs it."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "pwaqr_drake.cli", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=120, **kwargs)


def exit_status(capsys, *argv):
    """``main(argv)``'s exit status and what it printed (stdout, stderr)."""
    with pytest.raises(SystemExit) as exit_info:
        main([str(a) for a in argv])
    captured = capsys.readouterr()
    return exit_info.value.code, captured.out, captured.err


def help_of(capsys, command):
    """``pwaqr-drake COMMAND --help`` with its whitespace normalized."""
    status, out, _ = exit_status(capsys, command, "--help")
    assert status == 0
    return " ".join(out.split())


@pytest.mark.parametrize("argv, where", [
    (["synthesize", EXAMPLE, "--out", "{tmp}/missing/r.npz"], "the folder {tmp}/missing does not exist"),
    (["synthesize", EXAMPLE, "--out", "{tmp}"], "Is a directory"),
    (["simulate", EXAMPLE, "{tmp}/r.npz", "--x0=-4,-5", "--plot", "{tmp}/missing/run.png"],
     "the folder {tmp}/missing does not exist"),
    (["reproduce", "--only", "four_cell", "--out", "{tmp}/a_file/results"], "cannot write the --out folder"),
    (["synthesize", "{tmp}/missing.yaml"], "cannot read the system file"),
    (["simulate", EXAMPLE, "{tmp}/missing.npz", "--x0=-4,-5"], "cannot read the result file"),
])
def test_file_problems_exit_3_before_any_work(tmp_path, capsys, argv, where):
    (tmp_path / "a_file").write_text("in the way of the folder")
    argv = [str(a).format(tmp=tmp_path) for a in argv]
    status, out, err = exit_status(capsys, *argv)
    assert status == 3
    assert out == ""                   # nothing ran: not even the system was printed
    assert err.startswith("pwaqr-drake: error: ") and err.count("\n") == 1
    assert where.format(tmp=tmp_path) in err


def test_user_errors_print_one_line_and_exit_2_without_a_traceback(tmp_path):
    completed = run_cli("synthesize", EXAMPLE, "--method", "SDP2", "--x0", "-3,2",
                        "--out", tmp_path / "r.npz")
    assert completed.returncode == 2
    assert completed.stderr == ("pwaqr-drake: error: SDP2 does not depend on the initial "
                                "state; do not give x0\n")
    bad = tmp_path / "bad.yaml"
    bad.write_text("modes:\n  - A: [[1, 0], [0, O.9]]\n    B: [[0], [1]]\n")
    completed = run_cli("synthesize", bad, "--out", tmp_path / "r.npz")
    assert completed.returncode == 2
    assert completed.stderr == (f"pwaqr-drake: error: {bad}:2: modes[0].A: row 1, column 1: "
                                "'O.9' is not a number\n")


def test_negative_x0_is_accepted_with_or_without_the_equals_sign(tmp_path, capsys):
    out = tmp_path / "r.npz"
    assert main(["synthesize", str(EXAMPLE), "--method", "SDP1", "--x0", "-4,-5",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    # SDP1's gamma from x0 = [-4, -5], the bound the paper's 4-cell example reports.
    reference = synthesize_pl(four_cell.make_system(), four_cell.Q, four_cell.R, method="SDP1",
                              x0=[-4.0, -5.0])
    assert f"certified cost bound from x0: {reference.cost_bound([-4.0, -5.0]):.6g}" in printed
    costs = []
    for x0 in (["--x0", "-4,-5"], ["--x0=-4,-5"], ["--x0", "-4 -5"]):
        assert main(["simulate", str(EXAMPLE), str(out), *x0, "--steps", "50"]) == 0
        costs.append(capsys.readouterr().out.splitlines()[0])
    assert len(set(costs)) == 1 and costs[0].startswith("cost over 50 steps: ")


def test_the_x0_help_names_exactly_the_methods_that_require_it(capsys):
    help_text = help_of(capsys, "synthesize")
    required = help_text.split("required by ")[1].split(" (")[0].split(", ")
    assert set(required) == {"SDP1", "SDP1*", "SDP4", "SDP4*"}
    assert "refused by the other methods" in help_text
    pwa = four_cell.make_system()
    for name in METHODS:
        # The library is the reference: a method the help names refuses to run without x0,
        # every other one refuses x0 (both before any solve).
        if name in required:
            with pytest.raises(MethodError, match="give x0"):
                synthesize_pl(pwa, four_cell.Q, four_cell.R, method=name)
        else:
            with pytest.raises(MethodError, match="do not give x0"):
                synthesize_pl(pwa, four_cell.Q, four_cell.R, method=name, x0=[-4.0, -5.0])


def test_unknown_experiments_are_refused_with_a_suggestion(tmp_path, capsys):
    status, out, err = exit_status(capsys, "reproduce", "--out", tmp_path, "--only", "fourcell")
    assert status == 2 and out == ""
    assert "unknown experiment 'fourcell'; did you mean four_cell?" in err
    with pytest.raises(OptionError, match="unknown experiment 'bogus'; choose from cartpole"):
        reproduce(tmp_path, experiments=["bogus"])
    assert not (tmp_path / "report.md").exists()
    help_text = help_of(capsys, "reproduce")
    assert f"run only these experiments: {', '.join(EXPERIMENTS)}" in help_text
    for name, experiment in EXPERIMENTS.items():     # and what each one runs, at each size
        assert f"{name} {experiment.summary}" in help_text
        assert f"quick (the default): {experiment.quick}" in help_text
        assert f"--full: {experiment.full} ({experiment.full_time})" in help_text


INTERRUPTED_RUN = textwrap.dedent("""
    import signal, sys, time
    # A shell may start background jobs with SIGINT ignored; a user's terminal does not.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from pwaqr_drake import cli, reproduce

    class Slow(reproduce.Experiment):
        def __call__(self, out_dir, full=False, executor=None):
            (out_dir / "slow_started").write_text("")
            time.sleep(60)
            return []

    reproduce.EXPERIMENTS["slow"] = Slow("slow", "Sleeps.", "a minute", "a minute")
    sys.exit(cli.main(["reproduce", "--out", sys.argv[1], "--only", "four_cell", "slow"]))
""")


def test_ctrl_c_in_reproduce_writes_the_partial_report_and_exits_130(tmp_path):
    out = tmp_path / "results"
    process = subprocess.Popen([sys.executable, "-c", INTERRUPTED_RUN, str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = time.monotonic() + 60
    while not (out / "slow_started").exists():
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.1)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=30)
    assert process.returncode == 130
    assert stderr.strip().splitlines()[-1] == (
        f"pwaqr-drake: interrupted during slow; wrote the partial report of 1 finished "
        f"experiment(s) to {out}/report.md")
    assert "Traceback" not in stderr
    results = json.loads((out / "results.json").read_text())
    assert results["partial"] and results["interrupted"] == "slow"
    assert list(results["seconds"]) == ["four_cell"]
    rows = {r["quantity"]: r["ours"] for r in results["rows"]}
    # The four_cell row of a full run (README), rounded there to 4 decimals.
    assert rows["SDP2 cost from [-4, -5]"] == pytest.approx(143.5464, abs=2e-4)
    report = (out / "report.md").read_text()
    assert "Partial report: interrupted during slow; finished: four_cell." in report


def test_output_checks_leave_files_as_they_were(tmp_path):
    existing = tmp_path / "kept.npz"
    existing.write_bytes(b"previous result")
    assert check_writable(existing) == existing and existing.read_bytes() == b"previous result"
    assert check_writable(tmp_path / "new.npz") == tmp_path / "new.npz"
    assert not (tmp_path / "new.npz").exists()
    assert check_writable_folder(tmp_path / "a" / "b").is_dir()
    assert sorted(p.name for p in (tmp_path / "a" / "b").iterdir()) == []
    with pytest.raises(FileAccessError, match="the folder .*missing does not exist"):
        check_writable(tmp_path / "missing" / "r.npz")


def system_file(tmp_path, A="[[1, 0], [0, 1]]", B="[[0], [1]]", extra=""):
    path = tmp_path / "system.yaml"
    path.write_text(f"modes:\n  - A: {A}\n    B: {B}\n{extra}"
                    "costs: {Q: [[1, 0], [0, 1]], R: [[1]]}\n")
    return path


@pytest.mark.parametrize("fields, message", [
    ({"A": "[[1, 0], [0]]"}, r":2: modes\[0\]\.A: row 1 has 1 entry, expected 2$"),
    ({"A": "[[1, O.9], [0, 1]]"}, r":2: modes\[0\]\.A: row 0, column 1: 'O.9' is not a number$"),
    ({"A": "[[1, 0], [1e-3., 1]]"}, r":2: modes\[0\]\.A: row 1, column 0: '1e-3\.' is not a number$"),
    ({"A": "[[1, 0,9], [0, 1]]"}, r":2: modes\[0\]\.A: row 0 has 3 entries, expected 2 \(a decimal comma"),
    ({"A": "[[1, '0,9'], [0, 1]]"}, r"row 0, column 1: '0,9' is not a number \(decimals are written with a point"),
    ({"B": "[0, 1]"}, r":3: modes\[0\]\.B: expected shape \(2, any\), got a flat list of 2 entries; "
                      r"write each row as a list, e.g. \[\[0\], \[1\]\]"),
    ({"A": "[[1, 0], [0, 1]]\n    c: [0, true]"}, r":3: modes\[0\]\.c: entry 1: 'true' is not a number"),
    ({"A": "[[1, 0], [0, 1]]\n    c: [0, [1]]"}, r":3: modes\[0\]\.c: entry 1: expected a number, got a list"),
    ({"A": "\n      - [1, 0]\n      - [0, .inf]"}, r":4: modes\[0\]\.A: row 1, column 1: '\.inf': entries must be finite"),
    ({"extra": "    cel: {lower: [-1, -1], upper: [1, 1]}\n"},
     r":4: modes\[0\]\.cel: unknown key; did you mean 'cell'\? allowed: A, B, c, cell, Q, R"),
    ({"extra": "domian: {lower: [-1, -1], upper: [1, 1]}\n"}, r"domian: unknown key; did you mean 'domain'\?"),
])
def test_file_errors_point_at_the_entry(tmp_path, fields, message):
    with pytest.raises(SystemFileError, match=message):
        load_system(system_file(tmp_path, **fields))


def test_numbers_yaml_reads_as_text_still_load_and_entries_count_from_0(tmp_path):
    # PyYAML reads 1e-3 (no decimal point) as a string; it is a number to a user.
    system = load_system(system_file(tmp_path, A="[[1, 1e-3], [-2E+1, 1]]"))
    np.testing.assert_array_equal(system.pwa.A[0], [[1, 1e-3], [-20, 1]])
    with pytest.raises(SystemFileError, match=r"modes\[0\]\.A: row 1, column 1: 'x'"):
        load_system(system_file(tmp_path, A="[[1, 1e-3], [-2E+1, x]]"))
