"""The terminal ingredients of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`.

A certified synthesis result (SDP1-SDP4, SDP1*-SDP4*, or the PWA law of (26)) gives a
piecewise-quadratic ``V(x) = x'P_i x + 2 q_i'x + r_i`` on cell ``i`` that decreases by the
stage cost under its law ``kappa(x) = K_i x + b_i`` ((13), or (28) for the full form).
:func:`certified_terminal` reads it as a :class:`PiecewiseQuadraticTerminal`, with the level
``c`` of the sublevel set ``Omega_c = {x in D : V(x) <= c}`` that ``kappa`` keeps in the
domain ``D`` with inputs in ``U`` (:func:`invariant_level`); :func:`lqr_terminal` gives the
second, local ingredient: the LQR of the origin's mode with its exact cost-to-go on its
maximal invariant set (:class:`LocalTerminal`). Why these make the MPC cost a Lyapunov
function is in :mod:`pwaqr_drake.mpc.certified` and ``docs/mpc_comparison.md``.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from pydrake.geometry.optimization import HPolyhedron

from ..errors import MethodError, MismatchError, ModelError, OptionError, ShapeError, SolverFailure
from ..model.cells import cell_region, maximize
from ..model.control import lqr
from ..model.fingerprint import check_result
from ..model.invariant import bounds_polyhedron, maximal_invariant_set
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.quadratic import PiecewiseQuadratic, QuadraticParts, least_value
from ..model.tighten import planning_cells
from ..records import CompactRepr, SolveStatus
from ..validation import integer, real
from .problem import TerminalKind, TerminalPiece, input_rows
from .terminal_level import entering_level, forbidden_sets

if TYPE_CHECKING:
    from ..synthesis.pl import PLSynthesisResult
    from ..synthesis.pwa_bmi import PWASynthesisResult
    from ..synthesis.results import CertifiedController

__all__ = ["LocalTerminal", "PiecewiseQuadraticTerminal", "certified_terminal",
           "invariant_level", "lqr_terminal", "subsystem_terminal"]

#: Relative slack of the containment LPs of :func:`subsystem_terminal` (the LP's accuracy).
CONTAINMENT_TOLERANCE = 1e-7


@dataclass(frozen=True, eq=False, repr=False)
class PiecewiseQuadraticTerminal(QuadraticParts, CompactRepr):
    """The terminal ingredients of :class:`CertifiedMPC`: a certified ``V`` and its law.

    Attributes
    ----------
    V : PiecewiseQuadratic
        ``V_i(x) = x'P_i x + 2 q_i'x + r_i`` on cell ``i`` ((14), or the full form (27)).
    K, b : tuple
        The certified law ``kappa(x) = K_i x + b_i`` ((2), (26)).
    level : float
        ``c`` of the invariant sublevel set ``Omega_c = {x in D : V(x) <= c}``
        (:func:`invariant_level`); ``inf`` when ``D`` and ``U`` impose nothing.
    source : str
        The synthesis method the function came from.
    """

    V: PiecewiseQuadratic
    K: tuple
    b: tuple
    level: float
    source: str

    def value(self, x: np.ndarray, mode: int) -> float:
        """``V_mode(x)``.

        Parameters
        ----------
        x : (n,) ndarray
        mode : int
            The cell whose piece is evaluated.
        """
        return self.V.value(x, mode)

    def pieces(self, cells: list, bounded: bool) -> list[TerminalPiece]:
        """One ``CELL`` piece per cell: ``V_i`` on ``cells[i]`` with the law of cell ``i``.

        Parameters
        ----------
        cells : list of (H, h)
            The polytope of each cell's piece (the planning cells).
        bounded : bool
            Impose the level ``V <= c`` (when it is finite).
        """
        level = self.level if bounded and np.isfinite(self.level) else None
        return [TerminalPiece(self.V.piece(j), *cells[j], level, self.K[j], self.b[j], j,
                              self.source, TerminalKind.CELL) for j in range(len(cells))]


@dataclass(frozen=True, eq=False, repr=False)
class LocalTerminal(CompactRepr):
    """A second terminal ingredient: the LQR law ``u = K x`` of one mode, whose cost-to-go
    ``x'P x`` (the DARE solution) is exact on an invariant polytope ``region`` of that cell.

    With it the terminal cost is ``W(x) = min(V(x) on Omega_c, x'P x on region)``, which
    decreases by the stage cost under the law achieving the minimum, so the argument of
    the module docstring holds for ``W``; near the origin ``W`` is the exact cost-to-go
    instead of the conservative ``V``.

    Attributes
    ----------
    P, K : ndarray
    region : HPolyhedron
        Positively invariant under ``A + B K``, inside the cell and the domain, with
        ``K x`` in ``U`` (:func:`~pwaqr_drake.model.invariant.maximal_invariant_set`).
    mode : int
    """

    P: np.ndarray
    K: np.ndarray
    region: HPolyhedron
    mode: int

    def piece(self) -> TerminalPiece:
        """The ``INVARIANT`` piece: ``x'P x`` on :attr:`region` with no level."""
        n, m = self.K.shape[1], self.K.shape[0]
        return TerminalPiece(PiecewiseQuadratic((self.P,), (np.zeros(n),), (0.0,)),
                             self.region.A(), self.region.b(), None, self.K, np.zeros(m),
                             self.mode, "lqr", TerminalKind.INVARIANT)


def lqr_terminal(pwa: PiecewiseAffineSystem, Q: ArrayLike, R: ArrayLike,
                 input_bounds: tuple | HPolyhedron | None = None,
                 mode: int | None = None, margin: float = 0.0) -> LocalTerminal:
    """The :class:`LocalTerminal` of the LQR of ``mode`` (default: the first cell containing
    the origin), with its maximal invariant set in that cell.

    ``margin`` (the MPC's planning margin, default 0) puts the invariant set inside the
    tightened cell (:func:`~pwaqr_drake.model.tighten.planning_cells`).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : array_like
        The state and input weights (shared or per mode).
    input_bounds : tuple or HPolyhedron, optional
        ``U``; None: unbounded inputs.
    mode : int, optional
    margin : float, default 0

    Raises
    ------
    OptionError
        ``mode`` is not the index of a mode.
    ModelError
        The mode has an affine term (the origin is not its equilibrium), the origin is not
        in its tightened cell, or its LQR closed loop has no finitely determined invariant
        set.
    """
    i = pwa.origin_modes[0] if mode is None else integer(mode, "mode", minimum=0,
                                                         maximum=pwa.num_modes - 1)
    if np.any(pwa.c[i]):
        raise ModelError(f"mode {i} has an affine term c_{i} != 0; its LQR is not about the "
                         "origin")
    Qs, Rs = pwa.per_mode_costs(Q, R)
    A, B = pwa.A[i], pwa.B[i]
    regulator = lqr(A, B, Qs[i], Rs[i])
    P, K = regulator.P, regulator.K
    # Inside the planning cell of a margin, so that the region holds in the MPC's cells.
    H, h = planning_cells(pwa, real(margin, "margin", lower=0.0))[i]
    if not np.all(h >= 0):
        raise ModelError(f"the origin is not in the planning cell of mode {i} tightened by "
                         f"margin={margin:g}: the LQR has no invariant set there")
    if input_bounds is not None:
        U = bounds_polyhedron(input_bounds, pwa.num_inputs, "input_bounds")
        H, h = np.vstack([H, U.A() @ K]), np.concatenate([h, U.b()])
    return LocalTerminal(P=P, K=K, region=maximal_invariant_set(A + B @ K, H, h), mode=i)


def _least_level(P, q, r, H, h, what):
    """``min V`` over ``{H x <= h}`` (:func:`~pwaqr_drake.model.quadratic.least_value`): ``inf``
    for a polyhedron that an LP confirms empty.

    Raises
    ------
    SolverFailure
        The QP has no confirmed answer (``what`` names the cell and row).
    """
    minimum = least_value(P, q, r, H, h)
    if minimum.status in (SolveStatus.OPTIMAL, SolveStatus.INFEASIBLE):
        return minimum.value
    raise SolverFailure(f"the sublevel-set QP of {what} is {minimum.status}"
                        + (f": {minimum.reason}" if minimum.reason else ""))


def invariant_level(pwa: PiecewiseAffineSystem, P: ArrayLike, q: ArrayLike, r: ArrayLike,
                    K: ArrayLike, b: ArrayLike,
                    input_bounds: tuple | HPolyhedron | None = None, cells: list | None = None,
                    transitions: tuple | None = None) -> float:
    """The largest ``c`` for which ``kappa`` keeps ``Omega_c = {x in D : V(x) <= c}`` in ``D``
    with inputs in ``U``.

    For each cell ``i`` and each inequality ``g'y <= g0`` of ``D`` (applied to the successor
    ``y = (A_i + B_i K_i) x + B_i b_i + c_i``) and of ``U`` (applied to ``K_i x + b_i``),
    ``c_{i,g}`` is the least ``V_i`` over the points of ``X_i ∩ D`` that violate it (one convex
    QP); ``c`` is the least of them. Every ``x`` in ``Omega_c`` then has its successor in
    ``D`` and, by the decrease condition, ``V(x^+) <= V(x) <= c``: ``Omega_c`` is positively
    invariant, which makes the terminal constraint of :class:`CertifiedMPC` recursively
    feasible. The level also keeps every successor out of the sets of
    :func:`~pwaqr_drake.mpc.terminal_level.forbidden_sets` (the cover's gaps, the strips
    of a margin's ``cells``, the cells of transitions outside ``transitions``).

    ``cells`` (default: the plant's cells ∩ ``D``) are the pieces' cells: with a planning
    margin, the tightened cells, so that the level is certified on them.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    P, q, r : sequence
        ``V_i(x) = x'P_i x + 2 q_i'x + r_i`` per mode.
    K, b : sequence
        The law ``kappa(x) = K_i x + b_i`` per mode.
    input_bounds : tuple or HPolyhedron, optional
        ``U``; None: unbounded inputs.
    cells : list of (H, h), optional
    transitions : sequence of (int, int), optional
        The pairs the certificate covers; None: all.

    Returns
    -------
    float
        ``c``; ``inf`` only when an LP confirms, for every inequality, that no state of the
        domain violates it (e.g. the 4-cell system, whose domain is the plane, without
        input bounds).

    Raises
    ------
    SolverFailure
        A QP has no confirmed answer (a "PrimalInfeasible" that an LP refutes, a numerical
        error): the level is not known, so it is not returned.
    """
    m = pwa.num_inputs
    Fu, fu = input_rows(input_bounds, m)
    cells = [cell_region(pwa, i) for i in range(pwa.num_modes)] if cells is None else cells
    forbidden = forbidden_sets(pwa, cells, transitions)
    level = np.inf
    for i in range(pwa.num_modes):
        law, dynamics = (K[i], b[i]), (pwa.A[i], pwa.B[i], pwa.c[i])
        level = min(level, leaving_level((P[i], q[i], r[i]), cells[i], dynamics, law,
                                         (pwa.domain.A(), pwa.domain.b()), (Fu, fu),
                                         f"cell {i}"),
                    entering_level((P[i], q[i], r[i]), cells[i], dynamics, law, forbidden[i],
                                   f"cell {i}"))
    return float(level)


#: How far (relative) below a row's bound the LP maximum over the region must lie for
#: :func:`leaving_level` to skip the row's QP.
RELATIVE_CLEARANCE = 1e-7


def leaving_level(quadratic, region, dynamics, law, target, inputs, what: str) -> float:
    """The least ``V`` over the states of ``region`` whose successor under the law leaves
    ``target`` or whose input leaves ``U``: below it, the sublevel set stays in ``target``.

    For each row ``g'y <= g0`` of ``target = (G, g)`` applied to the successor
    ``y = (A + B K) x + B b + c``, and each row of ``U = (Fu, fu)`` applied to ``K x + b``,
    the least ``V`` over ``region ∩ {row x >= bound}`` is one convex QP
    (:func:`~pwaqr_drake.model.quadratic.least_value`); the answer is the least of them
    (``inf`` when no state of ``region`` violates any row).

    Parameters
    ----------
    quadratic : (P, q, r)
    region : (H, h)
    dynamics : (A, B, c)
    law : (K, b)
    target : (G, g)
    inputs : (Fu, fu)
    what : str
        Names the region in a failure.

    Raises
    ------
    SolverFailure
        A QP has no confirmed answer.
    """
    P, q, r = quadratic
    H, h = region
    A, B, c = dynamics
    K, b = law
    closed, offset = A + B @ K, B @ b + c
    rows = [(f"{what}, successor row {k}", row @ closed, g0 - row @ offset)
            for k, (row, g0) in enumerate(zip(*target))]
    rows += [(f"{what}, input row {k}", row @ K, f0 - row @ b)
             for k, (row, f0) in enumerate(zip(*inputs))]
    level = np.inf
    for name, row, bound in rows:
        if not np.any(row):
            # A constant inequality: violated by the whole region, or by none of it.
            if bound < 0:
                level = min(level, _least_level(P, q, r, H, h, name))
            continue
        # A row no state of the region can violate needs no QP: e.g. a gain row that is zero
        # up to rounding on the region, whose violating set is empty but too thin for the
        # QP's own emptiness check to confirm. The LP's maximum must clear the bound by a
        # relative 1e-7; a closer call is left to the QP.
        highest = maximize(H, h, row)
        if highest is None or highest < bound - RELATIVE_CLEARANCE * (abs(bound) + abs(highest)):
            continue
        # Points on the hyperplane itself are allowed: violating means row x > bound
        # (the QP includes the hyperplane, which can only lower the level).
        level = min(level, _least_level(P, q, r, np.vstack([H, -row[None, :]]),
                                        np.append(h, -bound), name))
    return float(level)


def certified_terminal(pwa: PiecewiseAffineSystem,
                       result: "PLSynthesisResult | PWASynthesisResult",
                       input_bounds: tuple | HPolyhedron | None = None,
                       level: str | float = "invariant",
                       cells: list | None = None) -> PiecewiseQuadraticTerminal:
    """The :class:`PiecewiseQuadraticTerminal` of a certified synthesis result.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
        The system the result was synthesized for.
    result : PLSynthesisResult or PWASynthesisResult
        Must be ``success`` (its certificate passed) and certify a cost (not "stabilize").
    input_bounds : (lower, upper) or HPolyhedron, optional
        ``U`` of the MPC, which ``kappa`` must respect on ``Omega_c``.
    level : "invariant" or float
        ``c`` of ``Omega_c``: computed by :func:`invariant_level`, or given as a finite
        positive real (it must not exceed the invariant level, else the
        recursive-feasibility argument fails).
    cells : list of (H, h), optional
        The pieces' cells (:func:`invariant_level`): the planning cells of a margin.

    Raises
    ------
    MethodError
        The result is not certified, or certifies no cost, or ``level`` exceeds the
        invariant level, or the invariant level is not positive (no sublevel set of ``V``
        is kept in ``D`` and ``U``).
    MismatchError
        The result certifies another system (:mod:`pwaqr_drake.model.fingerprint`).
    OptionError
        ``level`` is neither "invariant" nor a finite positive real.
    SolverFailure
        From :func:`invariant_level`: a QP without a confirmed answer.
    """
    pwa = as_system(pwa)
    if not (isinstance(level, str) and level == "invariant"):
        if isinstance(level, str):
            raise OptionError(f"level must be 'invariant' or a finite positive real; got "
                              f"{level!r}")
        level = real(level, "level", lower=0.0, strict=True)
    P, q, r, K, b = certified_parts(pwa, result, "certified_terminal: the result")
    invariant = invariant_level(pwa, P, q, r, K, b, input_bounds, cells, result.transitions)
    if not invariant > 0:
        raise MethodError(f"the invariant level is {invariant:.6g} <= 0: no sublevel set of V "
                          "is kept in the domain with inputs in U by the certified law")
    if isinstance(level, str):
        chosen = invariant
    else:
        chosen = level
        if not chosen <= invariant:
            raise MethodError(f"level {chosen:.6g} exceeds the invariant level {invariant:.6g}: "
                              "Omega_c would not be invariant under the certified law")
    return PiecewiseQuadraticTerminal(V=PiecewiseQuadratic(P, q, r), K=K, b=b, level=chosen,
                                      source=result.method)


def certified_parts(pwa: PiecewiseAffineSystem, result: "CertifiedController",
                    what: str) -> tuple:
    """``(P, q, r, K, b)`` of a certified result of ``pwa``, per mode, as float arrays (the
    parts of its ``V`` and its law).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    result : CertifiedController
        A synthesis result.
    what : str
        Names the result in the messages.

    Raises
    ------
    MethodError
        The result is not certified, certifies no cost, or has a ``P`` that is not positive
        semidefinite (the QPs would not be convex).
    MismatchError
        The result certifies another system (:mod:`pwaqr_drake.model.fingerprint`).
    ShapeError
        Its ``P`` does not fit ``pwa``.
    """
    if not result.success or result.law is None:
        raise MethodError("certified MPC needs a certified synthesis result (success=True); got "
                          f"one with message {result.message!r}")
    check_result(result, pwa, what=what)
    method = result.method
    if not result.certifies_cost:
        raise MethodError(f"method {method!r} certifies stability only, not a cost: its V "
                          "cannot serve as the terminal cost")
    n, s = pwa.num_states, pwa.num_modes
    P = tuple(np.asarray(p, dtype=float) for p in result.P)
    if len(P) != s or any(p.shape != (n, n) for p in P):
        raise ShapeError(f"the result's P must be {s} matrices of shape ({n}, {n}); is it for "
                         "this system?")
    q = tuple(np.asarray(v, dtype=float) for v in result.q)
    r = tuple(float(v) for v in result.r)
    K = tuple(np.asarray(k, dtype=float) for k in result.law.K)
    b = tuple(np.asarray(v, dtype=float) for v in result.law.b)
    PiecewiseQuadratic(tuple(0.5 * (p + p.T) for p in P), q, r).check_convex(what)
    return P, q, r, K, b


def subsystem_terminal(pwa: PiecewiseAffineSystem, result, subsystem: PiecewiseAffineSystem,
                       mode: int = 0, margin: float = 0.0,
                       input_bounds: tuple | HPolyhedron | None = None) -> TerminalPiece:
    """The :class:`TerminalPiece` of a controller certified on a one-mode restriction of
    ``pwa`` (e.g. the box Valkyrie's no-contact cell), on the tightened cell of ``mode``.

    ``T = {x in C : V(x) <= level}`` with ``C`` the planning cell of ``mode``
    (:func:`~pwaqr_drake.model.tighten.planning_cells`: ``X_mode ∩ D`` tightened by
    ``margin``) and ``level`` the least ``V`` over the states of ``C`` whose successor under
    the law leaves ``C`` or whose input leaves ``U`` (:func:`leaving_level`). Because the
    subsystem's dynamics are those of ``mode`` and its domain contains ``C``, the
    certificate (13) holds on ``C``: every ``x`` in ``T`` has its successor in ``C`` with
    ``V(x+) <= V(x) - l(x, u) <= level``, so ``T`` is invariant and the law's inputs lie
    in ``U`` on it.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
        The system of the MPC.
    result : PLSynthesisResult or PWASynthesisResult
        Certified (``success``) for ``subsystem``, with a cost.
    subsystem : PiecewiseAffineSystem
        One mode, with ``pwa``'s ``A``, ``B``, ``c`` of ``mode``.
    mode : int
    margin : float
        ``>= 0``, the planning margin of the MPC.
    input_bounds : (lower, upper) or HPolyhedron, optional
        ``U`` of the MPC.

    Raises
    ------
    MismatchError
        The result certifies another system than ``subsystem``, or the subsystem's dynamics
        differ from mode ``mode`` of ``pwa`` (naming which of ``A``, ``B``, ``c``).
    ModelError
        The subsystem has more than one mode or other dimensions, or its domain (cell ∩
        domain) misses part of the planning cell (naming the row).
    MethodError
        The result is not certified, or the level is not positive.
    OptionError
        Bad ``mode`` or ``margin``.
    SolverFailure
        An LP or QP without a confirmed answer.
    """
    pwa, subsystem = as_system(pwa), as_system(subsystem)
    mode = integer(mode, "mode", minimum=0, maximum=pwa.num_modes - 1)
    margin = real(margin, "margin", lower=0.0)
    if subsystem.num_modes != 1 or (subsystem.num_states, subsystem.num_inputs) != (
            pwa.num_states, pwa.num_inputs):
        raise ModelError(f"subsystem must have one mode and {pwa.num_states} states, "
                         f"{pwa.num_inputs} inputs; got {subsystem.num_modes} modes, "
                         f"{subsystem.num_states} states, {subsystem.num_inputs} inputs")
    P, q, r, K, b = certified_parts(subsystem, result, "subsystem_terminal: the result")
    differs = [name for name, ours, theirs in (("A", subsystem.A[0], pwa.A[mode]),
                                               ("B", subsystem.B[0], pwa.B[mode]),
                                               ("c", subsystem.c[0], pwa.c[mode]))
               if not np.array_equal(ours, theirs)]
    if differs:
        raise MismatchError(f"subsystem_terminal: the subsystem's {', '.join(differs)} "
                            f"differ{'s' if len(differs) == 1 else ''} from mode {mode} of the "
                            "system")
    H, h = planning_cells(pwa, margin)[mode]
    G, g = cell_region(subsystem, 0)
    for k, (row, bound) in enumerate(zip(G, g)):
        top = maximize(H, h, row)
        if top is not None and top > bound + CONTAINMENT_TOLERANCE * (
                float(np.linalg.norm(row)) + abs(bound) + 1.0):
            raise ModelError(f"subsystem_terminal: the subsystem's domain misses part of the "
                             f"planning cell of mode {mode}: its row {k} reaches {top:.6g} > "
                             f"{bound:.6g} there")
    Fu, fu = input_rows(input_bounds, pwa.num_inputs)
    level = leaving_level((P[0], q[0], r[0]), (H, h), (pwa.A[mode], pwa.B[mode], pwa.c[mode]),
                          (K[0], b[0]), (H, h), (Fu, fu), f"the planning cell of mode {mode}")
    if not level > 0:
        raise MethodError(f"subsystem_terminal: the level is {level:.6g} <= 0: no sublevel set "
                          "of V is kept in the planning cell by the certified law")
    return TerminalPiece(V=PiecewiseQuadratic(P[:1], q[:1], r[:1]), H=H, h=h,
                         level=None if not np.isfinite(level) else level, K=K[0], b=b[0],
                         mode=mode, source=f"{result.method} of a subsystem",
                         kind=TerminalKind.INVARIANT)
