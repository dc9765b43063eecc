"""The terminal level by DAQP alone: a one-dimensional multiplier search with a dual bound.

A sequence of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC` whose terminal piece has a
level is the convex problem

    min J(U) = U'H U + 2 g'U + j_0   s.t.  A U <= rhs,   V(x_N(U)) <= c,

with ``x_N = Gam U + base`` and ``V(x_N(U)) = U'G U + 2 h'U + v_0`` (``G = Gam'P Gam``,
``h = Gam'(P base + q)``, ``v_0 = V(base)``). When the QP without the level (the multiplier
``mu = 0``) ends outside the level, the level is active at the optimum, and the optimum is that
of the QP ``QP(mu) = min J + mu (V - c)`` over the rows at the ``mu* > 0`` where its minimizer
``U(mu)`` meets the level (``V(U(mu))`` does not increase with ``mu``). :func:`level_search`
finds ``mu*`` by bracketing and the Illinois method, one DAQP solve per ``mu``.

What it claims, and why it is exact (the certificate of the MPC is untouched):

* **plans**: a returned ``U`` is checked against the rows and the level by
  :func:`.qp.feasible`, as every plan is;
* **bounds**: for any ``mu >= 0`` and row multipliers ``lam >= 0`` (DAQP's, clipped at 0), the
  Lagrangian's minimum over ``U`` (closed form, ``H + mu G`` is positive definite),

      d(lam, mu) = j_0 + mu (v_0 - c) - lam'rhs - w'(H + mu G)^{-1} w,   w = g + mu h + A'lam / 2,

  is a lower bound on the sequence's optimal cost (weak duality), whatever DAQP's accuracy;
* a returned plan is **optimal to** :data:`GAP` (relative): its cost less the best bound found;
* the sequence is **pruned** (never read as infeasible) when a bound reaches the incumbent's
  cost: it cannot improve on a plan already held;
* anything else (DAQP without a checked answer, no bracket, the budget spent) is
  "unresolved": the caller decides that sequence by the cone re-solve as before.

On the box Valkyrie this replaces most cone solves of a step without a stored plan (the first
step of a push); the caller defers the sequences left unresolved until every other sequence
was visited, so that an incumbent usually prunes them by their bound
(``docs/mpc_comparison.md``, "The bounded first step").
"""

from ctypes import c_int

import numpy as np

from ..records import SolveStatus
from .condense import CondensedSequence
from .options import NamedEnum
from .qp import DAQP_SOLVED, PRIMAL_TOLERANCE, feasible, plan_quadratic, solve_qp

__all__ = ["BRACKET", "GAP", "ITERATIONS", "MAX_SOLVES", "FirstStep", "SequenceDecisions", "daqp_solve",
           "dual_bound", "level_search", "row_bound"]

#: Relative gap between a plan's cost and the best bound at which the search stops.
GAP = 1e-7
#: DAQP solves one sequence's search may take.
MAX_SOLVES = 40
#: DAQP's iteration limit here (its default 10000 took 70 ms on an ill-conditioned elastic QP
#: of the box Valkyrie before failing): a solve that reaches it gives no bound, which is safe.
ITERATIONS = 500
#: Decades of ``mu`` searched for a bracket above the first guess.
MAX_DECADES = 12
#: The relative bracket around a hinted ``mu`` (:func:`level_search`).
BRACKET = 0.02


class FirstStep(NamedEnum):
    """How :class:`~pwaqr_drake.mpc.certified.CertifiedMPC` handles the terminal level.

    ``EXACT``: a sequence whose QP ends outside the level is re-solved with the level as a
    cone (Clarabel), at once. ``BOUNDED``: :func:`level_search` first; the sequences it leaves
    unresolved are re-solved as before after every other sequence, unless a bound prunes them.
    """

    EXACT = "exact"
    BOUNDED = "bounded"


