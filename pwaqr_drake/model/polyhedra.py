"""Polyhedra ``{x | H x <= h}``: construction, the one membership rule, and inscribed balls.

The paper writes cells as ``X_i = {x | E_i x >= e_i}``; Drake's ``HPolyhedron`` is
``{x | A x <= b}``. :func:`cell_from_geq` converts the former into the latter.

**Membership.** A point ``x`` belongs to ``{H x <= h}`` when, row by row,
``H_k x - h_k <= tol * (|h_k| + sum_j |H_kj| |x_j|)``, ``tol =`` :data:`MEMBERSHIP_TOLERANCE`:
the state may pass the facet by ``tol`` times the size of the terms of ``H_k x - h_k``, which
bounds its rounding. On the normalized row ``a = H_k / |H_k|``, ``b = h_k / |H_k|`` that is
``tol (|b| + sum_j |a_j| |x_j|)``, at most ``tol (|b| + |x|)``. The slack is scale-free per
coordinate (the same for ``x = S z`` with any diagonal ``S``, so a state vector mixing
micro-units and units of ``1e3`` has each row judged in the units of the coordinates it
reads: a row ``x_0 >= 0`` does not take a slack from a large ``x_1``), the same for a row
written ``1e-8 x_0 <= 0`` as for ``x_0 <= 0``, and a row's slack does not depend on any other
row (a far domain facet does not loosen the others). Points on a
boundary shared by several cells belong to all of them (the tie rule of
:meth:`pwaqr_drake.PiecewiseAffineSystem.mode_of` then picks the lowest index). Every
membership test of the package goes through :func:`violated_rows` (one point:
:func:`contains`; many polyhedra at once: :class:`PolyhedronStack`); the ray routines of
:mod:`pwaqr_drake.model.rays` decide a ray by the same rule.
"""

import numpy as np
from pydrake.geometry.optimization import HPolyhedron
from pydrake.solvers import MathematicalProgram, Solve

from ..errors import ModelError, ShapeError
from ..validation import as_array, integer

#: Relative slack of the membership test ``H x - h <= tol * (|h| + |H_k| |x|)`` (per
#: coordinate ``|H_k| |x| = sum_j |H_kj| |x_j|``; module docstring).
MEMBERSHIP_TOLERANCE = 1e-9

#: States per block in :meth:`PolyhedronStack.contains_many`.
BATCH_ROWS = 4096

#: A polyhedron whose largest inscribed ball (radius capped at 1) has a radius at most this
#: has no interior (:func:`inscribed_ball`).
INTERIOR_TOLERANCE = 1e-7


def _shape(value, what, ndim):
    """The shape of ``value`` (array-like of ``ndim`` dimensions), before any conversion."""
    try:
        shape = np.shape(value)
    except ValueError:                   # ragged nesting
        shape = None
    if shape is None or len(shape) != ndim:
        raise ShapeError(f"{what} must be a {'matrix' if ndim == 2 else 'vector'} of numbers; "
                         f"got {'ragged nesting' if shape is None else f'shape {shape}'}")
    return shape


def halfspaces(H, h, names=("H", "h"), dimension=None) -> tuple:
    """``(H, h)`` of ``{x | H x <= h}`` as finite float arrays of shapes ``(k, n)``, ``(k,)``,
    checked before they reach Drake (whose constructors abort the process on NaN or inf).

    Parameters
    ----------
    H, h : array_like
    names : (str, str)
        How the error messages name ``H`` and ``h``.
    dimension : int, optional
        The required ``n``.

    Raises
    ------
    ShapeError
        Not numbers, not a matrix and a vector, mismatched rows, or ``n != dimension``.
    ModelError
        A non-finite entry.
    """
    rows, columns = _shape(H, names[0], 2)
    if dimension is not None and columns != dimension:
        raise ShapeError(f"{names[0]} must have {dimension} columns; got shape {(rows, columns)}")
    return (as_array(H, (rows, columns), names[0]),
            as_array(h, (rows,), names[1]))


