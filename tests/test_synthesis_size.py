"""Synthesis one size up: the shared successor bounds give the certificate of the pair blocks,
the hub form a certificate within the shared optimum (a restriction), the memory estimate
bounds a measured peak, and a problem too large for the memory limit is refused before
anything is built."""

import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np
import pytest

from pwaqr_drake import synthesize_pl
from pwaqr_drake.errors import OptionError, ProblemTooLargeError, PwaqrValueError
from pwaqr_drake.experiments import synthesis_growth
from pwaqr_drake.model.pwa import PiecewiseAffineSystem
from pwaqr_drake.synthesis import formulation
from pwaqr_drake.synthesis.methods import get_method
from pwaqr_drake.synthesis.size import estimate_memory, memory_limit
from pwaqr_drake.synthesis.successor import HUB_FROM, PairForm, pair_form, shared_modes
from pwaqr_drake.testing import certifiable_family, dare_gain, random_stabilizable_system


def test_shared_successor_bounds_give_the_pair_blocks_certificate():
    pwa = certifiable_family(3, 8, 2)
    Q, R = np.eye(8), np.eye(2)
    pair = synthesize_pl(pwa, Q, R, pair_form="pair")
    shared = synthesize_pl(pwa, Q, R, pair_form="shared")
    assert pair.success and shared.success
    # The same optimum of (23): the objective and the Lyapunov matrices to solver accuracy.
    assert sum(np.trace(w) for w in shared.W) == pytest.approx(
        sum(np.trace(w) for w in pair.W), rel=1e-8)
    for a, b in zip(shared.P, pair.P):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 * np.abs(b).max())
    for a, b in zip(shared.K, pair.K):
        np.testing.assert_allclose(a, b, atol=1e-5)
    assert shared.gains_refined      # the duals of the shared blocks weigh the refinement
    # "auto" shares on systems of 8 states and more: the same problem as "shared".
    auto = synthesize_pl(pwa, Q, R)
    np.testing.assert_allclose(auto.P[0], shared.P[0], rtol=1e-9)


@pytest.mark.parametrize("form", ["shared", "hub"])
def test_shared_and_hub_forms_on_a_linear_system_return_the_dare_solution(form):
    # One pair: the hub's L_0 <= U <= W_0 is the same as L_0 <= W_0, so it is exact here.
    A, B, Q, R = random_stabilizable_system(np.random.default_rng(3), 6, 2)
    K_dare, P_dare = dare_gain(A, B, Q, R)
    result = synthesize_pl(PiecewiseAffineSystem([A], [B]), Q, R, pair_form=form)
    assert result.success
    np.testing.assert_allclose(result.P[0], P_dare, rtol=1e-6)
    np.testing.assert_allclose(result.K[0], K_dare, atol=1e-6)


def test_a_problem_too_large_is_refused_before_it_is_built(monkeypatch):
    small = synthesize_pl(certifiable_family(2, 3, 1), np.eye(3), np.eye(1), memory_limit=1.0)
    assert small.success      # the same limit lets a small problem through

    def never(*args, **kwargs):
        raise AssertionError("the formulation was built")

    monkeypatch.setattr(formulation.Formulation, "__init__", never)
    # One mode, 40 states, 10 inputs: one block of 130 rows in 2040 unknowns, about 5 GB.
    A, B, _, _ = random_stabilizable_system(np.random.default_rng(0), 40, 10)
    start = time.perf_counter()
    with pytest.raises(ProblemTooLargeError,
                       match=r"about [0-9.]+ GB \(1 LMI blocks.*above the limit of 1\.0 GB"):
        synthesize_pl(PiecewiseAffineSystem([A], [B]), np.eye(40), np.eye(10), memory_limit=1.0)
    assert time.perf_counter() - start < 5.0
    assert issubclass(ProblemTooLargeError, PwaqrValueError)
    assert memory_limit(None) > 0 and memory_limit(np.inf) == np.inf


