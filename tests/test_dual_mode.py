"""The plant-side terminal set and the dual-mode robust MPC (pwaqr_drake.mpc.plant_invariant,
dual_mode): the invariant set against a hand computation and against independent LPs, the
tail of a plan under every vertex model and disturbance (Claim R5), closed loops on vertex and
random plants whose offsets move the equilibrium, the box Valkyrie's full set, and the
refusals."""

import itertools

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron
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
from pwaqr_drake.mpc.tube import ErrorTube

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


@pytest.fixture(scope="module")
def fed():
    """With the tube's feedback (the terminal gain) and a model error bound."""
    uncertain = with_offsets()
    law = lqr(uncertain.nominal.A[0], uncertain.nominal.B[0], Q, R)
    return dual_mode(uncertain, feedback=law.K, error_bound=0.5)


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


@pytest.mark.parametrize("which", ["mpc", "fed"])
def test_the_tail_is_feasible_after_every_vertex_model_and_disturbance(which, request):
    # Claim R5 by brute force: from plans at the horizon, every vertex model of the first mode
    # with every disturbance vertex gives an x_1 at which the plan's tail (corrected by the
    # feedback) passes the check.
    mpc = request.getfixturevalue(which)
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
        s, K_e = modes[0], mpc.tube.feedback
        for (A, B, c), w in itertools.product(uncertain.vertices[s],
                                              uncertain.disturbance.state_vertices()):
            x1 = A @ x0 + B @ plan.inputs[0] + c + w
            assert pwa.mode_of(x1) == modes[1]
            inputs, z = [], x1
            for k, i in enumerate(modes[1:], start=1):
                v = plan.inputs[k] + (0.0 if K_e is None else K_e @ (z - plan.states[k]))
                inputs.append(v)
                z = pwa.A[i] @ z + pwa.B[i] @ v + pwa.c[i]
            assert feasible(data, np.concatenate(inputs), x1, data.rows.piece)
            checked += 1
    assert checked >= 8 * 4 * 4 * 0.5


def test_the_feedback_tube_holds_sampled_plants():
    # The plant's input is v + K_e (x - z): its error from the plan stays in the tube carried
    # by A + B K_e (supports against 500 sampled runs at the set's vertices and inside).
    uncertain = with_offsets(offset=0.01, spread=0.1, w=0.01)
    pwa, W = uncertain.nominal, uncertain.disturbance
    K_e = lqr(pwa.A[0], pwa.B[0], Q, R).K
    tube = ErrorTube(uncertain, input_rows(BOUNDS, 1), feedback=K_e)
    rng = np.random.default_rng(5)
    directions = rng.normal(size=(6, 2))
    support, kept, reached = {}, 0, -np.inf
    for _ in range(500):
        x = np.array([rng.uniform(-1.5, 3.0), rng.uniform(-2.0, 2.0)])
        z, modes = x.copy(), []
        for k in range(3):
            i = pwa.mode_of(x)
            modes.append(i)
            extreme = rng.random() < 0.5
            v = rng.uniform(-U_BOUND, U_BOUND, size=1)
            u = v + K_e @ (x - z)
            if abs(u[0]) > U_BOUND:
                break
            weights = np.eye(4)[rng.integers(4)] if extreme else rng.dirichlet(np.ones(4))
            A, B, c = (sum(t * part for t, part in zip(weights, parts))
                       for parts in zip(*uncertain.vertices[i]))
            w = W.vertices[rng.integers(4)] if extreme else W.sample(rng, 1)[0]
            x = A @ x + B @ u + c + w
            z = pwa.A[i] @ z + pwa.B[i] @ v + pwa.c[i]
            if not pwa.domain.PointInSet(x, 1e-12):
                break
            key = tuple(modes)
            if key not in support:
                support[key] = tube.support(key, directions)
            assert np.all(directions @ (x - z) <= support[key] + 1e-9), key
            reached = max(reached, float(np.max(directions @ (x - z) / support[key])))
            kept += 1
    assert kept > 600 and reached > 0.8
    # The feedback's input rows: F v <= f - sigma_{E_k}(K_e'F') after a prefix, none at k = 0.
    Hx, Hu, h = tube.input_rows((0,))
    assert not np.any(Hx) and Hu.shape == (2, 1)
    assert h == pytest.approx(U_BOUND - tube.support((0,), Hu @ K_e))
    assert tube.input_rows(())[2].size == 0


