"""Rays through polyhedra and covers, decided by the package's one membership rule.

A point ``o + t d`` of a ray lies in ``{H x <= h}`` when every row passes the membership
rule of :func:`~pwaqr_drake.model.polyhedra.contains`:
``f_k(t) = H_k (o + t d) - h_k - tol (|h_k| + sum_j |H_kj| |o_j + t d_j|) <= 0``. Each ``f_k``
is piecewise linear, with kinks where a coordinate ``o_j + t d_j`` changes sign, so it changes
sign only at those kinks or at the one root of each linear piece
(:func:`row_breakpoints`). Between two consecutive roots of all the rows of all the
polyhedra involved, which polyhedra hold the point is constant; so the membership of the
whole ray is known from the rule itself evaluated at the roots and at one point between
each pair (:func:`ray_pieces`). That is exact (up to the rounding of a root), and it
decides a cover the way the plant does: on a ray that runs along a face shared by two
cells, both hold every point and :meth:`~pwaqr_drake.PiecewiseAffineSystem.mode_of` picks
the lower index, which is what a caller reads off the pieces (not an interval per cell).

* :func:`ray_interval`: the closed intervals of ``t`` where the ray lies in one polyhedron.
* :func:`ray_pieces`: the ray cut at every breakpoint, as points and open pieces with a
  sample ``t`` each, in order; :func:`first_exit` follows them from ``t = t0`` and returns
  the supremum of ``t`` such that a caller's predicate holds on all of ``[t0, t)``.
"""

from collections.abc import Callable, Sequence

import numpy as np

from .polyhedra import MEMBERSHIP_TOLERANCE, contains

__all__ = ["first_exit", "quadratic_breakpoints", "ray_interval", "ray_pieces", "row_breakpoints"]


def _real_roots(a: float, b: float, c: float) -> list:
    """The real roots of ``a t^2 + b t + c`` (every ``t`` a root when all are 0: none listed)."""
    scale = max(abs(a), abs(b), abs(c))
    if scale == 0.0:
        return []
    a, b, c = a / scale, b / scale, c / scale
    if abs(a) <= 1e-15 * max(abs(b), abs(c)):
        return [-c / b] if b != 0.0 else []
    discriminant = b * b - 4.0 * a * c
    if discriminant < 0.0:
        return [-b / (2.0 * a)] if discriminant > -1e-14 * b * b else []
    root = np.sqrt(discriminant)
    # The stable pair of formulas (no cancellation between b and the root).
    q = -0.5 * (b + np.copysign(root, b))
    return [q / a] + ([c / q] if q != 0.0 else [])


def row_breakpoints(H, h, direction, origin=None,
                    tolerance: float = MEMBERSHIP_TOLERANCE) -> np.ndarray:
    """The ``t`` where a row of ``{H x <= h}`` can change its verdict on ``o + t d``
    (module docstring), unsorted, possibly repeated.

    Parameters
    ----------
    H : array_like, shape (r, n)
    h : array_like, shape (r,)
    direction : array_like, shape (n,)
        The ray's direction ``d``.
    origin : array_like, shape (n,), optional
        The ray's origin ``o``; None: the zero state.
    tolerance : float, default MEMBERSHIP_TOLERANCE
        The membership rule's relative tolerance ``tol``.
    """
    H, h = np.asarray(H, dtype=float), np.asarray(h, dtype=float)
    d = np.asarray(direction, dtype=float)
    o = np.zeros_like(d) if origin is None else np.asarray(origin, dtype=float)
    moving = d != 0
    # The kinks: where a coordinate of o + t d changes sign.
    kinks = np.unique(-o[moving] / d[moving])
    if not len(h):
        return kinks
    ends = np.concatenate([[-np.inf], kinks, [np.inf]])
    magnitudes = tolerance * np.abs(H)
    base = H @ o - h - tolerance * np.abs(h)
    slope = H @ d
    found = [kinks]
    for lo, hi in zip(ends[:-1], ends[1:]):
        # One linear piece: the signs of the coordinates at a point inside it.
        if np.isfinite(lo) and np.isfinite(hi):
            inside = 0.5 * (lo + hi)
        elif np.isfinite(lo):
            inside = lo + max(1.0, abs(lo))
        elif np.isfinite(hi):
            inside = hi - max(1.0, abs(hi))
        else:
            inside = 0.0
        signs = np.sign(o + inside * d)
        c = base - magnitudes @ (signs * o)
        beta = slope - magnitudes @ (signs * d)
        nonzero = beta != 0
        found.append(-c[nonzero] / beta[nonzero])
    return np.concatenate(found)


