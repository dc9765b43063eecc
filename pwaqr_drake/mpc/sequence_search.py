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
:data:`MAX_NODES` prefix QPs; the step is then "suboptimal" (or "unresolved" without a plan),
never "optimal".
"""

import heapq
import itertools

import numpy as np

from .condense import condense, plan_cost
from .first_step import daqp_solve, dual_bound, row_bound
from .options import NamedEnum
from .qp import feasible
from .terminal import TerminalPiece

__all__ = ["MAX_NODES", "PrefixBounds", "SequenceSearch", "branch_and_bound",
           "global_minimum"]

#: Prefix QPs one step may solve before it returns its incumbent (not proven optimal).
MAX_NODES = 5000


class SequenceSearch(NamedEnum):
    """How :class:`~pwaqr_drake.mpc.certified.CertifiedMPC` visits the mode sequences."""

    ENUMERATE = "enumerate"
    BRANCH_AND_BOUND = "branch-and-bound"


class PrefixBounds:
    """The prefix QPs of an MPC (condensed when first needed) and the tail bound.

    Parameters
    ----------
    mpc : CertifiedMPC
        Its ``pwa``, ``Q``, ``R``, ``stage_cells``, ``Fu``, ``fu`` and ``pieces``.
    """

    def __init__(self, mpc) -> None:
        self.mpc = mpc
        n, m = mpc.pwa.num_states, mpc.pwa.num_inputs
        # x_{k+1}'Q_low x_{k+1} <= the next stage cost, whatever its mode (Q_low <= every Q_i).
        same = all(np.array_equal(Q, mpc.Q[0]) for Q in mpc.Q)
        low = mpc.Q[0] if same else max(0.0, min(float(np.min(np.linalg.eigvalsh(Q)))
                                                  for Q in mpc.Q)) * np.eye(n)
        self.tails = {name: TerminalPiece(P, np.zeros(n), 0.0, np.zeros((0, n)), np.zeros(0),
                                          None, np.zeros((m, n)), np.zeros(m), 0, "prefix")
                      for name, P in (("stage", low), ("terminal", np.zeros((n, n))))}
        self.tail = min(global_minimum(p.P, p.q, p.r) for p in mpc.pieces)
        self.cache = {}

    def data(self, prefix: tuple) -> dict:
        """The condensed QP of the prefix's steps, ``x_{k+1}`` free."""
        if prefix not in self.cache:
            mpc = self.mpc
            tail = self.tails["stage" if len(prefix) < mpc.horizon else "terminal"]
            self.cache[prefix] = condense(mpc.pwa, mpc.Q, mpc.R, prefix + (-1,),
                                          mpc.stage_cells, tail, mpc.Fu, mpc.fu)
        return self.cache[prefix]

    def bound(self, prefix: tuple, x0: np.ndarray, incumbent: float = np.inf) -> float:
        """``LB(prefix)`` at ``x0`` (module docstring; rows DAQP does not solve are bounded
        until the bound reaches ``incumbent``)."""
        data = self.data(prefix)
        g = data["F"] @ x0 + data["f"]
        j0 = float(x0 @ data["Y"] @ x0 + 2.0 * data["y"] @ x0 + data["w"])
        unconstrained = j0 - float(g @ data["Hinv"] @ g)
        A = data["A"]
        if not len(A):
            return unconstrained + self.tail
        rhs = data["b"] + data["E"] @ x0
        answer = daqp_solve(data["H"], g, A, rhs)
        if answer is None:
            best = max(unconstrained, row_bound(data, g, rhs, x0, incumbent - self.tail))
        else:
            zero = np.zeros_like(data["H"])
            best = max(unconstrained, dual_bound(data["H"], g, j0, zero, np.zeros(len(g)), 0.0,
                                                 0.0, A, rhs, answer[1], 0.0))
        return best + self.tail


def global_minimum(P: np.ndarray, q: np.ndarray, r: float) -> float:
    """``min_x x'P x + 2 q'x + r`` over the whole space for ``P >= 0``: ``r - q'P^+ q`` when
    ``q`` lies in the range of ``P`` (to rounding), else ``-inf``."""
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
    sequence is decided when it is popped."""
    mpc = bounds.mpc
    N, modes = mpc.horizon, range(mpc.pwa.num_modes)
    counter = itertools.count()
    root = (mpc.pwa.mode_of(x0),)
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
            g = data["F"] @ x0 + data["f"]
            free = -data["Hinv"] @ g
            rhs = data["b"] + data["E"] @ x0
            if feasible(data, free, x0, mpc.pieces[node[-1]]):
                decisions.offer(node, free, plan_cost(data, free, x0))
            else:
                decisions.visit(node, data, g, rhs, lower)
            continue
        pushed = []
        for child in ([node] if len(node) == N else [node + (mode,) for mode in modes]):
            if len(child) < N:
                nodes += 1
                pushed.append((max(lower, bounds.bound(child, x0, decisions.best_cost)), child))
            else:
                pushed += [(max(lower, leaf_bound(mpc.condensed(child + (j,)), x0)), child + (j,))
                           for j in range(len(mpc.pieces))]
        for bound, item in pushed:
            if bound < decisions.best_cost:
                heapq.heappush(heap, (bound, next(counter), item))
    decisions.qps += nodes
    decisions.settle()
    return visited


def leaf_bound(data: dict, x0: np.ndarray) -> float:
    """The unconstrained minimum of a condensed sequence's cost at ``x0`` (a lower bound)."""
    g = data["F"] @ x0 + data["f"]
    return float(x0 @ data["Y"] @ x0 + 2.0 * data["y"] @ x0 + data["w"] - g @ data["Hinv"] @ g)
