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
* **status discipline**: the answer is :class:`QuadraticMinimum` with a
  :class:`~pwaqr_drake.records.SolveStatus`: ``OPTIMAL``, ``INFEASIBLE`` (only when the LP of
  :func:`~pwaqr_drake.model.cells.maximize` confirms that the polyhedron is empty),
  ``UNBOUNDED`` (``P`` singular along a ray of a nonempty polyhedron) or ``UNRESOLVED`` with
  the reason. A "PrimalInfeasible" on a nonempty polyhedron is a failure, never "no state is
  there".

:class:`PiecewiseQuadratic` is the type of such a ``V`` with one piece per cell: its value,
gradient, convexity check and least value on a polyhedron are written here once.
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolutionResult, SolverOptions

from ..errors import MethodError, ShapeError, SolverFailure
from ..records import CompactRepr, SolveStatus
from ..validation import as_array
from .cells import maximize, normalized_rows, polyhedron_scale
from .polyhedra import inscribed_ball

__all__ = ["PSD_TOLERANCE", "PiecewiseQuadratic", "QuadraticMinimum", "QuadraticParts",
           "least_value"]

#: Clarabel's gap and feasibility tolerances on the normalized problem.
SOLVER_TOLERANCE = 1e-10
#: A solution may violate a normalized row by this much (relative to the polyhedron's unit).
FEASIBILITY_TOLERANCE = 1e-7
#: ``P`` counts as positive semidefinite when its least eigenvalue is at least
#: ``-PSD_TOLERANCE`` times ``max(1, max |P_ij|)`` (the rounding of a solver's ``P``).
PSD_TOLERANCE = 1e-9


@dataclass(frozen=True)
class QuadraticMinimum:
    """The answer of :func:`least_value`.

    Attributes
    ----------
    status : SolveStatus
        ``OPTIMAL``, ``INFEASIBLE`` (the polyhedron is empty, confirmed by an LP),
        ``UNBOUNDED`` or ``UNRESOLVED`` (a failure, with the reason).
    value : float
        The minimum; ``inf`` when infeasible, ``-inf`` when unbounded, NaN when unresolved.
    state : ndarray or None
        The minimizer (when optimal).
    reason : str
        Why it failed (``""`` otherwise).
    """

    status: SolveStatus
    value: float
    state: np.ndarray | None = None
    reason: str = ""


