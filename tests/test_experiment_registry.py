"""The experiments' one home: the table of benchmark systems, run() and rows() per experiment."""

import ast
import dataclasses
import importlib
import inspect
import typing
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pwaqr_drake.errors import OptionError
from pwaqr_drake.experiments import four_cell
from pwaqr_drake.experiments.contract import (DEFAULT_SIZE, MODULES, Measurement, Size,
                                              experiment_size)
from pwaqr_drake.experiments.report import Row
from pwaqr_drake.experiments.registry import benchmark_systems
from pwaqr_drake.reproduce import EXPERIMENTS
from pwaqr_drake.systems import four_cell as four_cell_system


EXPERIMENTS_DIR = Path(__file__).resolve().parents[1] / "pwaqr_drake" / "experiments"


def _modules_with_run():
    """The modules of ``experiments/`` that define a top-level ``run`` (read with ast)."""
    found = set()
    for path in EXPERIMENTS_DIR.rglob("*.py"):
        tree = ast.parse(path.read_text())
        if any(isinstance(node, ast.FunctionDef) and node.name == "run" for node in tree.body):
            found.add(".".join(path.relative_to(EXPERIMENTS_DIR).with_suffix("").parts))
    return found


def test_every_experiment_is_registered_and_reproduce_runs_registered_ones():
    assert _modules_with_run() == set(MODULES)
    assert {experiment.module for experiment in EXPERIMENTS.values()} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_every_experiment_meets_the_contract(name, tmp_path):
    # run(out_dir, size=DEFAULT_SIZE, <own keywords with defaults>) -> a frozen result
    # (frozen=True, eq=False) and rows(that result) -> list of Row.
    module = importlib.import_module(f"pwaqr_drake.experiments.{name}")
    parameters = list(inspect.signature(module.run).parameters.values())
    assert [p.name for p in parameters[:2]] == ["out_dir", "size"], name
    assert parameters[1].default is DEFAULT_SIZE is Size.QUICK
    assert all(p.default is not p.empty for p in parameters[1:]), name
    result = typing.get_type_hints(module.run)["return"]
    assert dataclasses.is_dataclass(result), name
    assert result.__dataclass_params__.frozen and not result.__dataclass_params__.eq, name
    (parameter,) = inspect.signature(module.rows).parameters
    hints = typing.get_type_hints(module.rows)
    assert hints[parameter] is result and hints["return"] == list[Row], name
    # One size vocabulary: an unknown size is refused before any work.
    with pytest.raises(OptionError, match="size must be one of quick, full"):
        module.run(tmp_path, "default")


def test_a_measurement_is_read_only_all_the_way_down(tmp_path):
    document = {"records": [{"x": 1.0}], "note": "n"}
    result = Measurement.of("law_step", Size.QUICK, document, tmp_path / "m.json")
    with pytest.raises(TypeError):
        result.document["records"][0]["x"] = 2.0
    with pytest.raises(TypeError):
        result.document["note"] = "changed"
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.size = Size.FULL
    assert result.document["records"][0]["x"] == 1.0 and document["records"][0]["x"] == 1.0
    assert experiment_size("full") is Size.FULL and experiment_size(Size.QUICK) is Size.QUICK


@pytest.mark.parametrize("quick", [True, False])
def test_the_benchmark_states_lie_in_each_domain_and_bounds(quick):
    systems = benchmark_systems(quick)
    assert [s.name for s in systems] == ["four_cell", "pendulum_wall", "spring_wall"]
    for system in systems:
        pwa = system.make()
        assert system.Q.shape == (pwa.num_states,) * 2 and system.R.shape == (pwa.num_inputs,) * 2
        for states in (system.states, system.grid_states):
            if states is None:
                assert not system.sections
                continue
            assert states.shape[1] == pwa.num_states
            assert len(states) == 2 if quick else len(states) >= 6
            # Every initial state lies in a cell (an independent membership test per cell).
            for x in states:
                assert any(np.all(cell.A() @ x <= cell.b() + 1e-9) for cell in pwa.cells), x
            if system.state_bounds is not None:
                lower, upper = map(np.asarray, system.state_bounds)
                assert np.all((lower <= states) & (states <= upper))
    four = systems[0]
    # The comparison takes every other state of the sections' 4 x 4 grid (the full run).
    if not quick:
        assert len(four.grid_states) == 16 and np.array_equal(four.states, four.grid_states[::2])


def test_benchmark_systems_compare_by_identity_and_print_short():
    system = benchmark_systems(True)[0]
    assert system != replace(system) and system == system
    text = repr(system)
    assert text.startswith("BenchmarkSystem(") and "-4." not in text and len(text) < 600


def test_four_cell_rows_put_the_papers_numbers_beside_ours(tmp_path):
    runs = (four_cell.MethodRun("SDP1", True, "", 145.4, 151.8, 151.8),
            four_cell.MethodRun("SDP3", False, "infeasible", None, None, None))
    rows = four_cell.rows(four_cell.FourCellResult(x0=(-4.0, -5.0), runs=runs,
                                                   figure=Path(tmp_path / "f.png")))
    assert [(r.quantity, r.ours, r.paper) for r in rows] == [
        ("SDP1 cost from [-4, -5]", 145.4, four_cell_system.PAPER_COSTS["SDP1"]),
        ("SDP1 certified bound from [-4, -5]", 151.8, four_cell_system.PAPER_GAMMA),
        ("SDP3 cost from [-4, -5]", "FAILED", four_cell_system.PAPER_COSTS["SDP3"])]
    assert rows[2].note == "infeasible"


def test_mpc_baseline_rows_name_each_system_and_controller():
    from types import SimpleNamespace

    from pwaqr_drake.experiments import mpc_baseline
    from pwaqr_drake.experiments.comparison import BackendRecord, MethodRecord, PushRecord

    four = benchmark_systems(True)[0]
    record = MethodRecord("four_cell", "MIQP MPC", 10, (1.0, 2.0), 0.01, 0.02, 1.0, 0, 1.0,
                          "bnb")
    check = SimpleNamespace(passed=True, worst=-1e-3, worst_bound_ratio=0.5)
    backend = BackendRecord("pendulum_wall", 10, "bnb", (0.5, 1.5), (True, False),
                            (True, True), ("optimal", "limit"), (1.0, 2.0), "")
    push = PushRecord("SDP2* law", None, (1.0,), (True,), (3.0,), 1.0, 1e-5, 2e-5, None, None,
                      None)
    result = mpc_baseline.MPCBaselineResult(
        (mpc_baseline.SystemComparison(four, (record,), {1: check}),), (backend,), (push,))
    rows = mpc_baseline.rows(result)
    assert {r.experiment for r in rows} == {"mpc"}
    assert [(r.quantity, r.ours) for r in rows] == [
        ("four_cell: MIQP MPC N=10: closed-loop cost / MIQP MPC(N=10), median over 2 states",
         1.0),
        ("four_cell: certified MPC N=1: sampled J_N decrease", "passed"),
        ("pendulum_wall: MIQP N=10 (DARE + terminal set), bnb: max seconds", 1.5),
        ("box_valkyrie (braced floor): SDP2* law: pushes recovered (largest m/s), cost sum",
         "1/1 (1), 3")]
    assert rows[2].note == "proven optimal 1/2, feasible 2"
