"""Branch and bound over the mode sequence of a :class:`~pwaqr_drake.mpc.hybrid.HybridMPC`,
with one Drake QP (Clarabel or OSQP) per node: the ``"bnb"`` back end, available without any
mixed-integer solver.

Why not Drake's ``MixedIntegerBranchAndBound``: from the 2-mode Bemporad-Morari system at
N = 2 (states [5, 5], [3, -2], [-5, 5]) it ends with "Unknown result" (its tree closes
without an incumbent whenever the first mode is fixed by bounds, as it is here), with the
first mode left free it returned a plan whose cost is below the true optimum, its gap is fixed
in C++ at 1e-2 and it has no time limit. This search is small and states what it proved:

* the binaries ``delta_k`` (``k >= 1``; ``delta_0`` is the plant's mode, fixed by bounds)
  are relaxed to ``[0, 1]`` in a copy of the program (the copy shares the constraint objects,
  so the bounds :meth:`HybridMPC.solve` sets on ``x_0`` and ``delta_0`` apply to it);
* a node fixes the modes of some steps by bounds on their ``delta_k``; its relaxation is
  solved, and the node is pruned only when the QP solver *proves* it infeasible or its
  optimum is within the gap of the incumbent; a relaxation that ends otherwise (a numerical
  failure) gives no bound, so the node is branched on without one, and a fully fixed node
  that fails costs the proof (the result is then not ``optimal``);
* a relaxation whose binaries are integral within :data:`INTEGRALITY_TOLERANCE` is rounded
  and its mode sequence solved with every ``delta_k`` fixed, which is the incumbent's plan;
* branching is on the earliest step whose ``delta_k`` is fractional, one child per mode,
  best bound first: the early modes decide where the state goes, while near the origin,
  where the cells meet, the hull relaxation stays fractional whatever is fixed (the 4-cell
  system at N = 6 from [-4, -5]: 21 QPs, against 1365 when branching on the most fractional
  step); the node and time limits stop the search with the incumbent, if any, and the
  proven gap.
"""

import heapq
import itertools
import time

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolutionResult

from ..errors import MethodError
from ..records import SolveStatus
from ..validation import integer, real
from .miqp import ModeMIQP
from .options import MPCOptions, RelaxationSolver

__all__ = ["DEFAULT_MAX_NODES", "INTEGRALITY_TOLERANCE", "RELAXATION_SOLVERS",
           "ModeBranchAndBound"]

#: A relaxed ``delta_k`` within this of 0 or 1 counts as integral.
INTEGRALITY_TOLERANCE = 1e-6
#: QP solves (nodes) one search may take before it returns its best plan.
DEFAULT_MAX_NODES = 2000
#: The QP solvers of the relaxations.
RELAXATION_SOLVERS = {RelaxationSolver.CLARABEL: ClarabelSolver,
                      RelaxationSolver.OSQP: OsqpSolver}


