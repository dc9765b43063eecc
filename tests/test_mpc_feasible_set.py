"""MPCFeasibleSet: the feasible set X_N of a certified MPC against analytic values, the online
solver and brute force along rays."""

import os
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import ModelError, OptionError, OutsideDomainError, PiecewiseAffineSystem
from pwaqr_drake import ShapeError, synthesize_pl
from pwaqr_drake.model.cells import cell_region
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.feasible_set import CERTIFICATION_SLACK, MPCFeasibleSet
from pwaqr_drake.model.quadratic import PiecewiseQuadratic
from pwaqr_drake.mpc.problem import MPCProblem, TerminalKind, TerminalPiece
from pwaqr_drake.systems import pendulum_wall

INPUTS = ([-6.0], [6.0])


def stub_mpc(pwa, piece, Fu, fu):
    """The problem MPCFeasibleSet reads, for N = 1 with one terminal piece."""
    cells = tuple(cell_region(pwa, i) for i in range(pwa.num_modes))
    s, n, m = pwa.num_modes, pwa.num_states, pwa.num_inputs
    return MPCProblem(system=pwa, horizon=1, Q=(np.eye(n),) * s, R=(np.eye(m),) * s, margin=0.0,
                      modes=tuple(range(s)), start_cells=cells, stage_cells=cells,
                      inputs=(Fu, fu), state_set=(pwa.domain.A(), pwa.domain.b()),
                      pieces=(piece,))


def box(lo, hi):
    n = len(lo)
    return HPolyhedron(np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([hi, np.negative(lo)]))


@pytest.fixture(scope="module")
def hole():
    """A 1-D system whose X_1 has a hole: x+ = x + u in x <= 1, x+ = x + u - 2 in x >= 1,
    |u| <= 0.5, x_N in {|x| <= 0.2} (a level set of V = x^2), domain [-3, 3]. By hand:
    X_1 = [-0.7, 0.7] (mode 0) and [1.3, 2.7] (mode 1)."""
    pwa = PiecewiseAffineSystem(
        A=[np.eye(1), np.eye(1)], B=[np.eye(1), np.eye(1)], c=[np.zeros(1), np.array([-2.0])],
        cells=[HPolyhedron(np.array([[1.0]]), np.array([1.0])),
               HPolyhedron(np.array([[-1.0]]), np.array([-1.0]))],
        domain=box([-3.0], [3.0]))
    piece = TerminalPiece(V=PiecewiseQuadratic.of(np.eye(1)), H=pwa.domain.A(), h=pwa.domain.b(),
                          level=0.04, K=np.zeros((1, 1)), b=np.zeros(1), mode=0, source="test")
    return MPCFeasibleSet(stub_mpc(pwa, piece, np.array([[1.0], [-1.0]]), np.array([0.5, 0.5])))


@pytest.fixture(scope="module")
def pendulum():
    pwa = pendulum_wall.make_system()
    sdp2 = synthesize_pl(pwa, pendulum_wall.Q, pendulum_wall.R, method="SDP2*")
    mpc = CertifiedMPC(pwa, sdp2, 2, pendulum_wall.Q, pendulum_wall.R, input_bounds=INPUTS)
    return mpc, MPCFeasibleSet(mpc.problem)


