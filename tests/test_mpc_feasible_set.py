"""MPCFeasibleSet: the feasible set X_N of a certified MPC against analytic values, the online
solver and brute force along rays."""

import types

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import ModelError, OptionError, OutsideDomainError, PiecewiseAffineSystem
from pwaqr_drake import ShapeError, synthesize_pl
from pwaqr_drake.model.cells import cell_region
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.feasible_set import CERTIFICATION_SLACK, MPCFeasibleSet
from pwaqr_drake.mpc.terminal import TerminalPiece
from pwaqr_drake.systems import pendulum_wall

INPUTS = ([-6.0], [6.0])


@pytest.fixture(scope="module")
def hole():
    """A 1-D system whose X_1 has a hole, built directly in the interface MPCFeasibleSet reads:
    x+ = x + u in x <= 1, x+ = x + u - 2 in x >= 1, |u| <= 0.5, x_N in {|x| <= 0.2} (a level
    set of V = x^2), domain [-3, 3]. By hand: X_1 = [-0.7, 0.7] (mode 0) and [1.3, 2.7]
    (mode 1)."""
    interval = lambda lo, hi: HPolyhedron(np.array([[1.0], [-1.0]]), np.array([hi, -lo]))
    pwa = PiecewiseAffineSystem(
        A=[np.eye(1), np.eye(1)], B=[np.eye(1), np.eye(1)], c=[np.zeros(1), np.array([-2.0])],
        cells=[HPolyhedron(np.array([[1.0]]), np.array([1.0])),
               HPolyhedron(np.array([[-1.0]]), np.array([-1.0]))],
        domain=interval(-3.0, 3.0))
    piece = TerminalPiece(P=np.eye(1), q=np.zeros(1), r=0.0, H=pwa.domain.A(), h=pwa.domain.b(),
                          level=0.04, K=np.zeros((1, 1)), b=np.zeros(1), mode=0, source="test")
    mpc = types.SimpleNamespace(
        pwa=pwa, horizon=1, stage_cells=[cell_region(pwa, i) for i in range(2)], pieces=[piece],
        Fu=np.array([[1.0], [-1.0]]), fu=np.array([0.5, 0.5]),
        sequences=lambda first: [(first, 0)])
    return MPCFeasibleSet(mpc)


@pytest.fixture(scope="module")
def pendulum():
    pwa = pendulum_wall.make_system()
    sdp2 = synthesize_pl(pwa, pendulum_wall.Q, pendulum_wall.R, method="SDP2*")
    mpc = CertifiedMPC(pwa, sdp2, 2, pendulum_wall.Q, pendulum_wall.R, input_bounds=INPUTS)
    return mpc, MPCFeasibleSet(mpc)


def test_intervals_and_the_sweep_stop_at_the_hole(hole):
    intervals = hole.ray_intervals([1.0])
    assert [iv.sequence for iv in intervals] == [(0, 0), (1, 0)]
    # The certified intervals are the analytic ones, shrunk by the certification slack: |u|
    # by 1e-7 and the level 0.04 by 1e-6 (relative), so |x_N| <= 0.2 - 1e-7.
    shrink = 2 * CERTIFICATION_SLACK
    low, high = zip(*((iv.low, iv.high) for iv in intervals))
    np.testing.assert_allclose(low, [0.0, 1.3 + shrink], atol=2e-9)
    np.testing.assert_allclose(high, [0.7 - shrink, 2.7 - shrink], atol=2e-9)
    # [0, t] is covered only up to the hole, not to the far end of the union.
    scaling = hole.largest_scaling([1.0])
    assert scaling == pytest.approx(0.7 - shrink, abs=2e-9)
    assert [iv.sequence for iv in hole.covering_sequences([1.0])] == [(0, 0)]
    assert hole.largest_scaling([-2.0]) == pytest.approx(0.35, abs=1e-6)
    # From inside the far piece the sweep runs to its end.
    assert hole.largest_scaling([1.0], origin=[1.5]) == pytest.approx(1.2, abs=1e-6)
    # Outside X_N at the origin: nothing is covered.
    assert hole.largest_scaling([1.0], origin=[1.0]) == 0.0


@pytest.mark.parametrize("x, inside", [(0.0, True), (0.69, True), (0.71, False), (1.0, False),
                                       (1.29, False), (1.31, True), (2.69, True), (2.71, False),
                                       (-0.69, True), (-0.71, False), (3.5, False)])
def test_contains_matches_the_hand_computed_set(hole, x, inside):
    assert hole.contains([x]) is inside


def test_contains_agrees_with_the_online_solver(pendulum):
    mpc, feasible = pendulum
    rng = np.random.default_rng(1)
    verdicts = []
    for x in rng.uniform([-0.4, -3.0], [0.4, 3.0], size=(80, 2)):
        verdicts.append(feasible.contains(x))
        assert verdicts[-1] == mpc.solve(x).success, x
    # Both answers occur, so the comparison tests both directions.
    assert 10 <= sum(verdicts) <= 70


@pytest.mark.parametrize("direction", [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.5], [1.0, -2.0]])
def test_largest_scaling_against_brute_force_along_the_ray(pendulum, direction):
    mpc, feasible = pendulum
    d = np.array(direction)
    scaling = feasible.largest_scaling(d)
    assert 0 < scaling < np.inf
    for t in np.linspace(0.0, scaling, 15):
        assert feasible.contains(t * d), t
        assert mpc.solve(t * d).success, t
    # Just beyond, still inside the domain: no plan (the set's edge, not the domain's).
    beyond = scaling * (1 + 1e-4) * d
    assert mpc.pwa.domain.PointInSet(beyond)
    assert not feasible.contains(beyond)
    assert not mpc.solve(beyond).success


def test_plot_slice_draws_the_union_of_polygons(pendulum):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, feasible = pendulum
    fig, ax = plt.subplots()
    returned = feasible.plot_slice(dims=(0, 1), ax=ax, directions=12, names=["theta", "omega"])
    assert returned is ax
    assert len(ax.patches) > 0
    assert ax.get_xlabel() == "theta" and ax.get_ylabel() == "omega"
    # Each polygon lies in the set: its vertices, pulled 0.1 % towards its centroid (off the
    # cell boundaries, where the tie rule may pick the other mode), are contained.
    for patch in ax.patches:
        corners = patch.get_xy()
        centroid = corners.mean(axis=0)
        assert all(feasible.contains(centroid + 0.999 * (v - centroid)) for v in corners[::3])
    plt.close(fig)
    with pytest.raises(OptionError):
        feasible.plot_slice(dims=(0, 0))


def test_bad_arguments_raise_named_errors(pendulum):
    _, feasible = pendulum
    with pytest.raises(ShapeError, match="nonzero"):
        feasible.largest_scaling([0.0, 0.0])
    with pytest.raises(ShapeError, match="direction"):
        feasible.ray_intervals([1.0, 0.0, 0.0])
    with pytest.raises(ModelError, match="direction"):
        feasible.covering_sequences([np.nan, 1.0])
    with pytest.raises(OutsideDomainError, match="origin"):
        feasible.largest_scaling([1.0, 0.0], origin=[5.0, 0.0])
    with pytest.raises(ShapeError, match="state x"):
        feasible.contains([0.0])
    assert "X_2" in feasible.summary()
