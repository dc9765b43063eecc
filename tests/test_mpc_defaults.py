"""HybridMPC defaults that work (issue 18, item 7): the default back end and the branch and
bound agree with brute force on small feasible (and infeasible) problems, and MPT3's known
answers are met."""

import importlib.util

import numpy as np
import pytest

from pwaqr_drake import PiecewiseAffineSystem, box
from pwaqr_drake.errors import MethodError
from pwaqr_drake.mpc.backends import AUTO_ORDER
from pwaqr_drake.mpc.brute_force import brute_force
from pwaqr_drake.mpc.hybrid import HybridMPC
from pwaqr_drake.records import SolveStatus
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
        reference = brute_force(mpc.problem, x0)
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
        assert solution.cost == pytest.approx(brute_force(mpc.problem, [x0]).cost, rel=1e-6,
                                              abs=1e-6)
    # Just beyond the edge no plan exists (x_2 would leave |x| <= 5).
    assert not mpc.solve([MPT3_LINE_EDGE + 1e-4]).success
    with pytest.raises(MethodError):
        brute_force(mpc.problem, [MPT3_LINE_EDGE + 1e-4])


#: ``name: (make(solver), half width of the sampled box, n, number of states)``; the box is
#: the domain, so a few samples are infeasible and the verdicts are compared too.
CASES = {
    "bemporad_morari_N2": (lambda solver: bemporad_morari_mpc(2, solver=solver), 10.0, 2, 40),
    "bemporad_morari_N3": (lambda solver: bemporad_morari_mpc(3, solver=solver), 10.0, 2, 40),
    "bemporad_morari_N4": (lambda solver: bemporad_morari_mpc(4, solver=solver), 10.0, 2, 25),
    "mpt3_line_N2": (lambda solver: line_mpc(2, solver=solver), 5.0, 1, 40),
    "mpt3_line_N4": (lambda solver: line_mpc(4, solver=solver), 5.0, 1, 25),
    "four_cell_N2": (lambda solver: four_cell_mpc(2, solver=solver), 10.0, 2, 40),
    "four_cell_N3": (lambda solver: four_cell_mpc(3, solver=solver), 10.0, 2, 25),
}


