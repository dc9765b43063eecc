"""The quick benchmarks run and write the JSON they promise (numbers are not asserted)."""

import importlib.util
import json
from pathlib import Path

import pytest

from pwaqr_drake.experiments import mpc_sections, mpc_vs_sdp
from pwaqr_drake.experiments.box_valkyrie import push_envelope
from pwaqr_drake.experiments.box_valkyrie import robust_baseline as rb
from pwaqr_drake.experiments.box_valkyrie.push_runs import CERTIFIED_FRACTIONS
from pwaqr_drake.experiments.contract import Size
from pwaqr_drake.experiments.registry import benchmark_systems
from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS
from pwaqr_drake.systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY


BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def load(name):
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_mpc_vs_sdp_quick_writes_its_json(tmp_path):
    assert load("mpc_vs_sdp").main(["--quick", "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "mpc_vs_sdp_quick.json").read_text())
    assert saved["quick"] and saved["mpc_solver"] == "bnb"
    systems = benchmark_systems(quick=True)
    names = [s.name for s in systems]
    online = saved["online"]
    for name in (s.name for s in systems if "online" in s.sections):
        rows = [r for r in online if r["system"] == name]
        assert [r["horizon"] for r in rows] == [None, 5]
        assert all(r["median_time"] > 0 for r in rows)
        assert all(status == "optimal" for r in rows[1:] for status in r["statuses"])
    for record in saved["cost"]:
        assert record["system"] in names
        assert len(record["costs"]) == len(record["initial_states"])
        assert all(ratio is not None and ratio["count"] == len(record["costs"])
                   for ratio in record["mpc_over_sdp"].values())
    fig4 = saved["fig4"][0]
    assert len(fig4["best"]) == len(fig4["initial_states"]) == 8
    assert set(fig4["best"]) <= set(fig4["methods"])
    # The side-by-side section: every method on every system, with the reference at 1.
    side = saved["side_by_side"]
    for name in ("four_cell", "pendulum_wall", "spring_wall"):
        rows = {(r["method"], r["horizon"]): r for r in side if r["system"] == name}
        assert rows[("MIQP MPC", 10)]["cost_ratio"] == 1.0
        assert {("certified MPC", h) for h in mpc_sections.QUICK_CERTIFIED_HORIZONS} <= set(rows)
        assert all(r["median_step_time"] > 0 for r in rows.values())
    assert all(check["passed"] for check in saved["certificate_checks"])
    assert {r["solver"] for r in saved["backends"]} >= {"bnb"}
    assert [r["controller"] for r in saved["box_valkyrie"]] == [
        "SDP2* law", "certified MPC", "MIQP MPC"]
    plots = sorted(tmp_path.glob("mpc_*_quick.png"))
    assert len(plots) == 3 and all(p.stat().st_size > 0 for p in plots)
    assert mpc_vs_sdp.summary(saved)


def test_synthesis_scaling_quick_writes_its_json(tmp_path):
    assert load("synthesis_scaling").main(["--quick", "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "synthesis_scaling_quick.json").read_text())
    records = saved["records"]
    assert {(r["solver"], r["pipeline"], r["num_modes"]) for r in records} == {
        (solver, pipeline, s) for solver in ("clarabel", "drake-clarabel")
        for pipeline in ("full", "one pass") for s in (2, 3, 4)}
    for r in records:
        assert r["success"], r          # the family is certifiable by construction
        assert r["num_transitions"] == r["num_modes"] ** 2
        assert 0 < r["solve_time"] <= r["total_time"] and r["iterations"] > 0
    assert (tmp_path / "synthesis_scaling_quick.png").stat().st_size > 0


def test_synthesis_growth_writes_its_json_with_the_ratios(tmp_path):
    # One small case (two fresh processes) keeps this fast; --quick runs four.
    assert load("synthesis_growth").main(["--quick", "--cases", "2,6,2", "--out",
                                          str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "synthesis_growth_quick.json").read_text())
    records = saved["records"]
    assert [r["pair_form"] for r in records] == ["pair", "shared", "hub"]
    for r in records:
        assert r["status"] == "certified", r
        assert r["num_transitions"] == 4 and 0 < r["cpu_time"] and r["wall_time"] > 0
        assert r["peak_memory"] > 0 and r["estimated_memory"] > 0 and r["load_average"] >= 0
        # The estimate is an upper bound of the measured peak (synthesis.size).
        assert r["peak_memory"] <= r["estimated_memory"], r
    ratio = saved["ratios"]["2,6,2"]
    assert ratio["pair"]["wall"] == records[0]["wall_time"] / records[1]["wall_time"]
    # The hub form is a restriction of the shared one: its optimum of (23) is no higher.
    assert ratio["hub"]["trace"] == records[2]["trace"] / records[1]["trace"] <= 1 + 1e-7


def test_law_step_quick_writes_its_json(tmp_path):
    assert load("law_step").main(["--quick", "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "law_step.json").read_text())
    records = {r["system"]: r for r in saved["records"]}
    assert set(records) == {"box_valkyrie", "four_cell"}
    assert (records["box_valkyrie"]["num_states"], records["box_valkyrie"]["num_modes"]) == (12, 4)
    for r in records.values():
        assert r["states_timed"] > 0 and r["law_step_us"] > 0 and r["baseline_mode_of_us"] > 0
        assert len(r["modes_seen"]) >= 2


def test_contact_walls_quick_writes_its_json(tmp_path):
    out = tmp_path / "contact_walls.json"
    assert load("contact_walls").main(["--quick", "--out", str(out)]) == 0
    saved = json.loads(out.read_text())
    assert [s["system"] for s in saved["systems"]] == ["spring_wall", "pendulum_wall"]
    for system in saved["systems"]:
        assert [m["method"] for m in system["methods"]] == ["SDP1*", "SDP2*", "SDP3*", "SDP4*",
                                                             "stabilize"]
        assert system["samples"]["count"] == saved["config"]["sample_count"] == 20
        assert len(system["lqr"]) == 2 and all(r["success"] for r in system["lqr"])


def test_pwa_vs_pl_quick_writes_its_json(tmp_path):
    out = tmp_path / "pwa_vs_pl.json"
    assert load("pwa_vs_pl").main(["--quick", "--out", str(out)]) == 0
    saved = json.loads(out.read_text())
    for system in saved["systems"]:
        assert system["pwa"]["success"] and not system["printed_29_success"]
        assert system["pwa"]["evaluation"]["runs"] == saved["config"]["states"] == 50
        assert len(system["pwa_details"]["q"]) == 2


def test_certified_regions_quick_writes_its_json(tmp_path):
    assert load("certified_regions").main(["--quick", "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "certified_regions_quick.json").read_text())
    records = {r["system"]: r for r in saved["records"]}
    assert set(records) == {"bemporad_morari", "spring_wall", "pendulum_wall",
                            "cartpole_linear", "cartpole_taylor"}
    morari = records["bemporad_morari"]["SDP4_constrained"]
    assert morari["success"] and morari["contains_9_9"]
    assert morari["largest_input_in_region_and_runs"] <= 1.0
    for name in ("cartpole_linear", "cartpole_taylor"):
        assert records[name]["free"]["certified_angle"] > 0
        assert records[name]["constrained"]["attempts"]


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


def test_box_valkyrie_sdp_quick_writes_its_json(tmp_path):
    assert load("box_valkyrie_sdp").main(["--quick", "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "box_valkyrie_sdp_quick.json").read_text())
    assert [(c["case"], c["solver"]) for c in saved["cases"]] == [
        ("decoupled", "clarabel"), ("decoupled, one pass", "clarabel")]
    assert all(c["success"] and c["total_time"] >= c["solve_time"] > 0 for c in saved["cases"])
    # The x/z split: the 12 states in two groups of 6.
    assert sorted(map(len, saved["groups"])) == [6, 6]


def test_conjecture1_quick_writes_its_json(tmp_path):
    out = tmp_path / "conjecture1.json"
    assert load("conjecture1").main(["--quick", "--out", str(out)]) == 0
    saved = json.loads(out.read_text())
    assert saved["config"]["quick"] and saved["config"]["finished_n"] == 8
    assert len(saved["records"]) == 7 * 5 == sum(s["systems"] for s in saved["summary"])
    assert all(s["certified"] == s["systems"] for s in saved["summary"])


def test_cartpole_recovery_quick_writes_its_json(tmp_path):
    out = tmp_path / "cartpole_recovery.json"
    assert load("cartpole_recovery").main(["--quick", "--out", str(out)]) == 0
    saved = json.loads(out.read_text())
    assert [r["controller"] for r in saved["records"]] == ["lqr", "lqr_saturated_100",
                                                           "multimode_SDP2*"]
    assert all(0 < r["fraction_recovered"] <= 1 for r in saved["records"])


@pytest.mark.slow
def test_push_envelope_quick_writes_its_json(tmp_path, monkeypatch, capsys, quick_push_envelope):
    # The run is the session's one quick push envelope (a minute): the command line asks
    # for it with the size and layouts of its flags, prints its summary and its files.
    calls = []

    def run(out, size, layouts=None):
        calls.append((out, size, layouts))
        return quick_push_envelope

    monkeypatch.setattr(push_envelope, "run", run)
    assert load("push_envelope").main(["--quick", "--layouts", "slippery",
                                       "--out", str(tmp_path)]) == 0
    assert calls == [(tmp_path, Size.QUICK, ["slippery"])]
    printed = capsys.readouterr().out
    assert "slippery (quick" in printed and str(quick_push_envelope.json) in printed
    saved = json.loads(quick_push_envelope.json.read_text())
    assert saved["quick"] and [layout["layout"] for layout in saved["layouts"]] == ["slippery"]
    assert quick_push_envelope.figure.stat().st_size > 0


def test_lcs_benchmarks_quick_writes_its_json(tmp_path):
    out = tmp_path / "lcs_benchmarks.json"
    assert load("lcs_benchmarks").main(["--quick", "--out", str(out)]) == 0
    saved = json.loads(out.read_text())
    assert [s["name"] for s in saved["systems"]] == ["cartpole", "partial_feedback"]
    assert [[law["success"] for law in s["laws"]] for s in saved["systems"]] == [
        [True, False], [False, True, True]]
    assert [s["mpc"]["failed_steps"] for s in saved["systems"]] == [0, 0]


def test_mpc_realtime_writes_its_json_with_the_law_step_ratios(tmp_path):
    # One push direction at N = 1 keeps this fast; --quick runs the six at N = 3.
    assert load("mpc_realtime").main(["--quick", "--cases", "slippery:1", "--methods", "bounded",
                                      "exact", "bounded+cuts", "--angles", "0", "--out",
                                      str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "mpc_realtime.json").read_text())
    unit = saved["law_step_us"] * 1e-3                   # ms
    assert unit > 0 and saved["law_step_us_after"] > 0 and saved["period_ms"] == 50.0
    [case] = saved["cases"]
    assert (case["layout"], case["horizon"], case["angles"]) == ("slippery", 1, [0.0])
    assert len(case["certified"]) == 1 and case["certified"][0] > 0
    assert case["terminal_seconds"] > 0 and case["build_seconds"] > 0
    assert list(case["methods"]) == ["bounded", "exact", "bounded+cuts"]
    assert saved["scheduler"].startswith("default") and "disabled" in saved["gc"]
    assert case["methods"]["bounded+cuts"]["prepare_seconds"] > 0
    assert case["methods"]["bounded"]["cuts"] == 0 <= case["methods"]["bounded+cuts"]["cuts"]
    for m in case["methods"].values():
        # Every certified push (the four fractions of the one envelope) recovered, no failed
        # step; one first step per run.
        assert m["all_certified_recovered"] and m["failed_steps"] == 0
        assert m["first"]["count"] == m["cpu_first"]["count"] == len(CERTIFIED_FRACTIONS)
        assert m["all"]["count"] == m["first"]["count"] + m["later"]["count"]
        assert m["cpu_all"]["count"] == m["all"]["count"]
        assert m["first_qps_max"] >= 0 and m["first_cones_max"] >= 0
        assert m["sequences_median"] >= 1
        for key in ("all", "first", "later", "cpu_all", "cpu_first"):
            stats = m[key]
            assert 0 < stats["median_ms"] <= stats["p99_ms"] <= stats["max_ms"]
            for name in ("median", "p99", "max"):     # in units of this run's law step
                assert stats[f"{name}_law_steps"] == pytest.approx(stats[f"{name}_ms"] / unit)


def test_robust_baseline_writes_its_json_and_the_runs_on_perturbed_plants(tmp_path):
    # One push direction and three bisection steps keep this fast (about 25 s); --quick
    # searches the six directions in four steps.
    assert load("robust_baseline").main(["--quick", "--angles", "0", "--steps", "3",
                                         "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "robust_baseline_quick.json").read_text())
    assert saved["quick"] and saved["layout"] == "slippery" and list(saved["envelopes"]) == ["all"]
    params = LAYOUTS["slippery"]
    size = load("robust_baseline").SIZES[True]
    # Per push fraction: every corner body and random body, with every disturbance source.
    plants = (len(SLIPPERY_UNCERTAINTY.corners(params)) + size["bodies"]) * len(
        rb.disturbance_policies(SLIPPERY_UNCERTAINTY, params.time_step, 0))
    envelope = saved["envelopes"]["all"]
    assert envelope["angles"] == [0.0] and envelope["solves"] == 3 and envelope["rate"] == 0.9
    # Bisection in [0, max_speed]: three steps end on a multiple of max_speed / 8.
    assert 0 < envelope["speed"] < params.max_speed
    assert (envelope["speed"] * 8 / params.max_speed) == pytest.approx(
        round(envelope["speed"] * 8 / params.max_speed))
    assert envelope["envelope"][0] >= envelope["speed"] * (1 - 1e-9)
    assert 0 < envelope["rho_min"] <= envelope["rho"] and 0 < envelope["contraction"] < 1
    assert envelope["cpu_seconds"] > 0
    runs = saved["runs"]
    # The law certified on the whole set holds on the plants of the set: no failure, the
    # state in the region at every step.
    assert runs["runs"] == len(size["fractions"]) * plants
    assert runs["failures"] == runs["left_region"] == 0
    assert not any(runs["events"].values())
    assert runs["worst_level"] <= 1 + 1e-6 and 0 <= runs["settled_level"] <= 1
    nominal = saved["nominal"]
    assert nominal["envelope"]["angles"] == [0.0] and nominal["envelope"]["speed"] > 0
    assert nominal["runs"]["runs"] == runs["runs"]
    assert 0 <= nominal["runs"]["left_region"] <= nominal["runs"]["failures"] <= runs["runs"]
    assert nominal["cpu_seconds"] > 0


def test_robust_error_bound_quick_writes_its_json(tmp_path):
    # N = 2 on 30 % of the whole set: beyond the whole-cell tube, certified with the split
    # bound, and the corner bodies on the 20-state plant (about 3 s).
    assert load("robust_error_bound").main(["--quick", "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "robust_error_bound_quick.json").read_text())
    (row,) = saved["rows"]
    assert row["horizon"] == 2 and row["share"] == 0.3 and not row["whole_cell"]["certified"]
    bound = row["bound"]
    assert 0 < bound["vertical"] < bound["horizontal"] <= 1
    assert bound["envelope"][0] > 1.0
    assert row["plant"]["runs"] == 16 * 5 and row["plant"]["failed"] == 0
    assert row["closed_loop"]["failures"] == 0


def test_robust_dual_mode_quick_writes_its_json(tmp_path):
    # One push at 0.999 of the envelope at 0 degrees on vertex plants (about 6 s of CPU time):
    # N = 3 planned steps (first, then the tail at horizons 2 and 1), then the terminal law.
    module = load("robust_dual_mode")
    assert module.main(["--quick", "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "robust_dual_mode_quick.json").read_text())
    row = saved["dual_mode"]["default"]
    assert list(saved["dual_mode"]) == ["default"]
    assert 1.5 < row["envelope"][0] < 2.0 and row["terminal_rows"] > 0
    loop = row["closed_loop"]
    assert loop["runs"] == 1 and loop["failures"] == 0 and loop["restarts"] == 0
    counts = {kind: loop["wall"][kind]["count"] for kind in loop["wall"]}
    assert counts == {"first": 1, "later_h2": 1, "later_h1": 1, "terminal": module.STEPS - 3,
                      "later": 2, "planned": 3, "all": module.STEPS}
    assert all(0 < s["median_ms"] <= s["p95_ms"] <= s["max_ms"] for s in loop["cpu"].values())
    old = saved["baselines"]["old_tube"]
    assert old["share"] == module.OLD_SHARE and old["closed_loop"]["failures"] == 0
    assert set(old["closed_loop"]["wall"]) == {"first", "shift", "planned", "all"}
    assert saved["baselines"]["nominal"]["envelope"][0] == pytest.approx(2.0, abs=1e-6)