def test_intervals_and_the_sweep_stop_at_the_hole(hole):
    intervals = hole.ray_intervals([1.0])
    assert [iv.sequence for iv in intervals] == [(0, 0), (1, 0)]
    # The certified intervals are the analytic ones, shrunk by the certification slack: |u|
    # by 1e-7 and the level 0.04 by 1e-6 (relative), so |x_N| <= 0.2 - 1e-7.
    # The room is relative (slack (|g| + |x_0|) per unit row), so the shrink is a few slacks.
    shrink = 2 * CERTIFICATION_SLACK
    low, high = zip(*((iv.low, iv.high) for iv in intervals))
    np.testing.assert_allclose(low, [0.0, 1.3 + shrink], atol=10 * CERTIFICATION_SLACK)
    np.testing.assert_allclose(high, [0.7 - shrink, 2.7 - shrink], atol=10 * CERTIFICATION_SLACK)
    assert all(lo <= 1.3 + 20 * CERTIFICATION_SLACK for lo in low[1:])
    assert high[0] < 0.7 and low[1] > 1.3
    # [0, t] is covered only up to the hole, not to the far end of the union.
    scaling = hole.largest_scaling([1.0])
    assert scaling == pytest.approx(high[0], abs=1e-12) and scaling < 0.7
    assert [iv.sequence for iv in hole.covering_sequences([1.0])] == [(0, 0)]
    assert hole.largest_scaling([-2.0]) == pytest.approx(0.35, abs=1e-6)
    # From inside the far piece the sweep runs to its end.
    assert hole.largest_scaling([1.0], origin=[1.5]) == pytest.approx(1.2, abs=1e-6)
    # Outside X_N at the origin: nothing is covered.
    assert hole.largest_scaling([1.0], origin=[1.0]) == 0.0


def test_a_ray_along_a_face_counts_only_the_plants_mode():
    # Cells y <= 0 (mode 0: x+ = x + u) and y >= 0 (mode 1: x+ = x / 2 + u), y+ = 0, |u| <= 0.5,
    # x_N in the box |x|, |y| <= 0.2. On the face y = 0 the plant's mode is 0 (the tie rule),
    # so X_1 reaches x = 0.7 there, although mode 1's sequence alone would reach 1.4.
    A = [np.diag([1.0, 0.0]), np.diag([0.5, 0.0])]
    pwa = PiecewiseAffineSystem(A=A, B=[np.array([[1.0], [0.0]])] * 2,
                                cells=[HPolyhedron(np.array([[0.0, 1.0]]), np.zeros(1)),
                                       HPolyhedron(np.array([[0.0, -1.0]]), np.zeros(1))],
                                domain=box([-3.0, -3.0], [3.0, 3.0]))
    terminal = box([-0.2, -0.2], [0.2, 0.2])
    piece = TerminalPiece(V=PiecewiseQuadratic.of(np.eye(2)), H=terminal.A(), h=terminal.b(),
                          level=None, K=np.zeros((1, 2)), b=np.zeros(1), mode=0, source="test")
    face = MPCFeasibleSet(stub_mpc(pwa, piece, np.array([[1.0], [-1.0]]), np.array([0.5, 0.5])))
    # Short of the exact ends by the certification's relative room (a few slacks).
    along, off = face.largest_scaling([1.0, 0.0]), face.largest_scaling([1.0, 1e-3])
    assert 0.7 - 10 * CERTIFICATION_SLACK < along < 0.7
    assert 1.4 - 20 * CERTIFICATION_SLACK < off < 1.4
    assert face.contains([0.69, 0.0]) and not face.contains([1.0, 0.0])
    assert face.contains([1.0, 1e-3])


