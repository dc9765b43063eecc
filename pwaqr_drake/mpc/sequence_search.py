"""Best-first branch and bound over the mode-sequence prefixes of a certified MPC.

:class:`~pwaqr_drake.mpc.certified.CertifiedMPC` with ``search="branch-and-bound"`` solves
the same problem as the enumeration (its module docstring), without visiting every one of the
``s^(N-1)`` sequences of a first mode. A node is a prefix ``p = (s_0, .., s_k)`` of modes; its
bound is

    LB(p) = min  sum_{t<=k} l(x_t, u_t)  s.t. the dynamics of s_0..s_k from x_0,
                 x_t in X_{s_t}^eps (1 <= t <= k), u_t in U          (x_{k+1} free)
            + min_j min_x V_j(x),

plus, for ``k + 1 < N``, ``x_{k+1}'Q_low x_{k+1}`` with ``Q_low <= Q_i`` for every mode (the
shared ``Q``, else the least eigenvalue of the ``Q_i`` times ``I``): a lower bound on the cost
of every sequence that starts with ``p``. Such a plan's first ``k + 1`` steps are feasible for
the prefix's QP, its next stage cost is at least ``x_{k+1}'Q_low x_{k+1}``, its later stage
costs are ``>= 0`` (``Q``, ``R`` positive semidefinite) and its terminal cost is at least the
least value of any piece's ``V`` over the whole space (:attr:`PrefixBounds.tail`). The prefix's QP is solved by
DAQP and read only through the dual bound of :func:`.first_step.dual_bound` (weak duality with
DAQP's multipliers: valid whatever its accuracy); rows DAQP calls empty give the
:func:`.first_step.row_bound` (an elastic QP's multipliers, never a claim of infeasibility), anything else the
unconstrained minimum. Nodes are expanded cheapest bound first; a node is pruned when its bound
reaches the incumbent (the shift of the stored plan to start with: the search is warm-started
by it). A prefix of all ``N`` modes is closed by its terminal pieces: each full sequence is
decided as in the enumeration (:class:`.first_step.SequenceDecisions`), so the plan, the
pruning of the level and the cone re-solves are those of the enumeration, and the optimum is
the same (to the level search's gap). The search stops with the incumbent after
:data:`MAX_NODES` prefix bounds; the step is then "suboptimal" (or "unresolved" without a plan),
never "optimal".
"""

import heapq
import itertools
from dataclasses import replace

import numpy as np

from ..model.quadratic import PiecewiseQuadratic
from .condense import CondensedSequence, condense
from .farkas_cuts import FarkasCuts, SingleSequence
from .first_step import daqp_solve, dual_bound, row_bound
from .options import NamedEnum
from .problem import TerminalKind, TerminalPiece
from .qp import feasible

__all__ = ["MAX_NODES", "PrefixBounds", "SequenceSearch", "branch_and_bound",
           "global_minimum"]

#: Prefix bounds one step may compute before it returns its incumbent (not proven optimal).
MAX_NODES = 5000


class SequenceSearch(NamedEnum):
    """How :class:`~pwaqr_drake.mpc.certified.CertifiedMPC` visits the mode sequences."""

    ENUMERATE = "enumerate"
    BRANCH_AND_BOUND = "branch-and-bound"


class PrefixBounds:
    """The prefix QPs of an MPC (condensed when first needed) and the tail bound.

    A prefix of ``k + 1`` modes is a sequence of the problem with horizon ``k + 1`` and one
    terminal piece: the cost ``x'Q_low x`` (``k + 1 < N``) or none, no rows, so that its rows
    come from :meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows` like every other sequence's.

    Parameters
    ----------
    mpc : CertifiedMPC
        Its ``problem`` and :meth:`condensed` sequences.
    """

    def __init__(self, mpc) -> None:
        self.mpc, problem = mpc, mpc.problem
        n = problem.system.num_states
        # x_{k+1}'Q_low x_{k+1} <= the next stage cost, whatever its mode (Q_low <= every Q_i).
        same = all(np.array_equal(Q, problem.Q[0]) for Q in problem.Q)
        low = problem.Q[0] if same else max(0.0, min(float(np.min(np.linalg.eigvalsh(Q)))
                                                      for Q in problem.Q)) * np.eye(n)
        self.problems = {}
        for length in range(1, problem.horizon + 1):
            P = low if length < problem.horizon else np.zeros((n, n))
            tail = TerminalPiece(PiecewiseQuadratic((P,), (np.zeros(n),), (0.0,)),
                                 np.zeros((0, n)), np.zeros(0), None, None, None, None,
                                 "prefix tail", TerminalKind.COST)
            self.problems[length] = replace(problem, horizon=length, pieces=(tail,))
        self.tail = min(global_minimum(p.P, p.q, p.r) for p in problem.pieces)
        self.cache = {}
        #: Node (prefix or full sequence) -> its Farkas cuts (:mod:`.farkas_cuts`), found
        #: while :attr:`learning` (:meth:`~pwaqr_drake.mpc.certified.CertifiedMPC.prepare`).
        self.cuts = {}
        self.learning = False
        #: Prefix QPs solved so far (a node bounded by its cuts solves none).
        self.qps = 0

    def cut_bound(self, node: tuple, data: CondensedSequence, x0: np.ndarray,
                  unconstrained: float) -> float:
        """The node's bound by its cuts at ``x0`` (at least ``unconstrained``, its free
        minimum); while :attr:`learning`, the node first learns cuts at ``x0``.

        Parameters
        ----------
        node : tuple of int
            A prefix, or a full sequence with its piece.
        data : CondensedSequence
            Its QP.
        x0 : (n,) ndarray
        unconstrained : float
        """
        if self.learning:
            self.cuts.setdefault(node, FarkasCuts(SingleSequence(data))).learn(x0)
        cuts = self.cuts.get(node)
        if cuts is None:
            return unconstrained
        return float(cuts.bounds(x0, np.array([unconstrained]))[0])

    def data(self, prefix: tuple) -> CondensedSequence:
        """The condensed QP of the prefix's steps, ``x_{k+1}`` free.

        Parameters
        ----------
        prefix : tuple of int
            The modes of the first steps.
        """
        if prefix not in self.cache:
            self.cache[prefix] = condense(self.problems[len(prefix)].rows(prefix + (0,)))
        return self.cache[prefix]

    def bound(self, prefix: tuple, x0: np.ndarray, incumbent: float = np.inf) -> float:
        """``LB(prefix)`` at ``x0`` (module docstring; rows DAQP does not solve are bounded
        until the bound reaches ``incumbent``).

        Parameters
        ----------
        prefix : tuple of int
            ``s_0 .. s_k``.
        x0 : (n,) ndarray
        incumbent : float
        """
        data = self.data(prefix)
        g = data.F @ x0 + data.f
        j0 = float(x0 @ data.Y @ x0 + 2.0 * data.y @ x0 + data.w)
        free = j0 - float(g @ data.Hinv @ g)
        unconstrained = self.cut_bound(prefix, data, x0, free)
        A = data.A
        if not len(A) or unconstrained + self.tail >= incumbent or (
                unconstrained > free and not self.learning):
            # No rows, pruned by its cuts, or bounded by them: a cut from a nearby state is
            # nearly the QP's own bound, at no QP (a weaker bound only prunes less).
            return unconstrained + self.tail
        rhs = data.b + data.E @ x0
        self.qps += 1
        answer = daqp_solve(data.H, g, A, rhs)
        if answer is None:
            best = max(unconstrained, row_bound(data, g, rhs, x0, incumbent - self.tail))
        else:
            zero = np.zeros_like(data.H)
            best = max(unconstrained, dual_bound(data.H, g, j0, zero, np.zeros(len(g)), 0.0,
                                                 0.0, A, rhs, answer[1], 0.0))
        return best + self.tail


