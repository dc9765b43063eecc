"""HybridMPC against brute-force enumeration of mode sequences and against the DARE."""

import importlib.util

import numpy as np
import pytest
from pydrake.math import DiscreteAlgebraicRiccatiEquation
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from pwaqr_drake import (CostError, MethodError, ModelError, OptionError, OutsideDomainError,
                         PiecewiseAffineSystem, ShapeError, box)
from pwaqr_drake import MPCController, simulate_closed_loop
from pwaqr_drake.model.invariant import maximal_invariant_set
from pwaqr_drake.mpc.brute_force import brute_force
from pwaqr_drake.mpc.hybrid import HybridMPC
from pwaqr_drake.systems import four_cell, pendulum_wall

BOUNDS = {"state_bounds": ([-10.0, -10.0], [10.0, 10.0]), "input_bounds": ([-20.0], [20.0])}
HAS_SCIP = importlib.util.find_spec("pyscipopt") is not None
HAS_GUROBIPY = importlib.util.find_spec("gurobipy") is not None
SOLVERS = ["bnb", pytest.param("scip", marks=pytest.mark.skipif(
    not HAS_SCIP, reason="pyscipopt (the 'mpc' extra) is not installed"))]


def four_cell_mpc(horizon, **kwargs):
    return HybridMPC(four_cell.make_system(), horizon, four_cell.Q, four_cell.R,
                     **{**BOUNDS, **kwargs})


def assert_optimum(solution, reference, solver):
    """Every back end proves optimality to its gap (1e-6 by default)."""
    assert solution.success and solution.optimal and solution.gap <= 1e-6
    assert solution.cost == pytest.approx(reference.cost, rel=1e-6), solver


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("formulation", ["big-M", "convex-hull"])
@pytest.mark.parametrize("x0", [[-4.0, -5.0], [3.0, 2.0], [1.0, -3.0]])
def test_four_cell_matches_brute_force(x0, formulation, solver):
    mpc = four_cell_mpc(3, formulation=formulation, solver=solver)
    solution = mpc.solve(x0)
    reference = brute_force(mpc.problem, x0)
    assert reference.sequences == 4 ** 3
    assert_optimum(solution, reference, solver)
    # The predicted trajectory obeys the PWA dynamics in the predicted modes, and each
    # predicted state lies in its predicted cell.
    pwa = mpc.pwa
    for k, i in enumerate(solution.modes):
        x, u = solution.states[k], solution.inputs[k]
        assert np.allclose(solution.states[k + 1], pwa.A[i] @ x + pwa.B[i] @ u, atol=1e-5)
        assert np.all(pwa.cells[i].A() @ x <= pwa.cells[i].b() + 1e-5)
    cost = sum(x @ four_cell.Q @ x + u @ four_cell.R @ u
               for x, u in zip(solution.states[:-1], solution.inputs))
    assert cost == pytest.approx(solution.cost, rel=1e-5)


@pytest.mark.skipif(not HAS_SCIP, reason="pyscipopt (the 'mpc' extra) is not installed")
def test_scip_finds_the_brute_force_mode_sequence_with_active_bounds():
    # Tight input bounds make the constraints active: the MIQP must still match enumeration.
    mpc = four_cell_mpc(4, solver="scip", input_bounds=([-0.3], [0.3]))
    solution, reference = mpc.solve([-4.0, -5.0]), brute_force(mpc.problem, [-4.0, -5.0])
    assert np.max(np.abs(reference.inputs)) == pytest.approx(0.3, abs=1e-6)
    assert solution.cost == pytest.approx(reference.cost, rel=1e-6)
    assert np.array_equal(solution.modes, reference.modes)
    assert np.allclose(solution.inputs, reference.inputs, atol=1e-4)


def affine_two_mode_system():
    """Mode-dependent B, R and an affine term: exercises the split inputs and per-mode costs."""
    A = [np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[1.0, 0.1], [-0.5, 0.9]])]
    B = [np.array([[0.0], [0.1]]), np.array([[0.0], [0.05]])]
    c = [np.zeros(2), np.array([0.0, 0.05])]
    cells = [box([-2.0, -3.0], [0.5, 3.0]), box([0.5, -3.0], [2.0, 3.0])]
    return PiecewiseAffineSystem(A, B, c=c, cells=cells, domain=box([-2.0, -3.0], [2.0, 3.0]))


