"""The plant-side terminal set and the dual-mode robust MPC (pwaqr_drake.mpc.plant_invariant,
dual_mode): the invariant set against a hand computation and against independent LPs, the
tail of a plan under every vertex model and disturbance (Claim R5), closed loops on vertex and
random plants whose offsets move the equilibrium, the box Valkyrie's full set, and the
refusals."""

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from pwaqr_drake.errors import MethodError, MismatchError, ShapeError
from pwaqr_drake.model.control import lqr
from pwaqr_drake.model.polyhedra import box, contains
from pwaqr_drake.model.pwa import PiecewiseAffineSystem
from pwaqr_drake.model.tighten import planning_cells
from pwaqr_drake.model.uncertainty import DisturbanceSet, UncertainPWA
from pwaqr_drake.mpc.dual_mode import DualModeMPC
from pwaqr_drake.mpc.plant_invariant import plant_invariant
from pwaqr_drake.mpc.problem import TerminalKind, input_rows
from pwaqr_drake.mpc.qp import feasible
from pwaqr_drake.mpc.robust import RobustCertifiedMPC

from test_robust_mpc import Q, R, U_BOUND, two_mode

BOUNDS = (-U_BOUND * np.ones(1), U_BOUND * np.ones(1))


def with_offsets(offset=0.004, **kw):
    """:func:`two_mode` whose vertex models of both modes also carry a velocity offset
    ``+-offset`` (their equilibria move off the nominal one, as a heavier body's does)."""
    base = two_mode(**kw)
    vertices = [[(A, B, c + sign * np.array([0.0, offset]))
                 for (A, B, c), sign in zip(models, itertools.cycle((-1.0, 1.0)))]
                for models in base.vertices]
    return UncertainPWA(base.nominal, vertices, base.disturbance)


def dual_mode(uncertain, horizon=3, **kw):
    law = lqr(uncertain.nominal.A[0], uncertain.nominal.B[0], Q, R)
    return DualModeMPC(uncertain, law.K, law.P, horizon, Q, R, input_bounds=BOUNDS, **kw)


@pytest.fixture(scope="module")
def mpc():
    return dual_mode(with_offsets())


def scipy_max(G, g, direction):
    """``max direction'x`` over ``{G x <= g}`` by scipy's HiGHS (independent of the package's
    LPs)."""
    result = linprog(-direction, A_ub=G, b_ub=g, bounds=[(None, None)] * G.shape[1],
                     method="highs")
    assert result.status == 0
    return -result.fun


def test_the_invariant_interval_of_a_hand_computation():
    # x+ = -0.9 x + 0.05 + w (both models: the offset only), |w| <= 0.01, cell [-1, 0.5]:
    # x <= 0.5 needs -0.9 x + 0.06 <= 0.5, x >= -0.48889; its image stays below 0.5.
    nominal = PiecewiseAffineSystem([-0.9 * np.eye(1)], [np.zeros((1, 1))], [np.zeros(1)],
                                    domain=box([-1.0], [0.5]))
    model = (-0.9 * np.eye(1), np.zeros((1, 1)), np.array([0.05]))
    uncertain = UncertainPWA(nominal, [[model, model]],
                             DisturbanceSet.box([-0.01], [0.01], np.eye(1)))
    T = plant_invariant(uncertain, np.zeros((1, 1)), np.array([[1.0 / 0.19]]), 0,
                        planning_cells(nominal, 0.0)[0], input_rows(None, 1), np.eye(1),
                        np.eye(1))
    G, g = T.piece.H, T.piece.h
    assert scipy_max(G, g, np.array([1.0])) == pytest.approx(0.5, abs=1e-9)
    assert scipy_max(G, g, np.array([-1.0])) == pytest.approx(0.44 / 0.9, abs=1e-9)
    assert T.equilibria[0, 0] == pytest.approx(0.05 / 1.9)
    assert T.piece.kind is TerminalKind.PLANT


def test_every_vertex_successor_of_the_set_stays_in_it(mpc):
    # Independent LPs (scipy): each row's largest successor value over T, every vertex model,
    # plus the disturbance's support, is within the row's bound.
    uncertain, piece = mpc.uncertain, mpc.terminal.piece
    G, g, K = piece.H, piece.h, piece.K
    W = uncertain.disturbance.state_vertices()
    for A, B, c in uncertain.vertices[0]:
        closed = A + B @ K
        for row, bound in zip(G, g):
            top = scipy_max(G, g, closed.T @ row) + row @ c + np.max(W @ row)
            assert top <= bound + 1e-7 * (1.0 + abs(bound))
    # The law's inputs stay in U on T, each model's equilibrium lies in T, T is in the cell.
    for direction in (K[0], -K[0]):
        assert scipy_max(G, g, direction) <= U_BOUND + 1e-7
    assert all(contains(G, g, e) for e in mpc.terminal.equilibria)
    H, h = planning_cells(mpc.pwa, 1e-4)[0]
    for row, bound in zip(H, h):
        assert scipy_max(G, g, row) <= bound + 1e-7