class ModeBranchAndBound:
    """The ``"bnb"`` back end of :class:`~pwaqr_drake.mpc.hybrid.HybridMPC` (module docstring).

    Parameters
    ----------
    miqp : ModeMIQP
        Its ``program`` and binaries ``delta``.
    settings : MPCOptions
        ``relaxation_solver`` (the QP solver of the relaxations, :data:`RELAXATION_SOLVERS`),
        ``time_limit``, ``gap``, and as ``solver_options`` ``max_explored_nodes`` (int >= 1,
        default :data:`DEFAULT_MAX_NODES`) and ``integrality_tolerance`` (in ``(0, 0.5)``).

    Raises
    ------
    MethodError
        An unknown option.
    OptionError
        An option of the wrong type or range.
    """

    def __init__(self, miqp: ModeMIQP, settings: MPCOptions) -> None:
        options = dict(settings.solver_options or {})
        self.time_limit, self.gap = settings.time_limit, settings.gap
        unknown = set(options) - {"max_explored_nodes", "integrality_tolerance"}
        if unknown:
            raise MethodError(f"unknown branch-and-bound option(s) {sorted(unknown)}; the "
                              "options are max_explored_nodes and integrality_tolerance")
        self.max_nodes = integer(options.get("max_explored_nodes", DEFAULT_MAX_NODES),
                                 "solver_options['max_explored_nodes']", minimum=1)
        self.tolerance = real(options.get("integrality_tolerance", INTEGRALITY_TOLERANCE),
                              "solver_options['integrality_tolerance']", lower=0.0, upper=0.5,
                              strict=True)
        self.solver = RELAXATION_SOLVERS[settings.relaxation_solver]()
        self.relaxed, self.copy_of = self._relax(miqp.program)
        # One [0, 1] box per branched step; a node narrows it to fix the step's mode.
        self.steps = [self.relaxed.AddBoundingBoxConstraint(
            np.zeros(len(d)), np.ones(len(d)), self.copied(d)) for d in miqp.delta[1:]]
        self.delta = [self.copied(d) for d in miqp.delta[1:]]

    def _relax(self, program):
        """A copy of ``program`` with continuous variables for its binaries; the constraint
        and cost objects are shared, so bounds changed on ``program``'s apply to the copy."""
        relaxed = MathematicalProgram()
        originals = program.decision_variables()
        copies = relaxed.NewContinuousVariables(len(originals), "v")
        copy_of = {v.get_id(): c for v, c in zip(originals, copies)}

        def mapped(binding):
            return [copy_of[v.get_id()] for v in binding.variables()]

        for binding in program.GetAllConstraints():
            relaxed.AddConstraint(binding.evaluator(), mapped(binding))
        for binding in program.GetAllCosts():
            relaxed.AddCost(binding.evaluator(), mapped(binding))
        return relaxed, copy_of

    def copied(self, variables: np.ndarray) -> np.ndarray:
        """The relaxed program's copies of ``variables`` (an array of the MIQP's).

        Parameters
        ----------
        variables : ndarray of Variable
        """
        return np.array([self.copy_of[v.get_id()] for v in np.ravel(variables)])

    def _solve_node(self, fixed):
        """Solve the relaxation with the modes ``fixed`` (``{step: mode index}``) imposed."""
        for k, box in enumerate(self.steps):
            size = len(self.delta[k])
            if k in fixed:
                point = np.eye(size)[fixed[k]]
                box.evaluator().set_bounds(point, point)
            else:
                box.evaluator().set_bounds(np.zeros(size), np.ones(size))
        return self.solver.Solve(self.relaxed, None, None)

    def solve(self, miqp: ModeMIQP, x0: np.ndarray, guess: dict | None) -> tuple:
        """``(status, note, gap, values)`` as the other back ends return them
        (:mod:`pwaqr_drake.mpc.backends`; ``x0`` is fixed in the shared program, ``guess``
        unused).

        Parameters
        ----------
        miqp, x0, guess
            As for :meth:`~pwaqr_drake.mpc.backends.Backend.solve` (``guess`` unused).
        """
        start, steps = time.perf_counter(), len(self.steps)
        gap_tolerance = self.gap
        incumbent = None                         # (cost, result)
        unproven = False                         # a fully fixed node failed: no proof
        counter = itertools.count()
        open_nodes = []                          # (lower bound, tie, fixed, result)
        nodes = 0
        stopped = None

        def evaluate(fixed):
            """Solve a node; record an incumbent; return its (bound, result) or None if
            the node is closed (infeasible, integral, or fully fixed)."""
            nonlocal incumbent, unproven, nodes
            nodes += 1
            result = self._solve_node(fixed)
            outcome = result.get_solution_result()
            if outcome == SolutionResult.kInfeasibleConstraints:
                return None
            if outcome != SolutionResult.kSolutionFound:
                if len(fixed) == steps:
                    unproven = True
                    return None
                return -np.inf, result
            bound = result.get_optimal_cost()
            if len(fixed) < steps:
                values = [result.GetSolution(d) for d in self.delta]
                if all(np.all(np.minimum(np.abs(v), np.abs(1.0 - v)) <= self.tolerance)
                       for v in values):
                    # Integral: the rounded sequence, solved with every mode fixed, is a
                    # plan; the node is closed by it.
                    before = incumbent
                    evaluate({k: int(np.argmax(v)) for k, v in enumerate(values)})
                    if incumbent is not before:
                        return None
                    # The rounded sequence did not give a better plan (another one is
                    # better, or its QP failed): keep the node open and branch on it.
                return bound, result
            if incumbent is None or bound < incumbent[0]:
                incumbent = (bound, result)
            return None

        def pruned(bound):
            return incumbent is not None and bound >= incumbent[0] - gap_tolerance * abs(
                incumbent[0])

        root = evaluate({})
        if root is not None:
            heapq.heappush(open_nodes, (root[0], next(counter), {}, root[1]))
        while open_nodes:
            bound, _, fixed, result = open_nodes[0]
            if pruned(bound):
                open_nodes.clear()
                break
            if nodes + 1 > self.max_nodes:
                stopped = "node limit"
                break
            if time.perf_counter() - start > self.time_limit:
                stopped = "time limit"
                break
            heapq.heappop(open_nodes)
            step = self._branching_step(fixed, result)
            for mode in range(len(self.delta[step])):
                child = evaluate({**fixed, step: mode})
                if child is not None and not pruned(child[0]):
                    heapq.heappush(open_nodes, (max(child[0], bound), next(counter),
                                                {**fixed, step: mode}, child[1]))
        if incumbent is None:
            if stopped:
                return SolveStatus.UNRESOLVED, stopped, np.nan, None
            if unproven:
                return SolveStatus.UNRESOLVED, "relaxation failures", np.nan, None
            return SolveStatus.INFEASIBLE, "infeasible", np.nan, None
        cost, result = incumbent
        optimal = not open_nodes and not unproven
        if optimal:
            return SolveStatus.OPTIMAL, "optimal", 0.0, self._values(result)
        if open_nodes:
            lowest = min(node[0] for node in open_nodes)
            return (SolveStatus.SUBOPTIMAL, stopped, (cost - lowest) / max(abs(cost), 1e-300),
                    self._values(result))
        return SolveStatus.SUBOPTIMAL, "relaxation failures", np.nan, self._values(result)

    def _branching_step(self, fixed, result):
        """The earliest unfixed step whose relaxed mode vector is fractional (any unfixed
        step after a failed relaxation, which gives no values)."""
        free = [k for k in range(len(self.steps)) if k not in fixed]
        if result.get_solution_result() != SolutionResult.kSolutionFound:
            return free[0]
        return next((k for k in free if 1.0 - float(np.max(result.GetSolution(self.delta[k])))
                     > self.tolerance), free[0])

    def _values(self, result):
        def values(variables):
            return np.array([result.GetSolution(self.copy_of[v.get_id()])
                             for v in np.ravel(variables)])
        return values
