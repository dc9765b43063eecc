"""The adversarial soundness table (benchmarks/soundness_table.py) in the suite's size: no
wrong certified answer and no untyped error in any class. Its probes re-check every answer
with code written there (the documented rule, scipy's LPs and SLSQP, sampling), in the unit
problem's coordinates of systems rescaled uniformly and per coordinate."""

import importlib.util
from pathlib import Path

import pytest

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "soundness_table.py"


@pytest.fixture(scope="module")
def table():
    spec = importlib.util.spec_from_file_location("soundness_table", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.run(quick=True)


@pytest.mark.parametrize("name", ["ray", "membership", "cover", "hybrid", "hostile"])
def test_no_wrong_answer_and_no_untyped_error(table, name):
    tally = table[name]
    assert tally["probes"] > 0
    assert tally["wrong"] == 0, tally
    assert tally["untyped"] == 0, tally.get("untyped_errors")
