"""Shared fixtures: seeded random stabilizable linear systems with their DARE solutions; the
4-cell system with its SDP2 controller and the pendulum and wall with its SDP2* and PWA
controllers (the certified-MPC tests)."""

import numpy as np
import pytest

from pwaqr_drake import synthesize_pl, synthesize_pwa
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
def four_cell_sdp2():
    pwa = four_cell.make_system()
    return pwa, synthesize_pl(pwa, four_cell.Q, four_cell.R)


@pytest.fixture(scope="session")
def pendulum():
    pwa = pendulum_wall.make_system()
    pl = synthesize_pl(pwa, pendulum_wall.Q, pendulum_wall.R, method="SDP2*")
    return pwa, pl, synthesize_pwa(pwa, pendulum_wall.Q, pendulum_wall.R)
