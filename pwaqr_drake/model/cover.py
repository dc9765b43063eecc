"""The cell cover of a PWA system: overlaps between cells and the part of the domain in no cell.

The paper's cells partition the domain (eq. (1)). A model whose cells overlap has two
dynamics at the same state; one whose cells leave a gap has none there, and a successor in
the gap "lies in no cell". Both are decided exactly, by LPs, up to a relative tolerance:
only full-dimensional sets count, those whose largest inscribed ball has a radius above
:data:`COVER_TOLERANCE` (overlaps) or :data:`GAP_TOLERANCE` (gaps) times the data's scale
(:func:`cover_scale`), so cells that only share a boundary neither overlap nor leave a gap
between them. A part of the domain thinner than that still counts as a gap down to
:data:`ROUNDING_FLOOR` times the scale (a shared face written twice, up to rounding, leaves
no gap: where the LP's own tolerance claims a radius above the floor at a centre outside the
part, a dual certificate that its radius is below :data:`ZERO_WIDTH` times the scale drops
it): the membership slack of :func:`~pwaqr_drake.model.polyhedra.contains` is per
coordinate, ``tol (|b| + sum_j |a_j| |x_j|)`` on a unit row, which has no lower bound in
``|x|`` (a row ``x_0 <= 0`` at ``x = (0, 1e3)`` has slack 0), so a thin part can hold states
in no cell wherever it lies, and only the LPs' own resolution is a reason to drop it. A
domain of ``+-1e3`` therefore does not hide a strip ``4e-7`` wide at the origin, nor one
``1e-7`` wide along ``x_0 = 0`` at ``x_1 = 1e3``.

* :func:`overlaps`: for each pair of cells, the Chebyshev ball of ``X_i ∩ X_j ∩ 𝕏`` (one LP
  per pair); an overlap is reported with the ball's centre, a point inside both cells.
* :func:`uncovered_pieces`: the set difference ``𝕏 \\ (X_1 ∪ ... ∪ X_s)`` by recursive
  splitting on facets. A piece ``S`` minus a cell ``{a_k'x <= b_k, k = 1..p}`` is the
  disjoint union of ``S ∩ {a_1'x <= b_1, ..., a_(k-1)'x <= b_(k-1), a_k'x >= b_k}``; the
  parts with no interior are dropped (one LP each), a piece that misses the cell's
  interior is kept whole. The number of pieces can grow with the number of cells and
  facets, so the splitting stops with a :class:`~pwaqr_drake.errors.ModelError` after
  :data:`MAX_COVER_LPS` LPs (exact below that; a model that large needs the check done
  some other way).

The pieces are returned without the domain's rows (each piece meets the domain in exactly
its part of the gap, and outside the domain the region checks bound successors anyway), with
rows made redundant by the domain or the other rows removed (``HPolyhedron.FindRedundant``).
"""

import numpy as np
from pydrake.geometry.optimization import HPolyhedron
from pydrake.solvers import MathematicalProgram, SolutionResult, Solve
from scipy.optimize import linprog

from ..errors import ModelError
from .polyhedra import MEMBERSHIP_TOLERANCE, inscribed_ball

#: Two cells overlap when their intersection holds a ball of a radius above this times
#: :func:`cover_scale` (cells that agree only up to rounding do not).
COVER_TOLERANCE = 1e-7

#: A part of the domain counts as uncovered when it holds a ball of a radius above this times
#: :func:`cover_scale`: the membership tolerance of :func:`~pwaqr_drake.model.polyhedra.contains`,
#: since a thinner part is not "in no cell" for :meth:`PiecewiseAffineSystem.mode_of`, while a
#: thicker one is (a looser tolerance let a 1e-6 strip of Bemporad-Morari's plane pass, and a
#: certified region stepped into it).
GAP_TOLERANCE = MEMBERSHIP_TOLERANCE

#: Below this times :func:`cover_scale` an inscribed radius is rounding (module docstring).
ROUNDING_FLOOR = 1e-12

#: A part whose inscribed radius is proven below this times :func:`cover_scale` (weak
#: duality, evaluated here) has no width: a face written twice up to rounding (measured:
#: below 1.1e-15 on the LCS test models), far below :data:`ROUNDING_FLOOR`, so that no
#: strip the LPs resolve is dropped by it.
ZERO_WIDTH = 1e-14

#: The most LPs :func:`uncovered_pieces` solves before it gives up (module docstring).
MAX_COVER_LPS = 20_000


