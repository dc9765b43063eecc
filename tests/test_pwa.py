"""PiecewiseAffineSystem: construction, validation errors, mode lookup, stepping, simulation."""

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import (CostError, ModelError, OptionError, OutsideDomainError,
                         PiecewiseAffineSystem, PwaqrValueError, ShapeError, box, cell_from_geq)
from pwaqr_drake.model.cells import bounding_box
from pwaqr_drake.model.polyhedra import contains
from pwaqr_drake.model.pwa import OUTSIDE
from pwaqr_drake.model.simulation import simulate_closed_loop
from pwaqr_drake.systems import box_valkyrie, four_cell


def half_planes():
    """Two modes split at x0 = 1: the left cell contains the origin, the right one does not."""
    left = cell_from_geq(np.array([[-1.0, 0.0]]), np.array([-1.0]))   # x0 <= 1
    right = cell_from_geq(np.array([[1.0, 0.0]]), np.array([1.0]))    # x0 >= 1
    return left, right


def test_errors_are_value_errors_of_ours():
    for error in (ShapeError, ModelError, CostError, OutsideDomainError, OptionError):
        assert issubclass(error, PwaqrValueError) and issubclass(error, ValueError)


def test_counts_and_origin_modes_of_the_four_cell_system():
    pwa = four_cell.make_system()
    assert (pwa.num_modes, pwa.num_states, pwa.num_inputs) == (4, 2, 1)
    assert pwa.origin_modes == (0, 1, 2, 3)
    assert pwa.other_modes == ()
    assert len(pwa.all_transitions()) == 16
    assert pwa.is_linear


def test_mode_of_follows_the_quadrants_and_the_lowest_index_tie_rule():
    pwa = four_cell.make_system()
    assert pwa.mode_of([1.0, 2.0]) == 0
    assert pwa.mode_of([1.0, -2.0]) == 1
    assert pwa.mode_of([-1.0, -2.0]) == 2
    assert pwa.mode_of([-1.0, 2.0]) == 3
    assert pwa.mode_of([0.0, -3.0]) == 1      # on the boundary of cells 1 and 2
    assert pwa.mode_of([-3.0, 0.0]) == 2      # on the boundary of cells 2 and 3
    assert pwa.mode_of([0.0, 0.0]) == 0       # the origin is in every cell


def test_step_applies_the_mode_of_the_state():
    left, right = half_planes()
    A = [np.eye(2), 2 * np.eye(2)]
    B = [np.ones((2, 1)), np.zeros((2, 1))]
    c = [np.zeros(2), np.array([0.5, -0.5])]
    pwa = PiecewiseAffineSystem(A, B, c, cells=[left, right])
    np.testing.assert_array_equal(pwa.step([0.5, 1.0], [2.0]), [2.5, 3.0])
    np.testing.assert_array_equal(pwa.step([3.0, 1.0], [2.0]), [6.5, 1.5])
    assert pwa.origin_modes == (0,) and pwa.other_modes == (1,)
    assert not pwa.is_linear


def test_simulate_records_states_inputs_modes_and_cost():
    pwa = four_cell.make_system()
    K = np.array([[0.1, -0.2]])
    trajectory = simulate_closed_loop(pwa, lambda x: K @ x, [1.0, -1.0], 5, four_cell.Q,
                                      four_cell.R)
    assert trajectory.states.shape == (6, 2) and trajectory.inputs.shape == (5, 1)
    x, expected_cost = np.array([1.0, -1.0]), 0.0
    for k in range(5):
        i = pwa.mode_of(x)
        assert trajectory.modes[k] == i
        u = K @ x
        expected_cost += x @ x + 10 * u @ u
        x = pwa.A[i] @ x + pwa.B[i] @ u
        np.testing.assert_allclose(trajectory.states[k + 1], x, rtol=0, atol=1e-15)
    assert trajectory.cost == pytest.approx(expected_cost, rel=1e-14)
    with pytest.raises(ValueError, match="without Q and R"):
        _ = simulate_closed_loop(pwa, lambda x: K @ x, [1.0, -1.0], 2).cost


def test_outside_every_cell_and_outside_the_domain_raise():
    left, right = half_planes()
    pwa = PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2,
                                cells=[left, right], domain=box([-2, -2], [3, 2]))
    with pytest.raises(OutsideDomainError, match="outside the domain"):
        pwa.mode_of([4.0, 0.0])
    gap = PiecewiseAffineSystem([np.eye(1)] * 2, [np.ones((1, 1))] * 2,
                                cells=[box([-1], [1]), box([2], [3])])
    with pytest.raises(OutsideDomainError, match="in no cell"):
        gap.mode_of([1.5])


