"""The quick benchmarks run and write the JSON they promise (numbers are not asserted)."""

import importlib.util
import json
from pathlib import Path


BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def load(name):
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_mpc_vs_sdp_quick_writes_its_json(tmp_path):
    benchmark = load("mpc_vs_sdp")
    document = benchmark.run(quick=True, out=tmp_path)
    saved = json.loads(Path(document["json"]).read_text())
    assert saved["quick"] and saved["mpc_solver"] == "bnb"
    names = [s.name for s in benchmark.SYSTEMS]
    online = saved["online"]
    for name in (s.name for s in benchmark.SYSTEMS if "online" in s.sections):
        rows = [r for r in online if r["system"] == name]
        assert [r["horizon"] for r in rows] == [None, 5]
        assert all(r["median_time"] > 0 for r in rows)
        assert all(status == "kSolutionFound" for r in rows[1:] for status in r["statuses"])
    for record in saved["cost"]:
        assert record["system"] in names
        assert len(record["costs"]) == len(record["initial_states"])
        assert all(ratio is not None and ratio["count"] == len(record["costs"])
                   for ratio in record["mpc_over_sdp"].values())
    fig4 = saved["fig4"][0]
    assert len(fig4["best"]) == len(fig4["initial_states"]) == 8
    assert set(fig4["best"]) <= set(fig4["methods"])
    assert all(Path(p).stat().st_size > 0 for p in document["plots"])
    assert benchmark.summary(saved)


def test_synthesis_scaling_quick_writes_its_json(tmp_path):
    document = load("synthesis_scaling").run(quick=True, out=tmp_path)
    saved = json.loads(Path(document["json"]).read_text())
    records = saved["records"]
    assert {(r["transition_set"], r["num_modes"]) for r in records} == {
        (t, s) for t in ("all", "neighbours") for s in (2, 3, 4)}
    for r in records:
        expected = r["num_modes"] ** 2 if r["transition_set"] == "all" else 3 * r["num_modes"] - 2
        assert r["num_transitions"] == expected
        assert r["build_time"] > 0 and r["solve_time"] > 0
    assert Path(document["plot"]).stat().st_size > 0


def test_certify_gains_quick_writes_its_json(tmp_path):
    document = load("certify_gains").run(quick=True, out=tmp_path)
    saved = json.loads(Path(document["json"]).read_text())
    assert [r["system"] for r in saved["small"]] == ["four_cell", "spring_wall"]
    for r in saved["small"]:
        assert r["local"]["success"] and r["sdp1"]["success"] and r["sdp2"]["success"]
        assert r["local_over_sdp1"] >= 1 - 1e-8
    for r in saved["synthetic"]:
        assert r["certify"]["cpu_seconds"] > 0 and r["sdp2"] is not None
        if r["trace_w_ratio"] is not None:
            assert r["trace_w_ratio"] <= 1 + 1e-8
