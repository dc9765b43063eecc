"""Shared fixtures: seeded random stabilizable linear systems with their DARE solutions; the
4-cell system with its SDP2 controller and the pendulum and wall with its SDP2* and PWA
controllers (the certified-MPC tests)."""

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake.model.polyhedra import box
from pwaqr_drake.model.pwa import PiecewiseAffineSystem
from pwaqr_drake.synthesis.pl import synthesize_pl
from pwaqr_drake.synthesis.pwa_bmi import synthesize_pwa
from pwaqr_drake.systems import four_cell, pendulum_wall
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


@pytest.fixture(scope="session")
def four_cell_sdp2():
    pwa = four_cell.make_system()
    return pwa, synthesize_pl(pwa, four_cell.Q, four_cell.R)


@pytest.fixture(scope="session")
def pendulum():
    pwa = pendulum_wall.make_system()
    pl = synthesize_pl(pwa, pendulum_wall.Q, pendulum_wall.R, method="SDP2*")
    return pwa, pl, synthesize_pwa(pwa, pendulum_wall.Q, pendulum_wall.R)