def test_a_junction_in_a_third_cell_is_checked_with_the_tie_rule():
    # Cell 0 is the cone y >= |x - 0.5| (apex on the ray y = 0), cells 1 and 2 the rest left
    # and right of x = 0.5. Everywhere x+ = x + u, |u| <= 0.5, x_N in |x|, |y| <= 0.6, but
    # mode 0 adds c = (-5, 0): no plan from it. Along the x axis the sequences of modes 1 and
    # 2 cover [0, 0.5] and [0.5, 1.1]; at x = 0.5 the plant's mode is 0, so X_1 has a hole
    # there and the sweep stops at 0.5.
    A, B = np.diag([1.0, 0.0]), np.array([[1.0], [0.0]])
    pwa = PiecewiseAffineSystem(
        A=[A] * 3, B=[B] * 3, c=[np.array([-5.0, 0.0]), np.zeros(2), np.zeros(2)],
        cells=[HPolyhedron(np.array([[1.0, -1.0], [-1.0, -1.0]]), np.array([0.5, -0.5])),
               HPolyhedron(np.array([[1.0, 0.0], [1.0, 1.0]]), np.array([0.5, 0.5])),
               HPolyhedron(np.array([[-1.0, 0.0], [-1.0, 1.0]]), np.array([-0.5, -0.5]))],
        domain=box([-3.0, -3.0], [3.0, 3.0]))
    terminal = box([-0.6, -0.6], [0.6, 0.6])
    piece = TerminalPiece(V=PiecewiseQuadratic.of(np.eye(2)), H=terminal.A(), h=terminal.b(),
                          level=None, K=np.zeros((1, 2)), b=np.zeros(1), mode=1, source="test")
    feasible = MPCFeasibleSet(stub_mpc(pwa, piece, np.array([[1.0], [-1.0]]),
                                       np.array([0.5, 0.5])))
    ends = {iv.sequence: (iv.low, iv.high) for iv in feasible.ray_intervals([1.0, 0.0])}
    np.testing.assert_allclose(ends[(1, 0)], [0.0, 0.5], atol=1e-8)
    np.testing.assert_allclose(ends[(2, 0)], [0.5, 1.1], atol=10 * CERTIFICATION_SLACK)
    assert ends[(2, 0)][1] < 1.1
    assert not feasible.contains([0.5, 0.0])
    assert feasible.largest_scaling([1.0, 0.0]) == pytest.approx(0.5, abs=1e-8)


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
    # One colour and one legend entry per group of sequences (by first mode), beside the
    # axes: the pendulum's sequences start in either mode.
    colours = {tuple(patch.get_facecolor()) for patch in ax.patches}
    entries = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(colours) == len(entries) == 2
    assert entries == ["first mode 0", "first mode 1"]
    named = feasible.plot_slice(dims=(0, 1), ax=plt.subplots()[1], directions=3,
                                mode_names=["free", "on the wall"])
    assert [t.get_text() for t in named.get_legend().get_texts()] == [
        "first mode 0 (free)", "first mode 1 (on the wall)"]
    assert ax.get_legend().get_title().get_text() == "mode sequences"
    # Each polygon lies in the set: its vertices, pulled 0.1 % towards its centroid (off the
    # cell boundaries, where the tie rule may pick the other mode), are contained.
    for patch in ax.patches:
        corners = patch.get_xy()
        centroid = corners.mean(axis=0)
        assert all(feasible.contains(centroid + 0.999 * (v - centroid)) for v in corners[::3])
    plt.close(fig)
    with pytest.raises(OptionError):
        feasible.plot_slice(dims=(0, 0))
    with pytest.raises(ShapeError, match="names"):
        feasible.plot_slice(names=["theta"])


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


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("PWAQR_FULL"),
                    reason="the no-contact SDP4 synthesis takes minutes (PWAQR_FULL=1 runs it)")
def test_box_valkyrie_certified_push_envelope():
    """Slippery floor, margin 1e-4, the best no-contact SDP4 as the terminal piece (its
    synthesis takes minutes). N = 2 along 0°: reaching the terminal set in two steps binds at
    1.7168 m/s, inside the domain; N = 3: the planned x_1 meets the speed range, 2 - 1e-4."""
    from pwaqr_drake.experiments.box_valkyrie.push_search import certified_envelope
    from pwaqr_drake.mpc.terminal import subsystem_terminal
    from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS, push_state
    from pwaqr_drake.systems.box_valkyrie.model import cost_matrices, make_system, no_contact_system

    params = LAYOUTS["slippery"]
    result = certified_envelope(params, "no contact", "foot shear 1e+05").result
    pwa = make_system(params)
    Q, R = cost_matrices(params)
    piece = subsystem_terminal(pwa, result, no_contact_system(params), 0, 1e-4)
    d = push_state(0.0, 1.0)
    mpc = CertifiedMPC(pwa, piece, 2, Q, R, margin=1e-4)
    feasible = MPCFeasibleSet(mpc.problem)
    scaling = feasible.largest_scaling(d)
    assert scaling == pytest.approx(1.7168, abs=1e-3)
    for t in np.linspace(0.0, scaling, 10):
        assert feasible.contains(t * d) and mpc.solve(t * d).success, t
    beyond = (scaling + 1e-3) * d
    assert mpc.pwa.domain.PointInSet(beyond)
    assert not feasible.contains(beyond) and not mpc.solve(beyond).success
    longer = CertifiedMPC(pwa, piece, 3, Q, R, margin=1e-4).feasible_set()
    assert longer.largest_scaling(d) == pytest.approx(2.0 - 1e-4, abs=1e-6)


