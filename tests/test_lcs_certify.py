"""Certifying contact-aware laws on cone modes: the cone S-procedure and a common V of
:func:`pwaqr_drake.certify_gains`, checked along simulated closed-loop runs."""

import numpy as np
import pytest

from pwaqr_drake import CertifiedMPC, PiecewiseAffineSystem, box, certify_gains
from pwaqr_drake.model.control import lqr
from pwaqr_drake.synthesis.local import synthesize_local
from pwaqr_drake.systems import cdesign


def decrease_along_runs(pwa, law_gains, offsets, P, Q, R, starts, steps):
    """The worst ``(V(x+) - V(x) + x'Qx + u'Ru) / (V(x+) + V(x) + stage)`` along closed-loop runs
    from ``starts`` while they stay in the domain (the reference the SDP's certificate must
    agree with), until ``|x| < 1e-4``: nearer the origin the absolute membership tolerance of
    the cells (1e-9) is no longer small next to ``|x|``, and a state that tolerance puts in a
    cone it lies just outside of is not covered by that cone's S-procedure (docs/lcs.md)."""
    worst = -np.inf
    for x in starts:
        for _ in range(steps):
            i = pwa.locate(x)
            if i < 0 or np.linalg.norm(x) < 1e-4:
                break
            u = law_gains[i] @ x + offsets[i]
            successor = pwa.step(x, u)
            j = pwa.locate(successor)
            if j < 0:
                break
            stage = x @ Q[i] @ x + u @ R[i] @ u
            now, after = x @ P[i] @ x, successor @ P[j] @ successor
            worst = max(worst, (after - now + stage) / max(after + now + stage, 1e-300))
            x = successor
    return worst


def test_the_partial_feedback_law_needs_and_gets_the_cone_s_procedure():
    system = cdesign.load("partial_feedback")
    pwa = system.pwa
    K, b = pwa.lcs.contact_aware_law(*system.contact_law)
    # The middle cart is unactuated and unobserved: with no contact its velocity is constant,
    # so no decrease holds on all of R^n; on the cones (and their successors) it does.
    assert not certify_gains(pwa, K, system.Q, system.R, b=b).success
    result = certify_gains(pwa, K, system.Q, system.R, b=b, cones=True)
    assert result.success, result.message
    assert {key[2] for key in result.multipliers} == {"cone"}
    rng = np.random.default_rng(0)
    worst = decrease_along_runs(pwa, K, b, result.P, system.Q, system.R,
                                rng.uniform(-0.3, 0.3, size=(40, 8)), 300)
    assert worst <= 1e-6


def cone_system():
    """A discrete LCS whose four cells are cones (c = 0)."""
    A = 0.9 * np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    return PiecewiseAffineSystem.from_lcs(
        A, [[0.0], [1.0]], [[0.2, 0.0], [0.0, -0.3]], [[1.0, 0.5], [-0.4, 1.0]], np.eye(2),
        domain=box(-np.ones(2), np.ones(2)))


def test_a_common_v_is_one_block_per_mode_and_no_better_than_per_mode_vs():
    pwa = cone_system()
    assert pwa.num_modes == 4 and pwa.origin_modes == (0, 1, 2, 3)
    K, b = pwa.lcs.contact_aware_law([[0.1, -0.2]], [[0.3, 0.1]])
    Q, R = 0.1 * np.eye(2), np.eye(1)
    common = certify_gains(pwa, K, Q, R, b=b, cones=True, common=True)
    separate = certify_gains(pwa, K, Q, R, b=b, cones=True)
    assert common.success and separate.success
    assert all(np.array_equal(P, common.P[0]) for P in common.P)
    # A common V is one point of the per-mode SDP's feasible set.
    assert common.bound >= separate.bound * (1 - 1e-6)
    # Every pair of S is checked, not only the (i, i) blocks the SDP had.
    assert len(common.certificate.pairs) == 16
    assert len({key[:2] for key in common.multipliers}) == 4
    rng = np.random.default_rng(1)
    starts = rng.uniform(-1, 1, size=(50, 2))
    for result in (common, separate):
        worst = decrease_along_runs(pwa, K, b, result.P, (Q,) * 4, (R,) * 4, starts, 50)
        assert worst <= 1e-6


