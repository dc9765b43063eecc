"""Certified MPC with planning margins, a terminal piece certified on a one-mode subsystem, the
stored plan's shift as a fallback, and the DAQP/Clarabel per-sequence solves (issue 20)."""

from dataclasses import replace

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron
from pydrake.solvers import ClarabelSolver, MathematicalProgram
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from pwaqr_drake import (MismatchError, ModelError, MPCController, PiecewiseAffinePlant,
                         PiecewiseAffineSystem, synthesize_pl)
from pwaqr_drake.model.cells import cell_region
from pwaqr_drake.model.quadratic import PiecewiseQuadratic
from pwaqr_drake.model.tighten import planning_cells, tighten
from pwaqr_drake.mpc import certified, qp
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.decrease import check_decrease
from pwaqr_drake.mpc.terminal import subsystem_terminal
from pwaqr_drake.records import SolveStatus
from pwaqr_drake.systems import pendulum_wall

MARGIN = 1e-3
INPUTS = ([-30.0], [30.0])


def restriction(pwa, mode, A=None, domain=None):
    """The one-mode restriction of ``pwa`` to the cell ``mode`` ∩ domain (or ``domain``)."""
    H, h = cell_region(pwa, mode) if domain is None else domain
    region = HPolyhedron(H, h)
    return PiecewiseAffineSystem([pwa.A[mode] if A is None else A], [pwa.B[mode]], [pwa.c[mode]],
                                 cells=[region], domain=region)


@pytest.fixture(scope="module")
def free_piece():
    """The pendulum on its wall, with the LQR-like SDP2 of its free cell as the terminal piece."""
    pwa = pendulum_wall.make_system()
    sub = restriction(pwa, 0)
    result = synthesize_pl(sub, pendulum_wall.Q, pendulum_wall.R)
    piece = subsystem_terminal(pwa, result, sub, 0, MARGIN, INPUTS)
    return pwa, sub, result, piece


def test_tighten_moves_rows_by_the_margin_and_keeps_implicit_equalities():
    # {0 <= x1 <= 1, x2 = 0 (two rows), x1 + x2 <= 2, 2 x1 <= 4}: the x2 rows are implicit
    # equalities; the others move by 0.1 |a|.
    H = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, 1.0], [2.0, 0.0]])
    h = np.array([1.0, 0.0, 0.0, 0.0, 2.0, 4.0])
    _, tight = tighten(H, h, 0.1)
    assert np.allclose(tight, [0.9, -0.1, 0.0, 0.0, 2.0 - 0.1 * np.sqrt(2.0), 3.8], atol=1e-12)
    # Full-dimensional: every row moves.
    _, tight = tighten(H[[0, 1, 4]], np.array([1.0, 0.0, 2.0]), 0.1)
    assert np.allclose(tight, [0.9, -0.1, 2.0 - 0.1 * np.sqrt(2.0)], atol=1e-12)
    _, same = tighten(H, h, 0.0)
    assert np.array_equal(same, h)


def test_planning_cells_are_apart_by_twice_the_margin():
    pwa = pendulum_wall.make_system()
    (H0, h0), (H1, h1) = planning_cells(pwa, MARGIN)
    # The common boundary theta = wall_angle: theta <= a - eps in mode 0, >= a + eps in 1.
    inside0 = np.array([pendulum_wall.PendulumWallParameters().wall_angle - 1.1 * MARGIN, 0.0])
    assert np.all(H0 @ inside0 <= h0) and not np.all(H1 @ inside0 <= h1)
    assert not np.all(H0 @ (inside0 + [1.5 * MARGIN, 0]) <= h0)
    assert not np.all(H1 @ (inside0 + [1.5 * MARGIN, 0]) <= h1)


def test_subsystem_terminal_refuses_a_wrong_subsystem(free_piece):
    pwa, sub, result, _ = free_piece
    # The result's fingerprint is for sub, not for another restriction.
    other = restriction(pwa, 0, A=pwa.A[0] * 1.01)
    with pytest.raises(MismatchError):
        subsystem_terminal(pwa, result, other, 0, MARGIN)
    # A subsystem certified on its own but with dynamics other than mode 0's.
    wrong = synthesize_pl(other, pendulum_wall.Q, pendulum_wall.R)
    with pytest.raises(MismatchError, match="A differs from mode 0"):
        subsystem_terminal(pwa, wrong, other, 0, MARGIN)
    # Mode 1 has another c (the wall's affine term): c differs.
    with pytest.raises(MismatchError, match="c"):
        subsystem_terminal(pwa, result, sub, 1, MARGIN)


