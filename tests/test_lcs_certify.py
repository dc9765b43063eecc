"""Certifying contact-aware laws on cone modes: the cone S-procedure and a common V of
:func:`pwaqr_drake.certify_gains`, checked along simulated closed-loop runs."""

import numpy as np
import pytest

from pwaqr_drake import PiecewiseAffineSystem, box, certify_gains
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
