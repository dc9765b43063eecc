"""Certified invariant regions of a result, and the constraint LMIs of the synthesis.

A certificate (:mod:`pwaqr_drake.certificate`) says that ``V`` decreases along the closed
loop while the state stays in the domain. This module says from where it does stay there,
and within which constraints (``docs/math.md``, "Certified regions"):

* :func:`certified_region` computes, for a certified result and a constraint set (the domain
  facets for the successor, input limits ``u_min <= u <= u_max``, state constraints
  ``G x <= g``), the largest level ``rho*`` such that ``L = {x in domain : V(x) <= rho*}`` is
  forward invariant and every state of ``L`` satisfies the constraints. For each cell ``i``
  and each row, the least ``V_i`` over the states of the cell that violate the row is a
  convex QP (``P_i > 0``); ``rho*`` is the least of them. Solved by Clarabel and polished on
  its active set (KKT checked), so it is exact to rounding.
* :func:`add_constraint_lmis` imposes sufficient conditions for ``rho* >= 1`` (``>= gamma``
  for SDP4) and for given states to lie in ``L`` as LMIs in the paper's ``(W_i, Y_i)``:
  ``[b^2, r(W_i, Y_i); *, W_i] >= 0`` for each row, on the whole ellipsoid
  ``x' W_i^{-1} x <= 1``, and ``[1, x0'; x0, W_i] >= 0`` for each state that must be
  contained; :func:`cell_multipliers` then aggregates each row with its cell's facets, so
  that the recentred pass imposes it on the piece in the cell.
"""

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from .cells import _maximize, _region, bounding_box
from .errors import MethodError, ModelError, OutsideDomainError, ShapeError
from .lmi import AffineBlockMatrix
from .methods import Method
from .records import CompactRepr