def test_subsystem_terminal_refuses_a_domain_that_misses_the_cell(free_piece):
    pwa = free_piece[0]
    H, h = cell_region(pwa, 0)
    small = restriction(pwa, 0, domain=(np.vstack([H, [[1.0, 0.0], [-1.0, 0.0]]]),
                                        np.concatenate([h, [0.05, 0.05]])))
    result = synthesize_pl(small, pendulum_wall.Q, pendulum_wall.R)
    with pytest.raises(ModelError, match="misses part of the planning cell"):
        subsystem_terminal(pwa, result, small, 0, MARGIN)


def test_terminal_piece_is_invariant_by_sampling(free_piece):
    pwa, _, _, piece = free_piece
    P, K = piece.P, piece.K
    rng = np.random.default_rng(0)
    samples = rng.uniform([-0.4, -3.0], [0.4, 3.0], size=(200_000, 2))
    inside = np.all(samples @ piece.H.T <= piece.h, axis=1)
    inside &= np.einsum("si,ij,sj->s", samples, P, samples) <= piece.level
    x = samples[inside]
    assert len(x) > 1000
    u = x @ K.T
    x_next = x @ pwa.A[0].T + u @ pwa.B[0].T
    assert np.all(x_next @ piece.H.T <= piece.h + 1e-12)
    assert np.all(np.abs(u) <= 30.0 + 1e-9)
    V, V_next = (np.einsum("si,ij,sj->s", y, P, y) for y in (x, x_next))
    stage = np.einsum("si,ij,sj->s", x, pendulum_wall.Q, x) + np.sum(u * u, axis=1)
    assert np.all(V_next - V + stage <= 1e-9 * V)
    # The level is the edge: some state just above it has a successor outside the piece.
    scaled = x * np.sqrt(piece.level * 1.02 / np.maximum(V, 1e-300))[:, None]
    keep = np.all(scaled @ piece.H.T <= piece.h, axis=1)
    successors = scaled[keep] @ (pwa.A[0] + pwa.B[0] @ K).T
    assert np.any(np.any(successors @ piece.H.T > piece.h, axis=1)
                  | np.any(np.abs(scaled[keep] @ K.T) > 30.0, axis=1))


def mpc_of(free_piece, horizon=2):
    pwa, _, _, piece = free_piece
    return CertifiedMPC(pwa, piece, horizon, pendulum_wall.Q, pendulum_wall.R,
                        input_bounds=INPUTS, margin=MARGIN)


@pytest.mark.parametrize("horizon", [1, 2, 3])
def test_recursive_feasibility_and_decrease_by_the_shift(free_piece, horizon):
    pwa = free_piece[0]
    mpc = mpc_of(free_piece, horizon)
    cells = planning_cells(pwa, MARGIN)
    rng = np.random.default_rng(horizon)
    checked = 0
    for x in rng.uniform([-0.4, -3.0], [0.4, 3.0], size=(60, 2)):
        mpc.reset()
        plan = mpc.solve_receding(x)
        if not plan.success:
            continue
        checked += 1
        u, i = plan.inputs, plan.modes
        stage = x @ pendulum_wall.Q @ x + u[0] @ pendulum_wall.R @ u[0]
        x1 = pwa.A[i[0]] @ x + pwa.B[i[0]] @ u[0] + pwa.c[i[0]]
        shift = mpc.shift(x1)
        assert shift is not None
        sequence, U = shift
        # Independent re-simulation of the shift: modes, tightened cells, terminal piece.
        piece = mpc.problem.pieces[sequence[-1]]
        assert sequence[0] == pwa.mode_of(x1)
        state, cost = x1, 0.0
        for k, mode in enumerate(sequence[:-1]):
            Hc, hc = cells[mode]
            assert k == 0 or np.all(Hc @ state <= hc + 1e-9)
            v = U[k:k + 1]
            assert np.all(np.abs(v) <= 30.0 + 1e-9)
            cost += state @ pendulum_wall.Q @ state + v @ v
            state = pwa.A[mode] @ state + pwa.B[mode] @ v + pwa.c[mode]
        assert np.all(piece.H @ state <= piece.h + 1e-9)
        assert piece.value(state) <= piece.level * (1 + 1e-7)
        cost += piece.value(state)
        assert cost <= plan.cost - stage + 1e-9 * plan.cost
        following = mpc.solve_receding(x1)
        assert following.cost <= following.shift_cost + 1e-9 * plan.cost
        assert np.isclose(following.shift_cost, cost, rtol=1e-9)
    assert checked >= 20
    check = check_decrease(mpc, rng.uniform([-0.4, -3.0], [0.4, 3.0], size=(20, 2)))
    assert check.passed and check.missing_shifts == 0, check


