"""CertifiedMPC against an independent enumeration by Clarabel, the DARE, and its certificate."""

import itertools

import numpy as np
import pytest
from pydrake.math import DiscreteAlgebraicRiccatiEquation
from pydrake.solvers import ClarabelSolver, MathematicalProgram
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from pwaqr_drake import (MethodError, OptionError, PiecewiseAffinePlant, PiecewiseAffineSystem,
                         ShapeError, synthesize_pl, synthesize_pwa)
from pwaqr_drake import MPCController, simulate_closed_loop
from pwaqr_drake.experiments.sweep import closed_loop_cost
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.decrease import check_decrease
from pwaqr_drake.mpc.terminal import certified_terminal, invariant_level, lqr_terminal
from pwaqr_drake.systems import four_cell, pendulum_wall

PENDULUM_INPUTS = ([-30.0], [30.0])


def enumerate_with_clarabel(pwa, results, horizon, Q, R, x0, input_bounds=None, local=None):
    """The certified-MPC problem by one Clarabel solve per sequence, written directly from
    the problem statement (the quadratic terminal constraint included): the reference."""
    n, m, s = pwa.num_states, pwa.num_inputs, pwa.num_modes
    Qs, Rs = pwa.per_mode_costs(Q, R)
    terminals = [certified_terminal(pwa, r, input_bounds) for r in results]
    pieces = [(T, j) for T in terminals for j in range(s)] + ([("local", 0)] if local else [])
    G, g = pwa.domain.A(), pwa.domain.b()
    x0 = np.asarray(x0, dtype=float)
    first = pwa.mode_of(x0)

    def inside(prog, H, h, v):
        if len(h):
            prog.AddLinearConstraint(H, np.full(len(h), -np.inf), h, v)

    best = np.inf
    for middle in itertools.product(range(s), repeat=horizon - 1):
        modes = (first,) + middle
        for T, j in pieces:
            prog = MathematicalProgram()
            x = [prog.NewContinuousVariables(n) for _ in range(horizon + 1)]
            u = [prog.NewContinuousVariables(m) for _ in modes]
            prog.AddBoundingBoxConstraint(x0, x0, x[0])
            for k, i in enumerate(modes):
                prog.AddLinearEqualityConstraint(np.hstack([np.eye(n), -pwa.A[i], -pwa.B[i]]),
                                                 pwa.c[i], np.concatenate([x[k + 1], x[k], u[k]]))
                if k > 0:
                    inside(prog, pwa.cells[i].A(), pwa.cells[i].b(), x[k])
                    inside(prog, G, g, x[k])
                if input_bounds is not None:
                    prog.AddBoundingBoxConstraint(input_bounds[0], input_bounds[1], u[k])
                prog.AddQuadraticCost(2 * Qs[i], np.zeros(n), x[k], True)
                prog.AddQuadraticCost(2 * Rs[i], np.zeros(m), u[k], True)
            xN = x[-1]
            if T == "local":
                inside(prog, local.region.A(), local.region.b(), xN)
                prog.AddQuadraticCost(2 * local.P, np.zeros(n), xN, True)
            else:
                inside(prog, pwa.cells[j].A(), pwa.cells[j].b(), xN)
                inside(prog, G, g, xN)
                prog.AddQuadraticCost(2 * T.P[j], 2 * T.q[j], T.r[j], xN, True)
                if np.isfinite(T.level):
                    # 0.5 x'(2P)x + (2q)'x + r - c <= 0.
                    prog.AddQuadraticAsRotatedLorentzConeConstraint(
                        2 * T.P[j], 2 * T.q[j], T.r[j] - T.level, xN)
            result = ClarabelSolver().Solve(prog)
            if result.is_success():
                best = min(best, result.get_optimal_cost())
    return best