@pytest.mark.parametrize("formulation", ["big-M", "convex-hull"])
def test_affine_modes_with_mode_dependent_costs_match_brute_force(formulation):
    pwa = affine_two_mode_system()
    Q = [np.eye(2), np.diag([3.0, 1.0])]
    R = [np.eye(1), 2.0 * np.eye(1)]
    mpc = HybridMPC(pwa, 4, Q, R, terminal_cost=np.eye(2), input_bounds=([-5.0], [5.0]),
                    formulation=formulation)
    assert mpc.miqp.split_inputs and mpc.miqp.split_costs
    for x0 in ([1.5, 0.0], [0.3, 1.0]):
        assert_optimum(mpc.solve(x0), brute_force(mpc.problem, x0), "bnb")


def test_long_horizon_first_move_approaches_lqr():
    A = np.array([[1.2, 0.5], [0.0, 0.9]])
    B = np.array([[0.0], [1.0]])
    Q, R = np.eye(2), np.eye(1)
    P = DiscreteAlgebraicRiccatiEquation(A, B, Q, R)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    pwa = PiecewiseAffineSystem.from_linear(A, B)
    x0 = np.array([1.0, -0.5])
    bounds = {"state_bounds": ([-50.0, -50.0], [50.0, 50.0])}
    errors = []
    for horizon in (2, 10, 30):
        u0 = HybridMPC(pwa, horizon, Q, R, **bounds).solve(x0).inputs[0]
        errors.append(abs(u0[0] - (K @ x0)[0]))
    assert errors[0] > 0.1 and errors[-1] < 1e-6
    assert errors[0] > errors[1] > errors[2]
    # With the DARE terminal cost the horizon-1 first move is the LQR move, and the
    # optimal cost is the cost-to-go x0' P x0.
    exact = HybridMPC(pwa, 1, Q, R, terminal_cost=P, **bounds).solve(x0)
    assert exact.inputs[0] == pytest.approx(K @ x0, abs=1e-6)
    assert exact.cost == pytest.approx(x0 @ P @ x0, rel=1e-6)


class _PwaPlant(LeafSystem):
    """Discrete-time plant x[k+1] = pwa.step(x[k], u[k]) (test-only reference wiring)."""

    def __init__(self, pwa, x0):
        super().__init__()
        self.pwa = pwa
        self.DeclareVectorInputPort("u", BasicVector(pwa.num_inputs))
        state = self.DeclareDiscreteState(np.asarray(x0, dtype=float))
        self.DeclarePeriodicDiscreteUpdateEvent(1.0, 0.0, self._update)
        self.DeclareStateOutputPort("x", state)

    def _update(self, context, discrete_state):
        x = context.get_discrete_state_vector().CopyToVector()
        u = self.get_input_port(0).Eval(context)
        discrete_state.set_value(self.pwa.step(x, u))


def test_leaf_system_closes_the_receding_horizon_loop():
    mpc = four_cell_mpc(3, formulation="convex-hull")
    x0 = np.array([-4.0, -5.0])
    steps = 4
    builder = DiagramBuilder()
    plant = builder.AddSystem(_PwaPlant(mpc.pwa, x0))
    controller = builder.AddSystem(MPCController(mpc))
    builder.Connect(plant.get_output_port(0), controller.GetInputPort("x"))
    builder.Connect(controller.GetOutputPort("u"), plant.get_input_port(0))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(steps - 0.5)
    reached = plant.GetMyContextFromRoot(simulator.get_context()).get_discrete_state_vector()
    expected = simulate_closed_loop(mpc.pwa, mpc.control, x0, steps).states[-1]
    assert reached.CopyToVector() == pytest.approx(expected, abs=1e-9)


