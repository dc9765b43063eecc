"""The per-sequence solves of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`.

Each mode sequence is a strictly convex QP in the stacked inputs (:mod:`.condense`), plus,
where its terminal piece has a level, the ellipsoid ``V_j(x_N) <= c``:

* :func:`solve_qp` solves the QP without the ellipsoid by DAQP (a dual active-set solver
  written for MPC; ``primal_tol=1e-9``). On the box Valkyrie at N = 3 it solved QPs that
  scipy's NNLS least-distance routine (the former back end) reported infeasible, and solved
  the others faster with the same cost (``docs/mpc_comparison.md`` has the numbers);
* :func:`solve_cone` solves the sequence with the ellipsoid as a second-order cone, by
  Clarabel called directly (no ``MathematicalProgram`` to build per solve; on the box
  Valkyrie at N = 3 both take about 2 ms, the interior-point iterations dominate). It also decides every QP that DAQP does not solve: a sequence is dropped as
  infeasible only when Clarabel reports it infeasible **and** the least terminal value over
  the sequence's rows exceeds the level (:func:`confirmed_infeasible`, a scale-free QP with
  an LP behind its own "infeasible"); any other outcome is ``UNRESOLVED``, never
  ``INFEASIBLE``.

Each takes the sequence's :class:`~pwaqr_drake.mpc.condense.CondensedSequence` and returns a
:class:`~pwaqr_drake.records.SolveStatus` with the inputs.
"""

import functools
import weakref
from ctypes import c_int

import numpy as np
import scipy.sparse

from ..model.polyhedra import contains
from ..model.quadratic import least_value
from ..records import SolveStatus
from ..sdp.conic import clarabel_settings
from .condense import CondensedSequence
from .units import median_facet_distance

__all__ = ["FEASIBILITY_TOLERANCE", "confirmed_infeasible", "feasible", "plan_quadratic",
           "solve_cone", "solve_qp"]

#: Relative tolerance of the constraint checks of a solution.
FEASIBILITY_TOLERANCE = 1e-7
#: DAQP's primal feasibility tolerance.
PRIMAL_TOLERANCE = 1e-9
#: Clarabel's gap and feasibility tolerances (its defaults; the solution is re-checked at
#: :data:`FEASIBILITY_TOLERANCE`).
CONE_TOLERANCE = 1e-8
#: DAQP's exit flags: a solution (optimal, or optimal to its soft tolerance), infeasible.
DAQP_SOLVED, DAQP_INFEASIBLE = (1, 2), -1


@functools.cache
def _cone_settings():
    """Clarabel's settings of :func:`solve_cone`, built (and checked) once: the solver copies
    them, and checking them per solve would cost a tenth of the solve."""
    return clarabel_settings({"verbose": False, "tol_gap_abs": CONE_TOLERANCE,
                              "tol_gap_rel": CONE_TOLERANCE, "tol_feas": CONE_TOLERANCE})


def feasible(data: CondensedSequence, U: np.ndarray, x0: np.ndarray, piece) -> bool:
    """Whether the inputs ``U`` from ``x0`` make a plan of the sequence: re-simulated with its
    modes' ``A, B, c``, every planned state, input, coupled state and input
    (:attr:`~.problem.SequenceRows.couplings`) and the terminal state in its rows by the
    package's membership rule (:func:`~pwaqr_drake.model.polyhedra.contains`) at the relative
    :data:`FEASIBILITY_TOLERANCE` of normalized rows, with each coordinate's largest value
    along the plan as the size of its rounding and at least the sequence's own unit along it
    (:func:`_units`: where its rows cross that axis, or its terminal sublevel set's extent, so
    that a plan converging to the origin is judged in the problem's unit, and a coordinate in
    small units not in a large one's), and ``V(x_N)`` within a relative
    :data:`FEASIBILITY_TOLERANCE` of the level. The
    one acceptance rule of every plan of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`
    (the hybrid MPC's plans pass the same rule in :mod:`pwaqr_drake.mpc.plan_check`).

    Parameters
    ----------
    data : CondensedSequence
    U : (N m,) ndarray
    x0 : (n,) ndarray
    piece : TerminalPiece
        Its level (if any) bounds ``V(x_N)``.
    """
    rows = data.rows
    inputs = np.asarray(U, dtype=float).reshape(rows.horizon, rows.num_inputs)
    states = [np.asarray(x0, dtype=float)]
    for (A, B, c), u in zip(rows.dynamics, inputs):
        states.append(A @ states[-1] + B @ u + c)
    if not (np.all(np.isfinite(states)) and np.all(np.isfinite(inputs))):
        return False
    # Per coordinate, so that a coordinate in small units is not judged in a large one's.
    state_unit, input_unit = _units(data)
    size = np.maximum(np.max(np.abs(np.array(states)), axis=0), state_unit)
    size_u = np.maximum(np.max(np.abs(inputs), axis=0, initial=0.0), input_unit)
    checks = [(x, cell, size) for x, cell in zip(states[1:-1], rows.stages)]
    checks += [(u, rows.inputs, size_u) for u in inputs]
    checks.append((states[-1], rows.terminal, size))
    # A robust problem's rows on a step's state and input together (its model error bound).
    checks += [(np.concatenate([x, u]), (np.hstack([Hx, Hu]), h), np.concatenate([size, size_u]))
               for x, u, (Hx, Hu, h) in zip(states, inputs, rows.couplings)]
    if not all(contains(H, h, value, FEASIBILITY_TOLERANCE, scale)
               for value, (H, h), scale in checks if len(h)):
        return False
    if piece.level is None:
        return True
    return piece.value(states[-1]) <= piece.level * (1.0 + FEASIBILITY_TOLERANCE)


