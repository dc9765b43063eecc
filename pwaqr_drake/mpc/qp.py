"""The per-sequence solves of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`.

Each mode sequence is a strictly convex QP in the stacked inputs (:mod:`.condense`), plus,
where its terminal piece has a level, the ellipsoid ``V_j(x_N) <= c``:

* :func:`solve_qp` solves the QP without the ellipsoid by DAQP (a dual active-set solver
  written for MPC; ``primal_tol=1e-9``). On the box Valkyrie at N = 3 it solved QPs that
  scipy's NNLS least-distance routine (the former back end) reported infeasible, and solved
  the others faster with the same cost (``docs/mpc_comparison.md`` has the numbers);
* :func:`solve_cone` solves the sequence with the ellipsoid as a second-order cone, by
  Clarabel called directly (no ``MathematicalProgram``: a few hundred microseconds instead of
  milliseconds). It also decides every QP that DAQP does not solve: a sequence is dropped as
  infeasible only when Clarabel reports it infeasible **and** its Farkas certificate checks
  (:func:`farkas_certificate`); any other outcome is "unresolved", never "infeasible".
"""

from ctypes import c_int

import numpy as np
import scipy.sparse

__all__ = ["FEASIBILITY_TOLERANCE", "OPTIMAL", "INFEASIBLE", "UNRESOLVED", "farkas_certificate",
           "feasible", "solve_cone", "solve_qp"]

#: Relative tolerance of the constraint checks of a solution.
FEASIBILITY_TOLERANCE = 1e-7
#: DAQP's primal feasibility tolerance.
PRIMAL_TOLERANCE = 1e-9
#: A Farkas certificate ``z`` confirms infeasibility when ``|A'z|_inf <= this * |b'z|``:
#: a feasible plan would need inputs of 1-norm above ``1 / this``.
CERTIFICATE_TOLERANCE = 1e-8
#: Clarabel's gap and feasibility tolerances.
CONE_TOLERANCE = 1e-9
#: Statuses of a sequence's solve.
OPTIMAL, INFEASIBLE, UNRESOLVED = "optimal", "infeasible", "unresolved"


def feasible(data: dict, U: np.ndarray, x0: np.ndarray, piece) -> bool:
    """Whether the inputs ``U`` satisfy the rows ``A U <= b + E x0`` and the terminal level
    of ``piece`` (relative tolerance :data:`FEASIBILITY_TOLERANCE`)."""
    rhs = data["b"] + data["E"] @ x0
    if not np.all(data["A"] @ U <= rhs + FEASIBILITY_TOLERANCE * (1.0 + np.abs(rhs))):
        return False
    if piece.level is None:
        return True
    x_N = data["Phi"] @ x0 + data["Gam"] @ U + data["phi"]
    return piece.value(x_N) <= piece.level * (1.0 + FEASIBILITY_TOLERANCE) + FEASIBILITY_TOLERANCE


def solve_qp(data: dict, g: np.ndarray, rhs: np.ndarray) -> tuple[str, np.ndarray | None]:
    """``min U'H U + 2 g'U`` s.t. ``A U <= rhs`` by DAQP: ``(status, U)``.

    ``status`` is :data:`OPTIMAL` (``U`` checked against the rows), :data:`INFEASIBLE`
    (DAQP's claim, to be confirmed by :func:`solve_cone` before a sequence is dropped) or
    :data:`UNRESOLVED`.
    """
    import daqp

    A = data["A"]
    U, _, flag, _ = daqp.solve(2.0 * data["H"], 2.0 * g, A, rhs, np.full(len(rhs), -1e30),
                               np.zeros(len(rhs), dtype=c_int), primal_tol=PRIMAL_TOLERANCE)
    if flag == -1:
        return INFEASIBLE, None
    if flag in (1, 2) and np.all(np.isfinite(U)) and np.all(
            A @ U <= rhs + FEASIBILITY_TOLERANCE * (1.0 + np.abs(rhs))):
        return OPTIMAL, np.asarray(U, dtype=float)
    return UNRESOLVED, None


def farkas_certificate(A, b, nonnegative: int, z) -> bool:
    """Whether ``z`` proves ``{U : b - A U in K}`` empty, ``K`` the nonnegative orthant of the
    first ``nonnegative`` rows times one second-order cone of the rest (if any).

    ``z`` is first projected on the dual cone ``K* = K``; it proves infeasibility when
    ``b'z < 0`` and ``A'z = 0`` up to :data:`CERTIFICATE_TOLERANCE` ``* |b'z|`` (for any
    ``U`` in the set, ``0 <= z'(b - A U) = b'z - (A'z)'U``).
    """
    z = np.array(z, dtype=float)
    z[:nonnegative] = np.maximum(z[:nonnegative], 0.0)
    if len(z) > nonnegative:
        head, tail = z[nonnegative], z[nonnegative + 1:]
        z[nonnegative] = max(head, float(np.linalg.norm(tail)))
    gap = float(b @ z)
    return gap < 0.0 and float(np.max(np.abs(A.T @ z), initial=0.0)) <= (
        CERTIFICATE_TOLERANCE * abs(gap))


def solve_cone(data: dict, g: np.ndarray, rhs: np.ndarray, x0: np.ndarray,
               piece) -> tuple[str, np.ndarray | None]:
    """The sequence's QP with the terminal level of ``piece`` (if any) by Clarabel:
    ``(status, U)``, :data:`INFEASIBLE` only with a checked Farkas certificate.

    ``V(x_N) <= c`` is scaled to ``V / c <= 1`` and written as the rotated cone
    ``2 t s >= |C x_N|^2`` with ``t = 1 - (2 q'x_N + r) / c``, ``s = 1/2``, ``C'C = P / c``, a
    second-order cone in ``((t + s) / sqrt 2, (t - s) / sqrt 2, C x_N)``.
    """
    import clarabel

    A_lin = data["A"]
    blocks, rhs_blocks = [A_lin], [rhs]
    cones = [clarabel.NonnegativeConeT(len(rhs))]
    if piece.level is not None:
        scale = piece.level
        eigenvalues, vectors = np.linalg.eigh(piece.P / scale)
        C = (vectors * np.sqrt(np.clip(eigenvalues, 0.0, None))).T
        base = data["Phi"] @ x0 + data["phi"]
        Gam = data["Gam"]
        t0 = 1.0 - (2.0 * piece.q @ base + piece.r) / scale
        t_row = 2.0 * (piece.q @ Gam) / scale
        root = np.sqrt(0.5)
        blocks.append(np.vstack([root * t_row, root * t_row, -C @ Gam]))
        rhs_blocks.append(np.concatenate([[root * (t0 + 0.5), root * (t0 - 0.5)], C @ base]))
        cones.append(clarabel.SecondOrderConeT(2 + len(C)))
    A = np.vstack(blocks)
    b = np.concatenate(rhs_blocks)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = CONE_TOLERANCE
    solver = clarabel.DefaultSolver(scipy.sparse.csc_matrix(np.triu(2.0 * data["H"])), 2.0 * g,
                                    scipy.sparse.csc_matrix(A), b, cones, settings)
    solution = solver.solve()
    status = str(solution.status)
    if status == "Solved":
        U = np.asarray(solution.x, dtype=float)
        if feasible(data, U, x0, piece):
            return OPTIMAL, U
        return UNRESOLVED, None
    if status == "PrimalInfeasible" and farkas_certificate(A, b, len(rhs), solution.z):
        return INFEASIBLE, None
    return UNRESOLVED, None
