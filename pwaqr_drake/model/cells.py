"""Cell bounds for the S-procedure of (9)/(10)/(20), and reachability of transitions.

**Why slabs.** The paper bounds each cell ``X_i`` (``i`` in ``I1``) by ellipsoids
``{x : |F x + f| <= 1}``. In (10)/(20) the block ``beta (f f' - I)`` must be PSD; for
``f`` in ``R^r`` its eigenvalues are ``beta (|f|^2 - 1)`` and ``-beta`` (``r - 1`` times), so
any full-dimensional ellipsoid (``r >= 2``) makes the LMI infeasible. The construction works
for one-row ``F``: a *slab* ``{x : |F x + f| <= 1}`` with ``|f| > 1``, i.e. one that contains
the cell and excludes the origin (``docs/math.md``, "Cell bounds are slabs"). Several slabs per cell are the paper's
``p = 1..n_i``: one LMI per slab, all imposed, which is valid whenever the cell lies in
their union (and in particular when each slab contains the cell).

**Automatic slabs.** For each facet ``H_k x <= h_k`` of an ``I1`` cell that excludes the
origin (``h_k < 0``), the slab is ``lo_k <= H_k x <= h_k`` where ``lo_k`` is the minimum of
``H_k x`` over the cell within the domain (an LP); facets along which the cell is unbounded
give no slab.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClpSolver, MathematicalProgram, SolutionResult

from ..errors import ModelError, ShapeError, SolverFailure
from ..validation import as_array, bound_pair
from .polyhedra import MEMBERSHIP_TOLERANCE, contains
from .pwa import PiecewiseAffineSystem

#: A facet excludes the origin when ``h_k < -ORIGIN_MARGIN * |H_k|``.
ORIGIN_MARGIN = 1e-9
#: Relative feasibility tolerance of the auxiliary LPs, in units of the polyhedron's scale.
FEASIBILITY_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class Slab:
    """The slab ``{x : |F x + f| <= 1}`` bounding cell ``mode``; ``F`` is a row, ``|f| > 1``."""

    mode: int
    F: np.ndarray
    f: float

    def matrix(self) -> np.ndarray:
        """``[F' F, F' f; f F, f^2 - 1]``: the quadratic form of (9), ``<= 0`` on the slab."""
        g = np.append(self.F, self.f)
        lifted = np.outer(g, g)
        lifted[-1, -1] -= 1.0
        return lifted

    def contains(self, x, tolerance: float = MEMBERSHIP_TOLERANCE) -> bool:
        """True when ``-1 <= F x + f <= 1`` by the membership rule of
        :func:`pwaqr_drake.model.polyhedra.contains`.

        Parameters
        ----------
        x : array_like, shape (n,)
        tolerance : float, default MEMBERSHIP_TOLERANCE
        """
        return contains(np.vstack([self.F, -self.F]), np.array([1.0 - self.f, 1.0 + self.f]), x,
                        tolerance)


def normalized_rows(H, h):
    """``{x : H x <= h}`` with unit rows: ``(H_n, h_n)``, or None when a zero row has
    ``h_k < 0`` (the polyhedron is empty); the other zero rows are dropped.

    Dividing each row by its norm makes ``h_n`` the signed distance of the facet from the
    origin, so that tolerances and solver accuracies are in units of ``x`` whatever the
    scale in which a row was written (``docs/math.md``, "Auxiliary LPs and QPs").

    Parameters
    ----------
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)
    """
    H = np.asarray(H, dtype=float)
    h = np.asarray(h, dtype=float)
    norms = np.linalg.norm(H, axis=1)
    zero = norms == 0
    if np.any(h[zero] < 0):
        return None
    return H[~zero] / norms[~zero, None], h[~zero] / norms[~zero]


def polyhedron_scale(h_n) -> float:
    """The length unit of a polyhedron with unit rows: the median nonzero facet distance
    ``|h_n|`` (1 when every facet passes through the origin). The median, not the largest,
    so that one far facet does not shrink the others below the solver's tolerance.

    Parameters
    ----------
    h_n
    """
    distances = np.abs(h_n[h_n != 0])
    return float(np.median(distances)) if len(distances) else 1.0


def column_scale(H, sweeps=8) -> np.ndarray:
    """Coordinate scales ``C`` with which ``H diag(C)`` has rows and columns of comparable
    size (Ruiz's equilibration: ``sweeps`` passes dividing rows and columns by the square root
    of their largest entry); ones for unconstrained coordinates. Writing ``x = C z`` undoes a
    change of units per coordinate, which row normalization alone does not.

    Parameters
    ----------
    H : ndarray, shape (k, n)
    sweeps : int, default 8
    """
    magnitude = np.abs(H)
    C = np.ones(H.shape[1])
    for _ in range(sweeps if magnitude.size else 0):
        rows = np.sqrt(np.max(magnitude, axis=1))
        columns = np.sqrt(np.max(magnitude, axis=0))
        rows[rows == 0], columns[columns == 0] = 1.0, 1.0
        magnitude = magnitude / rows[:, None] / columns[None, :]
        C = C / columns
    return C


def _clp(H, h, cost):
    """``min cost' y`` over ``{H y <= h}`` by CLP: ``(SolutionResult, value, y)``."""
    prog = MathematicalProgram()
    y = prog.NewContinuousVariables(H.shape[1], "y")
    if len(h):
        prog.AddLinearConstraint(H, np.full(len(h), -np.inf), h, y)
    prog.AddLinearCost(cost, 0.0, y)
    result = ClpSolver().Solve(prog)
    outcome = result.get_solution_result()
    if outcome != SolutionResult.kSolutionFound:
        return outcome, None, None
    return outcome, result.get_optimal_cost(), result.GetSolution(y)


