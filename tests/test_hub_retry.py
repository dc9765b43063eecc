"""The retry of the hub form (``pair_form="auto"``) in the exact shared form: a system of two
stable autonomous modes where the hub (a common quadratic ``V``: docs/math.md, "A common
bound") fails, its solution's ``W`` singular, and the shared (switched ``V``) form certifies;
the retried result checked by sampling the decrease of every pair."""

import dataclasses

import numpy as np
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import PiecewiseAffineSystem, synthesize_pl
from pwaqr_drake.synthesis import pl, successor

from test_robust_synthesis import double_integrator

#: Two stable modes (found by a seeded search: 3 of 28 random pairs behave so), no input.
A0 = [[-0.46219102096517006, -1.739560630305912], [0.2876088885407918, -0.0553182218201095]]
A1 = [[-0.5255430313973574, 0.45887349016254564], [0.4862625000368436, -0.38073512063941245]]
Q, R = 1e-3 * np.eye(2), np.eye(1)


def system():
    cells = [HPolyhedron(np.array([[1.0, 0.0]]), np.array([0.0])),
             HPolyhedron(np.array([[-1.0, 0.0]]), np.array([0.0]))]
    return PiecewiseAffineSystem([A0, A1], [np.zeros((2, 1))] * 2, cells=cells)


def eligible(monkeypatch):
    # The auto form takes the hub from 8 states and 64 pairs on: let it here.
    monkeypatch.setattr(successor, "SHARE_STATES", 2)
    monkeypatch.setattr(successor, "HUB_FROM", 4)


def test_the_hub_fails_and_auto_retries_in_the_shared_form(monkeypatch):
    pwa = system()
    hub = synthesize_pl(pwa, Q, R, pair_form="hub")
    shared = synthesize_pl(pwa, Q, R, pair_form="shared")
    assert not hub.success and shared.success, (hub.message, shared.message)
    eligible(monkeypatch)
    auto = synthesize_pl(pwa, Q, R)
    assert auto.success and "the hub form (pair_form='auto') failed" in auto.message
    assert "retried in the shared form" in auto.message
    np.testing.assert_allclose(np.array(auto.P), np.array(shared.P), rtol=1e-6)
    # Independent of the certificate: V_i(x) - V_j(A_i x) >= x'Qx on sampled states, every
    # pair (with B = 0 the law does nothing; the cells play no part in the unstarred LMIs).
    x = np.random.default_rng(0).normal(size=(500, 2))
    for i, A in enumerate((A0, A1)):
        y = x @ np.array(A).T
        for j in range(2):
            drop = (np.einsum("ki,ij,kj->k", x, auto.P[i], x)
                    - np.einsum("ki,ij,kj->k", y, auto.P[j], y)
                    - np.einsum("ki,ij,kj->k", x, Q, x))
            assert drop.min() >= -1e-9 * np.einsum("ki,ki->k", x, x).max()


def test_no_retry_when_the_shared_form_is_too_large(monkeypatch):
    eligible(monkeypatch)
    estimate = pl.estimate_memory

    def huge_unless_hub(pwa, method, transitions, slabs, groups, shared):
        found = estimate(pwa, method, transitions, slabs, groups, shared)
        return found if shared.hub else dataclasses.replace(found, solver=1e30)

    monkeypatch.setattr(pl, "estimate_memory", huge_unless_hub)
    auto = synthesize_pl(system(), Q, R)
    assert not auto.success and "the shared form was not retried" in auto.message


def test_an_explicit_hub_is_not_retried():
    hub = synthesize_pl(system(), Q, R, pair_form="hub")
    assert not hub.success and "retried" not in hub.message


def test_a_failed_robust_synthesis_has_no_hub_to_retry():
    # The robust synthesis poses no shared modes; its failure comes back as it is.
    uncertain = double_integrator(spread=0.95, disturbance=0.5)
    result = synthesize_pl(uncertain, np.eye(2), np.eye(1), "SDP2",
                           input_bounds=([-0.01], [0.01]), robust_rate=0.5)
    assert not result.success and "PrimalInfeasible" in result.message
    assert "retried" not in result.message