def test_missing_state_bounds_are_refused_by_name():
    with pytest.raises(ModelError, match="state_bounds"):
        HybridMPC(four_cell.make_system(), 3, four_cell.Q, four_cell.R)
    with pytest.raises(ModelError, match=r"coordinates \[1\]"):
        HybridMPC(four_cell.make_system(), 3, four_cell.Q, four_cell.R,
                  state_bounds=([-1.0, -np.inf], [1.0, np.inf]))


def test_split_inputs_need_input_bounds():
    with pytest.raises(ModelError, match="input_bounds"):
        HybridMPC(affine_two_mode_system(), 3, np.eye(2), np.eye(1))


@pytest.mark.parametrize("kwargs, error, match", [
    ({"horizon": 0}, OptionError, "horizon"),
    ({"horizon": 2.5}, OptionError, "horizon"),
    ({"formulation": "sos1"}, MethodError, "formulation"),
    ({"solver": "cplex"}, MethodError, "solver"),
    ({"relaxation_solver": "scs"}, MethodError, "relaxation"),
    ({"terminal_cost": np.eye(3)}, ShapeError, "terminal_cost"),
    ({"terminal_cost": -np.eye(2)}, CostError, "terminal_cost"),
    ({"state_bounds": ([1.0, 1.0], [-1.0, -1.0])}, ModelError, "state_bounds"),
    ({"state_bounds": ([1.0], [2.0])}, ShapeError, "state_bounds"),
    ({"input_bounds": "wide"}, ShapeError, "input_bounds"),
    ({"solver_options": {"gap": 0.0}}, MethodError, "gap"),
    ({"time_limit": 0.0}, OptionError, "time_limit"),
    ({"gap": 1.5}, OptionError, "gap"),
    ({"terminal_set": np.eye(2)}, ShapeError, "terminal_set"),
])
def test_bad_arguments_raise_named_errors(kwargs, error, match):
    kwargs = {"horizon": 2, **kwargs}
    with pytest.raises(error, match=match):
        four_cell_mpc(**kwargs)


@pytest.mark.skipif(HAS_SCIP, reason="pyscipopt is installed")
def test_scip_without_pyscipopt_names_the_extra():
    with pytest.raises(MethodError, match="pyscipopt"):
        four_cell_mpc(2, solver="scip")


@pytest.mark.skipif(HAS_GUROBIPY, reason="gurobipy is installed")
def test_gurobi_without_gurobipy_names_the_package():
    with pytest.raises(MethodError, match="gurobipy"):
        four_cell_mpc(2, solver="gurobi")


@pytest.mark.skipif(not HAS_GUROBIPY, reason="gurobipy is not installed")
@pytest.mark.parametrize("formulation", ["big-M", "convex-hull"])
def test_gurobi_matches_brute_force_on_a_small_problem(formulation):
    # N = 3 on the 4-cell system is ~40 variables: within the pip wheel's size-limited licence.
    mpc = four_cell_mpc(3, solver="gurobi", formulation=formulation)
    solution, reference = mpc.solve([-4.0, -5.0]), brute_force(mpc.problem, [-4.0, -5.0])
    assert solution.success and solution.optimal
    assert solution.cost == pytest.approx(reference.cost, rel=1e-6)
    assert np.array_equal(solution.modes, reference.modes)


@pytest.mark.skipif(not HAS_GUROBIPY, reason="gurobipy is not installed")
def test_gurobi_licence_refusal_is_a_named_error():
    # 264 variables with quadratic costs: beyond the size-limited licence (measured), fine
    # with a full licence.
    mpc = four_cell_mpc(20, solver="gurobi")
    try:
        solution = mpc.solve([-4.0, -5.0])
    except MethodError as error:
        assert "licence" in str(error) and "scip" in str(error)
    else:
        assert solution.success


