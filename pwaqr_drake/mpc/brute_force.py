"""The reference optimum of a :class:`~pwaqr_drake.mpc.hybrid.HybridMPC` problem: every mode
sequence enumerated, one convex QP each (the "enumerate all mode switch sequences" approach
of Section I). It reads only the problem data of the MPC (system, costs, bounds, terminal
cost and set), not its mixed-integer program, so it checks the MIQP independently.
"""

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from ..errors import MethodError
from ..records import CompactRepr
from ..validation import integer
from .hybrid import HybridMPC
from .miqp import add_equality, add_inequality

__all__ = ["BruteForceSolution", "brute_force"]


@dataclass(frozen=True, eq=False, repr=False)
class BruteForceSolution(CompactRepr):
    """The optimum of the MPC problem by enumerating every mode sequence (one QP each).

    Attributes
    ----------
    inputs, states, modes, cost
        As in :class:`~pwaqr_drake.mpc.hybrid.MPCSolution`, for the best sequence.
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


def brute_force(mpc: HybridMPC, x0: ArrayLike,
                max_sequences: int = 100000) -> BruteForceSolution:
    """Solve the MPC problem of ``mpc`` from ``x0`` by enumerating all mode sequences.

    For each sequence ``i(0..N-1)`` whose first mode is the plant's (``mode_of(x0)``), one
    convex QP with the dynamics and cells of that sequence is solved (Clarabel); the best is
    returned (with the terminal set, when given, imposed on ``x_N``). This uses
    only the problem data of ``mpc`` (system, costs, bounds), not its mixed-integer program,
    so it is an independent reference for :meth:`HybridMPC.solve`.

    Raises
    ------
    ShapeError, OutsideDomainError
        ``x0`` is not a finite ``(n,)`` vector in the MPC state set.
    OptionError
        ``max_sequences`` is not a positive integer.
    MethodError
        More than ``max_sequences`` sequences (``s^N``) would be enumerated, or none is feasible.
    """
    pwa, N = mpc.pwa, mpc.horizon
    x0 = mpc.check_x0(x0)
    max_sequences = integer(max_sequences, "max_sequences", minimum=1)
    count = len(mpc.miqp.modes) ** N
    if count > max_sequences:
        raise MethodError(f"brute force would enumerate {count} mode sequences "
                          f"(> max_sequences={max_sequences})")
    n, m = pwa.num_states, pwa.num_inputs
    solver = ClarabelSolver()
    best, enumerated, feasible = None, 0, 0
    for sequence in itertools.product(mpc.miqp.modes, repeat=N):
        enumerated += 1
        if sequence[0] != pwa.mode_of(x0):
            continue
        prog = MathematicalProgram()
        x = [x0] + [prog.NewContinuousVariables(n) for _ in range(N)]
        u = [prog.NewContinuousVariables(m) for _ in range(N)]
        constant = float(x0 @ mpc.Q[sequence[0]] @ x0)
        for k, i in enumerate(sequence):
            if k == 0:
                add_equality(prog, [(np.eye(n), x[1]), (-pwa.B[i], u[0])],
                              pwa.A[i] @ x0 + pwa.c[i])
            else:
                add_equality(prog, [(np.eye(n), x[k + 1]), (-pwa.A[i], x[k]),
                                     (-pwa.B[i], u[k])], pwa.c[i])
            if k > 0:
                add_inequality(prog, [(pwa.cells[i].A(), x[k])], pwa.cells[i].b())
                prog.AddQuadraticCost(2 * mpc.Q[i], np.zeros(n), x[k], True)
            add_inequality(prog, [(mpc.F, u[k])], mpc.f)
            prog.AddQuadraticCost(2 * mpc.R[i], np.zeros(m), u[k], True)
        for k in range(1, N + 1):
            add_inequality(prog, [(mpc.G, x[k])], mpc.g)
        prog.AddQuadraticCost(2 * mpc.terminal_cost, np.zeros(n), x[N], True)
        if mpc.terminal_set is not None:
            add_inequality(prog, [(mpc.terminal_set.A(), x[N])], mpc.terminal_set.b())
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