def cell_from_geq(E, e) -> HPolyhedron:
    """Return the cell ``{x | E x >= e}`` (the paper's form) as an ``HPolyhedron``.

    Parameters
    ----------
    E : array_like, shape (k, n)
    e : array_like, shape (k,)

    Returns
    -------
    HPolyhedron
        ``HPolyhedron(-E, -e)``.

    Raises
    ------
    ShapeError
        ``E`` is not a (k, n) matrix of numbers or ``e`` not a (k,) vector.
    ModelError
        A non-finite entry.
    """
    try:
        E, e = halfspaces(E, e, names=("E", "e"))
    except ShapeError as error:
        raise ShapeError(f"cell_from_geq: E must be (k, n) and e (k,): {error}") from None
    except ModelError as error:
        raise ModelError(f"cell_from_geq: {error}") from None
    return HPolyhedron(-E, -e)


def whole_space(num_states: int) -> HPolyhedron:
    """Return ``R^n`` as an ``HPolyhedron`` with no inequalities.

    Parameters
    ----------
    num_states : int

    Raises
    ------
    OptionError
        ``num_states`` is not an integer >= 1.
    """
    num_states = integer(num_states, "num_states", minimum=1)
    return HPolyhedron(np.zeros((0, num_states)), np.zeros(0))


def box(lower, upper) -> HPolyhedron:
    """Return the axis-aligned box ``{x | lower <= x <= upper}``.

    Parameters
    ----------
    lower, upper : array_like

    Raises
    ------
    ShapeError
        ``lower`` and ``upper`` are not vectors of numbers of the same size.
    ModelError
        A bound is not finite (Drake's ``MakeBox`` would abort the process; give an unbounded
        side as an ``HPolyhedron`` of the remaining rows), or ``lower > upper`` somewhere.
    """
    try:
        shape = _shape(lower, "lower", 1)
        lower = as_array(lower, shape, "lower", finite=False)
        upper = as_array(upper, shape, "upper", finite=False)
    except ShapeError as error:
        raise ShapeError(f"box: lower and upper must be vectors of one size: {error}") from None
    for name, bound in (("lower", lower), ("upper", upper)):
        bad = np.flatnonzero(~np.isfinite(bound))
        if bad.size:
            raise ModelError(f"box: {name} bound {int(bad[0])} is {bound[bad[0]]}; bounds must be "
                             "finite (build a one-sided set with HPolyhedron(H, h))")
    bad = np.flatnonzero(lower > upper)
    if bad.size:
        raise ModelError(f"box: lower > upper in coordinate {int(bad[0])} "
                         f"({lower[bad[0]]} > {upper[bad[0]]}): the box is empty")
    return HPolyhedron.MakeBox(lower, upper)


def state_norm(states) -> np.ndarray:
    """The Euclidean norm of ``states`` along the last axis, without overflow for entries
    near the largest float (``|(1e308, 1e308)|`` is finite).

    Parameters
    ----------
    states : array_like, shape (..., n)
    """
    states = np.asarray(states, dtype=float)
    largest = np.max(np.abs(states), axis=-1, initial=0.0)
    safe = np.where(largest > 0, largest, 1.0)
    return largest * np.linalg.norm(states / np.expand_dims(safe, -1), axis=-1)


