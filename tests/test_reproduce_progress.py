"""The main job's progress and report: the heartbeat, Drake's solver lines, the size labels,
and the independent parts on an executor (a Dask LocalCluster)."""

import json
import logging
import os
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest
from tqdm import tqdm

from pwaqr_drake.experiments import progress
from pwaqr_drake.experiments.progress import (Heartbeat, SolverNotes, elapsed_text, heartbeat,
                                              stage)
from pwaqr_drake.experiments.report import Row
from pwaqr_drake.reproduce import EXPERIMENTS, Experiment, reproduce

ROOT = str(Path(__file__).resolve().parents[1])


class TimedLines:
    """A file that keeps each line written and when (seconds after it was made)."""

    def __init__(self):
        self.start, self.lines = time.monotonic(), []

    def write(self, text):
        if text.strip():
            self.lines.append((time.monotonic() - self.start, text.strip()))

    def flush(self):
        pass


def test_a_slow_step_prints_its_stage_within_the_interval():
    out = TimedLines()
    with Heartbeat("slow step", interval=0.1, file=out):
        stage("napping")
        time.sleep(0.55)
    times = [t for t, _ in out.lines]
    assert out.lines[0][1] == "slow step: napping, 0 s elapsed"
    assert len(times) >= 4
    # Never silent much longer than the interval (scheduling slack on a loaded machine).
    assert times[0] < 0.3 and max(np.diff(times)) < 0.3
    count = len(out.lines)
    time.sleep(0.25)
    assert len(out.lines) == count     # it stops with the block
    assert stage("outside any heartbeat") is None


HELD_LOCK = """
import ctypes, sys, time
from pwaqr_drake.experiments.progress import Heartbeat, stage
with Heartbeat("solver", interval=0.4):
    stage("one long call")
    start = time.monotonic()
    ctypes.PyDLL(None).sleep(3)    # C's sleep through PyDLL keeps the interpreter lock
    print(f"held {time.monotonic() - start:.1f}", file=sys.stderr, flush=True)
"""


def test_a_call_holding_the_interpreter_lock_is_not_silent():
    completed = subprocess.run([sys.executable, "-c", HELD_LOCK], capture_output=True,
                               text=True, timeout=60, env={**os.environ, "PYTHONPATH": ROOT})
    lines = completed.stderr.splitlines()
    held = lines.index("held 3.0")
    # No Python thread ran for those 3 s; the watchdog process printed the stage.
    during = [line for line in lines[:held] if "still in one call" in line]
    assert len(during) >= 2, completed.stderr
    assert during[0].startswith("solver: one long call, 0 s elapsed; still in one call")


def test_the_heartbeat_names_the_innermost_plain_tqdm_bar():
    out = TimedLines()
    with tqdm(total=9, desc="opened before", disable=False) as outer:
        with Heartbeat("push_envelope", interval=0.1, file=out):
            with tqdm(total=6, desc="rung") as rung:
                rung.update(2)
                time.sleep(0.25)
    outer.close()
    assert out.lines[-1][1] == "push_envelope: running (rung 2/6), 0 s elapsed"


def test_a_bar_is_redrawn_while_a_call_runs():
    class Bar:
        refreshes = 0

        def refresh(self):
            self.refreshes += 1

    bar = Bar()
    with heartbeat(bar, period=0.05):
        time.sleep(0.4)
    done = bar.refreshes
    time.sleep(0.15)
    assert done >= 4 and bar.refreshes == done


def test_elapsed_text():
    assert [elapsed_text(s) for s in (0.4, 12, 80, 3725)] == ["0 s", "12 s", "1 min 20 s",
                                                              "1 h 2 min"]


