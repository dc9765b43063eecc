"""Slabs bounding the I1 cells, their validation, and reachability of transitions."""

import numpy as np
import pytest

from pwaqr_drake import ModelError, PiecewiseAffineSystem, ShapeError, box, synthesize_pl
from pwaqr_drake.model.cells import Slab, automatic_slabs, reachable_transitions, validate_slabs
from pwaqr_drake.systems import four_cell, spring_wall


def test_automatic_slab_of_the_spring_wall_is_one_to_three():
    slabs = automatic_slabs(spring_wall.make_system())
    assert list(slabs) == [1] and len(slabs[1]) == 1
    slab = slabs[1][0]
    # |F x + f| <= 1 is 1 <= p <= 3 for any velocity
    for p, inside in [(1.0, True), (2.0, True), (3.0, True), (0.99, False), (3.01, False), (0.0, False)]:
        assert slab.contains(np.array([p, 4.0]), tolerance=0) == inside
    assert abs(slab.f) > 1
    np.testing.assert_allclose(slab.F * np.sign(slab.f), [-1.0, 0.0], atol=1e-9)
    assert abs(slab.f) == pytest.approx(2.0, abs=1e-8)


def test_slab_matrix_is_the_quadratic_form_of_the_slab():
    slab = Slab(mode=1, F=np.array([0.5, -1.0]), f=3.0)
    for x in np.random.default_rng(0).normal(size=(20, 2)) * 3:
        z = np.append(x, 1.0)
        assert z @ slab.matrix() @ z == pytest.approx((slab.F @ x + slab.f) ** 2 - 1.0, abs=1e-12)


def test_unbounded_cell_without_domain_has_no_slab():
    pwa = PiecewiseAffineSystem([np.eye(1)] * 2, [np.ones((1, 1))] * 2,
                                c=[np.zeros(1), np.ones(1)],
                                cells=[_half_line(below=1.0), _half_line(above=1.0)])
    with pytest.raises(ModelError, match="cell 1 .* unbounded along every facet"):
        automatic_slabs(pwa)


def _half_line(below=None, above=None):
    from pwaqr_drake import cell_from_geq
    if below is not None:
        return cell_from_geq(np.array([[-1.0]]), np.array([-below]))
    return cell_from_geq(np.array([[1.0]]), np.array([above]))


@pytest.mark.parametrize("slabs, error, message", [
    ({1: [(np.eye(2), np.array([2.0, 2.0]))]}, ShapeError, "mode 1, slab 0: F has 2 rows.*indefinite"),
    ({1: [(np.array([[-1.0, 0.0]]), 0.5)]}, ModelError, r"mode 1, slab 0: \|f\| = 0.5 <= 1"),
    ({1: [(np.array([[-2.0, 0.0]]), 3.0)]}, ModelError, "mode 1, slab 0: F x \\+ f ranges over"),
    ({1: [(np.array([[-1.0, 0.0, 0.0]]), 2.0)]}, ShapeError, r"F must have shape \(1, 2\)"),
    ({}, ShapeError, "mode 1 is in I1 but no slab is given"),
    ({0: [(np.array([[-1.0, 0.0]]), 2.0)], 1: [(np.array([[-1.0, 0.0]]), 2.0)]}, ShapeError, r"modes \[0\], which are not in I1"),
])
def test_bad_slabs_are_refused_with_the_reason(slabs, error, message):
    with pytest.raises(error, match=message):
        validate_slabs(spring_wall.make_system(), slabs)


def test_two_slabs_cover_the_wall_cell_and_each_gets_a_multiplier():
    pwa = spring_wall.make_system()
    halves = {1: [(np.array([[-2.0, 0.0]]), 3.0), (np.array([[-2.0, 0.0]]), 5.0)]}
    with pytest.raises(ModelError, match="slab 0: F x \\+ f ranges over"):
        validate_slabs(pwa, halves)   # each half alone does not contain the cell
    # Two slabs that both contain the cell: 1 <= p <= 3 and 0.5 <= p <= 3.5.
    both = {1: [(np.array([[-1.0, 0.0]]), 2.0), (np.array([[-1 / 1.5, 0.0]]), 2.0 / 1.5)]}
    result = synthesize_pl(pwa, spring_wall.Q, spring_wall.R, method="SDP2*", slabs=both)
    assert result.success, result.message
    assert sorted(result.multipliers) == [(1, 0, 0), (1, 0, 1), (1, 1, 0), (1, 1, 1)]
    assert all(value > 0 for value in result.multipliers.values())


def test_reachability_prunes_pairs_like_brute_force():
    cells = [box([-10.0], [-1.0]), box([-1.0], [1.0]), box([1.0], [10.0])]
    pwa = PiecewiseAffineSystem([0.5 * np.eye(1)] * 3, [np.ones((1, 1))] * 3, cells=cells,
                                domain=box([-10.0], [10.0]))
    pairs = reachable_transitions(pwa, input_lower=[-0.1], input_upper=[0.1])
    brute = set()
    for i, cell in enumerate(cells):
        lo, hi = -cell.b()[1], cell.b()[0]
        for x in np.linspace(lo, hi, 201):
            for u in np.linspace(-0.1, 0.1, 21):
                successor = np.array([0.5 * x + u])
                brute.update((i, j) for j, c in enumerate(cells) if np.all(c.A() @ successor <= c.b() + 1e-12))
    assert set(pairs) == brute
    assert len(pairs) == 5   # 9 pairs, 4 pruned: nothing reaches the outer cells from outside them
    assert len(reachable_transitions(pwa)) == 9


def test_reachable_transitions_validate_bounds_and_serve_synthesize():
    pwa = four_cell.make_system()
    with pytest.raises(ShapeError, match=r"input bounds: lower must have shape \(1,\)"):
        reachable_transitions(pwa, input_lower=[0.0, 0.0])
    result = synthesize_pl(pwa, four_cell.Q, four_cell.R, transitions="reachable")
    assert result.success and len(result.transitions) == 16
