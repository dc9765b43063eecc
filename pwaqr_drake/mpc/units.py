"""The normalized units of a hybrid MPC problem: one normalization shared by the MIQP
(:mod:`pwaqr_drake.mpc.miqp`), the enumeration reference (:mod:`pwaqr_drake.mpc.brute_force`)
and the plan check (:mod:`pwaqr_drake.mpc.plan_check`).

Every solver has absolute tolerances (``1e-6`` to ``1e-9``): in a system written in
micro-units they are as large as the problem, in units of ``1e6`` far below the rounding of
its numbers, and in a state vector that mixes the two (a coordinate in ``1e-6``, another in
``1e3``) both at once. The problem is therefore posed in ``z = S_x^-1 x`` and
``v = S_u^-1 u`` with *diagonal* ``S_x``, ``S_u``, one power of ten per coordinate
(:func:`decade`):

* state coordinate ``j``: the largest ``|x_j|`` over the state set ``X`` (its bounding box,
  ``2 n`` LPs); a coordinate unbounded in ``X`` takes the median facet distance of ``X``;
* input coordinate ``j``: the largest ``|u_j|`` over ``U``; without a bound, the input that
  moves some state coordinate by its unit (``min_(i,k) s_x,k / |B_i[k, j]|``);
* the cost: one stage at the unit state and input, ``max(|S_x Q_i S_x|, |S_u R_i S_u|)``.

The dynamics become ``z+ = S_x^-1 A_i S_x z + S_x^-1 B_i S_u v + S_x^-1 c_i``, a row
``H x <= h`` the unit row of ``H S_x z <= h`` (:func:`unit_rows`) and the costs
``S Q S / cost``. A unit within a factor ``10^1.5`` of 1 is 1, so a unit-scale problem is
solved as written. Powers of ten make the maps between the units exact in floating point.
"""

import weakref
from dataclasses import dataclass

import numpy as np

from ..model.cells import bounding_box, normalized_rows
from ..records import CompactRepr
from .problem import MPCProblem

__all__ = ["ProblemUnits", "decade", "median_facet_distance", "problem_units", "unit_rows"]

#: One normalization per problem (its bounding box costs ``2 n`` LPs).
_UNITS = weakref.WeakKeyDictionary()


@dataclass(frozen=True, eq=False, repr=False)
class ProblemUnits(CompactRepr):
    """The diagonal units of a problem's states and inputs and the unit of its cost
    (module docstring).

    Attributes
    ----------
    state : ndarray, shape (n,)
        ``diag(S_x)``: ``x = state * z``.
    input : ndarray, shape (m,)
        ``diag(S_u)``: ``u = input * v``.
    cost : float
        The cost's unit: the normalized cost is the cost over it.
    """

    state: np.ndarray
    input: np.ndarray
    cost: float

    def dynamics(self, A: np.ndarray, B: np.ndarray, c: np.ndarray) -> tuple:
        """``(A_z, B_z, c_z)`` of ``z+ = A_z z + B_z v + c_z`` for ``x+ = A x + B u + c``.

        Parameters
        ----------
        A : (n, n) ndarray
        B : (n, m) ndarray
        c : (n,) ndarray
        """
        s, t = self.state, self.input
        return (A * (s[None, :] / s[:, None]), B * (t[None, :] / s[:, None]), c / s)

    def state_rows(self, H: np.ndarray, h: np.ndarray) -> tuple:
        """The unit rows of ``{z : H S_x z <= h}`` (:func:`unit_rows`).

        Parameters
        ----------
        H : (k, n) ndarray
        h : (k,) ndarray
        """
        return unit_rows(H, h, self.state)

    def input_rows(self, F: np.ndarray, f: np.ndarray) -> tuple:
        """The unit rows of ``{v : F S_u v <= f}``.

        Parameters
        ----------
        F : (k, m) ndarray
        f : (k,) ndarray
        """
        return unit_rows(F, f, self.input)

    def state_cost(self, Q: np.ndarray) -> np.ndarray:
        """``S_x Q S_x / cost``: a quadratic form of the state in normalized units.

        Parameters
        ----------
        Q : (n, n) ndarray
        """
        return Q * np.outer(self.state, self.state) / self.cost

    def input_cost(self, R: np.ndarray) -> np.ndarray:
        """``S_u R S_u / cost``.

        Parameters
        ----------
        R : (m, m) ndarray
        """
        return R * np.outer(self.input, self.input) / self.cost


