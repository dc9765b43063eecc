"""Polytopes of constraint sets and invariant sets: the terminal sets of the MPC floor.

:func:`bounds_polyhedron` reads a set given as ``(lower, upper)`` or as an HPolyhedron (the
``input_bounds`` and ``state_bounds`` of :class:`~pwaqr_drake.mpc.hybrid.HybridMPC` and
:class:`~pwaqr_drake.mpc.certified.CertifiedMPC`), :func:`checked_polyhedron` refuses an
HPolyhedron of the wrong dimension or with non-finite data before it reaches Drake, and
:func:`maximal_invariant_set` computes the maximal positively invariant set of a linear loop
in a polytope (a terminal set whose LQR cost-to-go is exact).
"""

import numpy as np
from numpy.typing import ArrayLike
from pydrake.geometry.optimization import HPolyhedron

from ..errors import ModelError, ShapeError
from ..validation import as_array, bound_pair, integer, real
from .cells import bounding_box, support
from .polyhedra import halfspaces

__all__ = ["bounds_polyhedron", "checked_polyhedron", "maximal_invariant_set"]


def bounds_polyhedron(bounds: tuple | HPolyhedron, dimension: int, name: str) -> HPolyhedron:
    """``bounds`` given as ``(lower, upper)`` (infinite entries: no bound) or as an
    HPolyhedron, as an HPolyhedron.

    Parameters
    ----------
    bounds : tuple or HPolyhedron
    dimension : int
    name : str

    Raises
    ------
    ShapeError
        Not a pair of size-``dimension`` vectors of numbers, or a polyhedron of another
        dimension.
    ModelError
        A NaN bound, ``lower > upper``, ``lower = +inf`` or ``upper = -inf``
        (:func:`~pwaqr_drake.validation.bound_pair`), or a polyhedron with non-finite data.
    """
    if isinstance(bounds, HPolyhedron):
        return checked_polyhedron(bounds, dimension, name)
    lower, upper = bound_pair(bounds, dimension, name)
    finite_lower, finite_upper = np.isfinite(lower), np.isfinite(upper)
    eye = np.eye(dimension)
    return HPolyhedron(np.vstack([eye[finite_upper], -eye[finite_lower]]),
                       np.concatenate([upper[finite_upper], -lower[finite_lower]]))


def checked_polyhedron(polyhedron: HPolyhedron, dimension: int, name: str) -> HPolyhedron:
    """``polyhedron`` if it is an HPolyhedron in ``R^dimension`` with finite data.

    Parameters
    ----------
    polyhedron : HPolyhedron
    dimension : int
    name : str

    Raises
    ------
    ShapeError
        Not an HPolyhedron, or another dimension.
    ModelError
        Non-finite ``A`` or ``b``.
    """
    if not isinstance(polyhedron, HPolyhedron):
        raise ShapeError(f"{name} must be an HPolyhedron; got {type(polyhedron).__name__}")
    if polyhedron.ambient_dimension() != dimension:
        raise ShapeError(f"{name} must live in R^{dimension}; got dimension "
                         f"{polyhedron.ambient_dimension()}")
    halfspaces(polyhedron.A(), polyhedron.b(), names=(f"{name}.A()", f"{name}.b()"))
    return polyhedron


def maximal_invariant_set(A: ArrayLike, H: ArrayLike, h: ArrayLike, max_iterations: int = 200,
                          tolerance: float = 1e-9) -> HPolyhedron:
    """The maximal positively invariant set of ``x+ = A x`` in ``{x : H x <= h}``.

    ``O_inf = {x : H A^k x <= h for all k >= 0}`` is computed by adding the rows ``H A^k``
    until every new row is redundant (an LP each; Gilbert and Tan's algorithm), which
    happens after finitely many steps when ``A`` is Schur stable and the set is bounded with
    the origin in its interior. Use it with the LQR closed loop of the origin's mode and
    ``{x : x in X_i ∩ X, K x in U}`` for a terminal set of
    :class:`~pwaqr_drake.mpc.hybrid.HybridMPC` whose DARE terminal cost is then the exact
    cost-to-go of the terminal controller.

    Parameters
    ----------
    A, H, h : array_like
    max_iterations : int, default 200
    tolerance : float, default 1e-09

    Returns
    -------
    HPolyhedron
        ``O_inf`` with redundant inequalities removed.

    Raises
    ------
    ShapeError
        ``H`` is not an (r, n) matrix of numbers, ``h`` not (r,), ``A`` not (n, n).
    ModelError
        A non-finite entry in ``A``, ``H`` or ``h``; ``A`` is not Schur stable, the set is
        empty, or no finite determination was found within ``max_iterations`` steps.
    OptionError
        ``max_iterations`` not a positive integer or ``tolerance`` not a number in [0, 1).
    """
    H, h = halfspaces(H, h)
    A = as_array(A, (H.shape[1], H.shape[1]), "A (n x n, n the columns of H)")
    max_iterations = integer(max_iterations, "max_iterations", minimum=1)
    tolerance = real(tolerance, "tolerance", lower=0.0, upper=1.0)
    radius = float(np.max(np.abs(np.linalg.eigvals(A))))
    if radius >= 1.0:
        raise ModelError(f"A must be Schur stable for a finite invariant set; its spectral "
                         f"radius is {radius:.6g}")
    if bounding_box(H, h) is None:
        raise ModelError("the constraint set {x : H x <= h} is empty")
    rows, bounds, power = [H], [h], H
    for _ in range(max_iterations):
        power = power @ A
        stacked, limits = np.vstack(rows), np.concatenate(bounds)
        if all(support(stacked, limits, row) <= bound + tolerance * (1.0 + abs(bound))
               for row, bound in zip(power, h)):
            return HPolyhedron(stacked, limits).ReduceInequalities()
        rows.append(power)
        bounds.append(h)
    raise ModelError(f"no finite determination of the invariant set within {max_iterations} "
                     "steps")