def test_drakes_solver_lines_are_counted_not_printed():
    drake = logging.getLogger("drake")
    seen = []
    handler = logging.Handler()
    handler.emit = lambda record: seen.append(record.getMessage())
    drake.addHandler(handler)
    try:
        with SolverNotes() as outer:
            drake.info("Clarabel returns NumericalError")
            with progress.solver_notes_counted() as inner:     # an experiment's own count
                drake.info("Clarabel returns NumericalError")
                drake.info("Meshcat listening for connections at http://localhost:7000")
            drake.info("something else")
            drake.warning("Clarabel returns NumericalError")   # warnings always pass
        drake.info("Clarabel returns NumericalError")           # the filter is gone
    finally:
        drake.removeHandler(handler)
    assert seen == ["something else", "Clarabel returns NumericalError",
                    "Clarabel returns NumericalError"]
    assert (outer.count, inner.count) == (3, 2)
    assert outer.summary().startswith("2 solver status lines (each solve's status is read")
    assert progress._drop_solver_notes not in drake.filters


@pytest.fixture
def fake_experiment(monkeypatch):
    """A registered experiment of a fake module whose run() records its arguments."""
    calls = []
    module = types.ModuleType("pwaqr_drake.experiments.fake_for_tests")

    def run(out_dir, quick=True, executor=None):
        calls.append((quick, executor))
        stage("sleeping")
        time.sleep(0.3)
        return 2.0 if quick else 3.0

    module.run = run
    module.rows = lambda result: [Row("fake", "value", result)]
    monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setitem(EXPERIMENTS, "fake", Experiment(
        "fake_for_tests", "A fake.", default="two", full="three", parallel=True))
    return calls


@pytest.mark.parametrize("full, size, value", [(False, "default", 2.0), (True, "full", 3.0)])
def test_every_row_says_which_size_produced_it(tmp_path, fake_experiment, capsys, full, size,
                                               value):
    executor = object()
    rows = reproduce(tmp_path, full=full, experiments=["fake"], executor=executor,
                     heartbeat=0.1)
    assert fake_experiment == [(not full, executor)]
    assert [(r.size, r.ours) for r in rows] == [(size, value)]
    report = (tmp_path / "report.md").read_text()
    assert "| experiment | size | quantity | ours | paper | note |" in report
    assert f"| fake | {size} | value | {value:.4f} | — |  |" in report
    assert f"- **fake** (0 s): {size}: {'three' if full else 'two'}" in report
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["size"] == size and results["rows"][0]["size"] == size
    assert "fake: sleeping, 0 s elapsed" in capsys.readouterr().err


def test_an_experiment_without_executor_support_runs_serially(tmp_path, fake_experiment,
                                                              monkeypatch):
    monkeypatch.setitem(EXPERIMENTS, "fake", Experiment("fake_for_tests", "A fake.", "two",
                                                        "three", parallel=False))
    reproduce(tmp_path, experiments=["fake"], executor=object())
    assert fake_experiment == [(True, None)]


def test_box_valkyrie_pushes_on_a_dask_local_cluster_equal_the_serial_ones():
    pytest.importorskip("distributed")
    from pwaqr_drake.experiments.box_valkyrie import recovery as experiment
    from pwaqr_drake.experiments.sweep import dask_client

    law, pushes = experiment.no_contact_lqr(), [0.4, 0.9]
    serial = experiment.push_sweep(law, pushes, steps=40)
    # Worker processes: the law and the parameters travel pickled.
    client, close = dask_client("local", workers=1)
    try:
        remote = experiment.push_sweep(law, pushes, steps=40, executor=client)
    finally:
        close()
    assert [r.push for r in remote] == pushes
    assert [r.cost for r in remote] == pytest.approx([r.cost for r in serial], rel=1e-12)
    assert [r.max_com_x for r in remote] == [r.max_com_x for r in serial]
    assert serial[0].max_com_x > 0.0      # the push moved the body


def test_progress_module_holds_one_heartbeat_register():
    # stage() reaches the innermost heartbeat only.
    outer, inner = TimedLines(), TimedLines()
    with Heartbeat("outer", interval=10, file=outer) as a:
        with Heartbeat("inner", interval=10, file=inner) as b:
            stage("deep")
        stage("shallow")
    assert (a.stage, b.stage) == ("shallow", "deep") and not progress._active