def test_the_tail_is_feasible_after_every_vertex_model_and_disturbance(mpc):
    # Claim R5 by brute force: from plans at the horizon, every vertex model of the first mode
    # with every disturbance vertex gives an x_1 at which the plan's tail passes the check.
    pwa, uncertain = mpc.pwa, mpc.uncertain
    region = mpc.feasible_set()
    checked = 0
    for angle in np.linspace(0.0, 2 * np.pi, 8, endpoint=False):
        direction = np.array([np.cos(angle), np.sin(angle)])
        reach = region.largest_scaling(direction)
        if not np.isfinite(reach) or reach <= 0:
            continue
        x0 = 0.95 * reach * direction
        plan = mpc.stages[-1].solve(x0)
        assert plan.success
        *modes, j = tuple(plan.modes) + (plan.terminal_piece,)
        tail = tuple(modes[1:]) + (j,)
        data = mpc.stages[-2].condensed(tail)
        s = modes[0]
        for (A, B, c), w in itertools.product(uncertain.vertices[s],
                                              uncertain.disturbance.state_vertices()):
            x1 = A @ x0 + B @ plan.inputs[0] + c + w
            assert pwa.mode_of(x1) == modes[1]
            assert feasible(data, plan.inputs[1:].reshape(-1), x1, data.rows.piece)
            checked += 1
    assert checked >= 8 * 4 * 4 * 0.5


def test_closed_loops_reach_the_set_and_stay_on_vertex_and_random_plants(mpc):
    pwa, uncertain = mpc.pwa, mpc.uncertain
    rng = np.random.default_rng(7)
    region = mpc.feasible_set()
    W = uncertain.disturbance.state_vertices()
    runs = 0
    for angle in np.linspace(0.0, 2 * np.pi, 6, endpoint=False):
        direction = np.array([np.cos(angle), np.sin(angle)])
        reach = region.largest_scaling(direction)
        for plant in ("vertex", "random"):
            mpc.reset()
            x = 0.99 * reach * direction
            for step in range(30):
                solution = mpc.solve_receding(x)
                assert solution.success
                u = solution.inputs[0]
                assert abs(u[0]) <= U_BOUND + 1e-9
                i = pwa.mode_of(x)
                models = uncertain.vertices[i]
                if plant == "vertex":
                    A, B, c = models[step % len(models)]
                    w = W[step % len(W)]
                else:
                    weights = rng.dirichlet(np.ones(len(models)))
                    A, B, c = (sum(t * np.asarray(part[k]) for t, part in zip(weights, models))
                               for k in range(3))
                    w = W.T @ rng.dirichlet(np.ones(len(W)))
                x = A @ x + B @ u + c + w
                assert pwa.domain.PointInSet(x, 1e-9)
                if step >= mpc.horizon - 1:
                    # At most N planned steps, then the plant is in T and stays there.
                    assert mpc.in_terminal(x) or mpc.remaining == 1
            assert mpc.remaining == 0
            runs += 1
    assert mpc.restarts == 0 and runs == 12


def test_the_old_terminal_has_no_set_where_the_plant_side_one_certifies():
    # Offsets of +-0.08 per step: the nominal-state terminal polytope of the shift reads them
    # as a disturbance of changing sign and is empty; the plant-side set exists.
    uncertain = with_offsets(offset=0.08)
    law = lqr(uncertain.nominal.A[0], uncertain.nominal.B[0], Q, R)
    with pytest.raises(MethodError):
        RobustCertifiedMPC(uncertain, law.K, law.P, 3, Q, R, input_bounds=BOUNDS)
    mpc = dual_mode(uncertain)
    assert mpc.feasible_set().largest_scaling(np.array([1.0, 0.0])) > 0.9


def test_refusals(mpc):
    uncertain = mpc.uncertain
    law = lqr(uncertain.nominal.A[0], uncertain.nominal.B[0], Q, R)
    with pytest.raises(ShapeError, match="uncertain"):
        DualModeMPC(uncertain.nominal, law.K, law.P, 3, Q, R, input_bounds=BOUNDS)
    with pytest.raises(ShapeError, match="K"):
        DualModeMPC(uncertain, np.ones((2, 2)), law.P, 3, Q, R, input_bounds=BOUNDS)
    with pytest.raises(MethodError, match="decrease"):
        DualModeMPC(uncertain, law.K, 0.01 * law.P, 3, Q, R, input_bounds=BOUNDS)
    with pytest.raises(MethodError, match="plant_invariant"):
        dual_mode(with_offsets(offset=0.6))
    with pytest.raises(MismatchError):
        mpc.check_uncertainty(with_offsets(offset=0.005))
    with pytest.raises(ShapeError, match="shape"):
        mpc.in_terminal(np.zeros(3))


def test_box_valkyrie_whole_set_is_certified_and_its_envelope_is_tight():
    from pwaqr_drake.experiments.box_valkyrie.robust_mpc import (COST, split_fraction,
                                                                 terminal_law)
    from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS, push_state
    from pwaqr_drake.systems.box_valkyrie.model import (input_bounds, planning_parameters,
                                                        push_costs, uncertain_system)
    from pwaqr_drake.systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY
    params, intervals = LAYOUTS["slippery"], SLIPPERY_UNCERTAINTY
    planned = planning_parameters(params, intervals)
    Qv, Rv = push_costs(planned)[COST]
    K, P = terminal_law(planned, Qv, Rv)
    mpc = DualModeMPC(uncertain_system(params, intervals), K, P, 3, Qv, Rv,
                      input_bounds=input_bounds(planned),
                      error_bound=split_fraction(params, intervals, 0.6, 0.05))
    reach = mpc.feasible_set().largest_scaling(push_state(0.0, 1.0))
    assert 0.726 < reach < 2.0       # above 1.5 x the robust no-contact envelope 0.484
    assert mpc.solve(push_state(0.0, 0.999 * reach)).success
    assert not mpc.solve(push_state(0.0, 1.01 * reach)).success
