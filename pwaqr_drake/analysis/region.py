"""Certified invariant regions of a result, and the constraint LMIs of the synthesis.

A certificate (:mod:`pwaqr_drake.analysis.certificate`) says that ``V`` decreases along the closed
loop while the state stays in the domain. This module says from where it does stay there,
and within which constraints (``docs/math.md``, "Certified regions"):

* :func:`certified_region` computes, for a certified result and a constraint set (the domain
  facets for the successor, input limits ``u_min <= u <= u_max``, state constraints
  ``G x <= g``), the largest level ``rho*`` such that ``L = {x in domain : V(x) <= rho*}`` is
  forward invariant and every state of ``L`` satisfies the constraints. For each cell ``i``
  and each row, the least ``V_i`` over the states of the cell that violate the row is a
  convex QP (``P_i > 0``); ``rho*`` is the least of them. The LPs
  (:func:`~pwaqr_drake.model.cells.maximize`) and QPs
  (:func:`~pwaqr_drake.model.quadratic.least_value`) are scale-free, exact to rounding, and a
  row is dropped only on a confirmed answer.
* :func:`add_constraint_lmis` imposes sufficient conditions for ``rho* >= 1`` (``>= gamma``
  for SDP4) and for given states to lie in ``L`` as LMIs in the paper's ``(W_i, Y_i)``:
  ``[b^2, r(W_i, Y_i); *, W_i] >= 0`` for each row, on the whole ellipsoid
  ``x' W_i^{-1} x <= 1``, and ``[1, x0'; x0, W_i] >= 0`` for each state that must be
  contained; :func:`cell_multipliers` then aggregates each row with its cell's facets, so
  that the recentred pass imposes it on the piece in the cell.
"""

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from ..errors import (MethodError, ModelError, OptionError, OutsideDomainError, ShapeError,
                      SolverFailure)
from ..model.cells import bounding_box, cell_region, maximize, normalized_rows, polyhedron_scale
from ..model.fingerprint import check_result
from ..model.quadratic import least_value
from ..records import CompactRepr
from ..sdp.lmi import AffineBlockMatrix
from ..validation import as_array, bound_pair, integer, real

if TYPE_CHECKING:
    # For the annotation only: synthesis imports this module, so the synthesis floor (whose
    # __init__ imports pl.py, which imports this module) must not be imported from here.
    from ..synthesis.methods import Method

#: Relative margin by which the synthesis tightens its constraint LMIs (bounds ``b`` become
#: ``(1 - margin) b``, the contained states ``x0' W^-1 x0 <= 1 - margin``), so that the exact
#: post-solve check passes without a tolerance at a solver accuracy of ~1e-9.
CONSTRAINT_MARGIN = 1e-6
#: Share of ``|b|`` that the aggregated bound of a gap row keeps (:func:`cell_multipliers`).
GAP_SLACK = 0.1

#: A row whose largest value on a cell is within this (relative) of its bound is never
#: violated there; e.g. a state constraint that coincides with a facet of the cell.
FACET_TOLERANCE = 1e-9


@dataclass(frozen=True)
class ConstraintRow:
    """One constraint row ``a_x' x + a_u' u <= b`` of a cell.

    Attributes
    ----------
    kind : str
        ``"state"`` (row ``index`` of ``G x <= g``), ``"input"`` (``u[index] <= u_max`` with
        ``side`` ``"upper"``, or ``u[index] >= u_min``), ``"successor"`` (row ``index`` of the
        domain ``D x+ <= d``, with ``x+ = A_i x + B_i u + c_i``), ``"transition"`` (the
        successor lies in cell ``index``, a pair not in ``S``) or ``"gap"`` (the successor
        lies in polyhedron ``index`` of ``gaps``, a part of the domain in no cell).
    index : int
    side : str or None
    """

    kind: str
    index: int
    side: str | None = None

    def __str__(self):
        if self.kind == "input":
            return f"input {self.index} {'<= u_max' if self.side == 'upper' else '>= u_min'}"
        if self.kind == "transition":
            return f"successor in cell {self.index} (pair not in S)"
        if self.kind == "gap":
            return f"successor in gap {self.index} (in no cell)"
        return f"{self.kind} row {self.index}"