def test_shift_is_used_when_every_solve_fails(free_piece, monkeypatch):
    pwa = free_piece[0]
    mpc = mpc_of(free_piece, 2)
    used = 0
    for x in np.random.default_rng(5).uniform([-0.4, -3.0], [0.4, 3.0], size=(40, 2)):
        mpc.reset()
        first = mpc.solve_receding(x)
        if not first.success:
            continue
        x1 = pwa.step(x, first.inputs[0])
        shift = mpc.shift(x1)
        with monkeypatch.context() as patch:
            patch.setattr(certified, "solve_qp", lambda *args: (SolveStatus.UNRESOLVED, None))
            patch.setattr(certified, "solve_cone", lambda *args: (SolveStatus.UNRESOLVED, None))
            second = mpc.solve_receding(x1)
        # Every QP failed: the plan is the shift or an unconstrained minimizer cheaper than it.
        assert second.success and second.cost <= second.shift_cost * (1 + 1e-12)
        stage = x @ pendulum_wall.Q @ x + first.inputs[0] @ first.inputs[0]
        assert second.cost <= first.cost - stage + 1e-9 * first.cost
        if second.used_shift and second.unresolved:
            used += 1
            assert second.status is SolveStatus.SUBOPTIMAL
            assert np.allclose(second.inputs.reshape(-1), shift[1])
            assert np.allclose(second.inputs[0], first.inputs[1])
    assert used >= 3


def test_a_first_step_whose_solves_stay_unresolved_gets_a_feasible_plan(free_piece,
                                                                        monkeypatch):
    # Without a stored plan, every QP and cone solve "unresolved": the phase-1 program of the
    # feasible set gives a plan; without it the step had no plan ("unresolved"), never a
    # verdict of infeasibility.
    pwa = free_piece[0]
    mpc = mpc_of(free_piece, 2)
    region = mpc.feasible_set()
    checked = rescued = 0
    for x in np.random.default_rng(11).uniform([-0.4, -3.0], [0.4, 3.0], size=(30, 2)):
        exact = mpc.solve(x)
        with monkeypatch.context() as patch:
            patch.setattr(certified, "solve_qp", lambda *args: (SolveStatus.UNRESOLVED, None))
            patch.setattr(certified, "solve_cone", lambda *args: (SolveStatus.UNRESOLVED, None))
            fallback = mpc.solve(x)
            patch.setattr(certified.CertifiedMPC, "_phase_one_plan", lambda *args: None)
            none = mpc.solve(x)
        if fallback.success:
            checked += 1
            assert fallback.status is (SolveStatus.SUBOPTIMAL if fallback.unresolved
                                       else SolveStatus.OPTIMAL)
            assert fallback.cost >= exact.cost * (1 - 1e-9)
            # Independent re-simulation: every planned state in its tightened cell, x_N in T.
            state = x
            for k, mode in enumerate(fallback.modes):
                if k > 0:
                    H, h = mpc.problem.stage_cells[mode]
                    assert np.all(H @ state <= h + 1e-7 * (1 + np.abs(h)))
                state = pwa.A[mode] @ state + pwa.B[mode] @ fallback.inputs[k] + pwa.c[mode]
            piece = mpc.problem.pieces[fallback.terminal_piece]
            assert np.all(piece.H @ state <= piece.h + 1e-7 * (1 + np.abs(piece.h)))
            assert piece.value(state) <= piece.level * (1 + 1e-7) + 1e-7
        # Both agree with the feasible set, and no undecided step calls itself infeasible.
        assert fallback.success == exact.success == region.contains(x)
        if not none.success:
            assert none.status is SolveStatus.UNRESOLVED
            rescued += fallback.success
    assert checked >= 10 and rescued >= 3


