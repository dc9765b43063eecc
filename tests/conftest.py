"""Shared fixtures: seeded random stabilizable linear systems with their DARE solutions."""

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import PiecewiseAffineSystem, box
from pwaqr_drake.testing import dare_gain, random_stabilizable_system

__all__ = ["dare_gain", "random_linear_systems"]


def random_linear_systems(count, seed):
    """``count`` random ``(A, B, Q, R)`` with n up to 10 and m up to 4 whose DARE has a
    stabilizing solution; every other Q is diagonal and rank deficient."""
    rng = np.random.default_rng(seed)
    systems = []
    for index in range(count):
        n = int(rng.integers(2, 11))
        m = int(rng.integers(1, min(4, n) + 1))
        systems.append(random_stabilizable_system(rng, n, m, diagonal_q=index % 2 == 0))
    return systems


@pytest.fixture(scope="session")
def linear_systems():
    return random_linear_systems(50, seed=2017)


@pytest.fixture(scope="session")
def quick_push_envelope(tmp_path_factory):
    """One quick push-envelope run (the slippery floor), shared by the tests that read it: it
    takes about a minute."""
    from pwaqr_drake.experiments.box_valkyrie import push_envelope

    return push_envelope.run(tmp_path_factory.mktemp("push_envelope"), "quick",
                             layouts=("slippery",))
@pytest.fixture
def two_cell_pwa():
    """A double integrator (time step 0.1) on the box |x_i| <= 1 split at x_0 = 0.5; the
    right cell's model has the affine term (0, -0.01)."""
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005], [0.1]])
    left = HPolyhedron(np.array([[1.0, 0.0]]), np.array([0.5]))
    right = HPolyhedron(np.array([[-1.0, 0.0]]), np.array([-0.5]))
    return PiecewiseAffineSystem([A, A], [B, B], [np.zeros(2), np.array([0.0, -0.01])],
                                 cells=[left, right], domain=box([-1.0, -1.0], [1.0, 1.0]))