@dataclass(frozen=True, eq=False, repr=False)
class RegionConstraints(CompactRepr):
    """Validated constraints: input limits, state constraints and states that must be in ``L``.

    Build with :meth:`from_arguments`. ``input_lower``/``input_upper`` hold ``-inf``/``inf``
    for unlimited inputs; ``G`` has no rows when there are no state constraints;
    ``must_contain`` has shape ``(p, n)``. ``multipliers`` (synthesis only,
    :func:`cell_multipliers`) maps ``(mode, row)`` to the cell multipliers ``nu >= 0`` with
    which :func:`add_constraint_lmis` aggregates that row with the cell's facets, and
    ``(mode, ("gap", k))`` to ``(r, nu)``: the row ``r`` of gap ``k`` that the successor
    violates, with the multipliers of the cell's facets and of the gap's other rows.
    ``gaps`` (synthesis only, :func:`check_gaps`) are the polyhedra of the domain in no cell.
    """

    input_lower: np.ndarray
    input_upper: np.ndarray
    G: np.ndarray
    g: np.ndarray
    must_contain: np.ndarray
    multipliers: dict = dataclasses.field(default_factory=dict)
    gaps: tuple = ()

    @classmethod
    def from_arguments(cls, pwa, input_bounds=None, state_constraints=None, must_contain=None):
        """Check the keyword arguments of :func:`certified_region` and :func:`synthesize_pl`.

        Parameters
        ----------
        pwa : PiecewiseAffineSystem
        input_bounds : (array_like, array_like), optional
            ``(u_min, u_max)``, each of shape ``(m,)``; ``u_min = -inf`` or ``u_max = inf``
            leave that side of an input unbounded.
        state_constraints : (array_like, array_like), optional
            ``(G, g)`` with ``G`` of shape ``(k, n)`` and ``g`` of shape ``(k,)``.
        must_contain : array_like, optional
            States of shape ``(p, n)``, each in the domain.

        Raises
        ------
        ShapeError
            A bound, ``G``, ``g`` or ``must_contain`` has the wrong shape, is not numeric or
            is not a pair.
        ModelError
            ``u_min > u_max``, ``u_min = +inf`` or ``u_max = -inf`` (no input satisfies
            it), a NaN bound, non-finite ``G`` or ``g``, or a state to contain outside the
            domain.
        """
        n, m = pwa.num_states, pwa.num_inputs
        lower, upper = np.full(m, -np.inf), np.full(m, np.inf)
        if input_bounds is not None:
            lower, upper = bound_pair(input_bounds, m, "input_bounds", ("u_min", "u_max"))
        G, g = np.zeros((0, n)), np.zeros(0)
        if state_constraints is not None:
            G, g = _rows(state_constraints, "state_constraints", "(G, g)", n)
        points = np.zeros((0, n))
        if must_contain is not None:
            points = _numeric(must_contain, "must_contain")
            if points.ndim != 2 or points.shape[1] != n:
                raise ShapeError(f"must_contain must have shape (p, {n}) (one state per row); "
                                 f"got {points.shape}")
            if not np.all(np.isfinite(points)):
                raise ModelError("must_contain has non-finite entries")
            for k, x in enumerate(points):
                try:
                    pwa.mode_of(x)
                except OutsideDomainError as error:
                    raise ModelError(f"must_contain: state {k} = {x} lies outside the domain "
                                     "or in no cell") from error
        return cls(input_lower=lower, input_upper=upper, G=G, g=g, must_contain=points)

    @property
    def active(self):
        """True when there is an input limit, a state constraint or a state to contain."""
        return bool(np.any(np.isfinite(self.input_lower)) or np.any(np.isfinite(self.input_upper))
                    or len(self.g) or len(self.must_contain))

    def rows(self, pwa, i):
        """The rows of cell ``i`` as ``(ConstraintRow, a_x, a_u, b)``: ``a_x' x + a_u' u <= b``.

        The successor rows ``D_r (A_i x + B_i u + c_i) <= d_r`` come from the domain facets
        and keep ``L`` inside the domain after a step (``docs/math.md``).
        """
        n, m = pwa.num_states, pwa.num_inputs
        rows = [(ConstraintRow("state", r), G_r, np.zeros(m), float(g_r))
                for r, (G_r, g_r) in enumerate(zip(self.G, self.g))]
        for k in range(m):
            e = np.eye(m)[k]
            if np.isfinite(self.input_upper[k]):
                rows.append((ConstraintRow("input", k, "upper"), np.zeros(n), e,
                             float(self.input_upper[k])))
            if np.isfinite(self.input_lower[k]):
                rows.append((ConstraintRow("input", k, "lower"), np.zeros(n), -e,
                             -float(self.input_lower[k])))
        D, d = pwa.domain.A(), pwa.domain.b()
        for r, (D_r, d_r) in enumerate(zip(D, d)):
            rows.append((ConstraintRow("successor", r), pwa.A[i].T @ D_r, pwa.B[i].T @ D_r,
                         float(d_r - D_r @ pwa.c[i])))
        return rows

    def gap_rows(self, pwa, i):
        """The conditions of mode ``i`` that keep a successor out of each gap.

        Yields ``(k, r, row, facets)`` for gap ``k = {H y <= h}`` and each of its rows ``r``:
        with ``x+ = A_i x + B_i u + c_i``, ``x+`` is outside the gap when row ``r`` is
        violated, ``H_r x+ > h_r``, which is the row ``row = (a_x, a_u, b)`` (``a_x'x + a_u'u
        <= b``, made strict by the margin of :func:`add_constraint_lmis`); it needs to hold
        only where the gap's other rows hold at ``x+``, the ``facets = (F_x, F_u, f)``
        (``F_x x + F_u u <= f``) with which it is aggregated (``docs/math.md``).
        """
        for k, (H, h) in enumerate(self.gaps):
            S_x, S_u, bound = H @ pwa.A[i], H @ pwa.B[i], h - H @ pwa.c[i]
            for r in range(len(h)):
                others = np.arange(len(h)) != r
                yield (k, r, (-S_x[r], -S_u[r], -float(bound[r])),
                       (S_x[others], S_u[others], bound[others]))

    def coupled_states(self, pwa):
        """Index sets of states that one constraint row or contained state links.

        The synthesis treats each set as coupled in
        :func:`pwaqr_drake.synthesis.pl.decoupled_groups`, so that every constraint LMI lives in
        one group (a row ``[b^2, r; r', W]`` over several groups is their sum, not separate).
        """
        sets = [np.flatnonzero(G_r) for G_r in self.G]
        if self.active:
            sets += [np.flatnonzero(D_r) for D_r in pwa.domain.A()]
        sets += [np.flatnonzero(x) for x in self.must_contain]
        if self.active:
            sets += [np.flatnonzero(np.any(H != 0, axis=0)) for H, _ in self.gaps]
        return [s for s in sets if len(s) > 1]