@pytest.mark.parametrize("which", ["mpc", "fed"])
def test_closed_loops_reach_the_set_and_stay_on_vertex_and_random_plants(which, request):
    mpc = request.getfixturevalue(which)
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
    # A second push in the terminal phase (outside T) is planned for at the horizon again.
    pushes = [0.99 * region.largest_scaling(d) * d for d in np.eye(2)]
    push = next(x for x in pushes if not mpc.in_terminal(x))
    solution = mpc.solve_receding(push)
    assert solution.success and mpc.remaining == mpc.horizon and solution.inputs.shape[0] == 3


def test_the_old_terminal_has_no_set_where_the_plant_side_one_certifies():
    # Offsets of +-0.07 per step: the nominal-state terminal polytope of the shift reads them
    # as a disturbance of changing sign and is empty; the plant-side set exists.
    uncertain = with_offsets(offset=0.07)
    law = lqr(uncertain.nominal.A[0], uncertain.nominal.B[0], Q, R)
    with pytest.raises(MethodError):
        RobustCertifiedMPC(uncertain, law.K, law.P, 3, Q, R, input_bounds=BOUNDS)
    mpc = dual_mode(uncertain)
    assert mpc.feasible_set().largest_scaling(np.array([1.0, 0.0])) > 0.9


def rescaled(uncertain, S):
    """The same system and set in the coordinates ``x = diag(S) x'``."""
    S = np.diag(S)
    Si, pwa, W = np.linalg.inv(S), uncertain.nominal, uncertain.disturbance
    nominal = PiecewiseAffineSystem(
        [Si @ A @ S for A in pwa.A], [Si @ B for B in pwa.B], [Si @ c for c in pwa.c],
        cells=[HPolyhedron(c.A() @ S, c.b()) for c in pwa.cells],
        domain=HPolyhedron(pwa.domain.A() @ S, pwa.domain.b()))
    vertices = [[(Si @ A @ S, Si @ B, Si @ c) for A, B, c in models]
                for models in uncertain.vertices]
    return UncertainPWA(nominal, vertices, DisturbanceSet(W.vertices, Si @ W.matrix)), S


def test_a_set_the_first_lp_solver_gets_wrong_is_refused_by_the_second():
    # In x = diag(1e-3, 1e3) x' CLP stops short of a row's maximum over the elongated T (5.0e-4
    # where HiGHS and the vertices give 6.0e-4: a vertex of T then has its successor outside T
    # by 7e-6); the re-check by a second solver refuses the set instead of certifying it.
    uncertain, S = rescaled(with_offsets(), (1e-3, 1e3))
    law = lqr(with_offsets().nominal.A[0], with_offsets().nominal.B[0], Q, R)
    K, P = law.K @ S, S @ law.P @ S
    with pytest.raises(MethodError, match="re-check"):
        DualModeMPC(uncertain, K, P, 3, S @ Q @ S, R, input_bounds=BOUNDS, feedback=K,
                    error_bound=0.5)