@pytest.mark.parametrize("common", [False, True])
def test_cone_terms_are_nonpositive_where_their_pairs_apply(common):
    pwa = cone_system()
    K, b = pwa.lcs.contact_aware_law([[0.1, -0.2]], [[0.3, 0.1]])
    result = certify_gains(pwa, K, 0.1 * np.eye(2), np.eye(1), b=b, cones=True, common=common)
    rng = np.random.default_rng(2)
    for x in rng.uniform(-1, 1, size=(500, 2)):
        i = pwa.mode_of(x)
        successor = (pwa.A[i] + pwa.B[i] @ K[i]) @ x
        j = pwa.locate(successor)
        key = (i, i, "cone") if common else (i, j, "cone")
        if j < 0 or key not in result.multipliers:
            continue
        Lam = result.multipliers[key]
        assert Lam.min() >= -1e-9
        rows = pwa.cells[i].A()[np.abs(pwa.cells[i].b()) < 1e-12]
        values = rows @ x
        if not common:
            below = pwa.cells[j].A()[np.abs(pwa.cells[j].b()) < 1e-12]
            values = np.concatenate([values, below @ successor])
        # The rows are unit-normalized inside; the sign is what matters.
        assert np.all(values <= 1e-9)


@pytest.fixture(scope="module")
def alternation():
    system = cdesign.load("partial_feedback")
    pwa = system.pwa
    # Our seed: the LQR gain of the mode with both contacts active (stabilizable) for Q and
    # R / 100, in every mode (lcs_benchmarks.contact_lqr_seed).
    assert pwa.lcs.active_sets[3] == (0, 1)
    Q, R = pwa.per_mode_costs(system.Q, system.R)
    seed = [lqr(pwa.A[3], pwa.B[3], Q[3], R[3] / 100).K] * 4
    # Five K-steps keep the test quick (the full run converges after 24).
    return system, synthesize_local(pwa, system.Q, system.R, initial_gains=seed, cones=True,
                                    max_iterations=5)


def test_the_cone_alternation_certifies_from_our_seed_checked_on_each_cone(alternation):
    system, result = alternation
    pwa = system.pwa
    assert result.success, result.message
    # The bound never increases, and it falls several times (measured: 14,276 to 3,885 in
    # five K-steps, 3,850 at convergence; from the published law 36,570 to 3,850).
    # (to the solver's rounding: the last step of the measured run rose by 2e-6 relative)
    assert all(b <= a * (1 + 1e-5) for a, b in zip(result.history, result.history[1:]))
    assert result.bound < 0.5 * result.history[0]
    Q, R = pwa.per_mode_costs(system.Q, system.R)
    rng = np.random.default_rng(3)
    worst, seen = {}, {}
    for x in rng.uniform(-0.5, 0.5, size=(3000, 8)):
        i = pwa.locate(x)
        u = result.K[i] @ x + result.b[i]
        successor = pwa.step(x, u)
        j = pwa.locate(successor)
        if i < 0 or j < 0:
            continue
        stage = x @ Q[i] @ x + u @ R[i] @ u
        now, after = x @ result.P[i] @ x, successor @ result.P[j] @ successor
        worst[i] = max(worst.get(i, -np.inf), (after - now + stage) / (after + now + stage))
        seen[i] = seen.get(i, 0) + 1
    # Every cone cell is sampled and V decreases by the stage cost on each (the reference
    # the certificate must agree with), and along closed-loop runs.
    assert sorted(seen) == [0, 1, 2, 3] and min(seen.values()) >= 100
    assert max(worst.values()) <= 1e-6
    assert decrease_along_runs(pwa, result.K, result.b, result.P, Q, R,
                               rng.uniform(-0.3, 0.3, size=(20, 8)), 300) <= 1e-6