@pytest.mark.parametrize("case, form", [((16, 20, 8), "pair"), ((64, 12, 4), "shared")])
def test_the_problems_that_crashed_a_24_gb_machine_are_refused(monkeypatch, case, form):
    # Clarabel asked for 47 GB (pair form of (16, 20, 8)) and 26 GB (shared (64, 12, 4)).
    monkeypatch.setattr(formulation.Formulation, "__init__", lambda *a, **k: pytest.fail("built"))
    s, n, m = case
    with pytest.raises(ProblemTooLargeError, match="above the limit of 24.0 GB"):
        synthesize_pl(certifiable_family(s, n, m, bounded=True), np.eye(n), np.eye(m),
                      pair_form=form, memory_limit=24.0)


def test_bad_pair_form_and_memory_limit_are_refused():
    assert pair_form("shared") is PairForm.SHARED
    with pytest.raises(OptionError, match="pair_form must be one of"):
        synthesize_pl(certifiable_family(2, 2, 1), np.eye(2), np.eye(1), pair_form="both")
    for bad in (0.0, -1.0, float("nan"), "8"):
        with pytest.raises(OptionError, match="memory_limit"):
            synthesize_pl(certifiable_family(2, 2, 1), np.eye(2), np.eye(1), memory_limit=bad)


@pytest.mark.parametrize("method", ["SDP1", "SDP4"])
def test_shared_form_gives_the_same_bound_from_x0(method):
    # SDP1's cost rows have I, SDP4's gamma I: both in the shared block.
    pwa = certifiable_family(3, 8, 2)
    x0 = np.full(8, 0.3)
    x0[0] = 0.5
    pair, shared = (synthesize_pl(pwa, np.eye(8), np.eye(2), method=method, x0=x0, pair_form=f)
                    for f in ("pair", "shared"))
    assert pair.success and shared.success
    assert shared.gamma == pytest.approx(pair.gamma, rel=1e-7)
    assert shared.cost_bound(x0) == pytest.approx(pair.cost_bound(x0), rel=1e-7)


def _sampled_decrease(result, pwa, Q, R, count=400, seed=1):
    """The largest ``V(x+) - V(x) + x'Qx + u'Ru`` over random states of the cells, relative
    to ``V(x)``: an independent re-check of the certificate by simulation of one step."""
    rng = np.random.default_rng(seed)
    worst = -np.inf
    for _ in range(count):
        x = rng.uniform(-1.5, 1.5, pwa.num_states)
        i = pwa.mode_of(x)
        u = result.K[i] @ x
        after = pwa.A[i] @ x + pwa.B[i] @ u
        j = pwa.mode_of(after)
        change = after @ result.P[j] @ after - x @ result.P[i] @ x + x @ Q @ x + u @ R @ u
        worst = max(worst, change / (x @ result.P[i] @ x))
    return worst


def test_hub_form_certifies_within_the_shared_optimum():
    # The hub form is a restriction of the shared one (docs/math.md, "A common bound"): its
    # optimum of (23) is at most the shared one; on this family it is within 1e-5 relative
    # (measured 4e-6), and its law decreases V by the cost at sampled states.
    pwa = certifiable_family(4, 8, 2, bounded=True)
    Q, R = np.eye(8), np.eye(2)
    shared = synthesize_pl(pwa, Q, R, pair_form="shared")
    hub = synthesize_pl(pwa, Q, R, pair_form="hub")
    assert shared.success and hub.success, hub.message
    trace_shared = sum(np.trace(w) for w in shared.W)
    trace_hub = sum(np.trace(w) for w in hub.W)
    assert trace_hub <= trace_shared * (1 + 1e-8)
    assert trace_hub >= trace_shared * (1 - 1e-5)
    assert not hub.gains_refined          # no pair duals in the hub form
    assert _sampled_decrease(hub, pwa, Q, R) <= 1e-6