@pytest.mark.parametrize("solver", BACK_ENDS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_random_states_match_brute_force(case, solver):
    make, limit, n, count = CASES[case]
    mpc = make(solver)
    for x0 in np.random.default_rng(18).uniform(-limit, limit, size=(count, n)):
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
    assert solution.cost == pytest.approx(brute_force(mpc.problem, [2.0]).cost, rel=1e-4)
    if solution.solver != "gurobi":
        assert "gurobi refused" in solution.solver_note and "licence" in solution.solver_note
        assert mpc.solver == solution.solver in AUTO_ORDER
        # Later solves keep the back end that worked.
        assert mpc.solve([1.0]).solver == solution.solver


def test_branch_and_bound_node_limit_returns_the_plan_with_its_gap():
    mpc = four_cell_mpc(4, solver="bnb", formulation="big-M",
                        solver_options={"max_explored_nodes": 3})
    solution = mpc.solve([-4.0, -5.0])
    reference = brute_force(mpc.problem, [-4.0, -5.0])
    assert solution.solver_status == "node limit" and not solution.optimal
    assert solution.status is (SolveStatus.SUBOPTIMAL if solution.success
                               else SolveStatus.UNRESOLVED)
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


# Issue 18, item 6: nothing reaches Drake unchecked. Drake's constructors abort the process on
# NaN or inf (a notebook loses its kernel), so the cases run in a subprocess: a regression
# fails the test instead of ending pytest.
PREAMBLE = """
import json
import numpy as np
from pwaqr_drake.drake.systems import PiecewiseAffinePlant
from pwaqr_drake.analysis.evaluation import initial_states_in_box
from pwaqr_drake.mpc.brute_force import brute_force
from pwaqr_drake.mpc.hybrid import HybridMPC
from pwaqr_drake.model.invariant import maximal_invariant_set
from pwaqr_drake.model.polyhedra import box, cell_from_geq, inscribed_ball, whole_space
from pwaqr_drake.systems import bemporad_morari as bm
from pwaqr_drake.systems.cartpole.model import angle_cell, make_taylor_system
nan, inf = np.nan, np.inf
A, H, h = 0.5 * np.eye(2), np.vstack([np.eye(2), -np.eye(2)]), np.ones(4)
H_nan = H.copy(); H_nan[0, 0] = nan
pwa = bm.make_system()
def mpc(**kw):
    return HybridMPC(pwa, kw.pop("horizon", 2), kw.pop("Q", bm.Q), kw.pop("R", bm.R),
                     **{"input_bounds": bm.INPUT_BOUNDS, **kw})
outcome = {}
for name, code in CASES.items():
    try:
        exec(code)
        outcome[name] = ["no error", ""]
    except Exception as error:
        outcome[name] = [type(error).__name__, str(error)]
print(json.dumps(outcome))
"""


def run_isolated(cases):
    """``{name: (error class name, message)}`` of each snippet, run in one subprocess."""
    import json
    import os
    import subprocess
    import sys
    names = {name: code for name, (code, _, _) in cases.items()}
    completed = subprocess.run([sys.executable, "-c", f"CASES = {names!r}\n" + PREAMBLE],
                               capture_output=True, text=True, timeout=300, env=os.environ)
    assert completed.returncode == 0, completed.stderr[-2000:]
    return json.loads(completed.stdout.strip().splitlines()[-1])


def assert_refused(cases):
    outcome = run_isolated(cases)
    for name, (_, error, word) in cases.items():
        kind, message = outcome[name]
        assert kind == error and word in message, (name, kind, message)


def test_maximal_invariant_set_refuses_bad_data_before_drake():
    assert_refused({
        "nan in h": ("maximal_invariant_set(A, H, [1, 1, nan, 1])", "ModelError", "h"),
        "inf in h": ("maximal_invariant_set(A, H, [1, 1, inf, 1])", "ModelError", "h"),
        "nan in H": ("maximal_invariant_set(A, H_nan, h)", "ModelError", "H"),
        "nan in A": ("maximal_invariant_set([[nan, 0], [0, 0.5]], H, h)", "ModelError", "A"),
        "strings": ("maximal_invariant_set('A', H, h)", "ShapeError", "A"),
        "h shape": ("maximal_invariant_set(A, H, [1, 1])", "ShapeError", "h"),
        "iterations": ("maximal_invariant_set(A, H, h, max_iterations='x')", "OptionError",
                       "max_iterations"),
        "tolerance": ("maximal_invariant_set(A, H, h, tolerance=nan)", "OptionError",
                      "tolerance"),
    })


def test_polyhedra_constructors_refuse_bad_data_before_drake():
    assert_refused({
        "box nan": ("box([nan, 0], [1, 1])", "ModelError", "lower"),
        "box inf": ("box([0, 0], [1, inf])", "ModelError", "upper"),
        "box strings": ("box(['a', 0], [1, 1])", "ShapeError", "lower"),
        "box matrix": ("box([[0, 0]], [[1, 1]])", "ShapeError", "lower"),
        "box sizes": ("box([0, 0], [1, 1, 1])", "ShapeError", "upper"),
        "cell nan": ("cell_from_geq([[nan, 0.0]], [0.0])", "ModelError", "E"),
        "cell inf": ("cell_from_geq(np.eye(2), [inf, 0])", "ModelError", "e"),
        "cell strings": ("cell_from_geq([['a', 'b']], [0.0])", "ShapeError", "E"),
        "cell ragged": ("cell_from_geq([[1.0], [1.0, 2.0]], [0.0, 0.0])", "ShapeError", "E"),
        "cell rows": ("cell_from_geq(np.eye(2), [0.0, 0.0, 0.0])", "ShapeError", "e"),
        "cell vector": ("cell_from_geq([1.0, 2.0], [0.0])", "ShapeError", "E"),
        "whole space": ("whole_space(-1)", "OptionError", "num_states"),
        "ball nan": ("inscribed_ball([[nan, 1.0]], [1.0])", "ModelError", "H"),
    })


def test_hybrid_mpc_refuses_bad_data_before_drake():
    assert_refused({
        "Q nan": ("mpc(Q=np.array([[nan, 0], [0, 1]]))", "ModelError", "Q"),
        "R nan": ("mpc(R=np.array([[nan]]))", "ModelError", "R"),
        "input nan": ("mpc(input_bounds=([nan], [1.0]))", "ModelError", "input_bounds"),
        "input +inf below": ("mpc(input_bounds=([inf], [inf]))", "ModelError", "input_bounds"),
        "state strings": ("mpc(state_bounds=(['a', 0], [1, 1]))", "ShapeError", "state_bounds"),
        "state nan": ("mpc(state_bounds=([nan, 0], [1, 1]))", "ModelError", "state_bounds"),
        "horizon string": ("mpc(horizon='2')", "OptionError", "horizon"),
        "horizon float": ("mpc(horizon=2.5)", "OptionError", "horizon"),
        "time_limit string": ("mpc(time_limit='10')", "OptionError", "time_limit"),
        "time_limit nan": ("mpc(time_limit=nan)", "OptionError", "time_limit"),
        "gap None": ("mpc(gap=None)", "OptionError", "gap"),
        "gap nan": ("mpc(gap=nan)", "OptionError", "gap"),
        "warm_start string": ("mpc(warm_start='no')", "OptionError", "warm_start"),
        "not a system": ("HybridMPC('pwa', 2, bm.Q, bm.R)", "ModelError", "pwa"),
        "plan nan": ("mpc(solver='bnb').solve([1.0, 1.0], initial_plan=(np.full((2, 1), nan), "
                     "[0, 0]))", "ModelError", "initial_plan"),
        "plan shape": ("mpc(solver='bnb').solve([1.0, 1.0], initial_plan=(np.zeros((3, 1)), "
                       "[0, 0]))", "ShapeError", "initial_plan"),
        "x0 strings": ("mpc(solver='bnb').solve(['a', 'b'])", "ShapeError", "x0"),
        "sequences": ("brute_force(mpc(solver='bnb').problem, [1.0, 1.0], max_sequences='x')",
                      "OptionError", "max_sequences"),
    })


def test_drake_system_constructors_refuse_bad_data_before_drake():
    assert_refused({
        "time_step string": ("PiecewiseAffinePlant(pwa, '0.1')", "OptionError", "time_step"),
        "time_step bool": ("PiecewiseAffinePlant(pwa, True)", "OptionError", "time_step"),
        "time_step nan": ("PiecewiseAffinePlant(pwa, nan)", "OptionError", "time_step"),
        "initial_state strings": ("PiecewiseAffinePlant(pwa, 0.1, initial_state=['a', 'b'])",
                                  "ShapeError", "initial_state"),
        "angle_cell nan": ("angle_cell(nan, 1.0)", "OptionError", "lower"),
        "taylor spacing": ("make_taylor_system(spacing=nan)", "OptionError", "spacing"),
        "sample count": ("initial_states_in_box([0.0], [1.0], 'x', seed=0)", "OptionError",
                         "count"),
        "sample bounds": ("initial_states_in_box([nan], [1.0], 3, seed=0)", "ModelError",
                          "lower"),
    })