def check_gaps(pwa, gaps) -> tuple:
    """``gaps`` as a tuple of float pairs ``(H, h)`` (``{x : H x <= h}``), shapes checked;
    None means no gaps, like ``()``.

    Raises
    ------
    ShapeError
        ``gaps`` is not a sequence, a gap is not a pair, or ``H`` is not ``(k, n)`` with
        ``h`` of shape ``(k,)``.
    ModelError
        A gap has non-finite entries.
    """
    if gaps is None:
        gaps = ()
    if isinstance(gaps, (str, bytes, np.ndarray)) or not hasattr(gaps, "__iter__"):
        raise ShapeError(f"gaps must be a sequence of pairs (H, h) or None; got {gaps!r}")
    return tuple(_rows(gap, f"gaps[{k}]", "(H, h)", pwa.num_states)
                 for k, gap in enumerate(gaps))


def all_gaps(pwa, gaps) -> tuple:
    """The checked ``gaps`` (:func:`check_gaps`) and the parts of the domain in no cell that
    they leave (:meth:`~pwaqr_drake.model.pwa.PiecewiseAffineSystem.uncovered_pieces`): every
    polyhedron a certified region must not step into. Results record the given gaps only
    (the rest follows from the system, which their fingerprint records)."""
    return tuple(gaps) + pwa.uncovered_pieces(gaps)


def _pair(value, name, form):
    if isinstance(value, (str, bytes)):
        raise ShapeError(f"{name} must be a pair {form}; got {value!r}")
    try:
        first, second = value
    except (TypeError, ValueError) as error:
        raise ShapeError(f"{name} must be a pair {form}") from error
    return first, second


def _numeric(value, what):
    """``value`` as a float array of its own shape; ShapeError for strings, objects or
    ragged nesting (:func:`~pwaqr_drake.validation.as_array`)."""
    return as_array(value, np.shape(np.asarray(value, dtype=object)), what, finite=False)


def _rows(value, name, form, n):
    """The pair ``value = (G, g)`` (names from ``form``) of ``G x <= g``: ``G`` of shape
    ``(k, n)``, ``g`` of shape ``(k,)``, both finite.

    Raises
    ------
    ShapeError
        Not a pair, not numeric, or the wrong shapes.
    ModelError
        Non-finite entries.
    """
    G, g = _pair(value, name, form)
    G_name, g_name = form.strip("()").split(", ")
    G, g = _numeric(G, f"{name}: {G_name}"), _numeric(g, f"{name}: {g_name}")
    if G.ndim != 2 or G.shape[1] != n or g.shape != (G.shape[0],):
        raise ShapeError(f"{name}: {G_name} must have shape (k, {n}) and {g_name} (k,); got "
                         f"{G_name} {G.shape} and {g_name} {g.shape}")
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(g))):
        raise ModelError(f"{name}: {G_name} and {g_name} must be finite")
    return G, g


@dataclass(frozen=True, eq=False, repr=False)
class LevelCandidate(CompactRepr):
    """The least ``V_i`` over the states of cell ``mode`` that violate ``row``.

    ``state`` is the minimizer (the closest violating state in ``V``); ``attained_inside`` is
    True when that minimizer violates the row strictly (the row's bound is inactive in the
    QP), in which case ``L`` must exclude the level itself.
    """

    mode: int
    row: ConstraintRow
    level: float
    state: np.ndarray
    attained_inside: bool