#: Relative margin by which the synthesis tightens its constraint LMIs (bounds ``b`` become
#: ``(1 - margin) b``, the contained states ``x0' W^-1 x0 <= 1 - margin``), so that the exact
#: post-solve check passes without a tolerance at a solver accuracy of ~1e-9.
CONSTRAINT_MARGIN = 1e-6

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
    which :func:`add_constraint_lmis` aggregates that row with the cell's facets.
    """

    input_lower: np.ndarray
    input_upper: np.ndarray
    G: np.ndarray
    g: np.ndarray
    must_contain: np.ndarray
    multipliers: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def from_arguments(cls, pwa, input_bounds=None, state_constraints=None, must_contain=None):
        """Check the keyword arguments of :func:`certified_region` and :func:`synthesize_pl`.

        Parameters
        ----------
        pwa : PiecewiseAffineSystem
        input_bounds : (array_like, array_like), optional
            ``(u_min, u_max)``, each of shape ``(m,)``; entries may be infinite.
        state_constraints : (array_like, array_like), optional
            ``(G, g)`` with ``G`` of shape ``(k, n)`` and ``g`` of shape ``(k,)``.
        must_contain : array_like, optional
            States of shape ``(p, n)``, each in the domain.

        Raises
        ------
        ShapeError
            A bound, ``G``, ``g`` or ``must_contain`` has the wrong shape or is not a pair.
        ModelError
            ``u_min > u_max``, non-finite ``G`` or ``g``, a NaN bound, or a state to contain
            outside the domain.
        """
        n, m = pwa.num_states, pwa.num_inputs
        lower, upper = np.full(m, -np.inf), np.full(m, np.inf)
        if input_bounds is not None:
            lower, upper = _pair(input_bounds, "input_bounds", "(u_min, u_max)")
            lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
            for name, value in (("u_min", lower), ("u_max", upper)):
                if value.shape != (m,):
                    raise ShapeError(f"input_bounds: {name} must have shape ({m},); got "
                                     f"{value.shape}")
                if np.any(np.isnan(value)):
                    raise ModelError(f"input_bounds: {name} has NaN entries")
            bad = np.flatnonzero(lower > upper)
            if bad.size:
                raise ModelError(f"input_bounds: u_min > u_max for inputs {bad.tolist()}")
        G, g = np.zeros((0, n)), np.zeros(0)
        if state_constraints is not None:
            G, g = _pair(state_constraints, "state_constraints", "(G, g)")
            G, g = np.asarray(G, dtype=float), np.asarray(g, dtype=float)
            if G.ndim != 2 or G.shape[1] != n or g.shape != (G.shape[0],):
                raise ShapeError(f"state_constraints: G must have shape (k, {n}) and g (k,); "
                                 f"got G {G.shape} and g {g.shape}")
            if not (np.all(np.isfinite(G)) and np.all(np.isfinite(g))):
                raise ModelError("state_constraints: G and g must be finite")
        points = np.zeros((0, n))
        if must_contain is not None:
            points = np.asarray(must_contain, dtype=float)
            if points.ndim != 2 or points.shape[1] != n:
                raise ShapeError(f"must_contain must have shape (p, {n}) (one state per row); "
                                 f"got {points.shape}")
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

    def coupled_states(self, pwa):
        """Index sets of states that one constraint row or contained state links.

        The synthesis treats each set as coupled in
        :func:`pwaqr_drake.synthesis.decoupled_groups`, so that every constraint LMI lives in
        one group (a row ``[b^2, r; r', W]`` over several groups is their sum, not separate).
        """
        sets = [np.flatnonzero(G_r) for G_r in self.G]
        if self.active:
            sets += [np.flatnonzero(D_r) for D_r in pwa.domain.A()]
        sets += [np.flatnonzero(x) for x in self.must_contain]
        return [s for s in sets if len(s) > 1]


def _pair(value, name, form):
    try:
        first, second = value
    except (TypeError, ValueError) as error:
        raise ShapeError(f"{name} must be a pair {form}") from error
    return first, second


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
        ``rho*``; ``inf`` when no row is violated anywhere in the domain.
    closed : bool
        False when the binding minimizer violates its row strictly (see
        :class:`LevelCandidate`); then ``L`` is the open sublevel set.
    binding : LevelCandidate or None
        The cell and row that attain ``rho``; None when ``rho`` is infinite.
    candidates : tuple of LevelCandidate
        Every finite per-cell, per-row level (sorted by level).
    pwa, law, P, q, r, constraints
        What the region was computed from.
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
        """
        d = np.asarray(direction, dtype=float)
        if d.shape != (self.pwa.num_states,):
            raise ShapeError(f"direction must have shape ({self.pwa.num_states},); got {d.shape}")
        if not np.any(d):
            raise ShapeError("direction must be nonzero")
        if not self.contains(np.zeros_like(d)):
            return 0.0
        intervals = []
        for i in range(self.pwa.num_modes):
            H, h = _region(self.pwa, i)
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
        """
        import matplotlib.pyplot as plt

        n = self.pwa.num_states
        base = np.zeros(n) if point is None else np.asarray(point, dtype=float)
        if base.shape != (n,):
            raise ShapeError(f"point must have shape ({n},); got {base.shape}")
        if limits is None:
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
        problems = []
        if not self.rho >= level:
            # The LMIs know no gaps of the cell cover, so a gap row can bind below their level
            # at an accurate solution; any other binding row means the solve was inaccurate.
            cause = ("the constraint LMIs do not see gaps in the cell cover"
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


def _least_value(P, q, H, h):
    """``argmin x'P x + 2 q'x`` over ``{H x <= h}`` (``P > 0``), or None when empty.

    Clarabel solves the QP; its solution is then polished on the active set (the KKT
    system solved exactly, primal feasibility and dual signs checked), which removes the
    interior-point solver's ~1e-9 offset from the boundary.
    """
    n = P.shape[0]
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(n, "x")
    prog.AddQuadraticCost(2.0 * P, 2.0 * q, x, is_convex=True)
    prog.AddLinearConstraint(H, np.full(len(h), -np.inf), h, x)
    solver = ClarabelSolver()
    options = SolverOptions()
    for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        options.SetOption(solver.id(), name, 1e-10)
    result = solver.Solve(prog, None, options)
    if not result.is_success():
        name = result.get_solution_result().name
        if "Infeasible" in name:
            return None
        raise ModelError(f"the QP of a certified level failed: {name}")
    x_star = result.GetSolution(x)
    scale = 1.0 + np.abs(h)
    for threshold in (1e-5, 1e-7, 1e-9):
        active = h - H @ x_star <= threshold * scale
        A = H[active]
        kkt = np.block([[2.0 * P, A.T], [A, np.zeros((len(A), len(A)))]])
        solution = np.linalg.lstsq(kkt, np.concatenate([-2.0 * q, h[active]]), rcond=None)[0]
        y, duals = solution[:n], solution[n:]
        dual_scale = 1.0 + np.linalg.norm(2.0 * P @ y + 2.0 * q)
        if (np.all(H @ y <= h + 1e-12 * scale) and np.all(duals >= -1e-9 * dual_scale)
                and np.allclose(kkt @ solution, np.concatenate([-2.0 * q, h[active]]),
                                atol=1e-9 * dual_scale)):
            return y
    return x_star


def _candidate(i, row, P, q, r, H, h, violating, strict):
    """The :class:`LevelCandidate` of one row on one cell: the QP over ``{H x <= h}`` plus the
    ``violating`` rows ``(C, e)`` (``C x <= e``), or None when that set is empty.

    ``strict`` says whether the last violating row is the complement of a non-strict
    constraint (then a minimizer strictly inside it is attained inside the violating set).
    """
    C, e = violating
    state = _least_value(P, q, np.vstack([H, C]), np.concatenate([h, e]))
    if state is None:
        return None
    level = float(state @ P @ state + 2.0 * q @ state + r)
    inside = (not strict) or bool(C[-1] @ state < e[-1] - FACET_TOLERANCE * (1.0 + abs(e[-1])))
    return LevelCandidate(mode=i, row=row, level=level, state=state, attained_inside=inside)


def region_from_parts(pwa, law, P, q, r, transitions, constraints, gaps=()):
    """:class:`CertifiedRegion` of ``V = x'P_i x + 2 q_i'x + r_i`` and the law ``u = K_i x + b_i``.

    The lower-level form of :func:`certified_region` (used by the synthesis' post-solve
    check before its result exists). The decrease of ``V`` is assumed certified. ``gaps``:
    polyhedra ``(H, h)`` of the domain that no cell covers (:func:`certified_region`).
    """
    candidates = []
    allowed = set(transitions)
    for i in range(pwa.num_modes):
        H, h = _region(pwa, i)
        if _maximize(H, h, np.zeros(pwa.num_states)) is None:
            continue
        K, b = law.K[i], law.b[i]
        for row, a_x, a_u, bound in constraints.rows(pwa, i):
            # The row in x: (a_x + K' a_u)' x <= bound - a_u' b.
            a = a_x + K.T @ a_u
            limit = bound - a_u @ b
            if _maximize(H, h, a) <= limit + FACET_TOLERANCE * (1.0 + abs(limit)):
                continue
            found = _candidate(i, row, P[i], q[i], r[i], H, h, (-a[None, :], np.array([-limit])),
                               strict=True)
            if found is not None:
                candidates.append(found)
        # A successor in a cell j with (i, j) not in S is not covered by the decrease.
        closed_map = pwa.A[i] + pwa.B[i] @ K
        offset = pwa.B[i] @ b + pwa.c[i]
        for j in range(pwa.num_modes):
            if (i, j) in allowed:
                continue
            H_j, h_j = _region(pwa, j)
            found = _candidate(i, ConstraintRow("transition", j), P[i], q[i], r[i], H, h,
                               (H_j @ closed_map, h_j - H_j @ offset), strict=False)
            if found is not None:
                candidates.append(found)
        # A successor in a gap lies in no cell: no mode, no decrease (treated as open).
        for k, (H_g, h_g) in enumerate(gaps):
            H_g, h_g = np.asarray(H_g, dtype=float), np.asarray(h_g, dtype=float)
            found = _candidate(i, ConstraintRow("gap", k), P[i], q[i], r[i], H, h,
                               (H_g @ closed_map, h_g - H_g @ offset), strict=False)
            if found is not None:
                candidates.append(found)
    candidates.sort(key=lambda candidate: candidate.level)
    binding = candidates[0] if candidates else None
    rho = binding.level if binding else np.inf
    closed = not any(c.attained_inside for c in candidates if c.level <= rho)
    return CertifiedRegion(rho=rho, closed=closed, binding=binding, candidates=tuple(candidates),
                           pwa=pwa, law=law, P=tuple(P), q=tuple(q), r=tuple(r),
                           constraints=constraints)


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
        not in ``S``). Without gaps the cells are assumed to cover the domain.

    Returns
    -------
    CertifiedRegion

    Raises
    ------
    MethodError
        The result carries no certified controller.
    ShapeError, ModelError
        Bad constraints (:meth:`RegionConstraints.from_arguments`).
    """
    if getattr(result, "law", None) is None:
        raise MethodError("the result carries no certified controller: "
                          f"{getattr(result, 'message', '')}")
    constraints = RegionConstraints.from_arguments(pwa, input_bounds, state_constraints)
    n, s = pwa.num_states, pwa.num_modes
    q = getattr(result, "q", None) or (np.zeros(n),) * s
    r = getattr(result, "r", None) or (0.0,) * s
    return region_from_parts(pwa, result.law, result.P, q, r, result.transitions,
                             constraints, gaps)


def synthesis_constraints(pwa, method: Method, x0, input_bounds, state_constraints,
                          must_contain, region_level):
    """The constraints of :func:`~pwaqr_drake.synthesize_pl` and the level of their LMIs.

    Returns ``(constraints, level)``: ``level`` is the ``level`` argument of
    :func:`add_constraint_lmis` (``region_level``, default 1; 1 for SDP4/SDP4*, whose
    ellipsoid ``x' W^-1 x <= 1`` is ``{V <= gamma}``). For SDP4 with constraints ``x0`` joins
    ``must_contain``: its region is ``{V <= gamma}``, which (22) makes contain ``x0``.

    Raises
    ------
    MethodError
        Constraints given to ``"stabilize"`` (its normalization ``W_i <= I`` fixes the scale
        the constraints need); ``region_level`` without constraints, with SDP4, or not
        positive.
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
    level = 1.0 if region_level is None else float(region_level)
    if not level > 0:
        raise MethodError(f"region_level must be positive; got {region_level!r}")
    if constraints.active and scaled:
        constraints = dataclasses.replace(
            constraints, must_contain=np.vstack([constraints.must_contain, x0]))
    return constraints, level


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


def _aggregate(nu, H, h, a_x, a_u, bound, groups):
    """``(a_x - H'nu, b - nu'h)``: the row aggregated with the cell's facets ``H x <= h``.

    For ``x`` in the cell, ``a'x = (a - H'nu)'x + nu'H x <= (a - H'nu)'x + nu'h``, so the
    aggregated row on the whole ellipsoid implies the row on its piece in the cell, for any
    ``nu >= 0``. Facets that would link the row to another group are dropped (``nu = 0``
    there is equally valid), and so is ``nu`` when it leaves no positive bound.
    """
    if nu is None:
        return a_x, bound
    own = {g for g, (x, u) in enumerate(groups) if np.any(a_x[x]) or np.any(a_u[u])}
    states = np.concatenate([groups[g][0] for g in own]) if own else np.zeros(0, int)
    outside = np.ones(H.shape[1], bool)
    outside[states] = False
    nu = np.where(np.any(H[:, outside] != 0, axis=1), 0.0, nu)
    if not bound - nu @ h > 0:
        return a_x, bound
    return a_x - H.T @ nu, bound - nu @ h


def cell_multipliers(pwa, constraints, W, Y, level=1.0):
    """``constraints`` with the best cell multipliers for the solution ``(W, Y)``.

    For mode ``i`` and row ``alpha'x <= beta`` (``alpha = a_x + K_i'a_u``, ``K_i = Y_i W_i^-1``),
    the largest ``alpha'x`` over ``{x' W_i^-1 x <= level} ∩ X_i`` is, by Lagrange duality,
    ``min_(nu >= 0) sqrt(level (alpha - H'nu)' W_i (alpha - H'nu)) + nu'h`` (a small SOCP,
    solved by Clarabel); its minimizer ``nu`` aggregates the row with the cell's facets in the
    next pass (``docs/math.md``). ``(W, Y)`` stays feasible for the aggregated rows, so the
    next pass can only improve on it. Rows whose SOCP fails keep ``nu = 0``.
    """
    multipliers = {}
    for i in range(pwa.num_modes):
        H, h = _region(pwa, i)
        K = np.linalg.solve(W[i], Y[i].T).T
        factor = np.linalg.cholesky(level * 0.5 * (W[i] + W[i].T))
        for k, (_, a_x, a_u, _) in enumerate(constraints.rows(pwa, i)):
            alpha = a_x + K.T @ a_u
            prog = MathematicalProgram()
            t = prog.NewContinuousVariables(1, "t")
            nu = prog.NewContinuousVariables(len(h), "nu")
            prog.AddBoundingBoxConstraint(0.0, np.inf, nu)
            # [t; L'(alpha - H'nu)] in the Lorentz cone, with L L' = level W_i.
            lorentz = np.zeros((1 + len(alpha), 1 + len(h)))
            lorentz[0, 0] = 1.0
            lorentz[1:, 1:] = -factor.T @ H.T
            prog.AddLorentzConeConstraint(lorentz, np.concatenate([[0.0], factor.T @ alpha]),
                                          np.concatenate([t, nu]))
            prog.AddLinearCost(np.concatenate([[1.0], h]), 0.0, np.concatenate([t, nu]))
            result = ClarabelSolver().Solve(prog)
            if result.is_success():
                multipliers[(i, k)] = np.maximum(result.GetSolution(nu), 0.0)
    return dataclasses.replace(constraints, multipliers=multipliers)


def add_constraint_lmis(prog, pwa, constraints, W, Y, T, groups, level=1.0):
    """Add the constraint LMIs of ``docs/math.md`` to a synthesis program.

    In the recentred variables ``W_i = T_i W'_i T_i'``, ``Y_i = Y'_i T_i'`` (one
    :class:`~pwaqr_drake.lmi.MatrixVariable` per mode and group in ``W[i][g]``, ``Y[i][g]``),
    each row ``a_x' x + a_u' u <= b`` of mode ``i`` holds on the ellipsoid
    ``x' W_i^{-1} x <= level`` when ``[W'_i, r'/beta; r/beta, 1/level] >= 0`` with
    ``r = a_x' T_i W'_i + a_u' Y'_i`` and ``beta = (1 - m) b`` (the largest ``a'x`` on it is
    ``sqrt(level r W'^-1 r')``), and a state ``x0`` of mode ``i = mode_of(x0)`` lies in it
    when ``[1 - m, z'; z, W'_i] >= 0`` with ``z = T_i^-1 x0 / sqrt(level)``; ``m`` is
    :data:`CONSTRAINT_MARGIN`. With ``P_i = W_i^{-1}`` that ellipsoid is ``{V_i <= level}``;
    with SDP4's ``P_i = gamma W_i^{-1}`` and ``level = 1`` it is ``{V_i <= gamma}``. Rows with
    ``constraints.multipliers`` are first aggregated with the cell's facets (:func:`_aggregate`),
    which imposes them on the piece in the cell rather than on the whole ellipsoid.

    Raises
    ------
    MethodError
        A row's bound ``b`` is not positive in some mode (the origin, which every ellipsoid
        contains, violates it), or a row spans several groups (the groups were built without
        :meth:`RegionConstraints.coupled_states`).
    """
    scale = 1.0 - CONSTRAINT_MARGIN
    for i in range(pwa.num_modes):
        H, h = _region(pwa, i)
        for k, (row, a_x, a_u, bound) in enumerate(constraints.rows(pwa, i)):
            a_x, bound = _aggregate(constraints.multipliers.get((i, k)), H, h, a_x, a_u, bound,
                                    groups)
            if not bound > 0:
                raise MethodError(
                    f"mode {i}: the {row} has bound {bound:.3g} <= 0 at the origin, so no "
                    "ellipsoid x' W_i^-1 x <= 1 satisfies it (constraint LMIs need the origin "
                    "strictly inside every constraint)")
            a_x = T[i].T @ a_x
            touched = [g for g, (x, u) in enumerate(groups)
                       if np.any(a_x[x]) or np.any(a_u[u])]
            if len(touched) > 1:
                raise MethodError(f"mode {i}: the {row} spans the groups {touched}")
            for g in touched:
                x, u = groups[g]
                # [W', r'/beta; r/beta, 1/level] with beta = (1 - m) b, the scalar last so
                # that r is a lower block; dividing by beta keeps the entries of order 1
                # (with b^2 in the corner, a small bound drowns in the solver's tolerance).
                beta = scale * bound
                block = AffineBlockMatrix([len(x), 1])
                block.add(0, 0, W[i][g])
                block.add(1, 0, W[i][g], left=a_x[x][None, :] / beta)
                block.add(1, 0, Y[i][g], left=a_u[u][None, :] / beta)
                block.add_constant(1, 1, np.array([[1.0 / level]]))
                block.bind(prog)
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