def membership_slack(H, h, x, tolerance: float = MEMBERSHIP_TOLERANCE,
                     size: "float | np.ndarray | None" = None) -> np.ndarray:
    """``(k,)``: how far ``H x`` may exceed ``h`` row by row (the membership rule):
    ``tolerance * (|h_k| + sum_j |H_kj| |x_j|)``; with ``size`` per coordinate (a plan's check
    gives each coordinate's largest ``|x_j|`` along the plan, the scale of its rounding)
    ``tolerance * (|h_k| + sum_j |H_kj| size_j)``, unchanged by a diagonal change of units;
    with one number, ``tolerance * (|h_k| + |H_k| size)``.

    Parameters
    ----------
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)
    x : array_like, shape (n,)
    tolerance : float, default MEMBERSHIP_TOLERANCE
    size : float or ndarray of shape (n,), optional
        The scale of ``x`` the slack grows with (one per coordinate, or one for all);
        ``|x_j|`` when omitted.
    """
    H = np.asarray(H, dtype=float)
    if size is None:
        terms = np.abs(H) @ np.abs(np.asarray(x, dtype=float))
    elif np.ndim(size) == 1:
        terms = np.abs(H) @ np.asarray(size, dtype=float)
    else:
        terms = np.linalg.norm(H, axis=1) * float(size)
    return tolerance * (np.abs(np.asarray(h, dtype=float)) + terms)


def violated_rows(H, h, x, tolerance: float = MEMBERSHIP_TOLERANCE,
                  size: float | None = None) -> np.ndarray:
    """The rows ``k`` of ``{H x <= h}`` that ``x`` violates beyond the membership slack
    (:func:`membership_slack`). A NaN in ``H x`` counts as a violation.

    Parameters
    ----------
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)
    x : array_like, shape (n,)
    tolerance : float, default MEMBERSHIP_TOLERANCE
    size : float, optional
        As for :func:`membership_slack`.
    """
    x = np.asarray(x, dtype=float)
    excess = np.asarray(H) @ x - np.asarray(h, dtype=float)
    return np.flatnonzero(~(excess <= membership_slack(H, h, x, tolerance, size)))


def contains(H, h, x, tolerance: float = MEMBERSHIP_TOLERANCE, size: float | None = None) -> bool:
    """True when ``x`` lies in ``{H x <= h}`` (module docstring: the membership rule).

    Parameters
    ----------
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)
    x : array_like, shape (n,)
    tolerance : float, default MEMBERSHIP_TOLERANCE
    size : float, optional
        As for :func:`membership_slack`.
    """
    return not violated_rows(H, h, x, tolerance, size).size


