"""The reference optimum of a hybrid MPC problem (``HybridMPC.problem``): every mode
sequence enumerated, one convex QP each (the "enumerate all mode switch sequences" approach
of Section I). It reads only the rows of each sequence (:meth:`~pwaqr_drake.mpc.problem.
MPCProblem.rows`), not the mixed-integer program, so it checks the MIQP independently. Each QP
is posed in the problem's normalized units (:mod:`pwaqr_drake.mpc.units`, the one
normalization the MIQP uses too), so Clarabel's absolute tolerances mean the same in any unit;
each plan is re-simulated, re-checked (:func:`~pwaqr_drake.mpc.plan_check.plan_violations`)
and costed in the original units.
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
from .plan_check import plan_violations
from .problem import MPCProblem
from .units import problem_units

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
        Sequences whose QP was feasible and whose plan passed the re-check.
    rejected : int
        Sequences whose QP returned a plan that failed the re-check (not counted as
        feasible; a plan is never taken on the solver's word).
    """

    inputs: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    cost: float
    sequences: int
    feasible: int
    rejected: int = 0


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
    units = problem_units(problem)
    solver = ClarabelSolver()
    best, enumerated, feasible, rejected = None, 0, 0, 0
    z0 = x0 / units.state
    for sequence in itertools.product(problem.modes, repeat=N):
        enumerated += 1
        if sequence[0] != pwa.mode_of(x0):
            continue
        rows = problem.rows(sequence + (0,))
        # The QP in normalized units z = x / S_x, v = u / S_u (mpc/units.py).
        prog = MathematicalProgram()
        z = [z0] + [prog.NewContinuousVariables(n) for _ in range(N)]
        v = [prog.NewContinuousVariables(m) for _ in range(N)]
        F, f = units.input_rows(*rows.inputs)
        for k, ((A, B, c), (Q, R)) in enumerate(zip(rows.dynamics, rows.costs)):
            A, B, c = units.dynamics(A, B, c)
            if k == 0:
                add_equality(prog, [(np.eye(n), z[1]), (-B, v[0])], A @ z0 + c)
            else:
                add_equality(prog, [(np.eye(n), z[k + 1]), (-A, z[k]), (-B, v[k])], c)
                add_inequality(prog, [(units.state_rows(*rows.stages[k - 1])[0], z[k])],
                               units.state_rows(*rows.stages[k - 1])[1])
                prog.AddQuadraticCost(2 * units.state_cost(Q), np.zeros(n), z[k], True)
            add_inequality(prog, [(F, v[k])], f)
            prog.AddQuadraticCost(2 * units.input_cost(R), np.zeros(m), v[k], True)
        Ht, ht = units.state_rows(*rows.terminal)
        add_inequality(prog, [(Ht, z[N])], ht)
        V = rows.piece.V
        prog.AddQuadraticCost(2 * units.state_cost(V.P[0]), 2 * units.state * V.q[0] / units.cost,
                              z[N], True)
        result = solver.Solve(prog)
        if not result.is_success():
            continue
        inputs = np.array([result.GetSolution(w) for w in v]).reshape(N, m) * units.input
        if plan_violations(problem, x0, inputs, sequence):
            rejected += 1
            continue
        feasible += 1
        # The plan stepped and costed in the original units.
        states, cost = [x0], 0.0
        for (A, B, c), (Q, R), u in zip(rows.dynamics, rows.costs, inputs):
            cost += float(states[-1] @ Q @ states[-1] + u @ R @ u)
            states.append(A @ states[-1] + B @ u + c)
        cost += float(rows.piece.value(states[-1]))
        if best is None or cost < best[0]:
            best = (cost, np.array(states), inputs, np.array(sequence))
    if best is None:
        raise MethodError(f"no mode sequence is feasible from x0 = {x0}"
                          + (f" ({rejected} plans failed the re-check)" if rejected else ""))
    return BruteForceSolution(inputs=best[2], states=best[1], modes=best[3], cost=best[0],
                              sequences=enumerated, feasible=feasible, rejected=rejected)