def _normalized(H, h):
    """Rows of unit norm (zero rows dropped; a zero row ``0 <= h`` with ``h >= 0`` is void)."""
    H, h = np.asarray(H, dtype=float), np.asarray(h, dtype=float)
    norms = np.linalg.norm(H, axis=1)
    keep = norms > 0
    return H[keep] / norms[keep, None], h[keep] / norms[keep]


def uncovered_point(domain, piece, scale=1.0) -> np.ndarray:
    """A state of the domain in the uncovered ``piece`` ``(H, h)`` of
    :func:`uncovered_pieces`: the centre of the largest ball in it (radius capped at
    ``scale``).

    Parameters
    ----------
    domain : HPolyhedron
    piece : (H, h)
    scale : float, default 1.0
    """
    H_dom, h_dom = _normalized(domain.A(), domain.b())
    return _radius(np.vstack([piece[0], H_dom]), np.concatenate([piece[1], h_dom]), scale)[1]


def cover_scale(domain, cells) -> float:
    """The length scale of the cover checks: the largest distance ``|h_k| / |H_k|`` of a
    facet of the domain or a cell from the origin (1 when there is none or it is 0).

    Parameters
    ----------
    domain : HPolyhedron
    cells : sequence of HPolyhedron
    """
    distances = [np.abs(_normalized(p.A(), p.b())[1]) for p in (domain, *cells)]
    largest = max((float(np.max(d)) for d in distances if d.size), default=0.0)
    return largest if largest > 0 else 1.0


def _radius(H, h, scale):
    """``(r, centre)`` of the largest ball in ``{H x <= h}`` with ``r`` capped at ``scale``."""
    radius, centre = inscribed_ball(H, h / scale)
    return radius * scale, None if centre is None else centre * scale


def overlaps(domain, cells, scale=None, tolerance=COVER_TOLERANCE) -> tuple:
    """The pairs of cells whose intersection within the domain has an interior (a ball of
    radius above ``tolerance * scale``; ``scale`` is :func:`cover_scale` when omitted).

    Parameters
    ----------
    domain : HPolyhedron
    cells : sequence of HPolyhedron
    scale : float, optional
    tolerance : float, default COVER_TOLERANCE

    Returns
    -------
    tuple of (int, int, ndarray)
        ``(i, j, x)`` with ``i < j`` and ``x`` the centre of the largest ball in
        ``X_i ∩ X_j ∩ 𝕏`` (a point inside both cells).
    """
    scale = cover_scale(domain, cells) if scale is None else scale
    H_dom, h_dom = _normalized(domain.A(), domain.b())
    normalized = [_normalized(cell.A(), cell.b()) for cell in cells]
    found = []
    for i, (H_i, h_i) in enumerate(normalized):
        for j in range(i + 1, len(cells)):
            H_j, h_j = normalized[j]
            radius, centre = _radius(np.vstack([H_i, H_j, H_dom]),
                                     np.concatenate([h_i, h_j, h_dom]), scale)
            if radius > tolerance * scale:
                found.append((i, j, centre))
    return tuple(found)