def _empty(H, h) -> bool:
    """Whether ``{H y <= h}`` (unit rows, unit scale) is empty, by the phase-1 LP
    ``min t`` s.t. ``H y <= h + t``, ``t >= 0``, which always has an optimum.

    Raises
    ------
    SolverFailure
        The phase-1 LP does not return its optimum.
    """
    n = H.shape[1]
    lifted = np.vstack([np.hstack([H, -np.ones((len(h), 1))]), np.append(np.zeros(n), -1.0)])
    outcome, t, _ = _clp(lifted, np.append(h, 0.0), np.append(np.zeros(n), 1.0))
    if t is None:
        raise SolverFailure(f"the phase-1 LP of a polyhedron's emptiness returned {outcome.name}")
    return t > FEASIBILITY_TOLERANCE * max(1.0, float(np.max(np.abs(h), initial=0.0)))


def maximize(H, h, direction):
    """``max direction' x`` over ``{x : H x <= h}`` by a scale-free LP (CLP).

    The coordinates are equilibrated (:func:`column_scale`), the rows normalized
    (:func:`normalized_rows`), the state measured in the polyhedron's own unit
    (:func:`polyhedron_scale`) and the direction has unit norm, so that a direction of size
    ``1e-5`` or a state written in other units is not lost in the solver's tolerances; the
    value is scaled back. Infeasibility and unboundedness are confirmed by the phase-1 LP.

    Parameters
    ----------
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)
    direction : array_like, shape (n,)

    Returns
    -------
    float or None
        The maximum (0 for the zero direction), ``inf`` when unbounded, None when the
        polyhedron is empty.

    Raises
    ------
    ShapeError, ModelError
        ``H``, ``h`` or ``direction`` has the wrong shape or is not finite (nothing
        unchecked reaches the solver).
    SolverFailure
        The LP ends with any other status, or its infeasibility is not confirmed.
    """
    H = as_array(H, np.shape(H), "H")
    if H.ndim != 2:
        raise ShapeError(f"H must be a matrix; got shape {H.shape}")
    h = as_array(h, (H.shape[0],), "h")
    d = as_array(direction, (H.shape[1],), "direction")
    # x = C z (coordinates equilibrated), z = unit y; the direction in y has unit norm.
    C = column_scale(H)
    rows = normalized_rows(H * C[None, :], h)
    if rows is None:
        return None
    H_n, h_n = rows
    unit = polyhedron_scale(h_n)
    h_n = h_n / unit
    d = C * d
    size = float(np.linalg.norm(d))
    outcome, value, y = _clp(H_n, h_n, -d / size if size else d)
    if outcome == SolutionResult.kSolutionFound:
        worst = float(np.max(H_n @ y - h_n, initial=0.0))
        # CLP's own primal tolerance is 1e-7; this only catches a point that is not a solution.
        if worst <= 1e-6 * max(1.0, float(np.max(np.abs(h_n), initial=0.0))):
            return -value * size * unit if size else 0.0
        raise SolverFailure(f"a bounding LP returned a point that violates a row by {worst:.3g} "
                            "(in the polyhedron's unit)")
    if outcome in (SolutionResult.kInfeasibleConstraints, SolutionResult.kUnbounded,
                   SolutionResult.kInfeasibleOrUnbounded):
        if _empty(H_n, h_n):
            return None
        if outcome != SolutionResult.kInfeasibleConstraints:
            return np.inf
    raise SolverFailure(f"a bounding LP returned {outcome.name}"
                        + (" but its polyhedron is not empty (phase-1 LP)"
                           if outcome == SolutionResult.kInfeasibleConstraints else ""))


