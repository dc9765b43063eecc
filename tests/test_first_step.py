"""The bounded first step (mpc/first_step.py) against the cone re-solve and the exact MPC."""

from types import SimpleNamespace

import numpy as np
import pytest

from pwaqr_drake import MethodError
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.first_step import dual_bound, level_search, row_bound
from pwaqr_drake.mpc.qp import feasible, plan_quadratic, solve_cone, solve_qp
from pwaqr_drake.records import SolveStatus
from pwaqr_drake.systems import pendulum_wall

INPUTS = ([-30.0], [30.0])


@pytest.fixture(scope="module")
def pendulum_mpcs(pendulum):
    pwa, *results = pendulum
    return pwa, {method: CertifiedMPC(pwa, results, 3, pendulum_wall.Q, pendulum_wall.R,
                                      input_bounds=INPUTS, first_step=method)
                 for method in ("exact", "bounded")}


def states(pwa, count, seed=0):
    """Seeded states of the domain, from its bounding box."""
    rng = np.random.default_rng(seed)
    box = rng.uniform([-0.6, -3.0], [0.6, 3.0], size=(20 * count, 2))
    return box[pwa.modes_of(box) >= 0][:count]


def replayed(pwa, mpc, sequence, U, x0):
    """The plan's states stepped by the system's own matrices (not the condensed map)."""
    m = pwa.num_inputs
    xs = [np.asarray(x0, dtype=float)]
    for k, i in enumerate(sequence[:-1]):
        xs.append(pwa.A[i] @ xs[-1] + pwa.B[i] @ U[k * m:(k + 1) * m] + pwa.c[i])
    return xs


def test_level_search_matches_the_cone_re_solve_sequence_by_sequence(pendulum_mpcs):
    pwa, mpcs = pendulum_mpcs
    mpc = mpcs["exact"]
    found = 0
    for x0 in states(pwa, 40):
        group = mpc.groups[pwa.mode_of(x0)]
        for sequence, data in zip(group.sequences, group.raw):
            piece = data.rows.piece
            g = data.F @ x0 + data.f
            rhs = data.b + data.E @ x0
            status, U = solve_qp(data, g, rhs)
            if piece.level is None or status is not SolveStatus.OPTIMAL or feasible(data, U, x0, piece):
                continue
            outcome, plan, bound = level_search(data, g, rhs, x0, piece, np.inf)
            cone, reference = solve_cone(data, g, rhs, x0, piece)
            if cone is SolveStatus.OPTIMAL:
                exact = data.cost(reference, x0)
                assert bound <= exact + 1e-6 * (1 + abs(exact))      # weak duality
                if outcome is SolveStatus.OPTIMAL:
                    found += 1
                    assert data.cost(plan, x0) == pytest.approx(exact, rel=1e-6, abs=1e-9)
                    xs = replayed(pwa, mpc, sequence, plan, x0)
                    for k, i in enumerate(sequence[1:-1], start=1):
                        H, h = mpc.problem.stage_cells[i]
                        assert np.all(H @ xs[k] <= h + 1e-7)
                    assert np.all(piece.H @ xs[-1] <= piece.h + 1e-7)
                    assert piece.value(xs[-1]) <= piece.level * (1 + 1e-7) + 1e-7
            else:
                assert outcome is not SolveStatus.OPTIMAL
    # The search must have answered some sequences itself, or the test checks nothing.
    assert found >= 5


def test_bounded_and_exact_mpc_make_the_same_decisions_and_costs(pendulum_mpcs):
    pwa, mpcs = pendulum_mpcs
    decided = 0
    for x0 in states(pwa, 25, seed=1):
        exact, bounded = mpcs["exact"].solve(x0), mpcs["bounded"].solve(x0)
        assert bounded.success == exact.success and bounded.status is exact.status
        if exact.success:
            decided += 1
            assert bounded.cost == pytest.approx(exact.cost, rel=1e-6, abs=1e-9)
            assert bounded.cones <= exact.cones
            xs = replayed(pwa, mpcs["bounded"], tuple(bounded.modes) + (bounded.terminal_piece,),
                          bounded.inputs.reshape(-1), x0)
            assert np.allclose(xs, bounded.states, atol=1e-9)
            piece = mpcs["bounded"].problem.pieces[bounded.terminal_piece]
            assert np.all(piece.H @ xs[-1] <= piece.h + 1e-7)
            if piece.level is not None:
                assert piece.value(xs[-1]) <= piece.level * (1 + 1e-7) + 1e-7
    assert decided >= 10


def _data(A, rhs):
    """A one-input sequence ``min u^2`` s.t. ``A u <= rhs`` (only the fields the bound reads)."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[1]
    return SimpleNamespace(H=np.eye(n), A=A, Y=np.zeros((1, 1)), y=np.zeros(1),
                           w=np.array(0.0)), np.asarray(rhs, dtype=float)


def test_row_bound_is_a_valid_bound_and_prunes_empty_rows():
    x0 = np.zeros(1)
    # u <= -1 and -u <= -1: empty; min u^2 + 2 (0) u would be +inf.
    data, rhs = _data([[1.0], [-1.0]], [-1.0, -1.0])
    assert row_bound(data, np.zeros(1), rhs, x0, 1e6) >= 1e6
    # u <= -1 alone: the optimum of u^2 is 1, any bound is below it.
    data, rhs = _data([[1.0]], [-1.0])
    assert row_bound(data, np.zeros(1), rhs, x0, np.inf) <= 1.0 + 1e-9


def test_dual_bound_is_exact_at_the_optimal_multipliers():
    # min u^2 s.t. u <= -1 and (u - 0)^2 <= 4 (G = 1, h = 0, v0 = 0, level 4): optimum 1 at
    # lam = 2, mu = 0; any other multipliers give less.
    H, G, A = np.eye(1), np.eye(1), np.array([[1.0]])
    args = (H, np.zeros(1), 0.0, G, np.zeros(1), 0.0, 4.0, A, np.array([-1.0]))
    assert dual_bound(*args, np.array([2.0]), 0.0) == pytest.approx(1.0)
    assert dual_bound(*args, np.array([1.0]), 0.5) < 1.0


def test_plan_quadratic_is_the_terminal_value(pendulum_mpcs):
    pwa, mpcs = pendulum_mpcs
    mpc = mpcs["bounded"]
    x0 = states(pwa, 1, seed=3)[0]
    data = mpc.groups[pwa.mode_of(x0)].raw[0]
    piece = data.rows.piece
    U = np.random.default_rng(0).normal(size=data.H.shape[0])
    G, h, v0 = plan_quadratic(data, x0, piece)
    x_N = data.terminal_state(U, x0)
    assert U @ G @ U + 2 * h @ U + v0 == pytest.approx(piece.value(x_N), rel=1e-10)


def test_unknown_first_step_is_refused(pendulum_mpcs):
    pwa, mpcs = pendulum_mpcs
    with pytest.raises(MethodError, match="first_step"):
        CertifiedMPC(pwa, [], 1, pendulum_wall.Q, pendulum_wall.R, first_step="fast")