class _Splitter:
    """The set difference of :func:`uncovered_pieces`, counting its LPs."""

    def __init__(self, domain, scale, limit, tolerance, reach):
        self.H_dom, self.h_dom = _normalized(domain.A(), domain.b())
        self.scale, self.limit, self.tolerance, self.solved = scale, limit, tolerance, 0
        self.reach = reach

    def count(self):
        """Count one LP, refusing beyond the limit."""
        self.solved += 1
        if self.solved > self.limit:
            raise ModelError(f"the cell cover check needs more than {self.limit} LPs "
                             "(MAX_COVER_LPS): too many cells and facets for the exact set "
                             "difference")

    def interior(self, H, h):
        """Whether ``{H x <= h} ∩ 𝕏`` is full-dimensional."""
        self.count()
        return self.witness(H, h) is not None

    def witness(self, H, h):
        """The centre of the largest ball in ``{H x <= h} ∩ 𝕏`` when its radius exceeds the
        tolerance, else None.

        The LP's radius is believed when its centre holds a ball of radius above the
        tolerance (evaluated here), or when no certificate says otherwise: a part is dropped
        when the LP says it is thin, or when :meth:`zero_width` proves it has no width at all
        (a face two cells share, written twice up to rounding, where the LP's own tolerance
        returns a radius of ``1e-12`` at a centre outside the part by as much)."""
        H, h = np.vstack([H, self.H_dom]), np.concatenate([h, self.h_dom])
        radius, centre = _radius(H, h, self.scale)
        # A part thin at the data's scale is still a gap for the per-coordinate membership
        # rule wherever it lies, down to the LPs' resolution (module docstring); a caller's
        # coarser tolerance ignores the parts below it.
        floor = self.scale * (ROUNDING_FLOOR if self.tolerance <= GAP_TOLERANCE
                              else self.tolerance)
        if radius <= floor:
            return None
        if float(np.min(h - H @ centre, initial=np.inf)) > floor or not self.zero_width(H, h):
            return centre
        return None

    def zero_width(self, H, h):
        """Whether ``{H x <= h}`` (unit rows, the domain's among them) provably holds no ball
        of radius above :data:`ZERO_WIDTH` times the scale: by weak duality of the ball LP
        ``max r, H x + r 1 <= h``, for ``y >= 0`` of sum 1 every ball has ``r = y'(r 1) <=
        y'(h - H x) <= h'y + |H'y|_1 |x|_inf``, with ``|x|_inf`` at most the domain's reach.
        ``y`` is HiGHS's dual, the bound evaluated here (any ``y`` gives a valid one)."""
        if not np.isfinite(self.reach):
            return False
        self.count()
        n = H.shape[1]
        found = linprog(np.r_[np.zeros(n), -1.0], A_ub=np.c_[H, np.ones(len(h))], b_ub=h,
                        bounds=[(None, None)] * (n + 1), method="highs")
        if found.status != 0:
            return False
        y = np.clip(-np.asarray(found.ineqlin.marginals, dtype=float), 0.0, None)
        total = float(np.sum(y))
        if not np.isfinite(total) or total <= 0.0:
            return False
        y = y / total
        return float(h @ y + np.sum(np.abs(H.T @ y)) * self.reach) <= ZERO_WIDTH * self.scale

    def on_domain(self, H, h):
        """The rows of ``(H, h)`` that are not rows of the domain."""
        if not len(self.h_dom):
            return H, h
        same = np.array([np.any(np.all(np.isclose(self.H_dom, row, rtol=0, atol=1e-12), axis=1)
                                & np.isclose(self.h_dom, bound, rtol=1e-12, atol=1e-12))
                         for row, bound in zip(H, h)], dtype=bool).reshape(len(h))
        return H[~same], h[~same]

    def subtract(self, pieces, H_c, h_c):
        """``pieces`` minus the cell ``{H_c x <= h_c}``: a list of disjoint pieces."""
        remaining = []
        for H_p, h_p in pieces:
            if not self.interior(np.vstack([H_p, H_c]), np.concatenate([h_p, h_c])):
                remaining.append((H_p, h_p))
                continue
            for k in range(len(h_c)):
                H_part = np.vstack([H_p, H_c[:k], -H_c[k:k + 1]])
                h_part = np.concatenate([h_p, h_c[:k], -h_c[k:k + 1]])
                if self.interior(H_part, h_part):
                    remaining.append((H_part, h_part))
        return remaining

    def valid_rows(self, H, h, other):
        """The rows of ``{H x <= h}`` that hold on all of ``other`` (no interior beyond)."""
        H_o, h_o = other
        keep = [k for k in range(len(h))
                if not self.interior(np.vstack([H_o, -H[k:k + 1]]), np.concatenate([h_o, -h[k:k + 1]]))]
        return H[keep], h[keep]

    def merged(self, first, second):
        """The union of two polyhedra when it is convex, else None: the union is convex
        exactly when it contains their envelope, the rows of each that hold on the other
        (Bemporad, Fukuda and Torrisi, 2001), decided by the set difference."""
        envelope = tuple(np.concatenate(parts) for parts in zip(
            self.valid_rows(*first, second), self.valid_rows(*second, first)))
        if self.subtract(self.subtract([envelope], *first), *second):
            return None
        return envelope

    def merge(self, polyhedra):
        """``polyhedra`` with pairs of convex union merged until none is left."""
        polyhedra = list(polyhedra)
        i = 0
        while i < len(polyhedra):
            for j in range(i + 1, len(polyhedra)):
                union = self.merged(polyhedra[i], polyhedra[j])
                if union is not None:
                    polyhedra[i] = union
                    del polyhedra[j]
                    break
            else:
                i += 1
        return polyhedra

    def reduced(self, H, h):
        """``(H, h)`` without the rows that the domain and its other rows make redundant."""
        count = len(h)
        stacked = HPolyhedron(np.vstack([H, self.H_dom]),
                              np.concatenate([h, self.h_dom]) / self.scale)
        redundant = {k for k in stacked.FindRedundant(self.tolerance) if k < count}
        keep = [k for k in range(count) if k not in redundant]
        return H[keep], h[keep]