@dataclass(frozen=True, eq=False, repr=False)
class PiecewiseQuadratic(CompactRepr):
    """``V(x) = x'P_i x + 2 q_i'x + r_i`` on piece ``i``: the value function of a certified
    controller ((14), or the full form (27)), of a certified region and of a terminal piece.

    The one place where such a ``V`` is evaluated, differentiated, checked convex and
    minimized over a polyhedron. Build it with :meth:`of` (checked shapes, ``P``
    symmetrized) or directly from float arrays.

    Attributes
    ----------
    P : tuple of ndarray, shape (n, n) each
    q : tuple of ndarray, shape (n,) each
    r : tuple of float
    """

    P: tuple
    q: tuple
    r: tuple

    @classmethod
    def of(cls, P: ArrayLike, q: ArrayLike | None = None, r: ArrayLike | None = None,
           what: str = "V") -> "PiecewiseQuadratic":
        """The function of per-piece ``P``, ``q``, ``r`` (one piece when ``P`` is a matrix).

        Parameters
        ----------
        P : (n, n) array_like or sequence of them
            Symmetrized (``(P + P')/2``).
        q : (n,) array_like or sequence of them, optional
            Zero when omitted.
        r : float or sequence of float, optional
            Zero when omitted.
        what : str
            Names the function in an error.

        Raises
        ------
        ShapeError, ModelError
            Pieces of different sizes or non-numeric, non-finite entries.
        """
        try:
            single = np.ndim(P) == 2
        except ValueError:  # pieces of different sizes: checked one by one below
            single = False
        Ps = [P] if single else list(P)
        if not Ps:
            raise ShapeError(f"{what} needs at least one piece")
        n = np.shape(Ps[0])[0] if np.ndim(Ps[0]) == 2 else -1
        if n < 0:
            raise ShapeError(f"{what}: P must be (n, n) matrices; got shape {np.shape(Ps[0])}")
        Ps = [as_array(p, (n, n), f"{what}: P[{i}]") for i, p in enumerate(Ps)]
        s = len(Ps)
        qs = ([np.zeros(n)] * s if q is None else [q] if single else list(q))
        rs = ([0.0] * s if r is None else [r] if single else list(r))
        if len(qs) != s or len(rs) != s:
            raise ShapeError(f"{what}: {s} pieces of P but {len(qs)} of q and {len(rs)} of r")
        return cls(tuple(0.5 * (p + p.T) for p in Ps),
                   tuple(as_array(v, (n,), f"{what}: q[{i}]") for i, v in enumerate(qs)),
                   tuple(float(as_array(v, (), f"{what}: r[{i}]")) for i, v in enumerate(rs)))

    @classmethod
    def lyapunov(cls, P, q=None, r=None) -> "PiecewiseQuadratic":
        """A synthesis's ``V`` as it came: ``P`` per piece as given (not symmetrized, so that
        the certified numbers are the solver's), ``q`` and ``r`` zeros when omitted (the PL
        routes, ``V = x'P_i x``).

        Parameters
        ----------
        P : sequence of ndarray
            Empty when the solver returned nothing usable.
        q : sequence of ndarray, optional
        r : sequence of float, optional
        """
        P = tuple(P)
        q = tuple(np.zeros(len(p)) for p in P) if q is None else tuple(q)
        r = tuple(0.0 for _ in P) if r is None else tuple(r)
        return cls(P, q, r)

    @property
    def num_pieces(self) -> int:
        """The number of pieces."""
        return len(self.P)

    @property
    def num_states(self) -> int:
        """``n``."""
        return self.P[0].shape[0]

    def piece(self, i: int) -> "PiecewiseQuadratic":
        """Piece ``i`` alone, as a one-piece function.

        Parameters
        ----------
        i : int
            The piece.
        """
        return PiecewiseQuadratic((self.P[i],), (self.q[i],), (self.r[i],))

    def value(self, x: ArrayLike, i: int = 0) -> float:
        """``V_i(x) = x'P_i x + 2 q_i'x + r_i``.

        Parameters
        ----------
        x : (n,) array_like
        i : int
            The piece.
        """
        x = np.asarray(x, dtype=float)
        return float(x @ self.P[i] @ x + 2.0 * self.q[i] @ x + self.r[i])

    def gradient(self, x: ArrayLike, i: int = 0) -> np.ndarray:
        """``grad V_i(x) = 2 P_i x + 2 q_i``.

        Parameters
        ----------
        x : (n,) array_like
        i : int
            The piece.
        """
        return 2.0 * (self.P[i] @ np.asarray(x, dtype=float) + self.q[i])

    def lowest_eigenvalue(self, i: int) -> float:
        """The least eigenvalue of ``P_i``.

        Parameters
        ----------
        i : int
            The piece.
        """
        return float(np.min(np.linalg.eigvalsh(self.P[i])))

    def is_convex(self, i: int, tolerance: float = PSD_TOLERANCE) -> bool:
        """Whether ``P_i`` is positive semidefinite, relative to its size.

        Parameters
        ----------
        i : int
            The piece.
        tolerance : float
            The least eigenvalue may be ``-tolerance * max(1, max |P_ij|)``.
        """
        P = self.P[i]
        return self.lowest_eigenvalue(i) >= -tolerance * max(1.0, float(np.max(np.abs(P))))

    def check_convex(self, what: str, tolerance: float = PSD_TOLERANCE) -> None:
        """Raise unless every ``P_i`` is positive semidefinite (:meth:`is_convex`).

        Parameters
        ----------
        what : str
            Names the function in the error.
        tolerance : float
            As for :meth:`is_convex`.

        Raises
        ------
        MethodError
            A piece's ``P`` has a negative eigenvalue: the QPs with this ``V`` are not convex.
        """
        for i in range(self.num_pieces):
            if not self.is_convex(i, tolerance):
                label = f"mode {i}: P" if self.num_pieces > 1 else "P"
                raise MethodError(f"{what}: {label} has eigenvalue {self.lowest_eigenvalue(i):.3g}"
                                  " < 0, so the QPs with this V are not convex")

    def least_value(self, H: ArrayLike, h: ArrayLike, i: int = 0) -> QuadraticMinimum:
        """``min V_i`` over ``{x : H x <= h}`` (:func:`least_value`).

        Parameters
        ----------
        H : (k, n) array_like
        h : (k,) array_like
        i : int
            The piece.
        """
        return least_value(self.P[i], self.q[i], self.r[i], H, h)


class QuadraticParts:
    """Mixin: ``P``, ``q``, ``r`` as views of the ``V`` (a :class:`PiecewiseQuadratic`) of a
    result, region or terminal ingredient, for the readers of its parts."""

    @property
    def P(self) -> tuple:
        """``P_i`` of ``V``, per piece."""
        return self.V.P

    @property
    def q(self) -> tuple:
        """``q_i`` of ``V``, per piece."""
        return self.V.q

    @property
    def r(self) -> tuple:
        """``r_i`` of ``V``, per piece."""
        return self.V.r


def _failed(reason):
    return QuadraticMinimum(SolveStatus.UNRESOLVED, np.nan, None, reason)


def _empty_or(status, H, h, reason):
    """``INFEASIBLE`` when an LP confirms that ``{H x <= h}`` is empty, else ``status``
    (``UNBOUNDED``, or ``None``: a failure with ``reason`` for a claimed infeasibility the LP
    refutes)."""
    try:
        empty = maximize(H, h, np.zeros(H.shape[1])) is None
    except SolverFailure as error:
        return _failed(f"{reason}, and the LP that would confirm it failed: {error}")
    if empty:
        return QuadraticMinimum(SolveStatus.INFEASIBLE, np.inf)
    if status is SolveStatus.UNBOUNDED:
        return QuadraticMinimum(SolveStatus.UNBOUNDED, -np.inf)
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


