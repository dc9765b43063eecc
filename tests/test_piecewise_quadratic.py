"""PiecewiseQuadratic, the one type of V: value and gradient against finite differences, the
least value on a polyhedron against a sampled minimum, the convexity check, and the V of a
synthesis result, a certified region and a terminal piece."""

import numpy as np
import pytest

from pwaqr_drake import MethodError, ShapeError, synthesize_pl
from pwaqr_drake.analysis.region import certified_region
from pwaqr_drake.model.quadratic import PiecewiseQuadratic
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.records import SolveStatus
from pwaqr_drake.systems import four_cell


def random_V(rng, n=3, pieces=2):
    Ps = []
    for _ in range(pieces):
        M = rng.normal(size=(n, n))
        Ps.append(M @ M.T + 0.1 * np.eye(n))
    return PiecewiseQuadratic.of(Ps, [rng.normal(size=n) for _ in Ps],
                                 [float(rng.normal()) for _ in Ps])


def test_value_and_gradient_match_the_formula_and_finite_differences():
    rng = np.random.default_rng(2)
    V = random_V(rng)
    assert V.num_pieces == 2 and V.num_states == 3
    for i in range(2):
        x = rng.normal(size=3)
        P, q, r = V.P[i], V.q[i], V.r[i]
        assert V.value(x, i) == pytest.approx(x @ P @ x + 2 * q @ x + r, rel=1e-14)
        step = 1e-6
        numeric = [(V.value(x + step * e, i) - V.value(x - step * e, i)) / (2 * step)
                   for e in np.eye(3)]
        np.testing.assert_allclose(V.gradient(x, i), numeric, rtol=1e-6, atol=1e-6)
        assert V.piece(i).value(x) == V.value(x, i)


def test_least_value_is_the_sampled_minimum_on_a_box():
    rng = np.random.default_rng(4)
    V = random_V(rng, n=2, pieces=1)
    # The box [1, 2] x [-1, 0.5]: its minimizer is on the boundary or inside.
    H = np.vstack([np.eye(2), -np.eye(2)])
    h = np.array([2.0, 0.5, -1.0, 1.0])
    least = V.least_value(H, h)
    assert least.status is SolveStatus.OPTIMAL
    grid = np.stack(np.meshgrid(np.linspace(1.0, 2.0, 401), np.linspace(-1.0, 0.5, 401)),
                    axis=-1).reshape(-1, 2)
    sampled = min(V.value(x) for x in grid)
    assert least.value <= sampled + 1e-12
    assert least.value == pytest.approx(sampled, abs=1e-4 * (1 + abs(sampled)))
    assert np.all(H @ least.state <= h + 1e-9)
    empty = V.least_value(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.0, -1.0]))
    assert empty.status is SolveStatus.INFEASIBLE and empty.value == np.inf


def test_the_convexity_check_is_relative_and_names_the_piece():
    V = PiecewiseQuadratic.of([np.eye(2), np.diag([1.0, -1e-3])])
    assert V.is_convex(0) and not V.is_convex(1)
    with pytest.raises(MethodError, match="mode 1: P has eigenvalue -0.001"):
        V.check_convex("the test")
    # Rounding of a large P is not a negative eigenvalue.
    PiecewiseQuadratic.of(1e9 * np.diag([1.0, 0.0]) - 1e-3 * np.eye(2)).check_convex("big")
    with pytest.raises(ShapeError, match="pieces of P"):
        PiecewiseQuadratic.of([np.eye(2)] * 2, q=[np.zeros(2)])
    with pytest.raises(ShapeError, match=r"P\[1\]"):
        PiecewiseQuadratic.of([np.eye(2), np.eye(3)])


def test_results_regions_and_terminal_pieces_share_one_V():
    pwa = four_cell.make_system()
    result = synthesize_pl(pwa, four_cell.Q, four_cell.R)
    assert isinstance(result.V, PiecewiseQuadratic) and result.P is result.V.P
    x = np.array(four_cell.PAPER_X0, dtype=float)
    i = pwa.mode_of(x)
    assert result.cost_bound(x) == pytest.approx(x @ result.P[i] @ x, rel=1e-14)
    region = certified_region(result, pwa)
    assert region.V is result.V and region.value(x) == result.value(x)
    mpc = CertifiedMPC(pwa, result, 1, four_cell.Q, four_cell.R)
    for j, piece in enumerate(mpc.problem.pieces):
        np.testing.assert_array_equal(piece.P, result.P[j])
        assert piece.value(x) == pytest.approx(result.V.value(x, j), rel=1e-12)
