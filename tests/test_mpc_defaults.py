"""HybridMPC defaults that work (issue 18, item 7): the default back end and the branch and
bound agree with brute force on small feasible (and infeasible) problems, and MPT3's known
answers are met."""

import importlib.util

import numpy as np
import pytest

from pwaqr_drake import PiecewiseAffineSystem, box
from pwaqr_drake.errors import MethodError
from pwaqr_drake.mpc import AUTO_ORDER, HybridMPC, brute_force
from pwaqr_drake.systems import bemporad_morari, four_cell

HAS_GUROBIPY = importlib.util.find_spec("gurobipy") is not None
#: The default (the best installed back end) and the branch and bound that is always there;
#: SCIP and Gurobi are also checked against brute force in test_mpc.py.
BACK_ENDS = ["auto", "bnb"]


def mpt3_line():
    """MPT3's 1-D PWA example (its test ``test_empccontroller_12_pass``): ``x+ = 1.4 x + u``
    on ``x >= 0``, ``x+ = -0.9 x + u`` on ``x <= 0``, ``|x| <= 5``, ``|u| <= 1``, ``Q = R = 1``.
    At N = 2 its feasible set is ``[-5, 3.7755...]`` with ``3.7755... = (6 / 1.4 + 1) / 1.4``."""
    limit = 5.0
    return PiecewiseAffineSystem([np.array([[1.4]]), np.array([[-0.9]])],
                                 [np.eye(1), np.eye(1)],
                                 cells=[box([0.0], [limit]), box([-limit], [0.0])],
                                 domain=box([-limit], [limit]))


MPT3_LINE_EDGE = (6.0 / 1.4 + 1.0) / 1.4


def bemporad_morari_mpc(horizon, **kwargs):
    return HybridMPC(bemporad_morari.make_system(), horizon, bemporad_morari.Q,
                     bemporad_morari.R, input_bounds=bemporad_morari.INPUT_BOUNDS, **kwargs)


def line_mpc(horizon, **kwargs):
    return HybridMPC(mpt3_line(), horizon, np.eye(1), np.eye(1),
                     input_bounds=([-1.0], [1.0]), **kwargs)


def four_cell_mpc(horizon, **kwargs):
    return HybridMPC(four_cell.make_system(), horizon, four_cell.Q, four_cell.R,
                     state_bounds=([-10.0, -10.0], [10.0, 10.0]), input_bounds=([-20.0], [20.0]),
                     **kwargs)


def assert_matches_brute_force(mpc, x0):
    """Same feasibility verdict as brute force and, when feasible, the same optimal cost."""
    solution = mpc.solve(x0)
    try:
        reference = brute_force(mpc, x0)
    except MethodError:
        assert not solution.success, (x0, solution.cost, mpc.solver)
        return
    assert solution.success and solution.optimal, (x0, solution.status, mpc.solver)
    assert solution.cost == pytest.approx(reference.cost, rel=1e-4, abs=1e-6), (x0, mpc.solver)
    assert solution.solver == mpc.solver


@pytest.mark.parametrize("solver", BACK_ENDS)
@pytest.mark.parametrize("x0", [[5.0, 5.0], [3.0, -2.0], [-5.0, 5.0], [-4.0, 0.0]])
def test_bemporad_morari_states_of_the_issue_and_of_mpt3(x0, solver):
    # [-4, 0] is the initial state of MPT3's demo of this system (mpt_demo_pwa1).
    assert_matches_brute_force(bemporad_morari_mpc(2, solver=solver), np.array(x0))


@pytest.mark.parametrize("solver", BACK_ENDS)
def test_mpt3_line_feasible_set_edges(solver):
    mpc = line_mpc(2, solver=solver)
    for x0 in (-5.0, MPT3_LINE_EDGE - 1e-6, 0.0, 2.0):
        solution = mpc.solve([x0])
        assert solution.success and solution.optimal, (x0, solution.status)
        assert solution.cost == pytest.approx(brute_force(mpc, [x0]).cost, rel=1e-6, abs=1e-6)
    # Just beyond the edge no plan exists (x_2 would leave |x| <= 5).
    assert not mpc.solve([MPT3_LINE_EDGE + 1e-4]).success
    with pytest.raises(MethodError):
        brute_force(mpc, [MPT3_LINE_EDGE + 1e-4])