def support(H, h, direction) -> float:
    """``max direction' x`` over ``{x : H x <= h}`` by an LP (:func:`maximize`); ``inf`` if
    unbounded.

    Parameters
    ----------
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)
    direction : array_like, shape (n,)

    Raises
    ------
    ModelError
        The polyhedron is empty.
    SolverFailure
        From :func:`maximize`.
    """
    value = maximize(H, h, direction)
    if value is None:
        raise ModelError("the polyhedron is empty")
    return value


def bounding_box(H, h) -> tuple | None:
    """Coordinatewise ``(lower, upper)`` of ``{x : H x <= h}`` (2 n LPs; entries may be
    infinite); None when the polyhedron is empty.

    Parameters
    ----------
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)
    """
    n = np.shape(H)[1]
    upper, lower = np.empty(n), np.empty(n)
    for j, axis in enumerate(np.eye(n)):
        top = maximize(H, h, axis)
        if top is None:
            return None
        upper[j], lower[j] = top, -maximize(H, h, -axis)
    return lower, upper


def cell_region(pwa, i):
    """``(H, h)`` of cell ``i`` intersected with the domain.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    i : int
    """
    cell, domain = pwa.cells[i], pwa.domain
    return np.vstack([cell.A(), domain.A()]), np.concatenate([cell.b(), domain.b()])


def automatic_slabs(pwa: PiecewiseAffineSystem) -> dict:
    """Slabs for every ``I1`` cell, one per facet that excludes the origin (module docstring).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem

    Returns
    -------
    dict
        ``{mode: (Slab, ...)}`` for each mode in ``pwa.other_modes``.

    Raises
    ------
    ModelError
        An ``I1`` cell has no bounded slab (it is unbounded along every facet that
        excludes the origin: give a bounded domain or slabs of your own).
    """
    slabs = {}
    for i in pwa.other_modes:
        H, h = cell_region(pwa, i)
        found = []
        for row, bound in zip(pwa.cells[i].A(), pwa.cells[i].b()):
            norm = np.linalg.norm(row)
            if norm == 0 or bound >= -ORIGIN_MARGIN * norm:
                continue
            row, bound = row / norm, bound / norm
            lowest = -support(H, h, -row)
            if not np.isfinite(lowest):
                continue
            # A cell flat along the facet still needs a slab of positive width.
            lowest = min(lowest, bound - 1e-9 * abs(bound))
            center, half_width = 0.5 * (lowest + bound), 0.5 * (bound - lowest)
            found.append(Slab(mode=i, F=row / half_width, f=-center / half_width))
        if not found:
            raise ModelError(
                f"cell {i} does not contain the origin but is unbounded along every facet that "
                "excludes it, so no slab bounds it: give a bounded domain or slabs")
        slabs[i] = tuple(found)
    return slabs


