"""The settings of the MPC floor (issue 19): ``MPCOptions`` or keywords, the kinds as Enums,
and the result classes compared by identity with a short repr."""

import dataclasses
import json

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake.errors import MethodError, OptionError
from pwaqr_drake.model.quadratic import PiecewiseQuadratic
from pwaqr_drake.mpc.brute_force import BruteForceSolution, brute_force
from pwaqr_drake.mpc.hybrid import HybridMPC
from pwaqr_drake.mpc.options import (Formulation, MIQPSolver, MPCOptions, RelaxationSolver,
                                     mpc_options)
from pwaqr_drake.mpc.solution import MPCSolution
from pwaqr_drake.mpc.terminal import LocalTerminal, PiecewiseQuadraticTerminal
from pwaqr_drake.records import SolveStatus
from pwaqr_drake.systems import bemporad_morari


def bemporad_morari_mpc(**kwargs):
    return HybridMPC(bemporad_morari.make_system(), 2, bemporad_morari.Q, bemporad_morari.R,
                     input_bounds=bemporad_morari.INPUT_BOUNDS, **kwargs)


def test_an_options_object_and_keywords_solve_the_same_problem():
    x0 = np.array([3.0, -2.0])
    reference = brute_force(bemporad_morari_mpc(solver="bnb").problem, x0).cost
    settings = MPCOptions(solver="bnb", relaxation_solver="osqp", time_limit=5.0)
    by_object = bemporad_morari_mpc(options=settings)
    by_keywords = bemporad_morari_mpc(solver="bnb", relaxation_solver="osqp", time_limit=5.0)
    # Keywords override the object's fields; the object itself is unchanged (frozen).
    overridden = bemporad_morari_mpc(options=settings, relaxation_solver="clarabel")
    for mpc in (by_object, by_keywords, overridden):
        solution = mpc.solve(x0)
        assert solution.success and solution.cost == pytest.approx(reference, rel=1e-5)
        # OSQP's relaxation objectives are 3e-4 (relative) below the plan's checked cost, so
        # its "optimal" is not proven to the gap (1e-6) and is reported as feasible.
        assert solution.optimal is (mpc.options.relaxation_solver == "clarabel")
        assert mpc.solver is MIQPSolver.BNB and solution.solver == "bnb"
    assert by_object.options is settings
    assert by_keywords.options.relaxation_solver is RelaxationSolver.OSQP
    assert overridden.options.relaxation_solver is RelaxationSolver.CLARABEL
    assert settings.relaxation_solver is RelaxationSolver.OSQP
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.gap = 0.1


def test_an_unknown_option_keyword_is_an_option_error_naming_it():
    with pytest.raises(OptionError, match="solver_option"):
        bemporad_morari_mpc(solver="bnb", solver_option={"max_explored_nodes": 3})
    with pytest.raises(OptionError, match="MPCOptions"):
        bemporad_morari_mpc(options={"solver": "bnb"})


@pytest.mark.parametrize("fields, error, match", [
    ({"solver": "cplex"}, MethodError, "cplex.*auto, bnb, scip, gurobi, mosek"),
    ({"relaxation_solver": "scs"}, MethodError, "scs.*clarabel, osqp"),
    ({"gap": 1.0}, OptionError, "gap"),
    ({"gap": "0.1"}, OptionError, "gap"),
    ({"time_limit": -1.0}, OptionError, "time_limit"),
    ({"warm_start": 1}, OptionError, "warm_start"),
    ({"solver": "bnb", "solver_options": ["max_explored_nodes"]}, OptionError, "dict"),
    ({"solver_options": {"limits/nodes": 3}}, MethodError, "solver="),
])
def test_options_are_validated_where_they_are_made(fields, error, match):
    with pytest.raises(error, match=match):
        MPCOptions(**fields)
    with pytest.raises(error, match=match):
        mpc_options(**fields)


def test_formulation_names_convert_to_the_enum_and_both_reach_the_optimum():
    x0 = np.array([-5.0, 5.0])
    costs = []
    for given in ("big-M", Formulation.BIG_M, "convex-hull", Formulation.CONVEX_HULL):
        mpc = bemporad_morari_mpc(solver="bnb", formulation=given)
        assert mpc.formulation is Formulation(given)
        costs.append(mpc.solve(x0).cost)
    reference = brute_force(bemporad_morari_mpc(solver="bnb").problem, x0).cost
    assert costs == pytest.approx([reference] * 4, rel=1e-5)
    with pytest.raises(MethodError, match="big-M, convex-hull"):
        bemporad_morari_mpc(formulation="sos1")


def test_enum_members_are_their_names():
    # A member prints, formats, serializes, compares and hashes as its name, so rows and
    # dictionaries keyed by the name keep working.
    member = MIQPSolver.SCIP
    assert str(member) == f"{member}" == "scip" and member == "scip"
    assert {"scip": 1}[member] == 1 and {member: 2}["scip"] == 2
    assert json.dumps({"formulation": Formulation.BIG_M}) == '{"formulation": "big-M"}'
    assert MIQPSolver("gurobi") is MIQPSolver.GUROBI


def test_result_classes_compare_by_identity_and_have_a_short_repr():
    def terminal():
        return PiecewiseQuadraticTerminal(V=PiecewiseQuadratic((np.eye(2),), (np.zeros(2),),
                                                               (0.0,)),
                                          K=(np.array([[0.5, 0.25]]),), b=(np.zeros(1),),
                                          level=1.0, source="SDP2")

    first, second = terminal(), terminal()
    # The default dataclass == compared the tuples of arrays and raised on their truth value.
    assert first == first and first != second
    region = HPolyhedron(np.vstack([np.eye(2), -np.eye(2)]), np.ones(4))
    N, n, m = 2, 2, 1
    plan = dict(inputs=np.full((N, m), 0.25), states=np.full((N + 1, n), 0.125),
                modes=np.zeros(N, dtype=int), cost=1.0)
    results = [
        first,
        LocalTerminal(P=np.eye(2), K=np.array([[0.5, 0.25]]), region=region, mode=0),
        MPCSolution(x0=np.ones(n), **plan, status=SolveStatus.OPTIMAL, gap=0.0,
                    solve_time=0.01, solver=MIQPSolver.BNB),
        BruteForceSolution(**plan, sequences=4, feasible=2),
        MPCSolution(x0=np.ones(n), **plan, terminal_piece=0, shift_feasible=True,
                    status=SolveStatus.OPTIMAL, sequences=4, qps=1, solve_time=0.01),
        MPCOptions(solver="bnb", solver_options={"max_explored_nodes": 3}),
    ]
    for result in results:
        text = repr(result)
        assert text.startswith(type(result).__name__ + "(")
        assert "0.25" not in text and "0.125" not in text and "[[" not in text
        assert result != dataclasses.replace(result)
