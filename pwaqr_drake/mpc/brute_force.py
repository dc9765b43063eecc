"""The reference optimum of a hybrid MPC problem (``HybridMPC.problem``): every mode
sequence enumerated, one convex QP each (the "enumerate all mode switch sequences" approach
of Section I). It reads only the rows of each sequence (:meth:`~pwaqr_drake.mpc.problem.
MPCProblem.rows`), not the mixed-integer program, so it checks the MIQP independently.
"""

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from ..errors import MethodError
from ..records import CompactRepr
from ..validation import integer
from .miqp import add_equality, add_inequality
from .problem import MPCProblem

__all__ = ["BruteForceSolution", "brute_force"]


@dataclass(frozen=True, eq=False, repr=False)
class BruteForceSolution(CompactRepr):
    """The optimum of the MPC problem by enumerating every mode sequence (one QP each).

    Attributes
    ----------
    inputs, states, modes, cost
        As in :class:`~pwaqr_drake.mpc.solution.MPCSolution`, for the best sequence.
    sequences : int
        Mode sequences enumerated (those whose first mode is not the plant's, ``mode_of(x0)``,
        are skipped without a QP).
    feasible : int
        Sequences whose QP was feasible.
    """

    inputs: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    cost: float
    sequences: int
    feasible: int


def brute_force(problem: MPCProblem, x0: ArrayLike,
                max_sequences: int = 100000) -> BruteForceSolution:
    """Solve an MPC problem from ``x0`` by enumerating all mode sequences.

    For each sequence ``i(0..N-1)`` of the problem's modes whose first mode is the plant's
    (``mode_of(x0)``), one convex QP with the rows of that sequence
    (:meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows`: dynamics, cells, inputs, the terminal
    piece's rows and cost) is solved (Clarabel); the best is returned. This reads only the
    problem, not the mixed-integer program of :class:`~pwaqr_drake.mpc.hybrid.HybridMPC`, so
    it is an independent reference for :meth:`HybridMPC.solve`.

    Parameters
    ----------
    problem : MPCProblem
        A problem with one terminal piece (``HybridMPC.problem``).
    x0 : (n,) array_like
    max_sequences : int
        Refuse to enumerate more sequences than this.

    Raises
    ------
    ShapeError, OutsideDomainError
        ``x0`` is not a finite ``(n,)`` vector in the MPC state set.
    OptionError
        ``max_sequences`` is not a positive integer.
    MethodError
        More than ``max_sequences`` sequences (``s^N``) would be enumerated, or none is feasible.
    """
    pwa, N = problem.system, problem.horizon
    x0 = problem.check_state(x0)
    max_sequences = integer(max_sequences, "max_sequences", minimum=1)
    count = len(problem.modes) ** N
    if count > max_sequences:
        raise MethodError(f"brute force would enumerate {count} mode sequences "
                          f"(> max_sequences={max_sequences})")
    n, m = pwa.num_states, pwa.num_inputs
    solver = ClarabelSolver()
    best, enumerated, feasible = None, 0, 0
    for sequence in itertools.product(problem.modes, repeat=N):
        enumerated += 1
        if sequence[0] != pwa.mode_of(x0):
            continue
        rows = problem.rows(sequence + (0,))
        prog = MathematicalProgram()
        x = [x0] + [prog.NewContinuousVariables(n) for _ in range(N)]
        u = [prog.NewContinuousVariables(m) for _ in range(N)]
        constant = float(x0 @ rows.costs[0][0] @ x0)
        for k, ((A, B, c), (Q, R)) in enumerate(zip(rows.dynamics, rows.costs)):
            if k == 0:
                add_equality(prog, [(np.eye(n), x[1]), (-B, u[0])], A @ x0 + c)
            else:
                add_equality(prog, [(np.eye(n), x[k + 1]), (-A, x[k]), (-B, u[k])], c)
                add_inequality(prog, [(rows.stages[k - 1][0], x[k])], rows.stages[k - 1][1])
                prog.AddQuadraticCost(2 * Q, np.zeros(n), x[k], True)
            add_inequality(prog, [(rows.inputs[0], u[k])], rows.inputs[1])
            prog.AddQuadraticCost(2 * R, np.zeros(m), u[k], True)
        add_inequality(prog, [(rows.terminal[0], x[N])], rows.terminal[1])
        V = rows.piece.V
        prog.AddQuadraticCost(2 * V.P[0], 2 * V.q[0], x[N], True)
        constant += V.r[0]
        result = solver.Solve(prog)
        if not result.is_success():
            continue
        feasible += 1
        cost = result.get_optimal_cost() + constant
        if best is None or cost < best[0]:
            states = np.array([x0] + [result.GetSolution(v) for v in x[1:]])
            inputs = np.array([result.GetSolution(v) for v in u]).reshape(N, m)
            best = (cost, states, inputs, np.array(sequence))
    if best is None:
        raise MethodError(f"no mode sequence is feasible from x0 = {x0}")
    return BruteForceSolution(inputs=best[2], states=best[1], modes=best[3], cost=best[0],
                              sequences=enumerated, feasible=feasible)