@pytest.mark.parametrize("kwargs, error, message", [
    (dict(A=[np.eye(2), np.eye(3)], B=[np.ones((2, 1))] * 2), ShapeError, r"mode 1: A must have shape \(2, 2\); got \(3, 3\)"),
    (dict(A=[np.eye(2)] * 2, B=[np.ones((2, 1)), np.ones((2, 2))]), ShapeError, r"mode 1: B must have shape \(2, 1\); got \(2, 2\)"),
    (dict(A=[np.ones((2, 3))], B=[np.ones((2, 1))]), ShapeError, r"mode 0: A must be square"),
    (dict(A=[np.eye(2)] * 2, B=[np.ones((2, 1))]), ShapeError, "A lists 2 modes but B lists 1"),
    (dict(A=[np.eye(2)] * 2, B=[np.ones((2, 1))] * 2), ShapeError, "cells must be given"),
    (dict(A=[np.eye(2)], B=[np.ones((2, 1))], c=[np.zeros(3)]), ShapeError, r"mode 0: c must have shape \(2,\)"),
    (dict(A=[np.array([[1.0, np.nan], [0, 1]])], B=[np.ones((2, 1))]), ModelError, "mode 0: A has non-finite"),
    (dict(A=[np.eye(2)], B=[np.ones((2, 1))], c=[np.array([0.0, 1.0])]), ModelError, "mode 0: c = .* cell 0 contains the origin"),
])
def test_bad_models_are_rejected_with_the_offending_mode(kwargs, error, message):
    with pytest.raises(error, match=message):
        PiecewiseAffineSystem(**kwargs)


def test_origin_in_no_cell_and_wrong_cell_dimension():
    with pytest.raises(ModelError, match="origin lies in no cell"):
        PiecewiseAffineSystem([np.eye(1)] * 2, [np.ones((1, 1))] * 2,
                              cells=[box([1], [2]), box([2], [3])])
    with pytest.raises(ShapeError, match="mode 1: cell has ambient dimension 1, expected 2"):
        PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2,
                              cells=[box([-1, -1], [1, 1]), box([1], [2])])
    with pytest.raises(ShapeError, match="mode 0: cell must be an HPolyhedron"):
        PiecewiseAffineSystem([np.eye(2)], [np.ones((2, 1))], cells=[np.eye(2)])
    with pytest.raises(ShapeError, match=r"E must be \(k, n\)"):
        cell_from_geq(np.eye(2), np.zeros(3))


@pytest.mark.parametrize("Q, R, error, message", [
    (-np.eye(2), np.eye(1), CostError, "mode 0: Q must be positive semidefinite"),
    (np.eye(2), np.zeros((1, 1)), CostError, "mode 0: R must be positive definite"),
    (np.array([[1.0, 2.0], [0.0, 1.0]]), np.eye(1), CostError, "mode 0: Q is not symmetric"),
    ([np.eye(2)] * 3, np.eye(1), ShapeError, "list of 4 matrices"),
    (np.eye(3), np.eye(1), ShapeError, r"mode 0: Q must have shape \(2, 2\)"),
    (np.eye(2), [np.eye(1), np.eye(1), np.eye(1), -np.eye(1)], CostError, "mode 3: R must be positive definite"),
])
def test_bad_costs_are_rejected(Q, R, error, message):
    with pytest.raises(error, match=message):
        four_cell.make_system().per_mode_costs(Q, R)


def test_transition_sets_are_validated():
    pwa = four_cell.make_system()
    assert pwa.check_transitions([(1, 0), (0, 1), (2, 2), (3, 3), (0, 1)]) == ((0, 1), (1, 0), (2, 2), (3, 3))
    with pytest.raises(ShapeError, match="mode 3 has no outgoing transition"):
        pwa.check_transitions([(0, 0), (1, 1), (2, 2)])
    with pytest.raises(ShapeError, match=r"transition \(0, 7\) names a mode outside 0..3"):
        pwa.check_transitions([(0, 7)])
    with pytest.raises(ShapeError, match="is not a pair of mode indices"):
        pwa.check_transitions([(0, 1, 2)])


def test_from_linear_is_one_mode_on_the_whole_space():
    pwa = PiecewiseAffineSystem.from_linear(np.eye(3), np.ones((3, 2)))
    assert (pwa.num_modes, pwa.num_states, pwa.num_inputs) == (1, 3, 2)
    assert pwa.mode_of([1e9, -1e9, 3.0]) == 0


@pytest.mark.parametrize("lower, upper, error, message", [
    ([0.0], [np.inf], ModelError, "box: upper bound 0 is inf; bounds must be finite"),
    ([-np.inf, 0.0], [1.0, 1.0], ModelError, "box: lower bound 0 is -inf"),
    ([np.nan], [1.0], ModelError, "box: lower bound 0 is nan"),
    ([1.0], [0.0], ModelError, r"box: lower > upper in coordinate 0 \(1.0 > 0.0\)"),
    ([0.0, 0.0], [1.0], ShapeError, "box: lower and upper must be vectors of one size"),
    ([[0.0]], [[1.0]], ShapeError, "box: lower and upper must be vectors"),
])
def test_box_refuses_bad_bounds_instead_of_aborting_in_drake(lower, upper, error, message):
    # Drake's MakeBox asserts (and kills the process) on a non-finite bound.
    with pytest.raises(error, match=message):
        box(lower, upper)


