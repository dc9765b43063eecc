"""Certified invariant regions of a result: the post-solve region of ``V``.

A certificate (:mod:`pwaqr_drake.analysis.certificate`) says that ``V`` decreases along the closed
loop while the state stays in the domain. This module says from where it does stay there,
and within which constraints (``docs/math.md``, "Certified regions"):
:func:`certified_region` computes, for a certified result and a constraint set
(:mod:`pwaqr_drake.analysis.constraints`: the domain facets for the successor, input limits
``u_min <= u <= u_max``, state constraints ``G x <= g``), the largest level ``rho*`` such
that ``L = {x in domain : V(x) <= rho*}`` is forward invariant and every state of ``L``
satisfies the constraints. For each cell ``i`` and each row, the least ``V_i`` over the
states of the cell that violate the row is a convex QP (``P_i > 0``); ``rho*`` is the least
of them. The LPs (:func:`~pwaqr_drake.model.cells.maximize`) and QPs
(:func:`~pwaqr_drake.model.quadratic.least_value`) are scale-free, exact to rounding, and a
row is dropped only on a confirmed answer. The synthesis imposes sufficient conditions for
such a level as LMIs (:mod:`pwaqr_drake.synthesis.constraint_lmis`) and checks its solution
here.
"""

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MethodError, OptionError, OutsideDomainError, ShapeError, SolverFailure
from ..model.cells import bounding_box, cell_region, maximize, normalized_rows, polyhedron_scale
from ..model.control import PiecewiseAffineControlLaw
from ..model.fingerprint import Fingerprint, check_result
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.quadratic import PiecewiseQuadratic, QuadraticParts, least_value
from ..model.rays import first_exit, quadratic_breakpoints, ray_pieces, row_breakpoints
from ..records import CompactRepr, SolveStatus
from ..validation import as_array, index_pair, integer
from .constraints import ConstraintRow, RegionConstraints, RowKind, all_gaps, check_gaps

if TYPE_CHECKING:
    # For the annotation only: matplotlib is imported where a slice is drawn.
    from matplotlib.axes import Axes

#: A row whose largest value on a cell is within this (relative) of its bound is never
#: violated there; e.g. a state constraint that coincides with a facet of the cell.
FACET_TOLERANCE = 1e-9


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