def daqp_solve(H: np.ndarray, g: np.ndarray, A: np.ndarray, rhs: np.ndarray) -> tuple | None:
    """DAQP on ``min U'H U + 2 g'U`` s.t. ``A U <= rhs``: ``(U, lam)`` or None.

    Parameters
    ----------
    H : (k, k) ndarray
    g : (k,) ndarray
    A : (r, k) ndarray
    rhs : (r,) ndarray
    """
    import daqp

    U, _, flag, info = daqp.solve(2.0 * H, 2.0 * g, A, rhs, np.full(len(rhs), -1e30),
                                  np.zeros(len(rhs), dtype=c_int), primal_tol=PRIMAL_TOLERANCE,
                                  iter_limit=ITERATIONS)
    if flag not in DAQP_SOLVED or not np.all(np.isfinite(U)):
        return None
    return np.asarray(U, dtype=float), np.clip(np.asarray(info["lam"], dtype=float), 0.0, None)


def dual_bound(H, g, j0, G, h, v0, level, A, rhs, lam, mu) -> float:
    """``d(lam, mu)`` of the module docstring: a lower bound on ``min J`` over the rows and
    the level for any ``lam >= 0``, ``mu >= 0`` (``-inf`` if ``H + mu G`` is not positive
    definite in floating point).

    Parameters
    ----------
    H, G : ndarray
        The quadratic terms of ``J`` and of ``V(x_N(U))`` (module docstring).
    g, h : ndarray
        Their linear terms.
    j0, v0 : float
        Their constants.
    level : float
        The level ``c``.
    A, rhs : ndarray
        The rows ``A U <= rhs``.
    lam : (r,) ndarray
        Row multipliers, ``>= 0``.
    mu : float
        The level's multiplier, ``>= 0``.
    """
    w = g + mu * h + 0.5 * (A.T @ lam)
    try:
        L = np.linalg.cholesky(H + mu * G)
    except np.linalg.LinAlgError:
        return -np.inf
    z = np.linalg.solve(L, w)
    return float(j0 + mu * (v0 - level) - lam @ rhs - z @ z)


def row_bound(data: CondensedSequence, g: np.ndarray, rhs: np.ndarray, x0: np.ndarray,
              incumbent: float) -> float:
    """A lower bound on the cost of a sequence whose QP DAQP did not solve (rows it calls
    empty), or ``-inf``: the best found before it reaches ``incumbent``.

    The elastic QP ``min J(U) + rho t^2`` s.t. ``A U - t 1 <= rhs`` (one slack ``t`` for every
    row) is solvable for every ``rho > 0``; its row multipliers ``lam >= 0`` are read through
    the dual function ``d(lam, 0)`` of the QP without the level (:func:`dual_bound`: valid
    whatever ``lam`` is), which is at least the elastic optimum plus ``(1'lam)^2 / (4 rho)``,
    so it grows with ``rho`` when the rows are empty. ``rho`` climbs by three decades at a time
    until the bound reaches ``incumbent``; the bound never claims infeasibility (it prunes
    against a plan already held).

    Parameters
    ----------
    data, g, rhs, x0, incumbent
        As for :func:`level_search`.
    """
    H, A = data.H, data.A
    rows, size = A.shape
    j0 = float(x0 @ data.Y @ x0 + 2.0 * data.y @ x0 + data.w)
    scale = float(np.trace(H)) / size / max(float(np.max(np.abs(A))), 1e-300) ** 2
    hessian = np.zeros((size + 1, size + 1))
    hessian[:size, :size] = H
    rows_t = np.hstack([A, -np.ones((rows, 1))])
    best = -np.inf
    for decade in range(3, 16, 3):
        hessian[size, size] = scale * 10.0 ** decade
        answer = daqp_solve(hessian, np.append(g, 0.0), rows_t, rhs)
        if answer is None:
            break                      # a larger rho is worse conditioned still
        best = max(best, dual_bound(H, g, j0, np.zeros_like(H), np.zeros(size), 0.0, 0.0,
                                    A, rhs, answer[1], 0.0))
        if best >= incumbent:
            break
    return best


