"""The LQR helper against the Riccati equation, and its errors."""

import numpy as np
import pytest
from pydrake.math import DiscreteAlgebraicRiccatiEquation

from pwaqr_drake import ModelError, ShapeError, lqr


def test_lqr_is_the_dare_gain_in_our_sign(linear_systems):
    for A, B, Q, R in linear_systems[:10]:
        result = lqr(A, B, Q, R)
        P = DiscreteAlgebraicRiccatiEquation(A, B, Q, R)
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        np.testing.assert_allclose(result.P, P, rtol=1e-9, atol=1e-9 * np.abs(P).max())
        np.testing.assert_allclose(result.K, K, rtol=1e-8, atol=1e-8 * np.abs(K).max())
        # u = K x stabilizes, and P solves the Riccati equation in closed-loop form.
        closed = A + B @ result.K
        assert np.max(np.abs(np.linalg.eigvals(closed))) < 1.0
        residual = closed.T @ result.P @ closed - result.P + Q + result.K.T @ R @ result.K
        assert np.abs(residual).max() <= 1e-8 * max(1.0, np.abs(result.P).max())


def test_lqr_errors_are_ours():
    with pytest.raises(ModelError, match="no stabilizing solution"):
        lqr(2.0 * np.eye(2), np.zeros((2, 1)), np.eye(2), np.eye(1))   # not stabilizable
    with pytest.raises(ShapeError, match=r"Q must be \(2, 2\) and R \(1, 1\)"):
        lqr(np.eye(2), np.ones((2, 1)), np.eye(3), np.eye(1))
    with pytest.raises(ShapeError, match="A must be"):
        lqr(np.ones((2, 3)), np.ones((2, 1)), np.eye(2), np.eye(1))
    with pytest.raises(ModelError, match="A has non-finite entries"):
        lqr(np.array([[np.nan]]), np.ones((1, 1)), np.eye(1), np.eye(1))
    assert "array(" in repr(lqr(np.eye(1), np.ones((1, 1)), np.eye(1), np.eye(1)))