def uncovered_pieces(domain, cells, covered=(), scale=None, limit=MAX_COVER_LPS,
                     tolerance=GAP_TOLERANCE) -> tuple:
    """The full-dimensional parts of the domain in no cell (module docstring).

    Parameters
    ----------
    domain : HPolyhedron
    cells : sequence of HPolyhedron
    covered : sequence of (H, h), optional
        Further polyhedra ``{H x <= h}`` to subtract (gaps already known).
    scale : float, optional
        The length scale of the tolerance; :func:`cover_scale` when omitted.
    limit : int
        The most LPs to solve (:data:`MAX_COVER_LPS`).
    tolerance : float
        A part counts when its largest inscribed ball has a radius above ``tolerance *
        scale``, and at :data:`GAP_TOLERANCE` or below down to :data:`ROUNDING_FLOOR` times
        the scale (module docstring).

    Returns
    -------
    tuple of (ndarray, ndarray)
        Disjoint polyhedra ``(H, h)`` (rows of unit norm, the domain's rows left out) whose
        union with the cells and ``covered`` contains the domain.

    Raises
    ------
    ModelError
        More than ``limit`` LPs would be needed.
    """
    # The set difference runs in per-coordinate units z = x / D (D from the domain's
    # extents): in a state vector mixing micro-units and units of 1e3 a strip along the small
    # coordinate is as thick for the LPs as it is in its own unit.
    extents = _extents(domain)
    D = _units(extents)
    domain = HPolyhedron(domain.A() * D, domain.b())
    cells = [HPolyhedron(cell.A() * D, cell.b()) for cell in cells]
    covered = [(np.asarray(H, dtype=float) * D, h) for H, h in covered]
    scale = cover_scale(domain, cells) if scale is None else scale
    # |z|_inf over the domain, twice the LPs' extents (room for their accuracy): the bound
    # of the thinness certificate (_Splitter.thin); inf where the domain is unbounded.
    reach = 2.0 * float(np.max(extents / D)) if np.all(extents > 0) else np.inf
    splitter = _Splitter(domain, scale, limit, tolerance, reach)
    n = domain.ambient_dimension()
    pieces = [(np.zeros((0, n)), np.zeros(0))]
    if not splitter.interior(*pieces[0]):
        return ()
    # A covered set with a row 0'x <= h < 0 is empty and covers nothing (_normalized would
    # drop the row and so enlarge it).
    covered = [(H, h) for H, h in covered
               if not np.any((np.linalg.norm(H, axis=1) == 0) & (np.asarray(h) < 0))]
    parts = [splitter.on_domain(*_normalized(H, h))
             for H, h in [(cell.A(), cell.b()) for cell in cells] + covered]
    for H_c, h_c in splitter.merge(parts):
        pieces = splitter.subtract(pieces, H_c, h_c)
        if not pieces:
            return ()
    return tuple(_normalized(*_in_x(*splitter.reduced(H, h), D)) for H, h in pieces)


def _in_x(H, h, D):
    """``{z : H z <= h}`` with ``z = x / D`` written in ``x``."""
    return H / D, h


def coordinate_units(domain) -> np.ndarray:
    """``(n,)``: per coordinate, the largest ``|x_j|`` over the domain relative to the
    largest over all coordinates (2 n LPs; 1 where the domain is unbounded or flat, or an LP
    fails).

    Parameters
    ----------
    domain : HPolyhedron
    """
    return _units(_extents(domain))


def _units(extents):
    """:func:`coordinate_units` from the extents of :func:`_extents`."""
    finite = np.isfinite(extents) & (extents > 0)
    if not np.any(finite):
        return np.ones(len(extents))
    largest = float(np.max(extents[finite]))
    return np.where(finite, extents / largest, 1.0)


def _extents(domain):
    """Per coordinate the largest ``|x_j|`` over the domain (``inf`` where it is unbounded
    or an LP fails; 1 without rows)."""
    H, h = _normalized(domain.A(), domain.b())
    n = domain.ambient_dimension()
    extents = np.ones(n)
    if not len(h):
        return extents
    for j in range(n):
        reach = 0.0
        for sign in (1.0, -1.0):
            prog = MathematicalProgram()
            x = prog.NewContinuousVariables(n, "x")
            prog.AddLinearConstraint(H, np.full(len(h), -np.inf), h, x)
            prog.AddLinearCost(-sign * x[j])
            result = Solve(prog)
            if result.get_solution_result() != SolutionResult.kSolutionFound:
                reach = np.inf
                break
            reach = max(reach, abs(float(result.GetSolution(x)[j])))
        extents[j] = reach
    return extents
