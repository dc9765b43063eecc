"""Small helpers around :class:`pydrake.geometry.optimization.HPolyhedron`.

The paper writes cells as ``X_i = {x | E_i x >= e_i}``; Drake's ``HPolyhedron``
is ``{x | A x <= b}``. :func:`cell_from_geq` converts the former into the latter.
"""

import numpy as np
from pydrake.geometry.optimization import HPolyhedron

from .errors import ShapeError


def cell_from_geq(E, e):
    """Return the cell ``{x | E x >= e}`` (the paper's form) as an ``HPolyhedron``.

    Parameters
    ----------
    E : array_like, shape (k, n)
    e : array_like, shape (k,)

    Returns
    -------
    HPolyhedron
        ``HPolyhedron(-E, -e)``.
    """
    E = np.asarray(E, dtype=float)
    e = np.asarray(e, dtype=float)
    if E.ndim != 2 or e.shape != (E.shape[0],):
        raise ShapeError(
            f"cell_from_geq: E must be (k, n) and e (k,); got E {E.shape} and e {e.shape}")
    return HPolyhedron(-E, -e)


def whole_space(num_states):
    """Return ``R^n`` as an ``HPolyhedron`` with no inequalities."""
    return HPolyhedron(np.zeros((0, num_states)), np.zeros(0))


def box(lower, upper):
    """Return the axis-aligned box ``{x | lower <= x <= upper}``."""
    return HPolyhedron.MakeBox(np.asarray(lower, float), np.asarray(upper, float))