CASES = {
    "bemporad_morari_N2": (lambda solver: bemporad_morari_mpc(2, solver=solver), 10.0, 2),
    "bemporad_morari_N3": (lambda solver: bemporad_morari_mpc(3, solver=solver), 10.0, 2),
    "mpt3_line_N2": (lambda solver: line_mpc(2, solver=solver), 5.0, 1),
    "four_cell_N2": (lambda solver: four_cell_mpc(2, solver=solver), 10.0, 2),
}


@pytest.mark.parametrize("solver", BACK_ENDS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_random_states_match_brute_force(case, solver):
    make, limit, n = CASES[case]
    mpc = make(solver)
    rng = np.random.default_rng(18)
    for x0 in rng.uniform(-limit, limit, size=(40, n)):
        assert_matches_brute_force(mpc, x0)


def test_default_back_end_is_the_best_installed_and_is_recorded():
    mpc = bemporad_morari_mpc(2)
    expected = next(name for name in AUTO_ORDER
                    if name == "bnb" or importlib.util.find_spec(
                        {"gurobi": "gurobipy", "scip": "pyscipopt"}[name]) is not None)
    assert mpc.requested_solver == "auto" and mpc.solver == expected
    solution = mpc.solve([5.0, 5.0])
    assert solution.solver == expected and solution.success and solution.optimal


@pytest.mark.skipif(not HAS_GUROBIPY, reason="gurobipy is not installed")
def test_default_falls_back_when_gurobi_refuses_the_size_and_says_so():
    # 250 steps of a one-mode line: beyond the pip wheel's size-limited licence (measured);
    # with a full licence Gurobi simply solves it.
    line = PiecewiseAffineSystem([np.array([[0.9]])], [np.eye(1)], cells=[box([-5.0], [5.0])],
                                 domain=box([-5.0], [5.0]))
    mpc = HybridMPC(line, 250, np.eye(1), np.eye(1), input_bounds=([-1.0], [1.0]))
    solution = mpc.solve([2.0])
    assert solution.success and solution.optimal
    assert solution.cost == pytest.approx(brute_force(mpc, [2.0]).cost, rel=1e-4)
    if solution.solver != "gurobi":
        assert "gurobi refused" in solution.solver_note and "licence" in solution.solver_note
        assert mpc.solver == solution.solver in AUTO_ORDER
        # Later solves keep the back end that worked.
        assert mpc.solve([1.0]).solver == solution.solver


def test_branch_and_bound_node_limit_returns_the_plan_with_its_gap():
    mpc = four_cell_mpc(4, solver="bnb", formulation="big-M",
                        solver_options={"max_explored_nodes": 3})
    solution = mpc.solve([-4.0, -5.0])
    reference = brute_force(mpc, [-4.0, -5.0])
    assert solution.status == "node limit" and not solution.optimal
    if solution.success:
        assert solution.cost >= reference.cost * (1 - 1e-6) and solution.gap >= 0
    exact = four_cell_mpc(4, solver="bnb", formulation="big-M").solve([-4.0, -5.0])
    assert exact.optimal and exact.cost == pytest.approx(reference.cost, rel=1e-5)


@pytest.mark.parametrize("options, match", [
    ({"max_explored_nodes": 0}, "max_explored_nodes"),
    ({"max_explored_nodes": "many"}, "max_explored_nodes"),
    ({"integrality_tolerance": 0.7}, "integrality_tolerance"),
    ({"bogus": 1}, "bogus"),
])
def test_branch_and_bound_options_are_checked(options, match):
    with pytest.raises(ValueError, match=match):
        bemporad_morari_mpc(2, solver="bnb", solver_options=options)


def test_options_without_a_solver_are_refused():
    with pytest.raises(MethodError, match="solver="):
        bemporad_morari_mpc(2, solver_options={"limits/nodes": 10})