def test_plans_in_coordinates_of_very_different_units_keep_their_rows():
    # x = diag(1e3, 1e-3) x': the plan check judges each coordinate in its own unit, so no
    # accepted plan misses a small coordinate's rows (with one size for all, 307 of 352 such
    # closed loops left a planning cell or T).
    uncertain, S = rescaled(with_offsets(), (1e3, 1e-3))
    law = lqr(with_offsets().nominal.A[0], with_offsets().nominal.B[0], Q, R)
    mpc = DualModeMPC(uncertain, law.K @ S, S @ law.P @ S, 3, S @ Q @ S, R, input_bounds=BOUNDS)
    pwa, cells = mpc.pwa, planning_cells(mpc.pwa, 1e-4)
    W = uncertain.disturbance.state_vertices()
    piece = mpc.terminal.piece
    starts = [x for x in (np.array([a, b]) / np.diag(S) for a, b in itertools.product(
        np.linspace(0.9, 1.5, 7), np.linspace(-2.0, -0.5, 7))) if mpc.solve(x).success]
    assert len(starts) >= 5
    for x0 in starts:
        mpc.reset()
        x = x0
        for step in range(10):
            solution = mpc.solve_receding(x)
            assert solution.success
            # The adversary: the vertex successor farthest out of T.
            candidates = [A @ x + B @ solution.inputs[0] + c + w
                          for A, B, c in uncertain.vertices[pwa.mode_of(x)] for w in W]
            x = max(candidates, key=lambda y: np.max(piece.H @ y - piece.h))
            # The plant lands in the planning cell of the plan's next mode, or in T.
            if len(solution.modes) > 1:
                assert contains(*cells[solution.modes[1]], x)
            else:
                assert contains(piece.H, piece.h, x, 1e-6)
    assert mpc.restarts == 0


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


#: The per-mode fractions of the box Valkyrie's error bound (rows: modes; columns: the error
#: subspace's horizontal velocity, vertical velocity, hand-relative position, vertical position).
VALKYRIE_FRACTIONS = [[0.05, 0.1, 1.0, 0.1], [0.82, 0.1, 0.82, 0.1], [0.82, 0.1, 0.82, 0.1],
                      [0.5, 0.1, 1.0, 0.1]]


def test_box_valkyrie_whole_set_is_certified_and_the_feedback_tail_is_needed():
    from pwaqr_drake.experiments.box_valkyrie.robust_mpc import COST, terminal_law
    from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS, push_state
    from pwaqr_drake.systems.box_valkyrie.model import (input_bounds, planning_parameters,
                                                        push_costs, uncertain_system)
    from pwaqr_drake.systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY
    params, intervals = LAYOUTS["slippery"], SLIPPERY_UNCERTAINTY
    planned = planning_parameters(params, intervals)
    Qv, Rv = push_costs(planned)[COST]
    K, P = terminal_law(planned, Qv, Rv)
    uncertain = uncertain_system(params, intervals)
    mpc = DualModeMPC(uncertain, K, P, 3, Qv, Rv, input_bounds=input_bounds(planned),
                      error_bound=VALKYRIE_FRACTIONS, feedback=K)
    reach = mpc.feasible_set().largest_scaling(push_state(0.0, 1.0))
    assert 1.5 < reach < 2.0        # the 1.5 m/s, below the model's 2 m/s range
    assert not mpc.solve(push_state(0.0, 1.01 * reach)).success
    # After the first step of the plan at 0.99 of the envelope, every vertex body with every
    # disturbance vertex: the tail corrected by the feedback passes the plan check, the plan's
    # inputs as they were do not (the plans use the tube's feedback).
    x0 = push_state(0.0, 0.99 * reach)
    plan = mpc.solve(x0)
    *modes, j = tuple(plan.modes) + (plan.terminal_piece,)
    data = mpc.stages[-2].condensed(tuple(modes[1:]) + (j,))
    pwa, corrected, plain = mpc.pwa, 0, 0
    for (A, B, c), w in itertools.product(uncertain.vertices[modes[0]],
                                          uncertain.disturbance.state_vertices()):
        x1 = A @ x0 + B @ plan.inputs[0] + c + w
        for correct in (True, False):
            inputs, z = [], x1
            for k, i in enumerate(modes[1:], start=1):
                v = plan.inputs[k] + (K @ (z - plan.states[k]) if correct else 0.0)
                inputs.append(v)
                z = pwa.A[i] @ z + pwa.B[i] @ v + pwa.c[i]
            ok = feasible(data, np.concatenate(inputs), x1, data.rows.piece)
            corrected, plain = corrected + (ok and correct), plain + (ok and not correct)
    assert corrected == 8 and plain < 8