@pytest.mark.parametrize("cell, domain, message", [
    (HPolyhedron(np.array([[1.0], [-1.0]]), np.array([-3.0, -2.0])), None,
     "mode 1: the cell is empty within the domain"),
    (box([2.0], [3.0]), box([-1.0], [1.0]), "mode 1: the cell is empty within the domain"),
    (box([1.0], [1.0]), None, "mode 1: the cell has no interior within the domain"),
])
def test_empty_and_flat_cells_are_refused_with_their_mode(cell, domain, message):
    with pytest.raises(ModelError, match=message):
        PiecewiseAffineSystem([np.eye(1)] * 2, [np.ones((1, 1))] * 2,
                              cells=[box([-1.0], [1.0]), cell], domain=domain)


def brute_force_mode(pwa, x):
    """The lowest cell containing ``x`` by one membership test per polyhedron, or OUTSIDE."""
    if not contains(pwa.domain.A(), pwa.domain.b(), x):
        return OUTSIDE
    return next((i for i, cell in enumerate(pwa.cells) if contains(cell.A(), cell.b(), x)),
                OUTSIDE)


def test_stacked_lookup_equals_brute_force_on_the_box_valkyrie_and_four_cell():
    rng = np.random.default_rng(12)
    valkyrie = box_valkyrie.make_system()
    lower, upper = bounding_box(valkyrie.domain.A(), valkyrie.domain.b())
    for pwa, states in ((valkyrie, rng.uniform(0.5 * lower, 0.5 * upper, size=(400, 12))),
                        (four_cell.make_system(), np.vstack([
                            rng.normal(size=(200, 2)), [[0.0, -3.0], [-3.0, 0.0], [0.0, 0.0]]]))):
        expected = np.array([brute_force_mode(pwa, x) for x in states])
        assert set(expected) >= {0, 1, 2, 3}     # every mode is hit
        assert (OUTSIDE in expected) == (pwa is valkyrie)   # the four-cell domain is R^2
        np.testing.assert_array_equal(pwa.modes_of(states), expected)
        for x, mode in zip(states, expected):
            if mode == OUTSIDE:
                with pytest.raises(OutsideDomainError):
                    pwa.mode_of(x)
            else:
                assert pwa.mode_of(x) == mode
    hits = pwa.modes_of(states)
    assert hits[-3:].tolist() == [1, 2, 0]             # the tie rule, batched


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_mode_lookup_refuses_bad_states():
    pwa = four_cell.make_system()
    with pytest.raises(ShapeError, match=r"state x must have shape \(2,\); got \(3,\)"):
        pwa.mode_of([1.0, 2.0, 3.0])
    with pytest.raises(ModelError, match="state x has non-finite entries"):
        pwa.mode_of([np.inf, 1.0])
    with pytest.raises(ShapeError, match=r"states must have shape \(N, 2\)"):
        pwa.modes_of(np.ones(2))
    with pytest.raises(ModelError, match="states has non-finite entries"):
        pwa.modes_of([[np.nan, 1.0]])


def test_trajectory_repr_is_short_and_equality_does_not_raise():
    pwa = four_cell.make_system()
    run = simulate_closed_loop(pwa, lambda x: np.zeros(1), [1.0, -1.0], 50, four_cell.Q,
                               four_cell.R)
    assert repr(run).startswith("Trajectory(states=array(51, 2), inputs=array(50, 1)")
    assert run == run and run != simulate_closed_loop(pwa, lambda x: np.zeros(1), [1.0, -1.0], 50)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.parametrize("x", [[np.inf, 0.0], [np.nan, 0.0], [np.inf, -np.inf], [1e308, 1e308]])
def test_non_finite_states_are_refused_in_bounded_and_unbounded_domains(x):
    bounded = PiecewiseAffineSystem([np.eye(2)], [np.ones((2, 1))], cells=[box([-1, -1], [1, 1])],
                                    domain=box([-1, -1], [1, 1]))
    one_sided = PiecewiseAffineSystem([np.eye(2)], [np.ones((2, 1))],
                                      cells=[HPolyhedron(np.array([[-1.0, 0.0]]), np.array([1.0]))])
    finite = np.all(np.isfinite(x))
    with pytest.raises(OutsideDomainError if finite else ModelError):
        bounded.mode_of(x)
    if finite:
        assert one_sided.mode_of(x) == 0        # the sum overflows; the state is still finite
    else:
        with pytest.raises(ModelError, match="non-finite"):
            one_sided.mode_of(x)


def test_batched_lookup_in_blocks_equals_one_block(monkeypatch):
    import pwaqr_drake.model.polyhedra as polyhedra

    pwa = four_cell.make_system()
    states = np.random.default_rng(3).normal(size=(25, 2))
    whole = pwa.modes_of(states)
    monkeypatch.setattr(polyhedra, "BATCH_ROWS", 4)
    np.testing.assert_array_equal(pwa.modes_of(states), whole)
    assert pwa.modes_of(np.zeros((0, 2))).shape == (0,)
