"""Results know what they certify: every consumer refuses another system, other costs or
fewer gaps (MismatchError naming what differs) and accepts the same model rebuilt."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pwaqr_drake import (MismatchError, PiecewiseAffineSystem, box, certify_gains, synthesize_pl,
                         synthesize_pwa)
from pwaqr_drake.analysis.region import certified_region
from pwaqr_drake.cli import main
from pwaqr_drake.fileio import SystemFileError, load_system
from pwaqr_drake.result_file import load_result, save_result
from pwaqr_drake.model.fingerprint import Fingerprint
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.terminal import certified_terminal
from pwaqr_drake.systems import bemporad_morari as bm
from pwaqr_drake.systems import four_cell

from test_region import gapped_line

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "four_cell.yaml"


@pytest.fixture(scope="module")
def sdp2():
    pwa = bm.make_system()
    result = synthesize_pl(pwa, bm.Q, bm.R)
    assert result.success
    return pwa, result


def scaled(pwa, factor):
    """``pwa`` with every ``A_i`` scaled by ``factor`` (same shapes, cells and domain)."""
    return PiecewiseAffineSystem([factor * a for a in pwa.A], pwa.B, pwa.c, pwa.cells,
                                 pwa.domain)


def three_modes():
    """The Bemporad-Morari dynamics with the cell x_1 <= 0 split at x_2 = 0: 3 modes."""
    L = bm.STATE_LIMIT
    left = bm.rotation(-bm.ANGLE)
    return PiecewiseAffineSystem(
        [bm.rotation(bm.ANGLE), left, left], [bm.B] * 3,
        cells=[box([0.0, -L], [L, L]), box([-L, -L], [0.0, 0.0]), box([-L, 0.0], [0.0, L])],
        domain=box([-L, -L], [L, L]))


def test_another_A_is_refused_and_would_let_V_rise(sdp2):
    pwa, result = sdp2
    other = scaled(pwa, 1.5)
    # Why it must be refused: on the other system the law and V do not satisfy (13)
    # (V(x+) - V(x) + l(x, u) <= 0) at sampled states of the domain.
    X = np.random.default_rng(0).uniform(-10.0, 10.0, (400, 2))
    rise = []
    for x in X:
        i, u = other.mode_of(x), result.law(x)
        x_next = other.step(x, u)
        j = other.mode_of(x_next) if np.all(np.abs(x_next) <= 10.0) else i
        rise.append(x_next @ result.P[j] @ x_next - x @ result.P[i] @ x + x @ x + u @ u)
    assert max(rise) > 0
    with pytest.raises(MismatchError, match="mode 0: A differs; mode 1: A differs"):
        certified_region(result, other)
    with pytest.raises(MismatchError, match="mode 1: A differs"):
        CertifiedMPC(other, result, 1, bm.Q, bm.R)
    with pytest.raises(MismatchError, match="mode 0: A differs"):
        certified_terminal(other, result)


@pytest.mark.parametrize("costs, named", [((2.0, 1.0), "Q of mode 0 differs"),
                                          ((1.0, 3.0), "R of mode 0 differs")])
def test_certified_mpc_refuses_other_costs(sdp2, costs, named):
    pwa, result = sdp2
    Q, R = costs[0] * bm.Q, costs[1] * bm.R
    with pytest.raises(MismatchError, match=named):
        CertifiedMPC(pwa, result, 1, Q, R)
    # One matrix per mode is the same cost as the shared one.
    CertifiedMPC(pwa, result, 1, [bm.Q, bm.Q], [bm.R, bm.R])


def test_a_two_mode_result_on_a_three_mode_system_is_a_mismatch_not_an_index_error(sdp2):
    _, result = sdp2
    named = "the system has 3 modes, the result certifies 2"
    with pytest.raises(MismatchError, match=named):
        certified_region(result, three_modes())
    with pytest.raises(MismatchError, match=named):
        CertifiedMPC(three_modes(), result, 1, bm.Q, bm.R)


def test_other_results_and_objects_without_a_fingerprint(sdp2):
    pwa, result = sdp2
    gains = certify_gains(pwa, result.K, bm.Q, bm.R)
    assert gains.success
    assert 0 < certified_region(gains, pwa).rho < np.inf   # its own system is accepted
    with pytest.raises(MismatchError, match="mode 1: A differs"):
        certified_region(gains, scaled(pwa, 1.5))
    with pytest.raises(MismatchError, match="mode 0: A differs"):
        synthesize_pwa(scaled(pwa, 1.2), bm.Q, bm.R, start=result, max_iterations=1)

    seed = synthesize_pl(scaled(pwa, 0.9), bm.Q, bm.R, method="SDP4", x0=np.ones(2),
                         input_bounds=bm.INPUT_BOUNDS)
    assert seed.success
    with pytest.raises(MismatchError, match="multipliers_from certifies other data: mode 0"):
        bm.synthesize(method="SDP4", x0=np.ones(2), multipliers_from=seed)

    class Bare:  # a law, P and transitions, but nothing that says for which system
        law, P, transitions, success, method = result.law, result.P, result.transitions, True, "x"
    with pytest.raises(MismatchError, match="records no fingerprint"):
        certified_region(Bare(), pwa)


def test_an_experiment_that_takes_the_system_apart_refuses_other_costs():
    from pwaqr_drake.experiments.contact_walls import sample_record
    from pwaqr_drake.systems import spring_wall

    pwa = spring_wall.make_system()
    other = synthesize_pl(pwa, 2 * spring_wall.Q, spring_wall.R, method="SDP2*")
    assert other.success
    with pytest.raises(MismatchError, match="Q of mode 0 differs; Q of mode 1 differs"):
        sample_record(pwa, spring_wall, other, np.zeros((1, 2)))


def test_fewer_gaps_than_the_synthesis_had_are_refused():
    # The synthesis of test_gap_rows_keep_successors_out_of_a_gap: certified with the gap.
    pwa, gap = gapped_line(0.9)
    limits = ([-10.0], [10.0])
    seeing = synthesize_pl(pwa, np.eye(1), 3 * np.eye(1), method="SDP4", x0=[0.9],
                           input_bounds=limits, gaps=[gap])
    assert seeing.success, seeing.message
    with pytest.raises(MismatchError, match="gap 0 of the synthesis is not among the given"):
        certified_region(seeing, pwa, input_bounds=limits)
    assert certified_region(seeing, pwa, input_bounds=limits, gaps=[gap]).rho == pytest.approx(
        seeing.region.rho, rel=1e-12)
    fingerprint = seeing.fingerprint
    fingerprint.check(pwa, input_bounds=limits, gaps=[gap])
    with pytest.raises(MismatchError, match="input bounds differ"):
        fingerprint.check(pwa, input_bounds=([-5.0], [5.0]))
    with pytest.raises(MismatchError, match="state constraints differ"):
        fingerprint.check(pwa, state_constraints=(np.eye(1), np.ones(1)))


def test_a_saved_result_refuses_another_system(tmp_path, sdp2):
    pwa, result = sdp2
    save_result(tmp_path / "r.npz", result)
    saved = load_result(tmp_path / "r.npz")
    with pytest.raises(MismatchError, match="mode 0: A differs"):
        saved.control_law(scaled(pwa, 1.5))
    with pytest.raises(MismatchError, match="the system has 3 modes"):
        saved.cost_bound(three_modes(), [1.0, 1.0])
    with pytest.raises(MismatchError, match="R of mode 1 differs"):
        saved.check(pwa, bm.Q, [bm.R, 2 * bm.R])
    assert saved.cost_bound(bm.make_system(), [1.0, 1.0]) == result.cost_bound([1.0, 1.0])


def test_a_result_file_without_a_fingerprint_or_with_a_broken_one_is_refused(tmp_path, sdp2):
    pwa, result = sdp2
    save_result(tmp_path / "r.npz", result)
    with np.load(tmp_path / "r.npz") as data:
        arrays = {key: data[key] for key in data.files}
    metadata = json.loads(str(arrays.pop("metadata")))
    del metadata["fingerprint"]   # as written before fingerprints were stored
    np.savez(tmp_path / "old.npz", metadata=json.dumps(metadata), **arrays)
    old = load_result(tmp_path / "old.npz")
    assert old.metadata["method"] == "SDP2" and old.fingerprint is None
    with pytest.raises(SystemFileError, match="records no fingerprint"):
        old.control_law(pwa)
    for broken in ({"num_modes": 2}, dict(result.fingerprint.to_json(), modes=[["x"]] * 2)):
        metadata["fingerprint"] = broken
        np.savez(tmp_path / "broken.npz", metadata=json.dumps(metadata), **arrays)
        with pytest.raises(SystemFileError, match="fingerprint is malformed"):
            load_result(tmp_path / "broken.npz")


def test_the_same_system_reloaded_is_accepted(tmp_path):
    first, second = load_system(EXAMPLE), load_system(EXAMPLE)
    result = synthesize_pl(first.pwa, first.Q, first.R)
    assert result.success
    save_result(tmp_path / "r.npz", result)
    saved = load_result(tmp_path / "r.npz")
    x0 = four_cell.PAPER_X0
    assert saved.cost_bound(second.pwa, x0) == result.cost_bound(x0)
    np.testing.assert_array_equal(saved.control_law(second.pwa)(x0), result.law(x0))
    # The code-built model and the file are the same model, up to the last bit.
    built = four_cell.make_system()
    assert (certified_region(result, built).rho == certified_region(result, second.pwa).rho
            == certified_region(result, first.pwa).rho)
    mpc = CertifiedMPC(built, result, 1, four_cell.Q, four_cell.R)
    assert mpc.solve(x0).cost <= result.cost_bound(x0) * (1 + 1e-9)
    fingerprint = Fingerprint.of(built, four_cell.Q, four_cell.R)
    assert (fingerprint.modes, fingerprint.domain, fingerprint.Q, fingerprint.R) == (
        result.fingerprint.modes, result.fingerprint.domain, result.fingerprint.Q,
        result.fingerprint.R)


def run_simulate(system, result):
    return subprocess.run([sys.executable, "-m", "pwaqr_drake.cli", "simulate", str(system),
                           str(result), "--x0=-4,-5", "--steps", "20"],
                          capture_output=True, text=True, timeout=120)


def test_cli_simulate_refuses_a_system_the_result_does_not_certify(tmp_path, capsys):
    system = load_system(EXAMPLE)
    result = synthesize_pl(system.pwa, system.Q, system.R)
    save_result(tmp_path / "r.npz", result)
    # The example file with mode 0's A scaled by 1.5, and with Q doubled.
    text = EXAMPLE.read_text()
    A_0 = "[[-0.04, -0.461], [-0.139, 0.341]]"
    assert A_0 in text and "Q: [[1, 0], [0, 1]]" in text
    (tmp_path / "other.yaml").write_text(text.replace(A_0, str((1.5 * np.array(
        json.loads(A_0))).tolist())))
    (tmp_path / "costs.yaml").write_text(text.replace("Q: [[1, 0], [0, 1]]",
                                                      "Q: [[2, 0], [0, 2]]"))
    for path, named in ((tmp_path / "other.yaml", "mode 0: A differs"),
                        (tmp_path / "costs.yaml", "Q of mode 0 differs")):
        completed = run_simulate(path, tmp_path / "r.npz")
        assert completed.returncode == 2, completed.stdout + completed.stderr
        assert "Traceback" not in completed.stderr and named in completed.stderr
        assert len(completed.stderr.strip().splitlines()) == 1
        assert "certified bound" not in completed.stdout
    assert main(["simulate", str(EXAMPLE), str(tmp_path / "r.npz"), "--x0=-4,-5"]) == 0
    assert "certified bound" in capsys.readouterr().out