@pytest.mark.parametrize("horizon", [1, 2, 3])
@pytest.mark.parametrize("x0", [[-4.0, -5.0], [1.0, -3.0], [-0.5, 4.0]])
def test_four_cell_matches_clarabel_enumeration(four_cell_sdp2, horizon, x0):
    pwa, sdp2 = four_cell_sdp2
    mpc = CertifiedMPC(pwa, sdp2, horizon, four_cell.Q, four_cell.R)
    solution = mpc.solve(x0)
    reference = enumerate_with_clarabel(pwa, [sdp2], horizon, four_cell.Q, four_cell.R, x0)
    assert solution.success
    assert solution.cost == pytest.approx(reference, rel=1e-6)
    # The plan obeys its modes' cells, and its first mode is the plant's.
    assert solution.modes[0] == pwa.mode_of(x0)
    for k, i in enumerate(solution.modes[1:], start=1):
        assert np.all(pwa.cells[i].A() @ solution.states[k] <= pwa.cells[i].b() + 1e-7)


@pytest.mark.parametrize("horizon", [1, 3])
@pytest.mark.parametrize("x0", [[0.3, 0.0], [0.15, -0.5], [-0.3, 0.5], [0.05, 1.2]])
def test_pendulum_with_two_certificates_and_lqr_piece_matches_clarabel(pendulum, horizon, x0):
    pwa, pl, pwa_law = pendulum
    local = lqr_terminal(pwa, pendulum_wall.Q, pendulum_wall.R, PENDULUM_INPUTS)
    mpc = CertifiedMPC(pwa, [pl, pwa_law], horizon, pendulum_wall.Q, pendulum_wall.R,
                       input_bounds=PENDULUM_INPUTS, local_terminal=local)
    solution = mpc.solve(x0)
    reference = enumerate_with_clarabel(pwa, [pl, pwa_law], horizon, pendulum_wall.Q,
                                        pendulum_wall.R, x0, PENDULUM_INPUTS, local)
    assert solution.success
    assert solution.cost == pytest.approx(reference, rel=1e-5)


def test_horizon_one_with_the_sdp2_function_of_a_linear_system_is_lqr():
    # SDP2 on one linear mode gives the DARE (Conjecture 1), so J_1 = x'P x and u_0 = K x.
    A = np.array([[1.2, 0.5], [0.0, 0.9]])
    B = np.array([[0.0], [1.0]])
    Q, R = np.eye(2), np.eye(1)
    pwa = PiecewiseAffineSystem.from_linear(A, B)
    P = DiscreteAlgebraicRiccatiEquation(A, B, Q, R)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    mpc = CertifiedMPC(pwa, synthesize_pl(pwa, Q, R), 1, Q, R)
    x0 = np.array([1.0, -0.5])
    solution = mpc.solve(x0)
    assert solution.inputs[0] == pytest.approx(K @ x0, abs=1e-6)
    assert solution.cost == pytest.approx(x0 @ P @ x0, rel=1e-6)
    assert solution.qps == 0  # the unconstrained minimizer is feasible: no QP solved


def test_invariant_level_is_the_edge_of_invariance(pendulum):
    pwa, pl, _ = pendulum
    T = certified_terminal(pwa, pl, PENDULUM_INPUTS)
    assert 0 < T.level < np.inf
    assert invariant_level(pwa, T.P, T.q, T.r, T.K, T.b, PENDULUM_INPUTS) == T.level
    # Sampled states of Omega_c stay in it (and in U) under the certified law; beyond c some
    # state leaves the domain or needs an input out of bounds.
    rng = np.random.default_rng(1)
    law = pl.law
    inside = outside_violations = 0
    for x in rng.uniform([-0.4, -3.0], [0.4, 3.0], size=(4000, 2)):
        i = pwa.mode_of(x)
        value, u = T.value(x, i), law(x)
        successor = pwa.A[i] @ x + pwa.B[i] @ u + pwa.c[i]
        ok = (pwa.domain.PointInSet(successor, 1e-9) and abs(u[0]) <= 30.0 + 1e-9)
        if value <= T.level:
            inside += 1
            assert ok
            assert T.value(successor, pwa.mode_of(successor)) <= T.level + 1e-9
        elif value <= 1.5 * T.level and not ok:
            outside_violations += 1
    assert inside > 100 and outside_violations > 0