def test_an_unconfirmed_infeasible_qp_does_not_drop_its_sequence(free_piece, monkeypatch):
    mpc = mpc_of(free_piece, 2)
    x = np.array([0.12, 0.5])
    exact = mpc.solve(x)
    monkeypatch.setattr(certified, "solve_qp", lambda *args: (SolveStatus.INFEASIBLE, None))
    claimed = mpc.solve(x)
    assert claimed.success and claimed.cones >= 1
    assert claimed.cost == pytest.approx(exact.cost, rel=1e-6)


def reference_qp(data, g, rhs):
    """The sequence's QP (no ellipsoid) by Drake's Clarabel, from the condensed data."""
    prog = MathematicalProgram()
    U = prog.NewContinuousVariables(len(g), "U")
    prog.AddQuadraticCost(2.0 * data.H, 2.0 * g, U, True)
    prog.AddLinearConstraint(data.A, np.full(len(rhs), -np.inf), rhs, U)
    result = ClarabelSolver().Solve(prog)
    return result.GetSolution(U) if result.is_success() else None


def test_daqp_and_clarabel_match_a_reference_on_random_sequences(free_piece):
    pwa = free_piece[0]
    mpc = mpc_of(free_piece, 3)
    free = replace(free_piece[3], level=None)
    rng = np.random.default_rng(7)
    compared = 0
    for x in rng.uniform([-0.4, -3.0], [0.4, 3.0], size=(30, 2)):
        group = mpc.groups[pwa.mode_of(x)]
        for index in rng.choice(len(group.sequences), size=3, replace=False):
            data = group.raw[index]
            g, rhs = data.F @ x + data.f, data.b + data.E @ x
            reference = reference_qp(data, g, rhs)
            status, U = qp.solve_qp(data, g, rhs)
            cone_status, V = qp.solve_cone(data, g, rhs, x, free)
            if reference is None:
                assert status is not SolveStatus.OPTIMAL
                assert cone_status is not SolveStatus.OPTIMAL
                continue
            compared += 1
            cost = data.cost(reference, x)
            assert status is SolveStatus.OPTIMAL and cone_status is SolveStatus.OPTIMAL
            assert data.cost(U, x) == pytest.approx(cost, rel=1e-6, abs=1e-9)
            assert data.cost(V, x) == pytest.approx(cost, rel=1e-6, abs=1e-9)
    assert compared >= 20


def test_margin_zero_reproduces_the_untightened_problem(free_piece):
    pwa, _, _, piece = free_piece
    mpc = CertifiedMPC(pwa, piece, 2, pendulum_wall.Q, pendulum_wall.R, input_bounds=INPUTS)
    assert mpc.margin == 0.0
    for (H, h), i in zip(mpc.problem.stage_cells, range(pwa.num_modes)):
        reference = cell_region(pwa, i)
        assert np.array_equal(H, reference[0]) and np.array_equal(h, reference[1])
    tight = mpc_of(free_piece, 2)
    x = np.array([0.1, 1.0])
    loose, tightened = mpc.solve(x), tight.solve(x)
    assert loose.success and tightened.success
    assert loose.cost <= tightened.cost + 1e-9


def test_mpc_controller_forgets_the_plan_when_a_diagram_is_simulated_again(free_piece):
    pwa = free_piece[0]
    builder = DiagramBuilder()
    x0 = np.array([0.12, 0.5])
    plant = builder.AddSystem(PiecewiseAffinePlant(pwa, time_step=0.05, initial_state=x0))
    controller = builder.AddSystem(MPCController(mpc_of(free_piece, 2)))
    builder.Connect(plant.get_output_port(0), controller.get_input_port_x())
    builder.Connect(controller.get_output_port_u(), plant.get_input_port(0))
    diagram = builder.Build()
    start = x0
    for run in range(2):
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        plant.GetMyMutableContextFromRoot(context).SetDiscreteState(start)
        count = len(controller.solutions)
        simulator.AdvanceTo(5 * 0.05)
        solutions = controller.solutions[count:]
        # A fresh run has no stored plan, even though the second starts exactly at the planned
        # x_1 of the first run's last plan (where that plan's shift would be feasible).
        assert not solutions[0].used_shift and np.isnan(solutions[0].shift_cost)
        assert any(np.isfinite(s.shift_cost) for s in solutions[1:])
        start = solutions[-1].states[1]
        assert controller.mpc.shift(start) is not None