def level_search(data: CondensedSequence, g: np.ndarray, rhs: np.ndarray, x0: np.ndarray,
                 piece, incumbent: float,
                 hints: dict | None = None,
                 start: np.ndarray | None = None) -> tuple[SolveStatus, np.ndarray | None, float]:
    """The sequence's optimum with the level of ``piece`` by DAQP QPs (module docstring):
    ``(status, U, bound)``.

    ``status`` is ``OPTIMAL`` (``U`` the checked plan, optimal to :data:`GAP`) or
    ``UNRESOLVED`` (no plan; the sequence is pruned when ``bound >= incumbent``); ``bound`` is
    the best lower bound on the sequence's cost found (``-inf`` if none).

    Parameters
    ----------
    data : CondensedSequence
    g : (N m,) ndarray
        The linear term at ``x0``.
    rhs : ndarray
        ``b + E x0``.
    x0 : (n,) ndarray
    piece : TerminalPiece
        With a level.
    incumbent : float
        The cost of the best plan held (``inf`` if none): the search stops once a bound
        reaches it.
    hints : dict, optional
        Sequence -> the ``mu*`` of its last optimal search (read as the first guess, with a
        bracket of :data:`BRACKET` around it, and written on success): a warm start, which
        changes the number of QPs, not what is returned (the same stopping rule).
    start : ndarray, optional
        The sequence's QP solution without the level (``mu = 0``), when the caller has one:
        it is not solved again (so its bound, the optimum without the level, is not counted:
        a weaker bound only prunes less).
    """
    H, A = data.H, data.A
    G, h, v0 = plan_quadratic(data, x0, piece)
    j0 = float(x0 @ data.Y @ x0 + 2.0 * data.y @ x0 + data.w)
    c = piece.level
    best = -np.inf
    solves = 0

    def at(mu):
        nonlocal best, solves
        solves += 1
        answer = daqp_solve(H + mu * G, g + mu * h, A, rhs)
        if answer is None:
            return None
        U, lam = answer
        best = max(best, dual_bound(H, g, j0, G, h, v0, c, A, rhs, lam, mu))
        return U, float(U @ G @ U + 2.0 * h @ U + v0) - c

    # mu = 0 is the sequence's own QP: the caller's checked solution when it gives one.
    answer = at(0.0) if start is None else (start, float(start @ G @ start + 2.0 * h @ start
                                                         + v0) - c)
    if answer is None or answer[1] <= 0.0:
        return SolveStatus.UNRESOLVED, None, best   # the caller's own QP decides
    low, excess_low = (0.0, answer[0]), answer[1]
    sequence = data.rows.sequence
    guess = None if hints is None else hints.get(sequence)
    # The first guess: the hint, else the balance of the cost's and the level's curvature.
    mu = float(np.trace(H) / max(np.trace(G), 1e-300)) if guess is None else guess
    step = 10.0 if guess is None else 1.0 + BRACKET
    high = None
    for _ in range(MAX_DECADES):
        answer = at(mu)
        if answer is None or best >= incumbent:
            break
        if answer[1] <= 0.0:
            high = (mu, answer[0], answer[1])
            break
        low, excess_low = (mu, answer[0]), answer[1]
        mu, step = mu * step, 10.0
    if high is not None and guess is not None and low[0] == 0.0 and best < incumbent:
        # The hint already meets the level: a point just below it closes the bracket.
        mu = high[0] / (1.0 + BRACKET)
        answer = at(mu)
        if answer is not None and answer[1] > 0.0:
            low, excess_low = (mu, answer[0]), answer[1]
        elif answer is not None:
            high = (mu, answer[0], answer[1])
    if best >= incumbent or high is None:
        return SolveStatus.UNRESOLVED, None, best
    f_low, f_high, kept = excess_low, high[2], None
    while True:
        U = high[1]
        cost = float(U @ H @ U + 2.0 * g @ U + j0)
        if cost - best <= GAP * (1.0 + abs(cost)) and feasible(data, U, x0, piece):
            if hints is not None:
                hints[sequence] = high[0]
            return SolveStatus.OPTIMAL, U, best
        if best >= incumbent or solves >= MAX_SOLVES:
            return SolveStatus.UNRESOLVED, None, best
        # Illinois: regula falsi on the excess V(U(mu)) - c, the value at an end kept twice
        # halved (the excess is monotone but not linear in mu).
        mu = (low[0] * f_high - high[0] * f_low) / (f_high - f_low)
        if not low[0] < mu < high[0]:
            mu = 0.5 * (low[0] + high[0])
        answer = at(mu)
        if answer is None:
            return SolveStatus.UNRESOLVED, None, best
        if answer[1] <= 0.0:
            high, f_high = (mu, answer[0], answer[1]), answer[1]
            f_low, kept = (0.5 * f_low if kept == "low" else f_low), "low"
        else:
            low, f_low = (mu, answer[0]), answer[1]
            f_high, kept = (0.5 * f_high if kept == "high" else f_high), "high"