def validate_slabs(pwa: PiecewiseAffineSystem, slabs: dict) -> dict:
    """Check user-given slabs and return them as ``{mode: (Slab, ...)}``.

    ``slabs`` maps each ``I1`` mode to a list of ``(F, f)`` pairs (or :class:`Slab`). A
    one-row ``F`` of length ``n`` with ``|f| > 1`` is required, and the slab must contain
    the cell within the domain (checked by two LPs).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    slabs : dict

    Raises
    ------
    ShapeError
        A mode is missing, is not in ``I1``, or ``F``/``f`` have the wrong shape; ``F`` with
        two or more rows (a full-dimensional ellipsoid) is refused with the reason.
    ModelError
        ``|f| <= 1`` (the slab contains the origin) or the slab does not contain the cell.
    """
    n = pwa.num_states
    unknown = set(slabs) - set(pwa.other_modes)
    if unknown:
        raise ShapeError(f"slabs given for modes {sorted(unknown)}, which are not in I1 "
                         f"(I1 = {pwa.other_modes})")
    checked = {}
    for i in pwa.other_modes:
        if i not in slabs or not len(slabs[i]):
            raise ShapeError(f"mode {i} is in I1 but no slab is given for it")
        H, h = cell_region(pwa, i)
        items = []
        for p, item in enumerate(slabs[i]):
            F, f = (item.F, item.f) if isinstance(item, Slab) else item
            F = np.atleast_2d(np.asarray(F, dtype=float))
            f = np.atleast_1d(np.asarray(f, dtype=float))
            if F.shape[0] >= 2:
                raise ShapeError(
                    f"mode {i}, slab {p}: F has {F.shape[0]} rows. A full-dimensional ellipsoid "
                    "{|F x + f| <= 1} makes the block beta (f f' - I) of (10)/(20) indefinite "
                    "(eigenvalue -beta), so the LMI is infeasible; use slabs (one-row F) instead")
            if F.shape != (1, n) or f.shape != (1,):
                raise ShapeError(f"mode {i}, slab {p}: F must have shape (1, {n}) and f be a "
                                 f"scalar; got F {F.shape} and f {f.shape}")
            slab = Slab(mode=i, F=F[0], f=float(f[0]))
            if abs(slab.f) <= 1.0:
                raise ModelError(f"mode {i}, slab {p}: |f| = {abs(slab.f):.3g} <= 1, so the slab "
                                 "contains the origin; (10)/(20) need |f| > 1")
            high, low = support(H, h, slab.F), -support(H, h, -slab.F)
            if not (low + slab.f >= -1.0 - 1e-9 and high + slab.f <= 1.0 + 1e-9):
                raise ModelError(f"mode {i}, slab {p}: F x + f ranges over [{low + slab.f:.3g}, "
                                 f"{high + slab.f:.3g}] on the cell, not within [-1, 1]")
            items.append(slab)
        checked[i] = tuple(items)
    return checked


def cone_rows(pwa: PiecewiseAffineSystem, modes) -> dict:
    """``{i: G_i}``: the facets of cell ``i`` through the origin (``h_k = 0`` after
    :func:`normalized_rows`), unit rows with ``G_i x <= 0`` on the cell, for each of ``modes``
    that has any. Cell ``i`` lies in the cone ``{G_i x <= 0}``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    modes : iterable of int
    """
    found = {}
    for i in modes:
        rows = normalized_rows(pwa.cells[i].A(), pwa.cells[i].b())
        if rows is None:
            continue
        H, h = rows
        through = np.abs(h) <= ORIGIN_MARGIN
        if np.any(through):
            found[i] = H[through]
    return found


def reachable_transitions(pwa: PiecewiseAffineSystem, input_lower=None,
                          input_upper=None) -> tuple:
    """The transition set ``S`` by one-step reachability: one LP per pair.

    ``(i, j)`` is kept when some ``x`` in cell ``i`` (within the domain) and some input
    ``u`` within the optional bounds reach cell ``j`` (within the domain) in one step. A pair
    is pruned only when the (scale-free) LP of :func:`maximize` confirms that no such
    ``(x, u)`` exists; an LP that fails raises rather than prune.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    input_lower, input_upper : array_like, optional

    Returns
    -------
    tuple of (int, int)
        The reachable pairs, sorted; ``len(pwa.all_transitions()) - len(result)`` pairs
        were pruned.

    Raises
    ------
    ShapeError, ModelError
        A bound has the wrong shape, is NaN, or ``lower > upper`` (``lower = +inf`` or
        ``upper = -inf`` included); infinite entries on their own side mean "no bound".
    SolverFailure
        From :func:`maximize`.
    """
    n, m = pwa.num_states, pwa.num_inputs
    lower, upper = bound_pair((np.full(m, -np.inf) if input_lower is None else input_lower,
                               np.full(m, np.inf) if input_upper is None else input_upper),
                              m, "input bounds")
    eye = np.eye(m)
    has_upper, has_lower = np.isfinite(upper), np.isfinite(lower)
    inputs = (np.hstack([np.zeros((has_upper.sum() + has_lower.sum(), n)),
                         np.vstack([eye[has_upper], -eye[has_lower]])]),
              np.concatenate([upper[has_upper], -lower[has_lower]]))
    pairs = []
    for i in range(pwa.num_modes):
        H_i, h_i = cell_region(pwa, i)
        for j in range(pwa.num_modes):
            H_j, h_j = cell_region(pwa, j)
            # In (x, u): x in cell i, u within its bounds, H_j (A_i x + B_i u + c_i) <= h_j.
            H = np.vstack([np.hstack([H_i, np.zeros((len(h_i), m))]), inputs[0],
                           np.hstack([H_j @ pwa.A[i], H_j @ pwa.B[i]])])
            h = np.concatenate([h_i, inputs[1], h_j - H_j @ pwa.c[i]])
            if maximize(H, h, np.zeros(n + m)) is not None:
                pairs.append((i, j))
    return tuple(pairs)