def test_an_unsolved_program_is_a_failure_never_a_verdict(hole, monkeypatch):
    import clarabel

    from pwaqr_drake import SolverFailure
    from pwaqr_drake.mpc import sequence_program

    class Stalled:
        # Clarabel stopping at its iteration limit, at the origin with zero multipliers.
        def __init__(self, P, c, A, b, cones, settings):
            self.size, self.rows = len(c), len(b)

        def solve(self):
            return SimpleNamespace(status=clarabel.SolverStatus.MaxIterations,
                                   x=np.zeros(self.size), z=np.zeros(self.rows))

    monkeypatch.setattr(sequence_program.clarabel, "DefaultSolver", Stalled)
    with pytest.raises(SolverFailure, match="MaxIterations"):
        hole.contains([2.0])
    with pytest.raises(SolverFailure, match="MaxIterations"):
        hole.largest_scaling([1.0])


def test_the_feasible_set_does_not_depend_on_the_units(pendulum):
    # The same MPC in the coordinates z with x = S z (an angle in milliradians, a rate in
    # hundreds of rad/s): its pieces moved along (P -> S'P S, H -> H S, K -> K S). The
    # certified envelope along a ray and the membership of states agree with the original
    # units; every certified scaling has a plan in both.
    from pwaqr_drake.testing import change_coordinates
    mpc, feasible = pendulum
    S = np.diag([1e-3, 1e2])
    pwa_z, Q_z, R_z = change_coordinates(mpc.pwa, S, pendulum_wall.Q, pendulum_wall.R)
    # Given by hand, each piece is imposed on its own polytope (kind INVARIANT).
    pieces = [replace(piece, V=PiecewiseQuadratic.of(S.T @ piece.P @ S, S.T @ piece.q, piece.r),
                      H=piece.H @ S, K=piece.K @ S, kind=TerminalKind.INVARIANT)
              for piece in mpc.problem.pieces]
    mpc_z = CertifiedMPC(pwa_z, pieces, mpc.horizon, Q_z, R_z, input_bounds=INPUTS)
    feasible_z = MPCFeasibleSet(mpc_z.problem)
    S_inv = np.linalg.inv(S)
    for direction in ([1.0, 0.0], [-1.0, 0.5], [0.3, -1.0]):
        d = np.array(direction)
        t, t_z = feasible.largest_scaling(d), feasible_z.largest_scaling(S_inv @ d)
        assert t_z == pytest.approx(t, rel=1e-5)
        for scale, x_mpc, z_mpc in ((t, mpc, mpc_z), (t_z, mpc, mpc_z)):
            x_mpc.reset(), z_mpc.reset()
            assert x_mpc.solve(scale * d).success and z_mpc.solve(scale * S_inv @ d).success
    states = np.random.default_rng(4).uniform([-0.4, -3.0], [0.4, 3.0], size=(40, 2))
    inside = [feasible.contains(x) for x in states]
    assert inside == [feasible_z.contains(S_inv @ x) for x in states]
    assert 5 <= sum(inside) <= 35   # both answers occur
    # The online optimum is the same plan in other units: the same cost and first input.
    for x in states[np.array(inside)][:8]:
        exact, exact_z = mpc.solve(x), mpc_z.solve(S_inv @ x)
        assert exact_z.cost == pytest.approx(exact.cost, rel=1e-6)
        assert np.allclose(exact_z.inputs, exact.inputs, rtol=1e-5, atol=1e-7)