@dataclass(frozen=True)
class CertifiedRegion:
    """The certified invariant region ``L`` of a result (:func:`certified_region`).

    ``L = {x in domain : V(x) <= rho}`` (``< rho`` when ``closed`` is False), with
    ``V(x) = x' P_i x + 2 q_i' x + r_i`` on the cell ``i = mode_of(x)`` (tie rule of
    :meth:`~pwaqr_drake.PiecewiseAffineSystem.mode_of`). Every state of ``L`` satisfies the
    constraints, its input too, and its successor lies in ``L``.

    Attributes
    ----------
    rho : float
        ``rho*``; ``inf`` when no row is violated anywhere in the domain; 0 (with ``closed``
        False, so ``L`` is empty) when a row is ``unresolved``.
    closed : bool
        False when the binding minimizer violates its row strictly (see
        :class:`LevelCandidate`); then ``L`` is the open sublevel set.
    binding : LevelCandidate or None
        The cell and row that attain ``rho``; None when ``rho`` is infinite.
    candidates : tuple of LevelCandidate
        Every finite per-cell, per-row level (sorted by level).
    pwa, law, P, q, r, constraints
        What the region was computed from.
    unresolved : tuple of str
        The rows whose LP or QP did not return a confirmed answer, with the reason; when
        there are any, nothing is certified: ``L`` is empty (``rho = 0``, open).
    """

    rho: float
    closed: bool
    binding: LevelCandidate | None
    candidates: tuple
    pwa: object
    law: object
    P: tuple
    q: tuple
    r: tuple
    constraints: RegionConstraints
    unresolved: tuple = ()

    def value(self, x):
        """``V(x)`` on the cell of ``x`` (raises ``OutsideDomainError`` outside the domain)."""
        x = np.asarray(x, dtype=float)
        i = self.pwa.mode_of(x)
        return float(x @ self.P[i] @ x + 2.0 * self.q[i] @ x + self.r[i])

    def contains(self, x):
        """True when ``x`` lies in ``L``."""
        try:
            value = self.value(x)
        except OutsideDomainError:
            return False
        return value <= self.rho if self.closed else value < self.rho

    def largest_scaling(self, direction):
        """The supremum of ``t >= 0`` such that ``s d`` lies in ``L`` for every ``0 <= s < t``.

        Computed exactly along the ray: on each cell the ``t`` with ``t d`` in the cell form an
        interval, and ``V_i(t d) <= rho`` another (a quadratic in ``t``); the segment from the
        origin is followed through their union, and each point where it changes cell is
        checked with the tie rule. 0 when the origin is not in ``L``; ``inf`` when the ray
        never leaves ``L``.

        Raises
        ------
        ShapeError
            ``direction`` does not have shape ``(n,)`` or is zero.
        ModelError
            ``direction`` has non-finite entries.
        """
        d = as_array(direction, (self.pwa.num_states,), "direction")
        if not np.any(d):
            raise ShapeError("direction must be nonzero")
        if not self.contains(np.zeros_like(d)):
            return 0.0
        intervals = []
        for i in range(self.pwa.num_modes):
            H, h = cell_region(self.pwa, i)
            lo, hi = _ray_interval(H @ d, h)
            a, b, c = d @ self.P[i] @ d, self.q[i] @ d, self.r[i] - self.rho
            if np.isinf(self.rho):
                low, high = -np.inf, np.inf
            else:
                discriminant = b * b - a * c
                if discriminant < 0 or a <= 0:
                    continue
                root = np.sqrt(discriminant)
                low, high = (-b - root) / a, (-b + root) / a
            lo, hi = max(lo, low), min(hi, high)
            if lo <= hi:
                intervals.append((lo, hi))
        reach, breaks = 0.0, []
        extended = True
        while extended and np.isfinite(reach):
            extended = False
            for lo, hi in intervals:
                if lo <= reach < hi:
                    if reach > 0:
                        breaks.append(reach)
                    reach, extended = hi, True
        for t in sorted(breaks):
            if not self.contains(t * d):
                return float(t)
        return float(reach)

    def plot_slice(self, ax=None, dims=(0, 1), point=None, limits=None, resolution=200,
                   **contour_options):
        """Draw the 2-D slice of ``L`` through ``point`` in coordinates ``dims``.

        The slice is evaluated with :meth:`contains` on a ``resolution`` x ``resolution`` grid
        over ``limits = ((lo0, hi0), (lo1, hi1))`` (the domain's bounding box when omitted);
        the binding state is marked when it lies in the slice's plane.

        Returns
        -------
        matplotlib.axes.Axes

        Raises
        ------
        OptionError
            ``dims`` is not two distinct state indices, ``resolution`` not an integer >= 2,
            or ``limits`` not increasing.
        ShapeError, ModelError
            ``point`` or ``limits`` has the wrong shape or non-finite entries.
        """
        import matplotlib.pyplot as plt

        n = self.pwa.num_states
        try:
            dims = tuple(integer(k, "dims entry", minimum=0, maximum=n - 1) for k in dims)
        except TypeError:
            raise OptionError(f"dims must be two state indices; got {dims!r}") from None
        if len(dims) != 2 or dims[0] == dims[1]:
            raise OptionError(f"dims must be two distinct state indices in [0, {n - 1}]; got "
                              f"{dims!r}")
        resolution = integer(resolution, "resolution", minimum=2)
        base = np.zeros(n) if point is None else as_array(point, (n,), "point")
        if limits is not None:
            limits = as_array(limits, (2, 2), "limits")
            if not np.all(limits[:, 0] < limits[:, 1]):
                raise OptionError(f"limits must be ((lo0, hi0), (lo1, hi1)) with lo < hi; got "
                                  f"{limits.tolist()}")
        else:
            box = bounding_box(self.pwa.domain.A(), self.pwa.domain.b())
            limits = [(box[0][k], box[1][k]) for k in dims]
            if not np.all(np.isfinite(limits)):
                raise ShapeError("the domain is unbounded in the slice: give limits")
        ax = plt.gca() if ax is None else ax
        grids = [np.linspace(lo, hi, resolution) for lo, hi in limits]
        inside = np.zeros((resolution, resolution))
        for a, u in enumerate(grids[0]):
            for b, v in enumerate(grids[1]):
                x = base.copy()
                x[list(dims)] = (u, v)
                inside[b, a] = self.contains(x)
        ax.contourf(grids[0], grids[1], inside, levels=[0.5, 1.5],
                    **({"alpha": 0.4} | contour_options))
        if self.binding is not None:
            others = [k for k in range(n) if k not in dims]
            if np.allclose(self.binding.state[others], base[others]):
                ax.plot(*self.binding.state[list(dims)], "kx")
        ax.set_xlabel(f"x[{dims[0]}]")
        ax.set_ylabel(f"x[{dims[1]}]")
        return ax

    def shortfall(self, level):
        """Why ``L`` falls short of what the constraint LMIs promise, or ``""``.

        The LMIs promise ``rho >= level`` (1, or ``gamma`` for SDP4) and that every state of
        ``constraints.must_contain`` lies in ``L``; both are checked exactly.
        """
        if self.unresolved:
            return ("the region check could not be completed (no level is certified): "
                    + "; ".join(self.unresolved))
        problems = []
        if not self.rho >= level:
            # The LMIs see a gap of the cell cover only through multipliers from a previous
            # pass (and skip it where none fit), so a gap row can bind below their level at an
            # accurate solution; any other binding row means the solve was inaccurate.
            cause = ("the constraint LMIs see gaps in the cell cover only through multipliers "
                     "from a previous solution, and not every gap"
                     if self.binding.row.kind == "gap" else "the solve is inaccurate")
            problems.append(f"the certified level rho = {self.rho:.6g} is below the level "
                            f"{level:.6g} that the constraint LMIs promise (binding: cell "
                            f"{self.binding.mode}, {self.binding.row}): {cause}")
        outside = [k for k, x in enumerate(self.constraints.must_contain) if not self.contains(x)]
        if outside:
            problems.append(f"the must_contain states {outside} lie outside the certified "
                            f"region (rho = {self.rho:.6g})")
        return "; ".join(problems)

    def summary(self):
        """One line for reports."""
        if self.unresolved:
            return (f"certified region: none ({len(self.unresolved)} rows unresolved: "
                    f"{self.unresolved[0]})")
        if self.binding is None:
            return "certified region: rho = inf (no constraint is violated in the domain)"
        return (f"certified region: rho = {self.rho:.6g} ({'closed' if self.closed else 'open'}), "
                f"binding: cell {self.binding.mode}, {self.binding.row}")