@pytest.mark.slow
def test_box_valkyrie_no_contact_piece_level():
    """The best no-contact SDP4 of the slippery floor as the terminal piece: rho_eps 4992.4 at
    the margin 1e-4 (5154.8, the certified region's level, untightened)."""
    from pwaqr_drake.experiments.push_search import certified_envelope, no_contact_system
    from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS
    from pwaqr_drake.systems.box_valkyrie.model import make_system

    params = LAYOUTS["slippery"]
    envelope = certified_envelope(params, "no contact", "foot shear 1e+05")  # about 75 s
    pwa, sub = make_system(params), no_contact_system(params)
    loose = subsystem_terminal(pwa, envelope.result, sub, 0, 0.0)
    tight = subsystem_terminal(pwa, envelope.result, sub, 0, 1e-4)
    assert loose.level == pytest.approx(envelope.rho, rel=1e-6)
    assert tight.level == pytest.approx(4992.42, rel=1e-4)


def test_infeasibility_is_confirmed_by_the_least_terminal_value(free_piece):
    pwa, _, _, piece = free_piece
    mpc = mpc_of(free_piece, 2)
    x = np.array([0.1, 1.0])
    plan = mpc.solve(x)
    sequence = tuple(plan.modes) + (plan.terminal_piece,)
    data = mpc.groups[pwa.mode_of(x)].raw[mpc.groups[pwa.mode_of(x)].index[sequence]]
    g, rhs = data.F @ x + data.f, data.b + data.E @ x
    # Feasible: not confirmed infeasible, whatever a solver would claim.
    assert not qp.confirmed_infeasible(data, rhs, x, piece)
    # Two steps with |u| <= 30 cannot bring x_N within a millionth of the plan's terminal
    # value (the plan's cost is dominated by the stage costs of a hard brake): Clarabel reports
    # the level infeasible and the least-value QP confirms it.
    least = piece.value(plan.states[-1])
    tiny = replace(piece, level=1e-6 * least)
    status, _ = qp.solve_cone(data, g, rhs, x, tiny)
    assert status is SolveStatus.INFEASIBLE and qp.confirmed_infeasible(data, rhs, x, tiny)


def test_bad_margins_and_pieces_raise_named_errors(free_piece):
    from pwaqr_drake import MethodError, OptionError, ShapeError

    pwa, sub, result, piece = free_piece
    Q, R = pendulum_wall.Q, pendulum_wall.R
    with pytest.raises(OptionError, match="margin"):
        CertifiedMPC(pwa, piece, 2, Q, R, margin=-1e-3)
    with pytest.raises(OptionError, match="margin"):
        tighten(np.eye(2), np.ones(2), float("nan"))
    with pytest.raises(OptionError, match="margin"):
        subsystem_terminal(pwa, result, sub, 0, margin="1e-3")
    with pytest.raises(ModelError, match="empty"):
        planning_cells(pwa, 1.0)
    with pytest.raises(ShapeError, match="terminal piece 0: P"):
        CertifiedMPC(pwa, replace(piece, V=PiecewiseQuadratic.of(np.eye(3))), 2, Q, R)
    with pytest.raises(MethodError, match="not convex"):
        CertifiedMPC(pwa, replace(piece, V=PiecewiseQuadratic.of(-np.eye(2))), 2, Q, R)
    with pytest.raises(OptionError, match="mode"):
        CertifiedMPC(pwa, replace(piece, mode=2), 2, Q, R)