@dataclass(frozen=True, eq=False, repr=False)
class CertifiedRegion(QuadraticParts, CompactRepr):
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
    pwa, law, V, constraints
        What the region was computed from (``V`` a
        :class:`~pwaqr_drake.model.quadratic.PiecewiseQuadratic`; :attr:`P`, :attr:`q`,
        :attr:`r` are its parts).
    unresolved : tuple of str
        The rows whose LP or QP did not return a confirmed answer, with the reason; when
        there are any, nothing is certified: ``L`` is empty (``rho = 0``, open).
    """

    rho: float
    closed: bool
    binding: LevelCandidate | None
    candidates: tuple
    pwa: PiecewiseAffineSystem
    law: PiecewiseAffineControlLaw
    V: PiecewiseQuadratic
    constraints: RegionConstraints
    unresolved: tuple = ()

    def value(self, x: ArrayLike) -> float:
        """``V(x)`` on the cell of ``x`` (raises ``OutsideDomainError`` outside the domain,
        ``ShapeError`` for anything but ``n`` numbers).

        Parameters
        ----------
        x : (n,) array_like
        """
        x = as_array(x, (self.pwa.num_states,), "state x")
        return self.V.value(x, self.pwa.mode_of(x))

    def contains(self, x: ArrayLike) -> bool:
        """True when ``x`` lies in ``L``.

        Parameters
        ----------
        x : array_like
        """
        try:
            value = self.value(x)
        except OutsideDomainError:
            return False
        return value <= self.rho if self.closed else value < self.rho

    def largest_scaling(self, direction: ArrayLike) -> float:
        """The supremum of ``t >= 0`` such that ``s d`` lies in ``L`` for every ``0 <= s < t``.

        Exact along the ray (:mod:`pwaqr_drake.model.rays`): the ray is cut wherever a row of
        a cell or of the domain changes its verdict under the membership rule, or a
        ``V_i(t d)`` crosses ``rho``; between two cuts the cell of the point (the tie rule
        of :meth:`~pwaqr_drake.PiecewiseAffineSystem.mode_of`, lowest index on a shared
        face) and its value's side of ``rho`` are constant, so :meth:`contains` at every cut
        and at one point between each pair decides the whole ray. 0 when the origin is not
        in ``L``; ``inf`` when the ray never leaves ``L``.

        Parameters
        ----------
        direction : array_like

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
        cuts = [quadratic_breakpoints(self.P[i], self.q[i], self.r[i], self.rho, d)
                for i in range(self.pwa.num_modes)]
        cuts += [row_breakpoints(*cell_region(self.pwa, i), d) for i in range(self.pwa.num_modes)]
        return first_exit(ray_pieces(np.concatenate(cuts)), lambda t, *_: self.contains(t * d))

    def plot_slice(self, ax: "Axes | None" = None, dims: tuple = (0, 1),
                   point: ArrayLike | None = None, limits: ArrayLike | None = None,
                   resolution: int = 200, **contour_options) -> "Axes":
        """Draw the 2-D slice of ``L`` through ``point`` in coordinates ``dims``.

        The slice is evaluated with :meth:`contains` on a ``resolution`` x ``resolution`` grid
        over ``limits = ((lo0, hi0), (lo1, hi1))`` (the domain's bounding box when omitted);
        the binding state is marked when it lies in the slice's plane.

        Parameters
        ----------
        ax : Axes or None, optional
        dims : tuple, default (0, 1)
        point, limits : array_like, optional
        resolution : int, default 200
        **contour_options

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
        dims = index_pair(dims, n)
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

    def shortfall(self, level: float) -> str:
        """Why ``L`` falls short of what the constraint LMIs promise, or ``""``.

        The LMIs promise ``rho >= level`` (1, or ``gamma`` for SDP4) and that every state of
        ``constraints.must_contain`` lies in ``L``; both are checked exactly.

        Parameters
        ----------
        level : float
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
                     if self.binding.row.kind is RowKind.GAP else "the solve is inaccurate")
            problems.append(f"the certified level rho = {self.rho:.6g} is below the level "
                            f"{level:.6g} that the constraint LMIs promise (binding: cell "
                            f"{self.binding.mode}, {self.binding.row}): {cause}")
        outside = [k for k, x in enumerate(self.constraints.must_contain) if not self.contains(x)]
        if outside:
            problems.append(f"the must_contain states {outside} lie outside the certified "
                            f"region (rho = {self.rho:.6g})")
        return "; ".join(problems)

    def summary(self) -> str:
        """One line for reports."""
        if self.unresolved:
            return (f"certified region: none ({len(self.unresolved)} rows unresolved: "
                    f"{self.unresolved[0]})")
        if self.binding is None:
            return "certified region: rho = inf (no constraint is violated in the domain)"
        return (f"certified region: rho = {self.rho:.6g} ({'closed' if self.closed else 'open'}), "
                f"binding: cell {self.binding.mode}, {self.binding.row}")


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
    if minimum.status is SolveStatus.INFEASIBLE:
        return None
    if minimum.status is not SolveStatus.OPTIMAL:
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
    checks += [(ConstraintRow(RowKind.TRANSITION, j),) + cell_region(pwa, j)
               for j in range(pwa.num_modes) if (i, j) not in allowed]
    # A successor in a gap lies in no cell: no mode, no decrease (treated as open).
    checks += [(ConstraintRow(RowKind.GAP, k), H_g, h_g) for k, (H_g, h_g) in enumerate(gaps)]
    found = []
    for row, G, g in checks:
        try:
            if row.kind in (RowKind.TRANSITION, RowKind.GAP):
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


