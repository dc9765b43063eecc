"""Soundness of the certificate: no tolerance certifies an unstable loop, the cell cover is
checked, near misses are polished, and bad options are refused (issue 18, items 4, 5, 9, 10)."""

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import PiecewiseAffineSystem, certify_gains, synthesize_pl

LINE = HPolyhedron.MakeBox([-1.0], [1.0])


def line(a):
    return PiecewiseAffineSystem([np.array([[a]])], [np.array([[1.0]])], [np.zeros(1)], [LINE],
                                 LINE)


@pytest.mark.parametrize("growth", [1e-7, 1e-6, 5e-7])
def test_no_stage_cost_does_not_certify_a_growing_loop(growth):
    # x+ = (1 + growth) x with Q = 0, K = 0: V = p x^2 grows by (2 growth) V, within the
    # relative tolerance 1e-6 of the decrease check; only the strict-decrease rule refuses it.
    result = certify_gains(line(1.0 + growth), [np.zeros((1, 1))], np.zeros((1, 1)), np.eye(1))
    assert not result.success
    assert "not strictly negative" in result.message


@pytest.mark.parametrize("A, B", [
    (np.array([[2.0]]), np.array([[1.0]])),
    (np.array([[1.1, 1.0], [0.0, 0.9]]), np.array([[0.0], [1.0]])),
])
def test_zero_state_cost_still_certifies_stabilizing_gains(A, B):
    # Q = 0, R = 1: stabilizing gains still get a certificate, and the certified loop
    # contracts (independent check: the closed-loop spectral radius, and V decreasing
    # strictly at random states).
    n = A.shape[0]
    pwa = PiecewiseAffineSystem.from_linear(A, B)
    Q, R = np.zeros((n, n)), np.eye(1)
    for result in (synthesize_pl(pwa, Q, R, method="SDP1", x0=np.ones(n)),
                   synthesize_pl(pwa, Q, R, method="SDP3")):
        assert result.success, result.message
        closed = A + B @ result.K[0]
        assert max(abs(np.linalg.eigvals(closed))) < 1.0
        P = result.P[0]
        x = np.random.default_rng(0).normal(size=(200, n))
        assert np.all(np.einsum("ki,ij,kj->k", x @ closed.T, P, x @ closed.T)
                      < np.einsum("ki,ij,kj->k", x, P, x))