#: Per condensed sequence, its units (:func:`_units`).
_UNITS = weakref.WeakKeyDictionary()


def _axis_units(H, h, fallback):
    """Per coordinate ``j``, the median distance ``|h_k / H_kj|`` at which the rows that move
    with ``x_j`` (``|H_kj|`` at least ``1e-3`` of the row's largest entry, ``h_k != 0``) cross
    its axis: a length in ``x_j``'s own unit; ``fallback`` for a coordinate no such row has."""
    H, h = np.asarray(H, dtype=float), np.asarray(h, dtype=float)
    units = np.full(H.shape[1], float(fallback))
    if not len(h):
        return units
    largest = np.max(np.abs(H), axis=1, keepdims=True)
    for j in range(H.shape[1]):
        moves = (np.abs(H[:, j]) >= 1e-3 * largest[:, 0]) & (h != 0) & (largest[:, 0] > 0)
        if np.any(moves):
            units[j] = float(np.median(np.abs(h[moves] / H[moves, j])))
    return units


def _units(data):
    """``(state units, input units)`` of a sequence, per coordinate: where its state rows
    (start, stages, terminal) cross each axis (:func:`_axis_units`), and at least the extent
    ``sqrt(c (P^-1)_jj)`` of its terminal sublevel set along it; the same for the input rows.
    A coordinate the rows do not give takes the median nonzero facet distance (1 when every
    row passes through the origin)."""
    if data not in _UNITS:
        rows, piece = data.rows, data.rows.piece
        state = [rows.start, *rows.stages, rows.terminal]
        H, h = np.vstack([H for H, _ in state]), np.concatenate([h for _, h in state])
        unit = _axis_units(H, h, median_facet_distance(H, h) or 1.0)
        if piece.level is not None and piece.level > 0:
            inverse = np.linalg.pinv(piece.P)
            unit = np.maximum(unit, np.sqrt(piece.level * np.clip(np.diag(inverse), 0, None)))
        _UNITS[data] = (unit, _axis_units(*rows.inputs,
                                          median_facet_distance(*rows.inputs) or 1.0))
    return _UNITS[data]


def solve_qp(data: CondensedSequence, g: np.ndarray,
             rhs: np.ndarray) -> tuple[SolveStatus, np.ndarray | None]:
    """``min U'H U + 2 g'U`` s.t. ``A U <= rhs`` by DAQP: ``(status, U)``.

    ``status`` is ``OPTIMAL`` (``U`` checked against the rows), ``INFEASIBLE`` (DAQP's
    claim, to be confirmed by :func:`solve_cone` before a sequence is dropped) or
    ``UNRESOLVED``.

    Parameters
    ----------
    data : CondensedSequence
    g : (N m,) ndarray
        The linear term at ``x_0``.
    rhs : ndarray
        ``b + E x_0``.
    """
    import daqp

    A = data.A
    U, _, flag, _ = daqp.solve(2.0 * data.H, 2.0 * g, A, rhs, np.full(len(rhs), -1e30),
                               np.zeros(len(rhs), dtype=c_int), primal_tol=PRIMAL_TOLERANCE)
    if flag == DAQP_INFEASIBLE:
        return SolveStatus.INFEASIBLE, None
    if flag in DAQP_SOLVED and np.all(np.isfinite(U)) and np.all(
            A @ U <= rhs + FEASIBILITY_TOLERANCE * (1.0 + np.abs(rhs))):
        return SolveStatus.OPTIMAL, np.asarray(U, dtype=float)
    return SolveStatus.UNRESOLVED, None


