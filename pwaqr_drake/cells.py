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
from pydrake.solvers import ClpSolver, MathematicalProgram, SolutionResult, Solve

from .errors import ModelError, ShapeError
from .polyhedra import MEMBERSHIP_TOLERANCE, contains
from .pwa import PiecewiseAffineSystem

#: A facet excludes the origin when ``h_k < -ORIGIN_MARGIN * |H_k|``.
ORIGIN_MARGIN = 1e-9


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
        :func:`pwaqr_drake.polyhedra.contains`."""
        return contains(np.vstack([self.F, -self.F]), np.array([1.0 - self.f, 1.0 + self.f]), x,
                        tolerance)


def _maximize(H, h, direction):
    """``max direction' x`` over ``{x : H x <= h}`` by an LP (CLP): a float, ``inf`` when
    unbounded, None when the polyhedron is empty."""
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(H.shape[1], "x")
    if H.shape[0]:
        prog.AddLinearConstraint(H, np.full(len(h), -np.inf), h, x)
    prog.AddLinearCost(-np.asarray(direction, dtype=float), 0.0, x)
    result = ClpSolver().Solve(prog)
    outcome = result.get_solution_result()
    if outcome == SolutionResult.kInfeasibleOrUnbounded:
        # Tell the two apart with the feasibility problem (the zero direction).
        return None if _maximize(H, h, np.zeros(H.shape[1])) is None else np.inf
    if outcome == SolutionResult.kUnbounded:
        return np.inf
    if outcome == SolutionResult.kInfeasibleConstraints:
        return None
    if not result.is_success():
        raise ModelError(f"a bounding LP failed: {outcome.name}")
    return -result.get_optimal_cost()


def support(H, h, direction) -> float:
    """``max direction' x`` over ``{x : H x <= h}`` by an LP; ``inf`` if unbounded.

    Raises
    ------
    ModelError
        The polyhedron is empty.
    """
    value = _maximize(H, h, direction)
    if value is None:
        raise ModelError("the polyhedron is empty")
    return value


def bounding_box(H, h) -> tuple | None:
    """Coordinatewise ``(lower, upper)`` of ``{x : H x <= h}`` (2 n LPs; entries may be
    infinite); None when the polyhedron is empty."""
    n = H.shape[1]
    upper, lower = np.empty(n), np.empty(n)
    for j, axis in enumerate(np.eye(n)):
        top = _maximize(H, h, axis)
        if top is None:
            return None
        upper[j], lower[j] = top, -_maximize(H, h, -axis)
    return lower, upper


def _region(pwa, i):
    """``(H, h)`` of cell ``i`` intersected with the domain."""
    cell, domain = pwa.cells[i], pwa.domain
    return np.vstack([cell.A(), domain.A()]), np.concatenate([cell.b(), domain.b()])


def automatic_slabs(pwa: PiecewiseAffineSystem) -> dict:
    """Slabs for every ``I1`` cell, one per facet that excludes the origin (module docstring).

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
        H, h = _region(pwa, i)
        found = []
        for row, bound in zip(pwa.cells[i].A(), pwa.cells[i].b()):
            norm = np.linalg.norm(row)
            if norm == 0 or bound >= -ORIGIN_MARGIN * norm:
                continue
            row, bound = row / norm, bound / norm
            lowest = -support(H, h, -row)
            if not np.isfinite(lowest):
                continue
            lowest = min(lowest, bound - 1e-9)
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
        H, h = _region(pwa, i)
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


def reachable_transitions(pwa: PiecewiseAffineSystem, input_lower=None,
                          input_upper=None) -> tuple:
    """The transition set ``S`` by one-step reachability: one LP per pair.

    ``(i, j)`` is kept when some ``x`` in cell ``i`` (within the domain) and some input
    ``u`` within the optional bounds reach cell ``j`` (within the domain) in one step.

    Returns
    -------
    tuple of (int, int)
        The reachable pairs, sorted; ``len(pwa.all_transitions()) - len(result)`` pairs
        were pruned.
    """
    n, m = pwa.num_states, pwa.num_inputs
    lower = np.full(m, -np.inf) if input_lower is None else np.asarray(input_lower, dtype=float)
    upper = np.full(m, np.inf) if input_upper is None else np.asarray(input_upper, dtype=float)
    if lower.shape != (m,) or upper.shape != (m,):
        raise ShapeError(f"input bounds must have shape ({m},); got {lower.shape} and {upper.shape}")
    pairs = []
    for i in range(pwa.num_modes):
        H_i, h_i = _region(pwa, i)
        for j in range(pwa.num_modes):
            H_j, h_j = _region(pwa, j)
            prog = MathematicalProgram()
            x = prog.NewContinuousVariables(n, "x")
            u = prog.NewContinuousVariables(m, "u")
            prog.AddLinearConstraint(H_i, np.full(len(h_i), -np.inf), h_i, x)
            prog.AddBoundingBoxConstraint(lower, upper, u)
            # H_j (A x + B u + c) <= h_j
            prog.AddLinearConstraint(np.hstack([H_j @ pwa.A[i], H_j @ pwa.B[i]]),
                                     np.full(len(h_j), -np.inf), h_j - H_j @ pwa.c[i],
                                     np.concatenate([x, u]))
            if Solve(prog).is_success():
                pairs.append((i, j))
    return tuple(pairs)
