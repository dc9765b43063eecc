"""The least value of a quadratic on a polyhedron: one scale-free convex QP for every check.

The certified region (:mod:`pwaqr_drake.analysis.region`), the terminal level of certified MPC
(:mod:`pwaqr_drake.mpc.certified`) and the sign of ``V`` on a cell
(:mod:`pwaqr_drake.synthesis.pwa_bmi`) all need ``min x'P x + 2 q'x + r`` over
``{x : H x <= h}`` with ``P >= 0``. Their answers decide what is certified, so
:func:`least_value` is written for that use
(``docs/math.md``, "Auxiliary LPs and QPs"):

* **scale-free**: each coordinate is measured in the unit in which ``P`` has a unit diagonal,
  the rows are normalized (:func:`~pwaqr_drake.model.cells.normalized_rows`), the state is
  measured in the polyhedron's own unit and the objective is divided by its size, so that
  the solver sees data of order 1 whether ``P`` is ``1`` or ``5e12`` and whatever the units
  of each state;
* **exact**: Clarabel's solution is polished on its active set (the KKT system solved,
  primal feasibility and dual signs checked), which removes the interior-point solver's
  ~1e-9 offset from the boundary;
* **status discipline**: the answer is :class:`QuadraticMinimum` with ``status``
  ``"optimal"``, ``"infeasible"`` (only when the LP of :func:`~pwaqr_drake.model.cells.maximize`
  confirms that the polyhedron is empty), ``"unbounded"`` (``P`` singular along a ray of a
  nonempty polyhedron) or ``"failed"`` with the reason. A "PrimalInfeasible" on a
  nonempty polyhedron is a failure, never "no state is there".
"""

from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from ..errors import SolverFailure
from .cells import maximize, normalized_rows, polyhedron_scale

#: Clarabel's gap and feasibility tolerances on the normalized problem.
SOLVER_TOLERANCE = 1e-10
#: A solution may violate a normalized row by this much (relative to the polyhedron's unit).
FEASIBILITY_TOLERANCE = 1e-7


@dataclass(frozen=True)
class QuadraticMinimum:
    """The answer of :func:`least_value`.

    Attributes
    ----------
    status : str
        ``"optimal"``, ``"infeasible"`` (the polyhedron is empty, confirmed by an LP),
        ``"unbounded"`` or ``"failed"``.
    value : float
        The minimum; ``inf`` when infeasible, ``-inf`` when unbounded, NaN when failed.
    state : ndarray or None
        The minimizer (when optimal).
    reason : str
        Why it failed (``""`` otherwise).
    """

    status: str
    value: float
    state: np.ndarray | None = None
    reason: str = ""


def _failed(reason):
    return QuadraticMinimum("failed", np.nan, None, reason)


def _empty_or(status, H, h, reason):
    """``"infeasible"`` when an LP confirms that ``{H x <= h}`` is empty, else ``status``
    (a failure with ``reason`` for a claimed infeasibility the LP refutes)."""
    try:
        empty = maximize(H, h, np.zeros(H.shape[1])) is None
    except SolverFailure as error:
        return _failed(f"{reason}, and the LP that would confirm it failed: {error}")
    if empty:
        return QuadraticMinimum("infeasible", np.inf)
    if status == "unbounded":
        return QuadraticMinimum("unbounded", -np.inf)
    return _failed(reason)


def _polish(P, q, H, h, x, unit):
    """The KKT point of ``min x'P x + 2 q'x`` on the active set of ``x``, or ``x`` itself
    when no threshold gives a feasible point with nonnegative duals.

    ``H`` has unit rows, ``|P| = 1`` and ``unit`` is the polyhedron's length, so that every
    threshold is relative (slacks to ``unit + |h|``, the KKT residual to the gradient)."""
    n = len(x)
    scale = unit + np.abs(h)
    for threshold in (1e-5, 1e-7, 1e-9):
        active = _independent(H, np.flatnonzero(h - H @ x <= threshold * scale))
        A = H[active]
        kkt = np.block([[2.0 * P, A.T], [A, np.zeros((len(A), len(A)))]])
        rhs = np.concatenate([-2.0 * q, h[active]])
        try:
            solution = np.linalg.solve(kkt, rhs)
        except np.linalg.LinAlgError:  # P singular on the active face
            solution = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
        y, duals = solution[:n], solution[n:]
        dual_scale = unit + np.linalg.norm(2.0 * P @ y + 2.0 * q)
        if (np.all(H @ y <= h + 1e-12 * scale) and np.all(duals >= -1e-9 * dual_scale)
                and np.allclose(kkt @ solution, rhs, atol=1e-9 * dual_scale)):
            return y
    return x