@pytest.mark.skipif(not HAS_GUROBIPY, reason="gurobipy is not installed")
def test_gurobi_hull_copy_with_split_inputs_matches_brute_force():
    # The pendulum's modes have different B: Gurobi gets x_k and u_k as sums of the per-mode
    # copies (class docstring of the back end); the optimum must not change.
    pwa, P, K, H, h = pendulum_terminal_ingredients()
    terminal_set = maximal_invariant_set(pwa.A[0] + pwa.B[0] @ K, H, h)
    mpc = HybridMPC(pwa, 4, pendulum_wall.Q, pendulum_wall.R, terminal_cost=P,
                    terminal_set=terminal_set, input_bounds=([-30.0], [30.0]), solver="gurobi")
    assert mpc.miqp.split_inputs
    for x0 in ([0.2, -0.5], [0.3, 0.0]):
        solution, reference = mpc.solve(x0), brute_force(mpc.problem, x0)
        assert solution.optimal
        assert solution.cost == pytest.approx(reference.cost, rel=1e-6)
        assert np.array_equal(solution.modes, reference.modes)


def test_bad_initial_states_raise_named_errors():
    mpc = four_cell_mpc(2)
    with pytest.raises(OutsideDomainError, match="x0"):
        mpc.solve([11.0, 0.0])
    with pytest.raises(ShapeError, match="x0"):
        mpc.solve([1.0, 2.0, 3.0])
    with pytest.raises(MethodError, match="max_sequences"):
        brute_force(mpc.problem, [1.0, 1.0], max_sequences=10)


def pendulum_terminal_ingredients():
    """The DARE cost and the maximal LQR-invariant set of the pendulum's free mode."""
    pwa = pendulum_wall.make_system()
    P = DiscreteAlgebraicRiccatiEquation(pwa.A[0], pwa.B[0], pendulum_wall.Q, pendulum_wall.R)
    K = -np.linalg.solve(pendulum_wall.R + pwa.B[0].T @ P @ pwa.B[0], pwa.B[0].T @ P @ pwa.A[0])
    H = np.vstack([pwa.cells[0].A(), pwa.domain.A(), K, -K])
    h = np.concatenate([pwa.cells[0].b(), pwa.domain.b(), [30.0, 30.0]])
    return pwa, P, K, H, h


def test_maximal_invariant_set_is_invariant_and_maximal():
    pwa, P, K, H, h = pendulum_terminal_ingredients()
    closed = pwa.A[0] + pwa.B[0] @ K
    invariant = maximal_invariant_set(closed, H, h)
    G, g = invariant.A(), invariant.b()
    # Invariance, by LPs: every facet holds at the successor of every point of the set.
    from pwaqr_drake.model.cells import support
    for row, bound in zip(G, g):
        assert support(G, g, closed.T @ row) <= bound + 1e-9
    # Inside the constraints, and maximal: sampled constraint-set points outside the set
    # leave the constraints within 200 steps, points inside never do.
    rng = np.random.default_rng(0)
    lower, upper = np.array([-0.4, -3.0]), np.array([0.1, 3.0])
    inside = outside = 0
    for x in rng.uniform(lower, upper, size=(400, 2)):
        if np.any(H @ x > h):
            continue
        trajectory = [x]
        for _ in range(200):
            trajectory.append(closed @ trajectory[-1])
        stays = all(np.all(H @ y <= h + 1e-9) for y in trajectory)
        member = bool(np.all(G @ x <= g + 1e-9))
        assert stays == member
        inside, outside = inside + member, outside + (not member)
    assert inside > 20 and outside > 20


def test_maximal_invariant_set_refuses_an_unstable_loop():
    with pytest.raises(ModelError, match="Schur"):
        maximal_invariant_set(np.array([[1.1]]), np.array([[1.0], [-1.0]]), np.ones(2))