def region_from_parts(pwa: PiecewiseAffineSystem, law: PiecewiseAffineControlLaw,
                      V: PiecewiseQuadratic, transitions: Sequence[tuple[int, int]],
                      constraints: RegionConstraints, gaps: tuple = ()) -> "CertifiedRegion":
    """:class:`CertifiedRegion` of ``V = x'P_i x + 2 q_i'x + r_i`` and the law ``u = K_i x + b_i``.

    The form of :func:`certified_region` on the law and ``V`` themselves (used by the
    synthesis' post-solve check before its result exists). The decrease of ``V`` is assumed
    certified. Every LP and QP is scale-free and a row is dropped only on a confirmed answer;
    when one fails, the region is empty (``rho = 0``, open) and ``unresolved`` says which and
    why.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    law : PiecewiseAffineControlLaw
    V : PiecewiseQuadratic
        One piece per mode.
    transitions : sequence of (int, int)
        The transition set ``S`` whose decrease is certified.
    constraints : RegionConstraints
    gaps : tuple of (H, h)
        Polyhedra of the domain that no cell covers (:func:`certified_region`).
    """
    P, q, r = V.P, V.q, V.r
    candidates, unresolved = [], []
    allowed = set(transitions)
    for i in range(pwa.num_modes):
        candidates += _cell_levels(pwa, i, law, P, q, r, allowed, constraints, gaps, unresolved)
    candidates.sort(key=lambda candidate: candidate.level)
    binding = candidates[0] if candidates and not unresolved else None
    rho = binding.level if binding else (0.0 if unresolved else np.inf)
    closed = not unresolved and not any(c.attained_inside for c in candidates if c.level <= rho)
    return CertifiedRegion(rho=rho, closed=closed, binding=binding, candidates=tuple(candidates),
                           pwa=pwa, law=law, V=V, constraints=constraints,
                           unresolved=tuple(unresolved))


class CertifiedLaw(Protocol):
    """What :func:`certified_region` reads of a certified controller (a synthesis result
    meets it): the law, its ``V``, the transition set whose decrease is certified, the
    fingerprint of what it certifies and its message."""

    law: PiecewiseAffineControlLaw | None
    V: PiecewiseQuadratic
    transitions: tuple
    fingerprint: Fingerprint | None
    message: str


def certified_region(result: CertifiedLaw, pwa: PiecewiseAffineSystem,
                     input_bounds: tuple[ArrayLike, ArrayLike] | None = None,
                     state_constraints: tuple[ArrayLike, ArrayLike] | None = None,
                     gaps: Sequence | None = ()) -> "CertifiedRegion":
    """The certified invariant region ``L`` of a synthesized controller.

    ``rho*`` is the largest level such that ``L = {x in domain : V(x) <= rho*}`` satisfies the
    constraints and is forward invariant (derivation in ``docs/math.md``): for each cell ``i``
    and each row (a state constraint, an input limit on ``u = K_i x + b_i``, a domain facet
    on the successor, a successor cell ``j`` with ``(i, j)`` not in ``S``), the least ``V_i``
    over the states of the cell that violate the row (a convex QP); ``rho*`` is their
    minimum.

    Parameters
    ----------
    result : CertifiedLaw
        A certified controller (e.g. a synthesis result with ``success``): its law and ``V``
        (``x'P_i x`` for PL, ``x'P_i x + 2 q_i'x + r_i`` for PWA), read through the
        :class:`CertifiedLaw` protocol.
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
    pwa = as_system(pwa)
    if result.law is None:
        raise MethodError(f"the result carries no certified controller: {result.message}")
    constraints = RegionConstraints.from_arguments(pwa, input_bounds, state_constraints)
    given = check_gaps(pwa, gaps)
    check_result(result, pwa, gaps=given, what="certified_region: the result")
    gaps = all_gaps(pwa, given)
    region = region_from_parts(pwa, result.law, result.V, result.transitions,
                               dataclasses.replace(constraints, gaps=gaps), gaps)
    if region.unresolved:
        raise SolverFailure(region.shortfall(np.inf))
    return region