def quadratic_breakpoints(P, q, r, level, direction, origin=None) -> np.ndarray:
    """The ``t`` where ``V(o + t d) = x'P x + 2 q'x + r`` crosses ``level``.

    Parameters
    ----------
    P : ndarray, shape (n, n)
    q : ndarray, shape (n,)
    r : float
    level : float
        The level; none listed when it is not finite.
    direction : array_like, shape (n,)
        The ray's direction ``d``.
    origin : array_like, shape (n,), optional
        The ray's origin ``o``; None: the zero state.
    """
    d = np.asarray(direction, dtype=float)
    o = np.zeros_like(d) if origin is None else np.asarray(origin, dtype=float)
    if not np.isfinite(level):
        return np.zeros(0)
    a = d @ P @ d
    b = 2.0 * (o @ P @ d + q @ d)
    c = o @ P @ o + 2.0 * q @ o + r - level
    return np.array(_real_roots(a, b, c), dtype=float)


def ray_pieces(breakpoints, start: float = 0.0, stop: float = np.inf) -> list:
    """``[(t, lo, hi)]``: ``[start, stop]`` cut at the ``breakpoints`` inside it, in order.

    A point piece has ``lo == hi == t``; an open piece ``(lo, hi)`` has a sample ``t``
    strictly inside (for an unbounded last piece, a point beyond its start). Everything a
    caller decides by the rule is constant on each open piece when the breakpoints are
    those of every row and level involved.

    Parameters
    ----------
    breakpoints : array_like of float
        Cuts; those outside ``(start, stop)`` or not finite are ignored.
    start : float, default 0
    stop : float, default inf
    """
    cuts = np.asarray(breakpoints, dtype=float)
    cuts = np.unique(cuts[np.isfinite(cuts) & (cuts > start) & (cuts < stop)])
    points = [start, *cuts.tolist()] + ([stop] if np.isfinite(stop) else [])
    pieces = []
    for k, t in enumerate(points):
        pieces.append((t, t, t))
        following = points[k + 1] if k + 1 < len(points) else np.inf
        if k + 1 == len(points) and np.isfinite(stop):
            break
        sample = 0.5 * (t + following) if np.isfinite(following) else t + max(1.0, abs(t))
        if sample > t and (sample < following):
            pieces.append((sample, t, following))
    return pieces


def first_exit(pieces: Sequence, holds: Callable[[float, float, float], bool]) -> float:
    """The supremum of ``t`` such that ``holds`` is True on ``[pieces[0][1], t)``.

    ``pieces`` from :func:`ray_pieces`; ``holds(t, lo, hi)`` decides each piece from its
    sample ``t`` (and its ends, for a caller whose verdict needs them). The answer is the
    start of the first piece that fails (``inf`` when none does).

    Parameters
    ----------
    pieces : sequence of (float, float, float)
        The ``(t, lo, hi)`` of :func:`ray_pieces`, in order.
    holds : callable
        ``holds(t, lo, hi) -> bool``, the caller's verdict on one piece.
    """
    for sample, lo, hi in pieces:
        if not holds(sample, lo, hi):
            return float(lo)
    return float(pieces[-1][2]) if pieces else 0.0


def ray_interval(H, h, direction, origin=None, start: float = 0.0,
                 stop: float = np.inf) -> tuple:
    """The ``t`` in ``[start, stop]`` with ``o + t d`` in ``{H x <= h}`` by the membership rule.

    Parameters
    ----------
    H, h, direction, origin
        As for :func:`row_breakpoints`.
    start : float, default 0
    stop : float, default inf

    Returns
    -------
    tuple of (float, float)
        Disjoint closed intervals ``(lo, hi)`` in increasing order (``hi`` may be ``inf``);
        empty when the ray misses the polyhedron. One interval except at the rule's
        tolerance scale (a ray parallel to a facet, just outside it).
    """
    d = np.asarray(direction, dtype=float)
    o = np.zeros_like(d) if origin is None else np.asarray(origin, dtype=float)
    intervals = []
    for sample, lo, hi in ray_pieces(row_breakpoints(H, h, d, o), start, stop):
        if not contains(H, h, o + sample * d):
            continue
        if intervals and intervals[-1][1] >= lo:
            intervals[-1][1:] = [hi, sample]
        else:
            intervals.append([lo, hi, sample])
    # A computed root may miss the rule's boundary by a rounding: each end moves toward the
    # interval's inside until the rule holds there.
    return tuple((_inward(H, h, o, d, lo, inside), _inward(H, h, o, d, hi, inside))
                 for lo, hi, inside in intervals)


def _inward(H, h, o, d, end, inside):
    """``end`` if ``o + end d`` passes the rule, else the nearest point toward ``inside``
    that does (bisection; ``inside`` passes)."""
    if not np.isfinite(end) or contains(H, h, o + end * d):
        return float(end)
    good, bad = inside, end
    for _ in range(200):
        middle = 0.5 * (good + bad)
        if middle in (good, bad):
            break
        if contains(H, h, o + middle * d):
            good = middle
        else:
            bad = middle
    return float(good)