def _coordinate_scale(P):
    """``D = diag(P)^(-1/2)`` (the median of it where ``P_jj = 0``; ones for ``P = 0``)."""
    diagonal = np.diag(P)
    positive = diagonal > 0
    if not np.any(positive):
        return np.ones(len(diagonal))
    inverse_roots = 1.0 / np.sqrt(diagonal[positive])
    D = np.full(len(diagonal), float(np.median(inverse_roots)))
    D[positive] = inverse_roots
    return D


def _independent(H, rows):
    """The rows of ``rows`` whose unit rows ``H`` are linearly independent of the ones before
    (a facet shared by a cell and a constraint appears twice; the KKT system needs it once)."""
    kept = []
    for k in rows:
        if np.linalg.matrix_rank(H[kept + [k]], tol=1e-10) > len(kept):
            kept.append(k)
    return kept


def least_value(P, q, r, H, h) -> QuadraticMinimum:
    """``min x'P x + 2 q'x + r`` over ``{x : H x <= h}`` for ``P >= 0`` (module docstring).

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Symmetric positive semidefinite (checked relative to its norm).
    q : ndarray, shape (n,)
    r : float
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)

    Returns
    -------
    QuadraticMinimum
        Never raises for a solver's outcome: a status other than a confirmed answer is
        ``"failed"`` with the reason, for the caller to report.
    """
    P = 0.5 * (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T)
    q, r = np.asarray(q, dtype=float), float(r)
    H, h = np.asarray(H, dtype=float).reshape(len(h), P.shape[0]), np.asarray(h, dtype=float)
    data = (P, q, r, H, h)
    if not all(np.all(np.isfinite(part)) for part in data):
        return _failed("the quadratic or the polyhedron has non-finite entries")
    size = float(np.linalg.norm(P, 2))
    if size and float(np.min(np.linalg.eigvalsh(P))) < -1e-9 * size:
        return _failed("P is not positive semidefinite, so the QP is not convex")
    # z = x / D: coordinates in which P has a unit diagonal, so that a state written in other
    # units per coordinate gives the same problem.
    D = _coordinate_scale(P)
    P_z, q_z = D[:, None] * P * D[None, :], D * q
    rows = normalized_rows(H * D[None, :], h)
    if rows is None:
        return QuadraticMinimum("infeasible", np.inf)
    H_n, h_z = rows
    # z = unit * y; the objective over y divided by its size.
    unit = polyhedron_scale(h_z)
    h_n = h_z / unit
    P_n, q_n = unit * unit * P_z, unit * q_z
    weight = max(float(np.linalg.norm(P_n, 2)), float(np.linalg.norm(q_n))) or 1.0
    P_n, q_n = P_n / weight, q_n / weight
    prog = MathematicalProgram()
    y = prog.NewContinuousVariables(P.shape[0], "y")
    prog.AddQuadraticCost(2.0 * P_n, 2.0 * q_n, y, is_convex=True)
    if len(h_n):
        prog.AddLinearConstraint(H_n, np.full(len(h_n), -np.inf), h_n, y)
    solver = ClarabelSolver()
    options = SolverOptions()
    for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        options.SetOption(solver.id(), name, SOLVER_TOLERANCE)
    result = solver.Solve(prog, None, options)
    name = result.get_solution_result().name
    if not result.is_success():
        reason = f"Clarabel returned {name}"
        if "Infeasible" in name and "Dual" not in name:
            return _empty_or("failed", H, h, f"{reason} but an LP finds the polyhedron nonempty")
        if "Dual" in name or "Unbounded" in name:
            return _empty_or("unbounded", H, h, reason)
        return _failed(reason)
    # Polished in z (unit rows, not divided by unit), so that a minimizer on a facet is exact
    # there (z = x when P has a unit diagonal).
    norm_z = float(np.linalg.norm(P_z, 2)) or 1.0
    z = _polish(P_z / norm_z, q_z / norm_z, H_n, h_z, unit * result.GetSolution(y), unit)
    worst = float(np.max(H_n @ z - h_z, initial=0.0)) / unit
    if worst > FEASIBILITY_TOLERANCE * (1.0 + float(np.max(np.abs(h_n), initial=0.0))):
        return _failed(f"Clarabel's solution violates a row by {worst:.3g} (normalized)")
    x = D * z
    return QuadraticMinimum("optimal", float(x @ P @ x + 2.0 * q @ x + r), x)
