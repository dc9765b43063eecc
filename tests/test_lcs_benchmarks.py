"""The lcs_benchmarks experiment at its default size: the numbers of the README's table."""

import numpy as np

from pwaqr_drake import PiecewiseAffineSystem, box, synthesize_pl
from pwaqr_drake.experiments import lcs_benchmarks
from pwaqr_drake.systems.cdesign import benchmarks
from pwaqr_drake.reproduce import EXPERIMENTS


def test_the_default_size_certifies_one_law_per_benchmark(tmp_path):
    assert EXPERIMENTS["lcs_benchmarks"].module == "lcs_benchmarks"
    result = lcs_benchmarks.run(tmp_path)
    results = {record.name: record for record in result.benchmarks}
    assert set(results) == {"cartpole", "partial_feedback"}
    cartpole, partial = results["cartpole"], results["partial_feedback"]
    assert (cartpole.modes, partial.modes) == (3, 4)
    ours, peer = cartpole.laws
    assert ours.success and not peer.success
    # None of the peer's starts lies in SDP2*'s small region, so no cost is bounded there.
    assert ours.starts_in_region == 0 and ours.worst_bound is None
    assert all(w > 0 for w in ours.half_widths)
    ours, peer, alternated = partial.laws
    assert not ours.success and "not stabilizable" in ours.message
    assert peer.success and 0 < peer.starts_in_region <= lcs_benchmarks.START_COUNT
    assert peer.worst_bound > 0
    # The cone alternation from the published law certifies a larger region on every axis
    # (measured: 7 of the 20 starts in it against 1).
    assert alternated.success and alternated.starts_in_region > peer.starts_in_region
    assert all(a > p for a, p in zip(alternated.half_widths, peer.half_widths))
    # Certified MPC (N = 2) with the alternation's terminal: every start in the certified
    # region has a plan (the law's own plan), the closed loop never exceeds the first plan's
    # cost J_N(x0) and never loses its plan (recursive feasibility).
    mpc = partial.mpc
    assert "cone alternation" in mpc.terminal and mpc.horizon == 2
    assert alternated.starts_in_region <= mpc.feasible <= lcs_benchmarks.START_COUNT
    assert mpc.failed_steps == 0 and 0 < mpc.worst_ratio <= 1 + 1e-9
    assert cartpole.mpc.failed_steps == 0 and cartpole.mpc.terminal == "SDP2*"
    # The judge: every certified grid state recovers on Drake's plant, which recovers from more.
    judge = result.judge
    assert judge.success and judge.certified_half_widths[1] > 0
    certified, both, recovered, size = lcs_benchmarks.judge_summary(judge)
    assert certified >= 1 and both == certified and recovered > certified
    # The Meshcat recording of the plant's run is a standalone page written by the experiment.
    page = (tmp_path / "walled_cartpole.html").read_text()
    assert judge.recording == str(tmp_path / "walled_cartpole.html") and "<html" in page.lower()
    assert "soft walls" in page
    rows = lcs_benchmarks.rows(result)
    assert len(rows) == 12 and rows[2].ours == "not certified"


def test_the_stabilizability_screen_passes_a_stabilizable_model():
    pwa = PiecewiseAffineSystem.from_lcs([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[0.0], [1.0]],
                                         [[1.0, 0.0]], [[0.1]], [0.2],
                                         domain=box(-np.ones(2), np.ones(2)), time_step=0.1)
    assert lcs_benchmarks.unstabilizable_origin_mode(pwa) is None
    unactuated = PiecewiseAffineSystem.from_lcs(np.zeros((2, 2)), [[0.0], [1.0]], [[1.0], [0.0]],
                                                [[1.0, 0.0]], [[1.0]],
                                                domain=box(-np.ones(2), np.ones(2)), time_step=0.1)
    assert "not stabilizable" in lcs_benchmarks.unstabilizable_origin_mode(unactuated)


def test_certified_mpc_by_branch_and_bound_stays_below_its_bound():
    # The search the 576-mode system takes (branch and bound), on the cart-pole (at N = 2: at
    # N = 1 none of the 20 starts has a plan there): the closed-loop cost never exceeds the
    # first plan's certified J_N(x0), and the plans are those of the enumeration.
    system = benchmarks.load("cartpole")
    pwa = system.pwa
    assert pwa.partition
    result = synthesize_pl(pwa, system.Q, system.R, method="SDP2*")
    searched, enumerated = (lcs_benchmarks.certified_mpc(pwa, result, system.Q, system.R,
                                                         "SDP2*", 2, search)
                            for search in ("branch-and-bound", "enumerate"))
    assert searched.search == "branch-and-bound" and searched.feasible == enumerated.feasible >= 1
    assert searched.failed_steps == 0 and 0 < searched.worst_ratio <= 1 + 1e-9
    assert abs(searched.worst_bound - enumerated.worst_bound) <= 1e-6 * enumerated.worst_bound