@pytest.mark.parametrize("solver", SOLVERS)
def test_terminal_set_is_imposed_and_matches_brute_force(solver):
    pwa, P, K, H, h = pendulum_terminal_ingredients()
    terminal_set = maximal_invariant_set(pwa.A[0] + pwa.B[0] @ K, H, h)
    mpc = HybridMPC(pwa, 4, pendulum_wall.Q, pendulum_wall.R, terminal_cost=P,
                    terminal_set=terminal_set, input_bounds=([-30.0], [30.0]), solver=solver)
    x0 = np.array([0.2, -0.5])
    solution, reference = mpc.solve(x0), brute_force(mpc.problem, x0)
    assert_optimum(solution, reference, solver)
    assert terminal_set.PointInSet(solution.states[-1], 1e-6)
    free = HybridMPC(pwa, 4, pendulum_wall.Q, pendulum_wall.R, terminal_cost=P,
                     input_bounds=([-30.0], [30.0]), solver=solver).solve(x0)
    assert free.cost <= solution.cost + 1e-6


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_solve_stopped_by_a_limit_returns_its_plan_with_the_gap(solver):
    options = {"max_explored_nodes": 1} if solver == "bnb" else {"limits/nodes": 1}
    mpc = four_cell_mpc(6, solver=solver, formulation="big-M", solver_options=options)
    solution = mpc.solve([-4.0, -5.0])
    reference = brute_force(mpc.problem, [-4.0, -5.0])
    if solution.success:
        assert not solution.optimal or solution.cost <= reference.cost * (1 + 1e-2)
        assert solution.cost >= reference.cost - 1e-6
        # The cost is the plan's, re-evaluated: it matches the re-simulated states.
        states, cost = mpc.plan_cost(solution.x0, solution.inputs, solution.modes)
        assert cost == pytest.approx(solution.cost)
        assert np.allclose(states, solution.states)
        if not solution.optimal and solver == "scip":
            assert 0 < solution.gap < np.inf
    else:
        assert np.isnan(solution.cost) and not solution.optimal


@pytest.mark.skipif(not HAS_SCIP, reason="pyscipopt (the 'mpc' extra) is not installed")
def test_scip_time_limit_default_and_warm_started_receding_horizon():
    # Twelve solves: more than SCIP's storage of partial solutions, which the first
    # version of the warm start filled.
    mpc = four_cell_mpc(4, solver="scip")
    assert mpc._backend.model.getParam("limits/time") == pytest.approx(30.0)
    cold = four_cell_mpc(4, solver="scip", warm_start=False)
    x0 = np.array([-4.0, -5.0])
    # Started from the shifted plan, every receding-horizon solve still reaches the optimum
    # of a cold solve (the trajectories may differ where x lands on a cell boundary and
    # the optimum is not unique).
    x = x0
    for _ in range(12):
        warm = mpc.solve_receding(x)
        # Near the origin SCIP's absolute tolerances are large against the cost (1e-4 of a
        # stage): its "optimal" is then not proven to the gap in the original units and the
        # plan is reported feasible, with the proven gap.
        assert warm.success and (warm.optimal or warm.gap > mpc.options.gap)
        assert warm.cost == pytest.approx(cold.solve(x).cost, rel=1e-6)
        x = mpc.pwa.step(x, warm.inputs[0])
    # A start from the optimal plan itself is accepted and changes nothing.
    again = mpc.solve(x0, initial_plan=(cold.solve(x0).inputs, cold.solve(x0).modes))
    assert again.cost == pytest.approx(cold.solve(x0).cost, rel=1e-9)


def test_mpc_controller_starts_a_hybrid_mpc_cold_in_every_simulation(monkeypatch):
    # The warm start of a second simulation of the same Diagram is not the first one's last
    # plan: MPCController resets the MPC at its initialization event.
    from pwaqr_drake import PiecewiseAffinePlant
    mpc = four_cell_mpc(2, solver="bnb", warm_start=True)
    guesses = []
    solve = HybridMPC.solve

    def recording(self, x0, initial_plan=None):
        guesses.append(initial_plan)
        return solve(self, x0, initial_plan)

    monkeypatch.setattr(HybridMPC, "solve", recording)
    builder = DiagramBuilder()
    x0 = np.array([-4.0, -5.0])
    plant = builder.AddSystem(PiecewiseAffinePlant(four_cell.make_system(), time_step=1.0,
                                                   initial_state=x0))
    controller = builder.AddSystem(MPCController(mpc))
    builder.Connect(plant.get_output_port(0), controller.get_input_port_x())
    builder.Connect(controller.get_output_port_u(), plant.get_input_port(0))
    diagram = builder.Build()
    for run in range(2):
        first = len(guesses)
        Simulator(diagram).AdvanceTo(3.0)
        assert guesses[first] is None and all(g is not None for g in guesses[first + 1:])
        assert len(guesses) - first >= 3