def test_no_pl_law_is_certified_on_all_of_r_n_where_a_mode_is_unactuated(alternation):
    system, result = alternation
    pwa = system.pwa
    # Mode 0 (no contact): the middle cart's velocity has eigenvalue 1 and no input reaches
    # it (a left eigenvector w with w' B = 0), so w' x is constant for every law and no V
    # decreases on R^n: the certified law is refused without the cone S-procedure.
    assert pwa.lcs.active_sets[0] == ()
    values, vectors = np.linalg.eig(pwa.A[0].T)
    w = np.real(vectors[:, np.argmin(np.abs(values - 1))])
    assert abs(values[np.argmin(np.abs(values - 1))] - 1) < 1e-12
    assert np.abs(w @ pwa.B[0]).max() < 1e-12
    refused = certify_gains(pwa, result.K, system.Q, system.R, b=result.b)
    assert not refused.success and "no PWQ certificate" in refused.message


def test_certified_mpc_with_the_cone_terminal_keeps_its_bound_in_closed_loop(alternation):
    system, result = alternation
    pwa = system.pwa
    mpc = CertifiedMPC(pwa, result, 2, system.Q, system.R)
    Q, R = pwa.per_mode_costs(system.Q, system.R)
    rng = np.random.default_rng(4)
    checked = 0
    for x in rng.uniform(-0.1, 0.1, size=(40, 8)):
        bound = mpc.bound(x)            # V(x0) where x0 lies in the terminal set, else inf
        if not np.isfinite(bound) or checked == 4:
            continue
        checked += 1
        mpc.reset()
        first = mpc.solve_receding(x)
        # J_N(x0) <= V(x0): the law's own plan is feasible and costs at most V(x0).
        assert first.success and first.cost <= bound * (1 + 1e-6)
        cost, solution = 0.0, first
        for step in range(200):
            if step:
                solution = mpc.solve_receding(x)
                assert solution.success            # recursive feasibility
            u, i = solution.inputs[0], pwa.mode_of(x)
            cost += x @ Q[i] @ x + u @ R[i] @ u
            x = pwa.step(x, u)
        # The closed-loop cost (a partial sum) never exceeds the first plan's cost.
        assert cost <= first.cost * (1 + 1e-6)
    assert checked == 4


def test_the_cone_alternation_on_a_planar_cone_system_beats_the_r_n_one():
    pwa = cone_system()
    Q, R = 0.1 * np.eye(2), np.eye(1)
    K, b = pwa.lcs.contact_aware_law([[0.1, -0.2]], [[0.3, 0.1]])
    plain = synthesize_local(pwa, Q, R, initial_gains=K, b=b)
    coned = synthesize_local(pwa, Q, R, initial_gains=K, b=b, cones=True)
    assert plain.success and coned.success
    # Lambda = 0 is feasible, so the first cone P-step bounds at most the plain one (measured
    # 3.73 against 5.81); at convergence 3.54 against 3.90.
    assert coned.history[0] <= plain.history[0] * (1 + 1e-6)
    assert coned.bound < plain.bound
    worst = -np.inf
    for x in np.random.default_rng(5).uniform(-1, 1, size=(2000, 2)):
        i = pwa.mode_of(x)
        u = coned.K[i] @ x + coned.b[i]
        successor = pwa.step(x, u)
        j = pwa.locate(successor)
        if j < 0 or np.linalg.norm(x) < 1e-4:
            continue
        stage = 0.1 * x @ x + u @ u
        now, after = x @ coned.P[i] @ x, successor @ coned.P[j] @ successor
        worst = max(worst, (after - now + stage) / (after + now + stage))
    assert worst <= 1e-6