def problem_units(problem: MPCProblem) -> ProblemUnits:
    """The normalization of ``problem`` (module docstring), computed once per problem.

    Parameters
    ----------
    problem : MPCProblem
    """
    if problem in _UNITS:
        return _UNITS[problem]
    pwa = problem.system
    G, g = problem.state_set
    box = bounding_box(G, g) if len(g) else None
    fallback = median_facet_distance(G, g) or 1.0
    if box is None:
        sizes = np.full(pwa.num_states, fallback)
    else:
        sizes = np.maximum(np.abs(box[0]), np.abs(box[1]))
        sizes = np.where(np.isfinite(sizes) & (sizes > 0), sizes, fallback)
    state = np.array([decade(size) for size in sizes])
    F, f = problem.inputs
    ubox = bounding_box(F, f) if len(f) else None
    m = pwa.num_inputs
    usizes = (np.full(m, np.inf) if ubox is None
              else np.maximum(np.abs(ubox[0]), np.abs(ubox[1])))
    for j in range(m):
        if np.isfinite(usizes[j]) and usizes[j] > 0:
            continue
        # The input that moves some state coordinate by its unit.
        gains = max(float(np.max(np.abs(B[:, j]) / state, initial=0.0)) for B in pwa.B)
        usizes[j] = 1.0 / gains if gains > 0 else 1.0
    inputs = np.array([decade(size) for size in usizes])
    stage = max(max(float(np.max(np.abs(q * np.outer(state, state)), initial=0.0))
                    for q in problem.Q),
                max(float(np.max(np.abs(r * np.outer(inputs, inputs)), initial=0.0))
                    for r in problem.R))
    units = ProblemUnits(state=state, input=inputs, cost=decade(stage))
    _UNITS[problem] = units
    return units


def median_facet_distance(H: np.ndarray, h: np.ndarray) -> float:
    """The median nonzero facet distance of ``{H x <= h}`` (0 when every facet passes
    through the origin, or there is none).

    Parameters
    ----------
    H : (k, n) ndarray
    h : (k,) ndarray
    """
    rows = normalized_rows(H, h)
    distances = np.abs(rows[1][rows[1] != 0]) if rows is not None else np.zeros(0)
    return float(np.median(distances)) if len(distances) else 0.0


def decade(size: float) -> float:
    """The unit of a normalized variable or cost of typical size ``size``: 1 when ``size`` is
    within a factor ``10^1.5`` of 1 (a unit-scale problem is solved as written), else the
    power of ten nearest to it (in ratio). 1 for a zero or non-finite size.

    Parameters
    ----------
    size : float
    """
    if not (np.isfinite(size) and size > 0) or abs(np.log10(size)) < 1.5:
        return 1.0
    return float(10.0 ** np.round(np.log10(size)))


def unit_rows(H: np.ndarray, h: np.ndarray, scale) -> tuple[np.ndarray, np.ndarray]:
    """``{z : H (scale * z) <= h}`` with unit rows (:func:`~pwaqr_drake.model.cells.
    normalized_rows`); an empty set's rows (a zero row with ``h < 0``) are kept as written.

    Parameters
    ----------
    H : (k, n) ndarray
    h : (k,) ndarray
    scale : float or (n,) ndarray
        The unit of ``z`` (per coordinate).
    """
    H = np.asarray(H, dtype=float) * np.asarray(scale, dtype=float)
    h = np.asarray(h, dtype=float)
    rows = normalized_rows(H, h)
    return (H, h) if rows is None else rows