def reference_with_margin(pwa, piece, horizon, x0):
    """The tightened problem by one Drake Clarabel solve per mode sequence, the cells tightened
    by hand (the pendulum's cells have interiors: every row moves by MARGIN |a|)."""
    n, m = pwa.num_states, pwa.num_inputs
    best = np.inf
    first = pwa.mode_of(x0)
    for middle in np.ndindex(*(pwa.num_modes,) * (horizon - 1)):
        modes = (first,) + tuple(middle)
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(horizon + 1, n, "x")
        u = prog.NewContinuousVariables(horizon, m, "u")
        prog.AddBoundingBoxConstraint(x0, x0, x[0])
        for k, i in enumerate(modes):
            prog.AddLinearEqualityConstraint(
                np.hstack([np.eye(n), -pwa.A[i], -pwa.B[i]]), pwa.c[i],
                np.concatenate([x[k + 1], x[k], u[k]]))
            prog.AddBoundingBoxConstraint(INPUTS[0], INPUTS[1], u[k])
            prog.AddQuadraticCost(2 * pendulum_wall.Q, np.zeros(n), x[k], True)
            prog.AddQuadraticCost(2 * pendulum_wall.R, np.zeros(m), u[k], True)
            if k > 0:
                H, h = cell_region(pwa, i)
                prog.AddLinearConstraint(H, np.full(len(h), -np.inf),
                                         h - MARGIN * np.linalg.norm(H, axis=1), x[k])
        H, h = cell_region(pwa, piece.mode)
        prog.AddLinearConstraint(H, np.full(len(h), -np.inf),
                                 h - MARGIN * np.linalg.norm(H, axis=1), x[horizon])
        prog.AddQuadraticCost(2 * piece.P, np.zeros(n), x[horizon], True)
        root = np.linalg.cholesky(piece.P).T
        prog.AddLorentzConeConstraint(np.vstack([np.zeros((1, n)), root]),
                                      np.concatenate([[np.sqrt(piece.level)], np.zeros(n)]),
                                      x[horizon])
        result = ClarabelSolver().Solve(prog)
        if result.is_success():
            best = min(best, result.get_optimal_cost())
    return best


@pytest.mark.parametrize("horizon", [1, 2, 3])
def test_tightened_problem_matches_a_clarabel_enumeration(free_piece, horizon):
    pwa, piece = free_piece[0], free_piece[3]
    mpc = mpc_of(free_piece, horizon)
    rng = np.random.default_rng(10 + horizon)
    matched = 0
    for x0 in rng.uniform([-0.3, -2.0], [0.3, 2.0], size=(12, 2)):
        solution, reference = mpc.solve(x0), reference_with_margin(pwa, piece, horizon, x0)
        assert solution.success == np.isfinite(reference)
        if solution.success:
            matched += 1
            assert solution.cost == pytest.approx(reference, rel=1e-5)
    assert matched >= 3


def test_a_row_no_state_can_violate_needs_no_level_qp(monkeypatch):
    # An input row of a gain that is zero up to rounding on the region ({1e-14 x_1 >= 2} is
    # empty): the level comes from the other rows, and that row's QP, whose emptiness its own
    # check may fail to confirm (as on the box Valkyrie's limb-limited SDP4), is never asked.
    from pwaqr_drake.model.quadratic import QuadraticMinimum
    from pwaqr_drake.mpc import terminal
    asked = []
    real_least = terminal.least_value

    def least(P, q, r, H, h):
        asked.append(H[-1].copy())
        if np.max(np.abs(H[-1])) < 1e-10:
            return QuadraticMinimum("failed", np.nan, None, "too thin to confirm")
        return real_least(P, q, r, H, h)

    monkeypatch.setattr(terminal, "least_value", least)
    P = np.diag([1.0, 4.0])
    region = (np.vstack([np.eye(2), -np.eye(2)]), np.ones(4))
    dynamics = (0.5 * np.eye(2), np.eye(2), np.zeros(2))
    law = (np.array([[1e-14, 0.0], [0.0, 1.0]]), np.zeros(2))
    target = (np.array([[1.0, 0.0]]), np.array([0.25]))   # the successor's x_1 <= 0.25
    inputs = (np.vstack([np.eye(2), -np.eye(2)]), np.array([2.0, 0.5, 2.0, 0.5]))
    level = terminal.leaving_level((P, np.zeros(2), 0.0), region, dynamics, law, target,
                                   inputs, "test")
    # Successor row: 0.5 x_1 > 0.25 from x_1 = 0.5 on (V = 0.25); input rows 1 and 3:
    # |x_2| > 0.5 (V = 4 * 0.25 = 1); the thin input rows 0 and 2 are skipped.
    assert level == pytest.approx(0.25, rel=1e-6)
    assert all(np.max(np.abs(row)) > 1e-10 for row in asked) and len(asked) == 3
    # A sample check of the level: every state of the region with V < level keeps both.
    x = np.random.default_rng(2).uniform(-1, 1, size=(20000, 2))
    x = x[np.einsum("si,ij,sj->s", x, P, x) < level]
    assert np.all(0.5 * x[:, 0] <= 0.25) and np.all(np.abs(x[:, 1]) <= 0.5)
