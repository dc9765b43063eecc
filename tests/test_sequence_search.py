"""The branch and bound over mode-sequence prefixes (mpc/sequence_search.py) against the
enumeration of every sequence (brute force)."""

import numpy as np
import pytest

from pwaqr_drake import MethodError
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.sequence_search import global_minimum
from pwaqr_drake.records import SolveStatus
from pwaqr_drake.systems import four_cell, pendulum_wall


def agree(enumerated, searched, x0):
    a, b = enumerated.solve(x0), searched.solve(x0)
    assert a.success == b.success and a.status is b.status
    if a.success:
        assert b.cost == pytest.approx(a.cost, rel=1e-6, abs=1e-9)
        if abs(b.cost - a.cost) > 1e-9 * (1 + abs(a.cost)):
            # A tie to rounding may pick another sequence; otherwise the same one.
            return a, b
        assert tuple(b.modes) == tuple(a.modes) and b.terminal_piece == a.terminal_piece
    return a, b


@pytest.mark.parametrize("horizon", [2, 3])
def test_four_cell_same_optimum_and_sequence_as_enumeration(four_cell_sdp2, horizon):
    pwa, sdp2 = four_cell_sdp2
    args = (pwa, sdp2, horizon, four_cell.Q, four_cell.R)
    enumerated = CertifiedMPC(*args)
    searched = CertifiedMPC(*args, search="branch-and-bound")
    fewer = 0
    for x0 in np.random.default_rng(0).uniform(-6, 6, size=(12, 2)):
        a, b = agree(enumerated, searched, x0)
        fewer += b.sequences < a.sequences
    assert fewer >= 6          # the search visits fewer sequences than the enumeration


@pytest.mark.parametrize("horizon", [1, 3])
def test_pendulum_same_optimum_as_enumeration(pendulum, horizon):
    pwa, *results = pendulum
    args = (pwa, results, horizon, pendulum_wall.Q, pendulum_wall.R)
    kwargs = dict(input_bounds=([-30.0], [30.0]))
    enumerated = CertifiedMPC(*args, **kwargs)
    searched = CertifiedMPC(*args, **kwargs, search="branch-and-bound")
    rng = np.random.default_rng(1)
    box = rng.uniform([-0.6, -3.0], [0.6, 3.0], size=(200, 2))
    solved = 0
    for x0 in box[pwa.modes_of(box) >= 0][:15]:
        a, _ = agree(enumerated, searched, x0)
        solved += a.success
    assert solved >= 5


def test_receding_horizon_with_the_shift_matches_enumeration(four_cell_sdp2):
    pwa, sdp2 = four_cell_sdp2
    args = (pwa, sdp2, 3, four_cell.Q, four_cell.R)
    enumerated, searched = CertifiedMPC(*args), CertifiedMPC(*args, search="branch-and-bound")
    x = np.array([-4.0, -5.0])
    for _ in range(6):
        a, b = enumerated.solve_receding(x), searched.solve_receding(x)
        assert b.success and b.cost == pytest.approx(a.cost, rel=1e-6, abs=1e-9)
        assert b.cost <= b.shift_cost + 1e-9 or np.isnan(b.shift_cost)
        i = b.modes[0]
        x = pwa.A[i] @ x + pwa.B[i] @ b.inputs[0] + pwa.c[i]


def test_long_horizon_builds_without_enumeration(four_cell_sdp2):
    pwa, sdp2 = four_cell_sdp2
    with pytest.raises(MethodError, match="branch-and-bound"):
        CertifiedMPC(pwa, sdp2, 8, four_cell.Q, four_cell.R)
    searched = CertifiedMPC(pwa, sdp2, 8, four_cell.Q, four_cell.R, search="branch-and-bound")
    solution = searched.solve([-4.0, -5.0])
    assert solution.success and solution.status is SolveStatus.OPTIMAL
    assert solution.sequences < 4 ** 7 * 4 / 100


def test_global_minimum_of_a_quadratic():
    P, q = np.diag([2.0, 0.0]), np.array([2.0, 0.0])
    assert global_minimum(P, q, 1.0) == pytest.approx(1.0 - 2.0)        # x = (-1, *)
    assert global_minimum(P, np.array([0.0, 1.0]), 0.0) == -np.inf      # unbounded below