def global_minimum(P: np.ndarray, q: np.ndarray, r: float) -> float:
    """``min_x x'P x + 2 q'x + r`` over the whole space for ``P >= 0``: ``r - q'P^+ q`` when
    ``q`` lies in the range of ``P`` (to rounding), else ``-inf``.

    Parameters
    ----------
    P : (n, n) ndarray
    q : (n,) ndarray
    r : float
    """
    eigenvalues, vectors = np.linalg.eigh(0.5 * (P + P.T))
    tolerance = 1e-12 * max(float(np.max(np.abs(eigenvalues))), 1e-300)
    components = vectors.T @ q
    kept = eigenvalues > tolerance
    if np.any(np.abs(components[~kept]) > 1e-9 * max(1.0, float(np.linalg.norm(q)))):
        return -np.inf
    return float(r - np.sum(components[kept] ** 2 / eigenvalues[kept]))


def branch_and_bound(bounds: PrefixBounds, x0: np.ndarray, decisions) -> int:
    """Search the sequences from ``x0`` into ``decisions``
    (:class:`.first_step.SequenceDecisions`, holding the shift as its incumbent); returns the
    number of full sequences visited.

    The heap holds prefixes of fewer than ``N`` modes, bounded by their QPs, and full
    sequences, bounded by their unconstrained minimum (and their parent's bound); a full
    sequence is decided when it is popped.

    Parameters
    ----------
    bounds : PrefixBounds
    x0 : (n,) ndarray
    decisions : SequenceDecisions
    """
    mpc, problem = bounds.mpc, bounds.mpc.problem
    N, modes = problem.horizon, problem.modes
    counter = itertools.count()
    root = (problem.system.mode_of(x0),)
    qps = bounds.qps
    heap = [(bounds.bound(root, x0) if N > 1 else -np.inf, next(counter), root)]
    nodes, visited = 1, 0
    while heap:
        lower, _, node = heapq.heappop(heap)
        if lower >= decisions.best_cost:
            break
        if nodes >= MAX_NODES:
            decisions.unresolved += 1     # open nodes below the incumbent: not proven
            break
        if len(node) == N + 1:
            visited += 1
            data = mpc.condensed(node)
            g = data.F @ x0 + data.f
            free = -data.Hinv @ g
            rhs = data.b + data.E @ x0
            if feasible(data, free, x0, data.rows.piece):
                decisions.offer(node, free, data.cost(free, x0))
            else:
                decisions.visit(node, data, g, rhs, lower)
            continue
        pushed = []
        for child in ([node] if len(node) == N else [node + (mode,) for mode in modes]):
            if len(child) < N:
                nodes += 1
                pushed.append((max(lower, bounds.bound(child, x0, decisions.best_cost)), child))
            else:
                for j in range(len(problem.pieces)):
                    data = mpc.condensed(child + (j,))
                    pushed.append((max(lower, bounds.cut_bound(child + (j,), data, x0,
                                                               leaf_bound(data, x0))),
                                   child + (j,)))
        for bound, item in pushed:
            if bound < decisions.best_cost:
                heapq.heappush(heap, (bound, next(counter), item))
    decisions.qps += bounds.qps - qps
    decisions.settle()
    return visited


def leaf_bound(data: CondensedSequence, x0: np.ndarray) -> float:
    """The unconstrained minimum of a condensed sequence's cost at ``x0`` (a lower bound).

    Parameters
    ----------
    data : CondensedSequence
    x0 : (n,) ndarray
    """
    g = data.F @ x0 + data.f
    return float(x0 @ data.Y @ x0 + 2.0 * data.y @ x0 + data.w - g @ data.Hinv @ g)
