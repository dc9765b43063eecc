"""One membership rule, one ray routine, a cover that sees thin gaps (issue 26, classes 1 and 2).

Each test names the wrong certified answer of the code before the fix: a ray along a shared
face read with the wrong cell, slacks in raw row units, a gap thinner than the data's scale.
"""

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import PiecewiseAffineSystem
from pwaqr_drake.analysis.region import CertifiedRegion
from pwaqr_drake.model.cover import uncovered_pieces
from pwaqr_drake.model.quadratic import PiecewiseQuadratic
from pwaqr_drake.model.polyhedra import PolyhedronStack, box, contains
from pwaqr_drake.model.rays import first_exit, ray_interval, ray_pieces, row_breakpoints
from systems import four_cell


def _region(pwa, P, rho):
    """A :class:`CertifiedRegion` of ``V_i = x'P_i x`` at level ``rho`` (no synthesis)."""
    return CertifiedRegion(rho=rho, closed=True, binding=None, candidates=(), pwa=pwa, law=None,
                           V=PiecewiseQuadratic.of(list(P)), constraints=None)


def _bisected(region, d, top=10.0):
    """The first sampled ``t`` on ``[0, top]`` with ``t d`` outside the region (a grid)."""
    grid = np.linspace(0.0, top, 20001)
    outside = [t for t in grid if not region.contains(t * d)]
    return outside[0] if outside else np.inf


def test_a_ray_along_a_shared_face_is_read_in_the_lower_index_cell():
    # Cells x_1 >= 0 (mode 0) and x_1 <= 0 (mode 1) share the face x_1 = 0; on it the plant is
    # in mode 0, where V_0 = 4|x|^2 reaches 1 at t = 0.5 (V_1 = |x|^2 only at t = 1). The old
    # sweep joined the two cells' intervals and returned 1.0.
    pwa = PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2,
                                cells=[HPolyhedron(np.array([[0.0, -1.0]]), np.zeros(1)),
                                       HPolyhedron(np.array([[0.0, 1.0]]), np.zeros(1))],
                                domain=box([-10, -10], [10, 10]))
    region = _region(pwa, [4.0 * np.eye(2), np.eye(2)], 1.0)
    d = np.array([1.0, 0.0])
    t = region.largest_scaling(d)
    assert t == pytest.approx(0.5, rel=1e-9)
    assert not region.contains(0.5001 * d) and region.contains(0.4999 * d)
    # Slightly off the face, in mode 1: the ray reaches V_1's level.
    assert region.largest_scaling(np.array([1.0, -1e-3])) == pytest.approx(1.0 / np.hypot(1, 1e-3))


def test_rays_from_the_vertex_where_the_four_cells_meet_give_the_true_envelope():
    pwa = four_cell.make_system()
    P = [np.diag([1.0, 2.0]), np.diag([3.0, 1.0]), np.diag([1.0, 5.0]), np.eye(2)]
    region = _region(pwa, P, 1.0)
    rng = np.random.default_rng(3)
    directions = [np.array(v, float) for v in ([1, 0], [0, 1], [-1, 0], [0, -1])]
    directions += list(rng.normal(size=(8, 2)))
    for d in directions:
        t = region.largest_scaling(d)
        assert 0.0 < t < np.inf
        first_outside = _bisected(region, d, 2.0 * t)
        assert t <= first_outside <= t * (1 + 1.01 / 10000)
        assert all(region.contains(s * d) for s in np.linspace(0, t, 400, endpoint=False))


def test_membership_slack_is_relative_to_normalized_rows():
    # A row written 1e-8 x_0 <= 0: the old slack 1e-9 * (1 + |h|) in raw units accepted 0.05.
    assert not contains(np.array([[1e-8, 0.0]]), np.zeros(1), np.array([0.05, 0.0]))
    assert contains(np.array([[1e-8, 0.0]]), np.zeros(1), np.array([0.0, 3.0]))
    # The same rule in any unit x = s z, and for the stacked lookup of mode_of.
    for s in (1e-6, 1.0, 1e6):
        H, h = np.array([[1.0, 1.0], [-1.0, 0.0]]), np.array([2.0 * s, 0.0])
        assert contains(H, h, s * np.array([1.0, 1.0]))
        assert not contains(H, h, s * np.array([1.0 + 1e-6, 1.0]))
        assert not contains(H, h, s * np.array([-1e-6, 1.0]))
        stack = PolyhedronStack([HPolyhedron(H, h)])
        assert stack.contains(s * np.array([1.0, 1.0]))[0]
        assert not stack.contains(s * np.array([-1e-6, 1.0]))[0]
        assert not stack.contains_many(s * np.array([[1.0 + 1e-6, 1.0]]))[0, 0]