def _ray_interval(slopes, bounds):
    """``{t >= 0 : t * slopes <= bounds}`` as ``(lo, hi)`` (``lo > hi`` when empty)."""
    lo, hi = 0.0, np.inf
    for a, b in zip(slopes, bounds):
        if a > 0:
            hi = min(hi, b / a)
        elif a < 0:
            lo = max(lo, b / a)
        elif b < 0:
            return 1.0, 0.0
    return lo, hi


def _candidate(i, row, P, q, r, H, h, violating, strict, unit):
    """The :class:`LevelCandidate` of one row on one cell: the QP over ``{H x <= h}`` plus the
    ``violating`` rows ``(C, e)`` (``C x <= e``), or None when an LP confirms that set empty.

    ``strict`` says whether the last violating row is the complement of a non-strict
    constraint (then a minimizer strictly inside it, by more than :data:`FACET_TOLERANCE`
    of the cell's length ``unit``, is attained inside the violating set).

    Raises
    ------
    SolverFailure
        The QP fails (:func:`~pwaqr_drake.model.quadratic.least_value`): no level can be read.
    """
    C, e = violating
    minimum = least_value(P, q, r, np.vstack([H, C]), np.concatenate([h, e]))
    if minimum.status == "infeasible":
        return None
    if minimum.status != "optimal":
        raise SolverFailure(f"its level QP {'failed' if minimum.reason else 'is unbounded'}"
                            + (f" ({minimum.reason})" if minimum.reason else ""))
    state = minimum.state
    inside = True
    if strict:
        norm = float(np.linalg.norm(C[-1]))
        slack = e[-1] - C[-1] @ state
        inside = bool(slack > FACET_TOLERANCE * (norm * unit + abs(e[-1])))
    return LevelCandidate(mode=i, row=row, level=minimum.value, state=state,
                          attained_inside=inside)


def _cell_levels(pwa, i, law, P, q, r, allowed, constraints, gaps, unresolved):
    """The :class:`LevelCandidate` of every row of cell ``i`` (:func:`region_from_parts`);
    a row whose LP or QP fails is appended to ``unresolved`` with the reason."""
    H, h = cell_region(pwa, i)
    try:
        if maximize(H, h, np.zeros(pwa.num_states)) is None:
            return []
    except SolverFailure as error:
        unresolved.append(f"cell {i}: {error}")
        return []
    unit = polyhedron_scale(normalized_rows(H, h)[1])
    K, b = law.K[i], law.b[i]
    closed_map = pwa.A[i] + pwa.B[i] @ K
    offset = pwa.B[i] @ b + pwa.c[i]
    checks = []
    for row, a_x, a_u, bound in constraints.rows(pwa, i):
        # The row in x: (a_x + K' a_u)' x <= bound - a_u' b.
        a = a_x + K.T @ a_u
        checks.append((row, a, bound - a_u @ b))
    # A successor in a cell j with (i, j) not in S is not covered by the decrease.
    checks += [(ConstraintRow("transition", j),) + cell_region(pwa, j)
               for j in range(pwa.num_modes) if (i, j) not in allowed]
    # A successor in a gap lies in no cell: no mode, no decrease (treated as open).
    checks += [(ConstraintRow("gap", k), H_g, h_g) for k, (H_g, h_g) in enumerate(gaps)]
    found = []
    for row, G, g in checks:
        try:
            if row.kind in ("transition", "gap"):
                candidate = _candidate(i, row, P[i], q[i], r[i], H, h,
                                       (G @ closed_map, g - G @ offset), False, unit)
            else:
                # Relative to the row's size on the cell: a row that coincides with a facet
                # (top = limit up to rounding) is never violated, whatever its units.
                top = maximize(H, h, G)
                if top <= g + FACET_TOLERANCE * (np.linalg.norm(G) * unit + abs(g)):
                    continue
                candidate = _candidate(i, row, P[i], q[i], r[i], H, h,
                                       (-G[None, :], np.array([-g])), True, unit)
        except SolverFailure as error:
            unresolved.append(f"cell {i}, {row}: {error}")
            continue
        if candidate is not None:
            found.append(candidate)
    return found


def region_from_parts(pwa, law, P, q, r, transitions, constraints, gaps=()):
    """:class:`CertifiedRegion` of ``V = x'P_i x + 2 q_i'x + r_i`` and the law ``u = K_i x + b_i``.

    The lower-level form of :func:`certified_region` (used by the synthesis' post-solve
    check before its result exists). The decrease of ``V`` is assumed certified. ``gaps``:
    polyhedra ``(H, h)`` of the domain that no cell covers (:func:`certified_region`). Every
    LP and QP is scale-free and a row is dropped only on a confirmed answer; when one fails,
    the region is empty (``rho = 0``, open) and ``unresolved`` says which and why.
    """
    candidates, unresolved = [], []
    allowed = set(transitions)
    for i in range(pwa.num_modes):
        candidates += _cell_levels(pwa, i, law, P, q, r, allowed, constraints, gaps, unresolved)
    candidates.sort(key=lambda candidate: candidate.level)
    binding = candidates[0] if candidates and not unresolved else None
    rho = binding.level if binding else (0.0 if unresolved else np.inf)
    closed = not unresolved and not any(c.attained_inside for c in candidates if c.level <= rho)
    return CertifiedRegion(rho=rho, closed=closed, binding=binding, candidates=tuple(candidates),
                           pwa=pwa, law=law, P=tuple(P), q=tuple(q), r=tuple(r),
                           constraints=constraints, unresolved=tuple(unresolved))


