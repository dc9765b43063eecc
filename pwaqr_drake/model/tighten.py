"""Planning margins: polyhedra shrunk by a stated distance, and the planning cells of a PWA system.

A plan that sits exactly on a cell boundary or a domain row is correct on the model but
fragile on a plant: a rounding-level excess (``2500.000000000002 N`` against a ``2500 N``
force bound, a hand at zero penetration) is flagged there, and on a shared boundary the
plant's tie rule may pick another mode than the plan. :func:`tighten` moves every row
``a'x <= b`` inward by ``margin * |a|`` (the Euclidean distance ``margin`` from the facet),
so that a state planned in the tightened set has room ``margin`` to every row.

Rows that are implicit equalities of the polyhedron (``a'x = b`` on all of it: the row and
its reverse are both implied) are left untouched: tightening one of them would empty the
set, although its points are as far as they can be from violating it. An LP per row finds
them, and only when the polyhedron has no interior (a full-dimensional polyhedron has
none).
"""

import numpy as np

from ..errors import ModelError, ShapeError
from ..validation import as_array, real
from .cells import cell_region, maximize
from .polyhedra import INTERIOR_TOLERANCE, inscribed_ball

__all__ = ["implicit_equalities", "planning_cells", "tighten"]

#: An implied row is an equality when its least value is within this relative distance of
#: its bound (the LP's own accuracy is about 1e-7 in the polyhedron's unit).
EQUALITY_TOLERANCE = 1e-7


def implicit_equalities(H, h) -> np.ndarray:
    """The rows ``k`` of ``{x : H x <= h}`` that hold with equality on the whole polyhedron.

    Parameters
    ----------
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)

    Returns
    -------
    ndarray of int
        Empty for a polyhedron with an interior (one LP); otherwise one LP per row
        (``min H_k x``, :func:`~pwaqr_drake.model.cells.maximize`).

    Raises
    ------
    ModelError
        The polyhedron is empty.
    SolverFailure
        From :func:`~pwaqr_drake.model.cells.maximize`.
    """
    radius, _ = inscribed_ball(H, h)
    if radius < -INTERIOR_TOLERANCE:
        raise ModelError("the polyhedron is empty: it has no rows to tighten")
    if radius > INTERIOR_TOLERANCE:
        return np.zeros(0, dtype=int)
    rows = []
    for k, (row, bound) in enumerate(zip(H, h)):
        norm = float(np.linalg.norm(row))
        if norm == 0.0:
            continue
        least = -maximize(H, h, -row)
        if bound - least <= EQUALITY_TOLERANCE * (norm + abs(bound)):
            rows.append(k)
    return np.array(rows, dtype=int)


def tighten(H, h, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """``{x : H x <= h}`` with every row moved inward by the distance ``margin``.

    Row ``a'x <= b`` becomes ``a'x <= b - margin * |a|``, except the implicit equalities of
    the polyhedron (:func:`implicit_equalities`), which are kept as they are, and zero rows.

    Parameters
    ----------
    H : array_like, shape (k, n)
    h : array_like, shape (k,)
    margin : float
        ``>= 0``; 0 returns the rows unchanged (and solves no LP).

    Returns
    -------
    (H, h_tightened) : (ndarray, ndarray)
        ``H`` as given (a float copy), the tightened right-hand side.

    Raises
    ------
    ShapeError, ModelError
        Bad ``H`` or ``h`` (not finite, wrong shapes); an empty polyhedron.
    OptionError
        ``margin`` is not a finite real ``>= 0``.
    """
    H = as_array(H, np.shape(H), "H")
    if H.ndim != 2:
        raise ShapeError(f"H must be a matrix (k, n); got shape {H.shape}")
    h = as_array(h, (H.shape[0],), "h")
    margin = real(margin, "margin", lower=0.0)
    if margin == 0.0:
        return H, h.copy()
    shift = margin * np.linalg.norm(H, axis=1)
    shift[implicit_equalities(H, h)] = 0.0
    return H, h - shift


def planning_cells(pwa, margin: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per mode ``i``, ``(H, h)`` of ``X_i ∩ D`` tightened by ``margin`` (:func:`tighten`).

    With ``margin > 0`` the planning cells of two modes are at distance ``>= margin`` from each
    other wherever their common boundary is a row of both (a boundary ``a'x = b`` is the row
    ``a'x <= b`` of one cell and ``-a'x <= -b`` of the other), so a planned state lies in one
    cell only and the plant's tie rule never matters for it.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    margin : float

    Raises
    ------
    OptionError
        ``margin`` is not a finite real ``>= 0``.
    ModelError
        A tightened cell is empty (the margin exceeds the cell's inscribed radius).
    """
    margin = real(margin, "margin", lower=0.0)
    cells = []
    for i in range(pwa.num_modes):
        H, h = tighten(*cell_region(pwa, i), margin)
        if margin > 0.0 and inscribed_ball(H, h)[0] < -INTERIOR_TOLERANCE:
            raise ModelError(f"mode {i}: the cell tightened by margin={margin:g} is empty")
        cells.append((H, h))
    return cells