class PolyhedronStack:
    """Several polyhedra ``{H_k x <= h_k}`` stored once as one padded array.

    The membership of a point in all of them is two matrix-vector products, which is what
    the online step of a PWA control law needs (find the cell, then apply its gain): the
    excess ``max(H x - h - slack, 0)`` of every row over its membership slack
    (:func:`membership_slack`), summed per polyhedron, is zero exactly for
    the polyhedra that contain ``x``. Polyhedra with fewer rows are padded with
    ``0 x <= inf``.

    Parameters
    ----------
    polyhedra : sequence of HPolyhedron
        All of one ambient dimension.
    tolerance : float
        Relative membership slack (:func:`membership_slack`).
    """

    def __init__(self, polyhedra, tolerance: float = MEMBERSHIP_TOLERANCE):
        polyhedra = list(polyhedra)
        if not polyhedra:
            raise ShapeError("PolyhedronStack needs at least one polyhedron")
        n = polyhedra[0].ambient_dimension()
        rows = max(1, max(p.A().shape[0] for p in polyhedra))
        H = np.zeros((len(polyhedra), rows, n))
        bound = np.full((len(polyhedra), rows), np.inf)
        magnitudes = np.zeros((len(polyhedra), rows, n))
        for k, polyhedron in enumerate(polyhedra):
            if polyhedron.ambient_dimension() != n:
                raise ShapeError(f"polyhedron {k} has ambient dimension "
                                 f"{polyhedron.ambient_dimension()}, expected {n}")
            count = polyhedron.A().shape[0]
            H[k, :count] = polyhedron.A()
            bound[k, :count] = polyhedron.b() + tolerance * np.abs(polyhedron.b())
            magnitudes[k, :count] = tolerance * np.abs(polyhedron.A())
        self._H = H.reshape(-1, n)
        self._HT = np.ascontiguousarray(self._H.T)
        self._bound = bound.reshape(-1)
        # The part of the slack that grows with |x_j| (membership_slack): tol |H_kj|.
        self._magnitudes_T = np.ascontiguousarray(magnitudes.reshape(-1, n).T)
        # Every polyhedron has `rows` consecutive stacked rows: the per-polyhedron sums are
        # a reshape, linear in the number of polyhedra (a 0/1 matrix product would be
        # quadratic: minutes for the certificate samples of a 576-cell model).
        self._shape = (len(polyhedra), rows)

    @property
    def size(self) -> int:
        """The number of polyhedra."""
        return self._shape[0]

    def excess(self, x) -> np.ndarray:
        """``(size,)``: the summed excess of ``x`` (shape (n,)) over each polyhedron's
        membership bounds; 0 exactly where the polyhedron contains ``x``, NaN for NaN ``x``.

        Parameters
        ----------
        x : array_like, shape (n,)
        """
        x = np.asarray(x, dtype=float)
        excess = np.maximum(self._H @ x - self._bound - np.abs(x) @ self._magnitudes_T, 0.0)
        return excess.reshape(self._shape).sum(axis=1)

    def contains(self, x) -> np.ndarray:
        """``(size,)`` booleans: which polyhedra contain the state ``x`` (shape (n,)).

        Parameters
        ----------
        x : array_like, shape (n,)
        """
        return self.excess(x) == 0.0

    def contains_many(self, states) -> np.ndarray:
        """``(N, size)`` booleans: which polyhedra contain each row of ``states`` (N, n).

        The rows are taken :data:`BATCH_ROWS` at a time, which bounds the memory of the
        intermediate ``(rows, stacked inequalities)`` array.

        Parameters
        ----------
        states : array_like, shape (N, n)
        """
        inside = np.empty((len(states), self.size), dtype=bool)
        for start in range(0, len(states), BATCH_ROWS):
            block = states[start:start + BATCH_ROWS]
            excess = np.maximum(block @ self._HT - self._bound
                                - np.abs(block) @ self._magnitudes_T, 0.0)
            inside[start:start + BATCH_ROWS] = (
                excess.reshape(len(block), *self._shape).sum(axis=2) == 0.0)
        return inside


def inscribed_ball(H, h) -> tuple:
    """``(r, x)``: the largest ball ``B(x, r)`` inside ``{H x <= h}`` (an LP), ``r`` capped at 1.

    The cap keeps the LP bounded for unbounded sets. The LP is always feasible (``r`` may be
    negative): ``r < 0`` means the set is empty, ``r = 0`` that it has no interior. A zero row
    with ``h_k < 0`` gives ``(-inf, None)``.

    Parameters
    ----------
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)

    Raises
    ------
    ShapeError, ModelError
        Bad ``H``, ``h`` (:func:`halfspaces`).
    ModelError
        The LP failed.
    """
    H, h = halfspaces(H, h)
    norms = np.linalg.norm(H, axis=1)
    keep = norms > 0
    if np.any(h[~keep] < 0):      # a zero row 0 <= h_k < 0
        return -np.inf, None
    H, h = H[keep] / norms[keep, None], h[keep] / norms[keep]
    n = H.shape[1]
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(n, "x")
    r = prog.NewContinuousVariables(1, "r")
    if H.shape[0]:
        prog.AddLinearConstraint(np.hstack([H, np.ones((H.shape[0], 1))]),
                                 np.full(H.shape[0], -np.inf), h, np.concatenate([x, r]))
    prog.AddBoundingBoxConstraint(-np.inf, 1.0, r)
    prog.AddLinearCost(-r[0])
    result = Solve(prog)
    if not result.is_success():
        raise ModelError(f"the inscribed-ball LP failed ({result.get_solution_result().name})")
    return float(result.GetSolution(r)[0]), result.GetSolution(x)