def certified_region(result, pwa, input_bounds=None, state_constraints=None, gaps=()):
    """The certified invariant region ``L`` of a synthesized controller.

    ``rho*`` is the largest level such that ``L = {x in domain : V(x) <= rho*}`` satisfies the
    constraints and is forward invariant (derivation in ``docs/math.md``): for each cell ``i``
    and each row (a state constraint, an input limit on ``u = K_i x + b_i``, a domain facet
    on the successor, a successor cell ``j`` with ``(i, j)`` not in ``S``), the least ``V_i``
    over the states of the cell that violate the row (a convex QP); ``rho*`` is their
    minimum.

    Parameters
    ----------
    result : PLSynthesisResult or PWASynthesisResult
        A certified result (``success``); ``V = x'P_i x`` (PL) or ``x'P_i x + 2 q_i'x + r_i``.
    pwa : PiecewiseAffineSystem
        The system the result was synthesized for.
    input_bounds : (array_like, array_like), optional
        ``(u_min, u_max)``, each of shape ``(m,)``; entries may be infinite.
    state_constraints : (array_like, array_like), optional
        ``(G, g)``: ``G x <= g`` must hold on ``L`` (e.g. friction cones).
    gaps : sequence of (array_like, array_like), optional
        Polyhedra ``{x : H x <= h}`` whose union contains every state of the domain that lies
        in no cell (e.g. a hand on a wall outside its friction cone, where a plant slides).
        The invariance argument needs every successor in a cell; when the cells do not cover
        the domain, each gap adds a row ``x+ in gap`` per cell (an open level, like a pair
        not in ``S``). Without gaps (``()`` or None) the cells are assumed to cover the
        domain.

    Returns
    -------
    CertifiedRegion

    Raises
    ------
    MethodError
        The result carries no certified controller.
    ShapeError, ModelError
        Bad constraints (:meth:`RegionConstraints.from_arguments`) or gaps
        (:func:`check_gaps`).
    SolverFailure
        An LP or QP of a row did not return a confirmed answer (the message names the cell,
        the row and the solver's status): no level can be certified.
    MismatchError
        ``result`` certifies another system, or was synthesized with gaps that ``gaps``
        lacks (:mod:`pwaqr_drake.model.fingerprint`).
    """
    if result.law is None:
        raise MethodError(f"the result carries no certified controller: {result.message}")
    constraints = RegionConstraints.from_arguments(pwa, input_bounds, state_constraints)
    given = check_gaps(pwa, gaps)
    check_result(result, pwa, gaps=given, what="certified_region: the result")
    q, r = result.q, result.r
    gaps = all_gaps(pwa, given)
    region = region_from_parts(pwa, result.law, result.P, q, r, result.transitions,
                               dataclasses.replace(constraints, gaps=gaps), gaps)
    if region.unresolved:
        raise SolverFailure(region.shortfall(np.inf))
    return region


def synthesis_constraints(pwa, method: "Method", x0, input_bounds, state_constraints,
                          must_contain, region_level, gaps=()):
    """The constraints of :func:`~pwaqr_drake.synthesize_pl` and the level of their LMIs.

    Returns ``(constraints, level)``: ``level`` is the ``level`` argument of
    :func:`add_constraint_lmis` (``region_level``, default 1; 1 for SDP4/SDP4*, whose
    ellipsoid ``x' W^-1 x <= 1`` is ``{V <= gamma}``). For SDP4 with constraints ``x0`` joins
    ``must_contain``: its region is ``{V <= gamma}``, which (22) makes contain ``x0``. The
    ``gaps`` (:func:`check_gaps`) join the constraints, for :func:`cell_multipliers`.

    Raises
    ------
    MethodError
        Constraints given to ``"stabilize"`` (its normalization ``W_i <= I`` fixes the scale
        the constraints need); ``region_level`` without constraints or with SDP4.
    OptionError
        ``region_level`` is not a finite positive real.
    ShapeError, ModelError
        From :meth:`RegionConstraints.from_arguments`.
    """
    constraints = RegionConstraints.from_arguments(pwa, input_bounds, state_constraints,
                                                   must_contain)
    if constraints.active and not method.certifies_cost:
        raise MethodError("'stabilize' normalizes W_i <= I, which fixes the scale the region "
                          "constraints need; use a cost method (e.g. SDP4) with constraints")
    scaled = method.gamma_scaling
    if region_level is not None and (scaled or not constraints.active):
        raise MethodError("region_level goes with input_bounds/state_constraints/must_contain "
                          "and a method with P = W^-1; SDP4 certifies the level gamma")
    level = 1.0 if region_level is None else real(region_level, "region_level", lower=0.0,
                                                       strict=True)
    if constraints.active and scaled:
        constraints = dataclasses.replace(
            constraints, must_contain=np.vstack([constraints.must_contain, x0]))
    return dataclasses.replace(constraints, gaps=all_gaps(pwa, check_gaps(pwa, gaps))), level


def check_region(pwa, law, P, transitions, constraints, level, gaps=()):
    """The post-solve check of a constrained PL synthesis: ``(region, problem)``.

    ``region`` is the exact :class:`CertifiedRegion` of ``V = x'P_i x`` and ``law`` (bounded
    by the ``gaps`` of the cell cover, as in :func:`certified_region`); ``problem`` is
    :meth:`CertifiedRegion.shortfall` at ``level`` (``""`` when it passes).
    """
    n, s = pwa.num_states, pwa.num_modes
    region = region_from_parts(pwa, law, P, (np.zeros(n),) * s, (0.0,) * s, transitions,
                               constraints, gaps)
    return region, region.shortfall(level)