def plan_quadratic(data: CondensedSequence, x0: np.ndarray,
                   piece) -> tuple[np.ndarray, np.ndarray, float]:
    """``(G, h, v0)`` with ``V_piece(x_N) = U'G U + 2 h'U + v0`` for ``x_N = Gam U + base``
    (``base`` the terminal state of ``U = 0``): the terminal value as a quadratic in ``U``.

    Parameters
    ----------
    data : CondensedSequence
    x0 : (n,) ndarray
    piece : TerminalPiece
    """
    Gam = data.Gam
    base = data.terminal_state(np.zeros(Gam.shape[1]), x0)
    return (Gam.T @ piece.P @ Gam, Gam.T @ (piece.P @ base + piece.q), float(piece.value(base)))


def confirmed_infeasible(data: CondensedSequence, rhs: np.ndarray, x0: np.ndarray,
                         piece) -> bool:
    """Whether the sequence is certainly infeasible: the least ``V_j(x_N)`` over the inputs
    that satisfy its rows exceeds the level (or no input satisfies them).

    ``x_N = Gam U + base`` makes ``V_j(x_N)`` a convex quadratic in ``U``; its least value on
    ``{U : A U <= rhs}`` is the scale-free, status-disciplined QP of
    :func:`~pwaqr_drake.model.quadratic.least_value` ("infeasible" only when an LP confirms
    the rows empty). Without a level the rows alone decide (a zero quadratic).

    Parameters
    ----------
    data : CondensedSequence
    rhs : ndarray
        ``b + E x_0``.
    x0 : (n,) ndarray
    piece : TerminalPiece
    """
    Gam = data.Gam
    if piece.level is None:
        quadratic = (np.zeros((Gam.shape[1],) * 2), np.zeros(Gam.shape[1]), 0.0)
    else:
        quadratic = plan_quadratic(data, x0, piece)
    least = least_value(*quadratic, data.A, rhs)
    if least.status is SolveStatus.INFEASIBLE:
        return True
    return (least.status is SolveStatus.OPTIMAL and piece.level is not None
            and least.value > piece.level * (1.0 + FEASIBILITY_TOLERANCE) + FEASIBILITY_TOLERANCE)


def solve_cone(data: CondensedSequence, g: np.ndarray, rhs: np.ndarray, x0: np.ndarray,
               piece) -> tuple[SolveStatus, np.ndarray | None]:
    """The sequence's QP with the terminal level of ``piece`` (if any) by Clarabel:
    ``(status, U)``, ``INFEASIBLE`` only with a checked Farkas certificate.

    ``V(x_N) <= c`` is scaled to ``V / c <= 1`` and written as the rotated cone
    ``2 t s >= |C x_N|^2`` with ``t = 1 - (2 q'x_N + r) / c``, ``s = 1/2``, ``C'C = P / c``, a
    second-order cone in ``((t + s) / sqrt 2, (t - s) / sqrt 2, C x_N)``.

    Parameters
    ----------
    data : CondensedSequence
    g : (N m,) ndarray
        The linear term at ``x_0``.
    rhs : ndarray
        ``b + E x_0``.
    x0 : (n,) ndarray
    piece : TerminalPiece
    """
    import clarabel

    A_lin = data.A
    blocks, rhs_blocks = [A_lin], [rhs]
    cones = [clarabel.NonnegativeConeT(len(rhs))]
    if piece.level is not None:
        scale = piece.level
        eigenvalues, vectors = np.linalg.eigh(piece.P / scale)
        C = (vectors * np.sqrt(np.clip(eigenvalues, 0.0, None))).T
        Gam = data.Gam
        base = data.terminal_state(np.zeros(Gam.shape[1]), x0)
        t0 = 1.0 - (2.0 * piece.q @ base + piece.r) / scale
        t_row = 2.0 * (piece.q @ Gam) / scale
        root = np.sqrt(0.5)
        blocks.append(np.vstack([root * t_row, root * t_row, -C @ Gam]))
        rhs_blocks.append(np.concatenate([[root * (t0 + 0.5), root * (t0 - 0.5)], C @ base]))
        cones.append(clarabel.SecondOrderConeT(2 + len(C)))
    A = np.vstack(blocks)
    b = np.concatenate(rhs_blocks)
    solver = clarabel.DefaultSolver(scipy.sparse.csc_matrix(np.triu(2.0 * data.H)), 2.0 * g,
                                    scipy.sparse.csc_matrix(A), b, cones, _cone_settings())
    solution = solver.solve()
    if solution.status == clarabel.SolverStatus.Solved:
        U = np.asarray(solution.x, dtype=float)
        if feasible(data, U, x0, piece):
            return SolveStatus.OPTIMAL, U
        return SolveStatus.UNRESOLVED, None
    if (solution.status == clarabel.SolverStatus.PrimalInfeasible
            and confirmed_infeasible(data, rhs, x0, piece)):
        return SolveStatus.INFEASIBLE, None
    return SolveStatus.UNRESOLVED, None