def _solve_scaled(P_z, q_z, H_n, h_z, unit):
    """``(y, "")`` with ``z = unit * y`` Clarabel's minimizer of ``z'P_z z + 2 q_z'z`` on the
    unit rows ``H_n z <= h_z``, the objective over ``y`` divided by its size; ``(None,
    reason)`` when Clarabel gives no solution (``reason`` ends in "nonempty" for a claimed
    infeasibility, "unbounded" for a claimed unboundedness, for the LP to confirm)."""
    h_n = h_z / unit
    P_n, q_n = unit * unit * P_z, unit * q_z
    weight = max(float(np.linalg.norm(P_n, 2)), float(np.linalg.norm(q_n))) or 1.0
    P_n, q_n = P_n / weight, q_n / weight
    prog = MathematicalProgram()
    y = prog.NewContinuousVariables(P_z.shape[0], "y")
    prog.AddQuadraticCost(2.0 * P_n, 2.0 * q_n, y, is_convex=True)
    if len(h_n):
        prog.AddLinearConstraint(H_n, np.full(len(h_n), -np.inf), h_n, y)
    solver = ClarabelSolver()
    options = SolverOptions()
    for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        options.SetOption(solver.id(), name, SOLVER_TOLERANCE)
    result = solver.Solve(prog, None, options)
    outcome = result.get_solution_result()
    if result.is_success():
        return result.GetSolution(y), ""
    reason = f"Clarabel returned {outcome.name}"
    if outcome in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
        return None, f"{reason} but an LP finds the polyhedron nonempty"
    if outcome in (SolutionResult.kDualInfeasible, SolutionResult.kUnbounded):
        return None, f"{reason}: unbounded"
    return None, reason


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
        ``UNRESOLVED`` with the reason, for the caller to report.
    """
    P = 0.5 * (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T)
    q, r = np.asarray(q, dtype=float), float(r)
    H, h = np.asarray(H, dtype=float).reshape(len(h), P.shape[0]), np.asarray(h, dtype=float)
    data = (P, q, r, H, h)
    if not all(np.all(np.isfinite(part)) for part in data):
        return _failed("the quadratic or the polyhedron has non-finite entries")
    size = float(np.linalg.norm(P, 2))
    if size and float(np.min(np.linalg.eigvalsh(P))) < -PSD_TOLERANCE * size:
        return _failed("P is not positive semidefinite, so the QP is not convex")
    # z = x / D: coordinates in which P has a unit diagonal, so that a state written in other
    # units per coordinate gives the same problem.
    D = _coordinate_scale(P)
    P_z, q_z = D[:, None] * P * D[None, :], D * q
    rows = normalized_rows(H * D[None, :], h)
    if rows is None:
        return QuadraticMinimum(SolveStatus.INFEASIBLE, np.inf)
    H_n, h_z = rows
    # z = unit * y; the objective over y divided by its size. The unit is the polyhedron's
    # median facet distance; when Clarabel then claims "infeasible" for a set an LP finds
    # nonempty (a minimizer far beyond that unit: margin rows of 1e-3 and an input row at
    # distance 49), the QP is posed again in the unit of a point of the set, the centre of
    # its largest ball (radius capped at the first unit).
    unit = polyhedron_scale(h_z)
    result, reason = _solve_scaled(P_z, q_z, H_n, h_z, unit)
    if result is None and reason.endswith("nonempty"):
        radius, centre = inscribed_ball(H_n, h_z / unit)
        if radius >= 0 and float(np.linalg.norm(centre)) > 1.0:
            unit = unit * float(np.linalg.norm(centre))
            result, reason = _solve_scaled(P_z, q_z, H_n, h_z, unit)
    if result is None:
        if reason.endswith("nonempty"):
            return _empty_or(None, H, h, reason)
        if reason.endswith("unbounded"):
            return _empty_or(SolveStatus.UNBOUNDED, H, h, reason)
        return _failed(reason)
    # Polished in z (unit rows, not divided by unit), so that a minimizer on a facet is exact
    # there (z = x when P has a unit diagonal).
    norm_z = float(np.linalg.norm(P_z, 2)) or 1.0
    z = _polish(P_z / norm_z, q_z / norm_z, H_n, h_z, unit * result, unit)
    worst = float(np.max(H_n @ z - h_z, initial=0.0)) / unit
    if worst > FEASIBILITY_TOLERANCE * (1.0 + float(np.max(np.abs(h_z / unit), initial=0.0))):
        return _failed(f"Clarabel's solution violates a row by {worst:.3g} (normalized)")
    x = D * z
    return QuadraticMinimum(SolveStatus.OPTIMAL, PiecewiseQuadratic((P,), (q,), (r,)).value(x), x)