def _aggregate(nu, facets, a_x, a_u, bound, groups):
    """``(a_x - F_x'nu, a_u - F_u'nu, b - nu'f)``: the row aggregated with ``facets``
    ``(F_x, F_u, f)``, i.e. ``F_x x + F_u u <= f`` (a cell's facets have ``F_u = 0``).

    Where the facets hold, ``a_x'x + a_u'u <= (a_x - F_x'nu)'x + (a_u - F_u'nu)'u + nu'f``, so
    the aggregated row on the whole ellipsoid implies the row on the part of it where the
    facets hold, for any ``nu >= 0``. Facets that would link the row to another group are
    dropped (``nu = 0`` there is equally valid); the bound may come out non-positive (the
    caller decides).
    """
    F_x, F_u, f = facets
    own = {g for g, (x, u) in enumerate(groups) if np.any(a_x[x]) or np.any(a_u[u])}
    states = np.concatenate([groups[g][0] for g in own]) if own else np.zeros(0, int)
    inputs = np.concatenate([groups[g][1] for g in own]) if own else np.zeros(0, int)
    outside_x = np.ones(F_x.shape[1], bool)
    outside_x[states] = False
    outside_u = np.ones(F_u.shape[1], bool)
    outside_u[inputs] = False
    linking = np.any(F_x[:, outside_x] != 0, axis=1) | np.any(F_u[:, outside_u] != 0, axis=1)
    nu = np.where(linking, 0.0, nu)
    return a_x - F_x.T @ nu, a_u - F_u.T @ nu, bound - nu @ f


def _cell_facets(pwa, i):
    """The facets ``(F_x, F_u, f)`` of cell ``i`` within the domain (no input part)."""
    H, h = cell_region(pwa, i)
    return H, np.zeros((len(h), pwa.num_inputs)), h


def _stack(*facets):
    return tuple(np.concatenate(parts) for parts in zip(*facets))


def _least_bound(alpha, F, f, factor, cap=None):
    """``min_(nu >= 0) |L'(alpha - F'nu)| + nu'f`` with ``L L' = level W_i`` (an SOCP,
    Clarabel): the largest ``alpha'x`` on the ellipsoid ``x' W_i^-1 x <= level`` where
    ``F x <= f``, by Lagrange duality; with ``cap``, over the ``nu`` with ``nu'f <= cap``.
    Returns ``(value, nu)``, or None when it fails."""
    prog = MathematicalProgram()
    t = prog.NewContinuousVariables(1, "t")
    nu = prog.NewContinuousVariables(len(f), "nu")
    prog.AddBoundingBoxConstraint(0.0, np.inf, nu)
    if cap is not None:
        prog.AddLinearConstraint(f[None, :], -np.inf, cap, nu)
    lorentz = np.zeros((1 + len(alpha), 1 + len(f)))
    lorentz[0, 0] = 1.0
    lorentz[1:, 1:] = -factor.T @ F.T
    prog.AddLorentzConeConstraint(lorentz, np.concatenate([[0.0], factor.T @ alpha]),
                                  np.concatenate([t, nu]))
    prog.AddLinearCost(np.concatenate([[1.0], f]), 0.0, np.concatenate([t, nu]))
    result = ClarabelSolver().Solve(prog)
    if not result.is_success():
        return None
    return float(result.get_optimal_cost()), np.maximum(result.GetSolution(nu), 0.0)


def cell_multipliers(pwa, constraints, W, Y, level=1.0):
    """``constraints`` with the best cell multipliers for the solution ``(W, Y)``.

    For mode ``i`` and row ``alpha'x <= beta`` (``alpha = a_x + K_i'a_u``, ``K_i = Y_i W_i^-1``),
    the largest ``alpha'x`` over ``{x' W_i^-1 x <= level} ∩ X_i`` is, by Lagrange duality,
    ``min_(nu >= 0) sqrt(level (alpha - H'nu)' W_i (alpha - H'nu)) + nu'h`` (a small SOCP,
    solved by Clarabel); its minimizer ``nu`` aggregates the row with the cell's facets in the
    next pass (``docs/math.md``). ``(W, Y)`` stays feasible for these aggregated rows (up to
    the margin of :func:`add_constraint_lmis`), so they do not cut it off. Rows whose SOCP
    fails keep ``nu = 0``.

    For each gap of ``constraints.gaps`` and mode, the row of the gap that the successor is
    made to violate (:meth:`RegionConstraints.gap_rows`) is the one with the most slack at
    ``(W, Y)`` (in the row's own units), aggregated with the cell's facets and the gap's other
    rows, with multipliers that keep :data:`GAP_SLACK` of its bound. Where that cap binds the
    multipliers are not the minimizer, and ``(W, Y)`` itself may violate the aggregated row
    (then the next pass can be infeasible, and the synthesis keeps the previous pass). A gap
    none of whose rows admits such multipliers, or whose bound the dropping of facets of
    other groups makes non-positive (:func:`add_constraint_lmis`), is left to the post-solve
    check.
    """
    multipliers = {}
    for i in range(pwa.num_modes):
        cell = _cell_facets(pwa, i)
        K = np.linalg.solve(W[i], Y[i].T).T
        factor = np.linalg.cholesky(level * 0.5 * (W[i] + W[i].T))
        for k, (_, a_x, a_u, _) in enumerate(constraints.rows(pwa, i)):
            found = _least_bound(a_x + K.T @ a_u, cell[0], cell[2], factor)
            if found is not None:
                multipliers[(i, k)] = found[1]
        best = {}
        for k, r, (a_x, a_u, b), others in constraints.gap_rows(pwa, i):
            F_x, F_u, f = _stack(cell, others)
            # The aggregated bound b - nu'f must stay positive (the origin lies in every
            # ellipsoid); keeping a tenth of |b| leaves the next pass room to satisfy it
            # where (W, Y) does not.
            found = _least_bound(a_x + K.T @ a_u, F_x + F_u @ K, f, factor,
                                 cap=b - GAP_SLACK * abs(b))
            if found is None or not b - found[1] @ f > 0:
                continue
            if k not in best or found[0] - b < best[k][0]:
                best[k] = (found[0] - b, r, found[1])
        for k, (_, r, nu) in best.items():
            multipliers[(i, ("gap", k))] = (r, nu)
    return dataclasses.replace(constraints, multipliers=multipliers)