def test_auto_form_takes_the_hub_on_complete_pair_sets_of_hub_from_pairs():
    method = get_method("SDP2")
    big, small = certifiable_family(8, 8, 2), certifiable_family(4, 8, 2)
    every = big.all_transitions()
    assert len(every) == HUB_FROM
    assert shared_modes(big, method, every, {}, PairForm.AUTO).hub
    # One pair fewer: mode 0 no longer reaches mode 7 while the others do, so U would bound
    # W_7 by L_0, which no pair asks; the exact shared form is kept.
    assert not shared_modes(big, method, every[1:], {}, PairForm.AUTO).hub
    assert shared_modes(big, method, every[1:], {}, PairForm.HUB).hub
    assert not shared_modes(small, method, small.all_transitions(), {}, PairForm.AUTO).hub
    assert pair_form("hub") is PairForm.HUB


def test_hub_estimate_and_refusal_before_anything_is_built(monkeypatch):
    method = get_method("SDP2")
    pwa = certifiable_family(64, 12, 4, bounded=True)
    every = pwa.all_transitions()
    groups = [(np.arange(12), np.arange(4))]
    hub, shared = (estimate_memory(pwa, method, every, {}, groups,
                                   shared_modes(pwa, method, every, {}, form))
                   for form in (PairForm.HUB, PairForm.SHARED))
    # 128 bound blocks instead of 4096; measured peak 1.29 GB (hub) below the 1.8 GB estimate.
    assert hub.blocks == 64 + 128 and shared.blocks == 64 + 4096
    assert 1.29e9 < hub.total < 2.5e9 < 26e9 < shared.total
    monkeypatch.setattr(formulation.Formulation, "__init__", lambda *a, **k: pytest.fail("built"))
    with pytest.raises(ProblemTooLargeError, match="above the limit of 1.0 GB"):
        synthesize_pl(pwa, np.eye(12), np.eye(4), pair_form="hub", memory_limit=1.0)


def test_hub_bound_from_x0_is_no_lower_than_the_shared_one():
    # SDP1 minimizes gamma >= V(x0) over a smaller feasible set in the hub form.
    pwa = certifiable_family(3, 8, 2)
    x0 = np.full(8, 0.3)
    x0[0] = 0.5
    shared, hub = (synthesize_pl(pwa, np.eye(8), np.eye(2), method="SDP1", x0=x0, pair_form=f)
                   for f in ("shared", "hub"))
    assert shared.success and hub.success
    assert hub.gamma >= shared.gamma * (1 - 1e-7)
    assert hub.gamma <= shared.gamma * (1 + 1e-3)      # measured: 7.1e-5 relative above
    assert hub.cost_bound(x0) <= hub.gamma * (1 + 1e-6)      # the start block (18)


def test_estimate_bounds_the_measured_peak_of_a_hub_synthesis():
    # A fresh process (its VmHWM, peak_resident_memory, is this synthesis's peak): measured
    # 0.31 GB for an estimate of 0.49 GB at (8, 12, 4), 64 pairs, the hub form "auto" takes.
    with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:
        record = pool.submit(synthesis_growth.run_case, (8, 12, 4), "auto", None).result()
    assert record.status is synthesis_growth.CaseStatus.CERTIFIED, record.message
    assert record.peak_memory <= record.estimated_memory <= 2.5 * record.peak_memory
    assert record.worst_sample <= 1e-6


def test_hub_form_with_input_bounds_recentres_and_certifies_the_shared_region():
    # The constraint LMIs and the recentred pass (T_i = chol W_i, U in the coordinates of
    # mode 0) in the hub form: measured rho 7.48918 against 7.48925 for the shared form.
    pwa = certifiable_family(3, 8, 2, bounded=True)
    limits = (-np.ones(2), np.ones(2))
    shared, hub = (synthesize_pl(pwa, np.eye(8), np.eye(2), pair_form=f, input_bounds=limits)
                   for f in ("shared", "hub"))
    assert shared.success and hub.success, hub.message
    assert [p.kind for p in hub.report.passes] == ["first", "recentred"]
    assert hub.region.rho == pytest.approx(shared.region.rho, rel=1e-4)
    # The region's input bound, re-checked at sampled states of its boundary.
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = rng.standard_normal(8)
        i = pwa.mode_of(x)
        x *= np.sqrt(hub.region.rho / (x @ hub.P[i] @ x))
        if pwa.mode_of(x) == i:
            assert np.all(np.abs(hub.K[i] @ x) <= 1 + 1e-6)