@pytest.mark.parametrize("horizon", [1, 2, 3])
def test_certificate_holds_on_sampled_closed_loop_steps(pendulum, four_cell_sdp2, horizon):
    pwa, pl, pwa_law = pendulum
    local = lqr_terminal(pwa, pendulum_wall.Q, pendulum_wall.R, PENDULUM_INPUTS)
    mpc = CertifiedMPC(pwa, [pl, pwa_law], horizon, pendulum_wall.Q, pendulum_wall.R,
                       input_bounds=PENDULUM_INPUTS, local_terminal=local)
    states = np.random.default_rng(2).uniform([-0.35, -2.0], [0.35, 2.0], size=(40, 2))
    check = check_decrease(mpc, states)
    assert check.passed, check
    assert check.count >= 20
    cell_pwa, sdp2 = four_cell_sdp2
    four = CertifiedMPC(cell_pwa, sdp2, horizon, four_cell.Q, four_cell.R)
    check = check_decrease(four, np.random.default_rng(3).uniform(-5, 5, size=(40, 2)))
    assert check.passed and check.count == 40


def test_closed_loop_cost_is_below_the_plan_cost_and_the_certified_bound(four_cell_sdp2):
    pwa, sdp2 = four_cell_sdp2
    mpc = CertifiedMPC(pwa, sdp2, 2, four_cell.Q, four_cell.R)
    for x0 in ([-4.0, -5.0], [2.0, 4.0], [-3.0, 1.0]):
        plan = mpc.solve(x0)
        run = closed_loop_cost(pwa, mpc.control, x0, four_cell.Q, four_cell.R, max_steps=300)
        assert run.converged
        assert run.cost <= plan.cost * (1 + 1e-9) <= sdp2.cost_bound(x0) * (1 + 1e-9)


def test_leaf_system_ports_and_closed_loop(four_cell_sdp2):
    pwa, sdp2 = four_cell_sdp2
    mpc = CertifiedMPC(pwa, sdp2, 2, four_cell.Q, four_cell.R)
    x0 = np.array([-4.0, -5.0])
    builder = DiagramBuilder()
    plant = builder.AddSystem(PiecewiseAffinePlant(pwa, time_step=1.0, initial_state=x0))
    controller = builder.AddSystem(MPCController(mpc))
    builder.Connect(plant.GetOutputPort("x"), controller.GetInputPort("x"))
    builder.Connect(controller.GetOutputPort("u"), plant.GetInputPort("u"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(3.5)
    reached = plant.GetMyContextFromRoot(simulator.get_context()).get_discrete_state_vector()
    expected = simulate_closed_loop(pwa, mpc.control, x0, 4).states[-1]
    assert reached.CopyToVector() == pytest.approx(expected, abs=1e-9)


def test_bad_arguments_raise_named_errors(four_cell_sdp2, pendulum):
    pwa, sdp2 = four_cell_sdp2
    with pytest.raises(OptionError, match="horizon"):
        CertifiedMPC(pwa, sdp2, 0, four_cell.Q, four_cell.R)
    with pytest.raises(MethodError, match="max_sequences"):
        CertifiedMPC(pwa, sdp2, 3, four_cell.Q, four_cell.R, max_sequences=10)
    with pytest.raises(MethodError, match="stability only"):
        CertifiedMPC(pwa, synthesize_pl(pwa, four_cell.Q, four_cell.R, method="stabilize"), 1,
                     four_cell.Q, four_cell.R)
    failed = synthesize_pl(pwa, four_cell.Q, four_cell.R, solver_options={"max_iter": 1})
    assert not failed.success
    with pytest.raises(MethodError, match="certified"):
        CertifiedMPC(pwa, failed, 1, four_cell.Q, four_cell.R)
    pend, pl, _ = pendulum
    with pytest.raises(MethodError, match="exceeds the invariant level"):
        certified_terminal(pend, pl, PENDULUM_INPUTS, level=1e9)
    with pytest.raises(ShapeError, match="x0"):
        CertifiedMPC(pwa, sdp2, 1, four_cell.Q, four_cell.R).solve([1.0, 2.0, 3.0])