def test_a_wide_domain_does_not_loosen_the_other_rows():
    # A cell x_0 <= 0 in a domain of +-1e6: a row's slack does not grow with another's bound.
    pwa = PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2,
                                cells=[HPolyhedron(np.array([[1.0, 0.0]]), np.zeros(1)),
                                       HPolyhedron(np.array([[-1.0, 0.0]]), np.zeros(1))],
                                domain=box([-1e6, -1e6], [1e6, 1e6]))
    assert pwa.mode_of(np.array([1e-4, 0.0])) == 1
    assert pwa.mode_of(np.array([-1e-4, 0.0])) == 0
    with pytest.raises(Exception):
        pwa.mode_of(np.array([1e6 * (1 + 1e-6), 0.0]))


@pytest.mark.parametrize("half_width", [1.0, 1e3, 1e6])
def test_a_thin_gap_at_the_origin_is_found_in_a_wide_domain(half_width):
    # The old tolerance (1e-9 times the largest facet distance) let a strip 4e-7 wide at the
    # origin pass in a domain of +-1e3, although mode_of finds its middle in no cell.
    domain = box([-half_width] * 2, [half_width] * 2)
    cells = [HPolyhedron(np.array([[1.0, 0.0]]), np.zeros(1)),
             HPolyhedron(np.array([[-1.0, 0.0]]), np.array([-4e-7]))]
    pwa = PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2, cells=cells, domain=domain)
    with pytest.raises(Exception):
        pwa.mode_of(np.array([2e-7, 0.0]))
    pieces = uncovered_pieces(domain, cells)
    assert len(pieces) == 1
    H, h = pieces[0]
    assert contains(H, h, np.array([2e-7, 0.0]))


def test_shared_faces_written_twice_leave_no_gap():
    domain = box([-1e3, -1e3], [1e3, 1e3])
    a = np.array([[0.3, -0.7]])
    cells = [HPolyhedron(a, np.zeros(1)), HPolyhedron(-a * 3.0, np.zeros(1))]
    assert uncovered_pieces(domain, cells) == ()


@pytest.mark.parametrize("width, found", [(0.0, False), (2e-13, True), (1e-11, True)])
def test_a_claimed_interior_is_dropped_only_when_proven_of_zero_width(monkeypatch, width,
                                                                      found):
    # The cells x_0 <= 0 and x_0 >= width (rows of other lengths, so that their unit rows
    # differ by rounding where width = 0) in the unit square, with the ball LP made lenient as
    # the LCS models found it: below 1e-11 it claims 1e-11 (above the floor 1e-12) at its own
    # centre. The strip of zero width is dropped by its dual certificate; a strip of half-width
    # 1e-13 (above ZERO_WIDTH, below the floor) is kept on the LP's word, and one of
    # half-width 5e-12 has a verified centre.
    from pwaqr_drake.model import cover
    exact = cover.inscribed_ball

    def lenient(H, h):
        radius, centre = exact(H, h)
        return (1e-11 if 0.0 <= radius < 1e-11 else radius), centre

    monkeypatch.setattr(cover, "inscribed_ball", lenient)
    a = np.array([[0.3, -0.7]]) / np.linalg.norm([0.3, -0.7])
    cells = [HPolyhedron(a * 7.0, np.zeros(1)), HPolyhedron(-a * 3.0, np.array([-3.0 * width]))]
    pieces = uncovered_pieces(box([-1.0, -1.0], [1.0, 1.0]), cells)
    assert bool(pieces) == found
    middle = 0.5 * width * a[0]
    assert all(any(contains(H, h, middle + s * np.array([0.7, 0.3])) for H, h in pieces)
               for s in (0.0, 0.5, -0.5)) == found


def test_ray_interval_agrees_with_contains():
    rng = np.random.default_rng(0)
    for _ in range(40):
        H, h = rng.normal(size=(5, 3)), rng.uniform(-0.5, 1.0, size=5)
        d, o = rng.normal(size=3), rng.normal(size=3)
        intervals = ray_interval(H, h, d, o, start=0.0, stop=5.0)
        for t in np.linspace(0.0, 5.0, 501):
            inside = any(lo <= t <= hi for lo, hi in intervals)
            if inside != contains(H, h, o + t * d):
                # Only within rounding of an endpoint.
                ends = [e for pair in intervals for e in pair]
                assert min(abs(t - e) for e in ends) < 1e-9


def test_first_exit_reads_each_piece_once():
    pieces = ray_pieces(row_breakpoints(np.array([[1.0]]), np.array([2.0]), np.array([1.0])))
    assert first_exit(pieces, lambda t, *_: t <= 2.0 + 1e-8) == pytest.approx(2.0)
    assert first_exit(pieces, lambda t, *_: True) == np.inf
    assert first_exit(pieces, lambda t, *_: t > 0) == 0.0