class SequenceDecisions:
    """The incumbent of one online step and the decision of each visited sequence.

    Shared by the enumeration of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC` and the
    branch and bound of :mod:`.sequence_search`: a sequence's QP is solved by DAQP; one that
    ends outside its level goes to :func:`level_search` (``bounded``) or to the cone re-solve
    at once; what is left is deferred to :meth:`settle`, which re-solves it by the cone unless
    a bound (its own, or :func:`row_bound` where DAQP gave no answer) reaches the incumbent.

    Parameters
    ----------
    x0 : ndarray
    bounded : bool
    cone_step : callable
        ``cone_step(data, g, rhs, x0, best_plan) -> (U or None, unresolved)``.
    shift : (sequence, U) or None
        The incumbent to start from, with its cost ``shift_cost``.
    shift_cost : float, default inf
    hints : dict, optional
        The level searches' warm starts (:func:`level_search`).
    """

    def __init__(self, x0, bounded: bool, cone_step, shift=None,
                 shift_cost: float = np.inf, hints: dict | None = None) -> None:
        self.x0, self.bounded, self.cone_step, self.hints = x0, bounded, cone_step, hints
        self.best_cost, self.best_plan = (np.inf, None) if shift is None else (shift_cost, shift)
        self.used_shift = shift is not None
        self.qps = self.cones = self.unresolved = 0
        self.deferred = []

    def offer(self, sequence: tuple, U: np.ndarray, cost: float) -> None:
        """A checked plan of ``sequence`` at ``cost``: the incumbent if it is cheaper.

        Parameters
        ----------
        sequence : tuple of int
        U : ndarray
            The stacked inputs of the plan.
        cost : float
        """
        if cost < self.best_cost:
            self.best_cost, self.best_plan, self.used_shift = cost, (sequence, U), False

    def visit(self, sequence: tuple, data: CondensedSequence, g: np.ndarray, rhs: np.ndarray,
              bound: float) -> None:
        """Decide one sequence (``bound``: a valid lower bound on its cost).

        Parameters
        ----------
        sequence : tuple of int
        data : CondensedSequence
        g : (N m,) ndarray
            The linear term at ``x0``.
        rhs : ndarray
            ``b + E x0``.
        bound : float
        """
        x0, piece = self.x0, data.rows.piece
        self.qps += 1
        status, U = solve_qp(data, g, rhs)
        if status is SolveStatus.OPTIMAL and feasible(data, U, x0, piece):
            self.offer(sequence, U, data.cost(U, x0))
        elif not self.bounded or (status is SolveStatus.OPTIMAL and piece.level is None):
            # Without a level there is no level to search (DAQP's plan failed the relative
            # acceptance rule of qp.feasible): Clarabel decides it.
            self._cone(sequence, data, g, rhs)
        elif status is SolveStatus.OPTIMAL:
            outcome, U, lower = level_search(data, g, rhs, x0, piece, self.best_cost,
                                             self.hints, U)
            if outcome is SolveStatus.OPTIMAL:
                self.offer(sequence, U, data.cost(U, x0))
            elif lower < self.best_cost:          # else pruned by its bound
                self.deferred.append((max(lower, bound), len(self.deferred), sequence, data, g,
                                      rhs, False))
        else:
            # DAQP without an answer (rows it calls empty, or a failure): row_bound later.
            self.deferred.append((bound, len(self.deferred), sequence, data, g, rhs, True))

    def settle(self) -> None:
        """The deferred sequences, cheapest bound first: pruned by a bound, else the cone."""
        for lower, _, sequence, data, g, rhs, empty in sorted(self.deferred, key=lambda d: d[:2]):
            if lower >= self.best_cost or (empty and np.isfinite(self.best_cost) and row_bound(
                    data, g, rhs, self.x0, self.best_cost) >= self.best_cost):
                continue
            self._cone(sequence, data, g, rhs)
        self.deferred = []

    def _cone(self, sequence, data, g, rhs):
        self.cones += 1
        U, lost = self.cone_step(data, g, rhs, self.x0, self.best_plan)
        self.unresolved += lost
        if U is not None:
            self.offer(sequence, U, data.cost(U, self.x0))
