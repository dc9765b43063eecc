"""The constraint LMIs of the synthesis: sufficient conditions for a certified region.

The post-solve region of :mod:`pwaqr_drake.analysis.region` is the largest invariant
sublevel set ``L = {V <= rho*}`` within the constraints of
:mod:`pwaqr_drake.analysis.constraints`. This module poses, in the paper's ``(W_i, Y_i)``,
sufficient conditions for ``rho* >= 1`` (``>= gamma`` for SDP4) and for given states to lie
in ``L`` (``docs/math.md``, "Certified regions"):

* :func:`add_constraint_lmis` imposes ``[b^2, r(W_i, Y_i); *, W_i] >= 0`` for each row, on
  the whole ellipsoid ``x' W_i^{-1} x <= 1``, and ``[1, x0'; x0, W_i] >= 0`` for each state
  that must be contained;
* :func:`cell_multipliers` then aggregates each row with its cell's facets, so that the
  recentred pass imposes it on the piece in the cell;
* :func:`check_region` is the exact check of the solution
  (:func:`~pwaqr_drake.analysis.region.region_from_parts`).
"""

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from ..analysis.constraints import (ConstraintRow, RegionConstraints, RowKind, all_gaps,
                                    check_gaps)
from ..analysis.region import CertifiedRegion, region_from_parts
from ..errors import MethodError
from ..model.cells import cell_region
from ..model.control import PiecewiseAffineControlLaw
from ..model.pwa import PiecewiseAffineSystem
from ..model.quadratic import PiecewiseQuadratic
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable
from ..validation import real
from .methods import Method

#: Relative margin by which the synthesis tightens its constraint LMIs (bounds ``b`` become
#: ``(1 - margin) b``, the contained states ``x0' W^-1 x0 <= 1 - margin``), so that the exact
#: post-solve check passes without a tolerance at a solver accuracy of ~1e-9.
CONSTRAINT_MARGIN = 1e-6
#: Share of ``|b|`` that the aggregated bound of a gap row keeps (:func:`cell_multipliers`).
GAP_SLACK = 0.1


def synthesis_constraints(pwa: PiecewiseAffineSystem, method: Method, x0: np.ndarray | None,
                          input_bounds: tuple[ArrayLike, ArrayLike] | None,
                          state_constraints: tuple[ArrayLike, ArrayLike] | None,
                          must_contain: ArrayLike | None, region_level: float | None,
                          gaps: Sequence | None = ()) -> tuple[RegionConstraints, float]:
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


def check_region(pwa: PiecewiseAffineSystem, law: PiecewiseAffineControlLaw,
                 P: Sequence[np.ndarray], transitions: Sequence[tuple[int, int]],
                 constraints: RegionConstraints, level: float,
                 gaps: tuple = ()) -> tuple[CertifiedRegion, str]:
    """The post-solve check of a constrained PL synthesis: ``(region, problem)``.

    ``region`` is the exact :class:`~pwaqr_drake.analysis.region.CertifiedRegion` of
    ``V = x'P_i x`` and ``law`` (bounded by the ``gaps`` of the cell cover, as in
    :func:`~pwaqr_drake.analysis.region.certified_region`); ``problem`` is
    :meth:`~pwaqr_drake.analysis.region.CertifiedRegion.shortfall` at ``level`` (``""`` when
    it passes).
    """
    region = region_from_parts(pwa, law, PiecewiseQuadratic.lyapunov(P), transitions,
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


def cell_multipliers(pwa: PiecewiseAffineSystem, constraints: RegionConstraints,
                     W: Sequence[np.ndarray], Y: Sequence[np.ndarray],
                     level: float = 1.0) -> RegionConstraints:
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


def add_constraint_lmis(prog: MathematicalProgram, pwa: PiecewiseAffineSystem,
                        constraints: RegionConstraints, W: Sequence[Sequence[MatrixVariable]],
                        Y: Sequence[Sequence[MatrixVariable]], T: Sequence[np.ndarray],
                        groups: Sequence[tuple[np.ndarray, np.ndarray]],
                        level: float = 1.0) -> None:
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
                _add_row_lmi(prog, i, ConstraintRow(RowKind.GAP, k), a_x, a_u, bound, W, Y, T,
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