def add_constraint_lmis(prog, pwa, constraints, W, Y, T, groups, level=1.0):
    """Add the constraint LMIs of ``docs/math.md`` to a synthesis program.

    In the recentred variables ``W_i = T_i W'_i T_i'``, ``Y_i = Y'_i T_i'`` (one
    :class:`~pwaqr_drake.sdp.lmi.MatrixVariable` per mode and group in ``W[i][g]``, ``Y[i][g]``),
    each row ``a_x' x + a_u' u <= b`` of mode ``i`` holds on the ellipsoid
    ``x' W_i^{-1} x <= level`` when ``[W'_i, r'/beta; r/beta, 1/level] >= 0`` with
    ``r = a_x' T_i W'_i + a_u' Y'_i`` and ``beta = (1 - m) b`` (the largest ``a'x`` on it is
    ``sqrt(level r W'^-1 r')``), and a state ``x0`` of mode ``i = mode_of(x0)`` lies in it
    when ``[1 - m, z'; z, W'_i] >= 0`` with ``z = T_i^-1 x0 / sqrt(level)``; ``m`` is
    :data:`CONSTRAINT_MARGIN`. With ``P_i = W_i^{-1}`` that ellipsoid is ``{V_i <= level}``;
    with SDP4's ``P_i = gamma W_i^{-1}`` and ``level = 1`` it is ``{V_i <= gamma}``. Rows with
    ``constraints.multipliers`` are first aggregated with the cell's facets (:func:`_aggregate`),
    which imposes them on the piece in the cell rather than on the whole ellipsoid. The gaps
    of ``constraints.gaps`` enter only with multipliers (a successor row of a gap excludes the
    origin): per mode and gap, its chosen row aggregated with the cell's facets and the gap's
    other rows (:meth:`RegionConstraints.gap_rows`).

    Raises
    ------
    MethodError
        A row's bound ``b`` is not positive in some mode (the origin, which every ellipsoid
        contains, violates it), or a row spans several groups (the groups were built without
        :meth:`RegionConstraints.coupled_states`).
    """
    for i in range(pwa.num_modes):
        cell = _cell_facets(pwa, i)
        for k, (row, a_x, a_u, bound) in enumerate(constraints.rows(pwa, i)):
            nu = constraints.multipliers.get((i, k))
            if nu is not None:
                aggregated = _aggregate(nu, cell, a_x, a_u, bound, groups)
                if aggregated[2] > 0:
                    a_x, a_u, bound = aggregated
            if not bound > 0:
                raise MethodError(
                    f"mode {i}: the {row} has bound {bound:.3g} <= 0 at the origin, so no "
                    "ellipsoid x' W_i^-1 x <= 1 satisfies it (constraint LMIs need the origin "
                    "strictly inside every constraint)")
            _add_row_lmi(prog, i, row, a_x, a_u, bound, W, Y, T, groups, level)
        for k, r, (a_x, a_u, bound), others in constraints.gap_rows(pwa, i):
            chosen = constraints.multipliers.get((i, ("gap", k)))
            if chosen is None or chosen[0] != r:
                continue
            a_x, a_u, bound = _aggregate(chosen[1], _stack(cell, others), a_x, a_u, bound,
                                         groups)
            if bound > 0:
                _add_row_lmi(prog, i, ConstraintRow("gap", k), a_x, a_u, bound, W, Y, T,
                             groups, level)
    scale = 1.0 - CONSTRAINT_MARGIN
    for k, x0 in enumerate(constraints.must_contain):
        i = pwa.mode_of(x0)
        z = np.linalg.solve(T[i], x0)
        touched = [g for g, (x, _) in enumerate(groups) if np.any(z[x])]
        if len(touched) > 1:
            raise MethodError(f"must_contain state {k} spans the groups {touched}")
        for g in touched:
            x = groups[g][0]
            block = AffineBlockMatrix([1, len(x)])
            block.add_constant(0, 0, np.array([[scale]]))
            block.add_constant(1, 0, z[x][:, None] / np.sqrt(level))
            block.add(1, 1, W[i][g])
            block.bind(prog)


def _add_row_lmi(prog, i, row, a_x, a_u, bound, W, Y, T, groups, level):
    """``[W'_i, r'/beta; r/beta, 1/level] >= 0`` for the row ``a_x'x + a_u'u <= bound`` of
    mode ``i`` (:func:`add_constraint_lmis`), in the one group it touches."""
    a_x = T[i].T @ a_x
    touched = [g for g, (x, u) in enumerate(groups) if np.any(a_x[x]) or np.any(a_u[u])]
    if len(touched) > 1:
        raise MethodError(f"mode {i}: the {row} spans the groups {touched}")
    for g in touched:
        x, u = groups[g]
        # [W', r'/beta; r/beta, 1/level] with beta = (1 - m) b, the scalar last so that r
        # is a lower block; dividing by beta keeps the entries of order 1 (with b^2 in the
        # corner, a small bound drowns in the solver's tolerance).
        beta = (1.0 - CONSTRAINT_MARGIN) * bound
        block = AffineBlockMatrix([len(x), 1])
        block.add(0, 0, W[i][g])
        block.add(1, 0, W[i][g], left=a_x[x][None, :] / beta)
        block.add(1, 0, Y[i][g], left=a_u[u][None, :] / beta)
        block.add_constant(1, 1, np.array([[1.0 / level]]))
        block.bind(prog)
