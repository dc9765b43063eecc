"""Shared fixtures: seeded random stabilizable linear systems with their DARE solutions."""

import numpy as np
import pytest
from pydrake.math import DiscreteAlgebraicRiccatiEquation


def dare_gain(A, B, Q, R):
    """``(K, P)`` of the DARE in the paper's sign convention ``u = K x``."""
    P = DiscreteAlgebraicRiccatiEquation(A, B, Q, R)
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), P


def random_linear_systems(count, seed):
    """``count`` random ``(A, B, Q, R)`` with n up to 10 and m up to 4, stabilizable and
    detectable (the DARE has a stabilizing solution); every other Q is rank deficient."""
    rng = np.random.default_rng(seed)
    systems = []
    while len(systems) < count:
        n = int(rng.integers(2, 11))
        m = int(rng.integers(1, min(4, n) + 1))
        A = rng.normal(size=(n, n)) * rng.uniform(0.5, 1.5) / np.sqrt(n)
        B = rng.normal(size=(n, m))
        if len(systems) % 2:
            C = rng.normal(size=(n, n))
            Q = C.T @ C + 1e-3 * np.eye(n)
        else:
            # Diagonal with exact zeros: rank deficient, yet exactly PSD for Drake's check.
            Q = np.diag(rng.uniform(0.1, 3.0, n) * (rng.uniform(size=n) < 0.7))
        G = rng.normal(size=(m, m))
        R = G @ G.T + 0.1 * np.eye(m)
        try:
            dare_gain(A, B, Q, R)
        except RuntimeError:
            continue
        systems.append((A, B, Q, R))
    return systems


@pytest.fixture(scope="session")
def linear_systems():
    return random_linear_systems(50, seed=2017)
