"""The certified region of a certified MPC without enumerating its mode sequences: the
feasible set of :mod:`.feasible_set`, its sequences reached through their prefixes.

A prefix ``p = (s_0, .., s_{L-1})`` of ``L < N`` modes is the program of its first ``L`` steps
with ``x_L`` free: the plant's cell of ``s_0`` on ``x_0``, the planning cells of
``x_1 .. x_{L-1}``, the input rows of ``u_0 .. u_{L-1}``, and nothing on ``x_L`` (a sequence
of horizon ``L`` whose one terminal piece has no rows and no level, read from
:meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows` like every other sequence). Every sequence
that starts with ``p`` has these rows and more, so

* ``X(sigma) ⊆ X(p)``: a state (or a ray's point) without a plan of ``p`` has none of any
  ``sigma`` that starts with ``p``, and the ray's interval of ``sigma`` lies in that of ``p``,
  tightened by the same slack (the programs of :class:`~.sequence_program.SequenceProgram`);
* so :class:`PrunedFeasibleSet` expands a prefix only while it may still matter:
  :meth:`~PrunedFeasibleSet.contains` drops a prefix without a plan at ``x`` (the phase-1
  rule of :meth:`.feasible_set.MPCFeasibleSet.contains`), depth first, and stops at the
  first sequence with a plan; :meth:`~PrunedFeasibleSet.ray_intervals` drops a prefix whose
  max-``t`` program is infeasible (unless the ray's origin has an exact plan of it, the
  special case of the enumeration) and, for :meth:`~PrunedFeasibleSet.largest_scaling`,
  a prefix whose max ``t`` lies below the reach already certified by the intervals found
  (best first, largest max ``t`` first): an interval inside ``[0, reach)`` cannot move the
  first exit (``covering_sequences`` then chains the intervals kept, the same reach).

What is certified is unchanged: the intervals kept are those of the enumeration, computed and
re-checked by the same programs; a dropped prefix can only remove intervals, which shrinks
the union and never certifies a state (a prefix whose program ends without a verdict is
expanded, not dropped). The tests compare it with the enumeration (``contains`` and
``largest_scaling`` on sampled states and directions).
"""

import heapq
import itertools
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike

from ..errors import SolverFailure
from ..model.polyhedra import contains
from ..model.quadratic import PiecewiseQuadratic
from ..validation import real
from .feasible_set import CERTIFICATION_SLACK, MPCFeasibleSet, SequenceInterval
from .problem import MPCProblem, TerminalKind, TerminalPiece
from .sequence_program import SequenceProgram

__all__ = ["PrunedFeasibleSet"]


class PrunedFeasibleSet(MPCFeasibleSet):
    """The feasible set ``X_N`` of :class:`~.feasible_set.MPCFeasibleSet`, its sequences
    visited through their prefixes (module docstring).

    Parameters
    ----------
    problem : MPCProblem
    slack : float
        As for :class:`~.feasible_set.MPCFeasibleSet`.

    Attributes
    ----------
    programs : int
        Prefix and sequence programs built so far (each once).
    """

    def __init__(self, problem: MPCProblem, slack: float = CERTIFICATION_SLACK) -> None:
        self.problem, self.pwa = problem, problem.system
        self.slack = real(slack, "slack", lower=0.0)
        self.left_out = []
        n = problem.system.num_states
        free = TerminalPiece(PiecewiseQuadratic((np.zeros((n, n)),), (np.zeros(n),), (0.0,)),
                             np.zeros((0, n)), np.zeros(0), None, None, None, None,
                             "free prefix end", TerminalKind.COST)
        self._prefix_problems = {length: replace(problem, horizon=length, pieces=(free,))
                                 for length in range(1, problem.horizon + 1)}
        self._programs = {}

    @property
    def programs(self) -> int:
        """Prefix and sequence programs built so far."""
        return len(self._programs)

    @property
    def data(self) -> dict:
        """Every sequence's program per first mode (this enumerates them: only for the
        questions that need all, :meth:`plot_slice` and :meth:`summary`)."""
        return {first: [self._program(q) for q in self.problem.sequences(first)]
                for first in range(self.pwa.num_modes)}

    def _program(self, node):
        """The program of a prefix (fewer than ``N`` modes) or of a full sequence."""
        if node not in self._programs:
            if len(node) <= self.problem.horizon:
                rows = self._prefix_problems[len(node)].rows(node + (0,))
            else:
                rows = self.problem.rows(node)
            self._programs[node] = SequenceProgram(rows)
        return self._programs[node]

    def _children(self, node):
        """The prefixes one mode longer, or the full sequences (every terminal piece)."""
        if len(node) < self.problem.horizon:
            return [node + (mode,) for mode in self.problem.modes]
        return [node + (j,) for j in range(len(self.problem.pieces))]

    def _full(self, node):
        return len(node) == self.problem.horizon + 1

    def _any_plan(self, first, x):
        """Membership (:meth:`~.feasible_set.MPCFeasibleSet.contains`) through the prefixes
        of ``first``: a prefix without a plan at ``x`` is dropped with its extensions."""
        return self._depth_first(first, lambda data: self._decides(data, x), strict=True)

    def _depth_first(self, first, has_plan, strict):
        """Whether a full sequence of first mode ``first`` passes ``has_plan``, depth first,
        a prefix that fails it dropped with every sequence that starts with it (a prefix
        without a verdict is expanded; a full sequence without one raises when ``strict``,
        else it fails)."""
        stack = [(first,)]
        while stack:
            node = stack.pop()
            data = self._program(node)
            if data.empty:
                continue
            try:
                passed = has_plan(data)
            except SolverFailure:
                if self._full(node) and strict:
                    raise
                passed = not self._full(node)
            if passed:
                if self._full(node):
                    return True
                stack.extend(reversed(self._children(node)))
        return False

    def _intervals(self, d, o, reach_pruning=True):
        """The certified intervals of the sequences whose prefixes the ray keeps (module
        docstring); with ``reach_pruning`` (``largest_scaling`` and ``covering_sequences``
        of the enumeration's class), only those that may move the first exit."""
        self.left_out = []
        intervals, heap, counter = [], [], itertools.count()
        reach = 0.0

        def visit(node):
            nonlocal reach
            data = self._program(node)
            if data.empty or not self._meets(data, d, o):
                return
            try:
                high = self._endpoint(data, o, d, -1)
            except SolverFailure as error:
                if self._full(node):
                    self.left_out.append(f"{node}: {error}")
                    high = None                # as the enumeration: only its origin counts
                else:
                    high = np.inf              # no verdict on the prefix: expand it
            if not self._full(node):
                if high is not None or self._starts_at_origin(data, o):
                    heapq.heappush(heap, (-(0.0 if high is None else high), next(counter),
                                          node))
                return
            interval = self._interval(data, node, high, d, o)
            if interval is not None:
                intervals.append(interval)
                if reach_pruning:
                    reach = self._cover(intervals, d, o)[1]

        for first in range(self.pwa.num_modes):
            visit((first,))
        while heap:
            bound, _, node = heapq.heappop(heap)
            if reach_pruning and -bound < reach:
                break                          # no interval left may reach beyond
            for child in self._children(node):
                visit(child)
        return tuple(sorted(intervals, key=lambda iv: iv.low))

    def _interval(self, data, sequence, high, d, o):
        """The certified interval of a full sequence (as the enumeration decides it)."""
        try:
            low = None if high is None else self._endpoint(data, o, d, +1)
        except SolverFailure as error:
            high = None
            self.left_out.append(f"{sequence}: {error}")
        if high is None:
            return (SequenceInterval(sequence, 0.0, 0.0)
                    if self._starts_at_origin(data, o) else None)
        if low is None:
            self.left_out.append(f"{sequence}: a feasible max-t program but an infeasible "
                                 "min-t one")
            return None
        return SequenceInterval(sequence, low, max(low, high))

    def _segment_holds(self, mode, a, b):
        """As the enumeration's: some sequence of first mode ``mode`` has exact plans at
        both ends ``a``, ``b`` in its start cell, its prefixes dropped where either end has
        none."""
        def both(data):
            return (contains(data.H0, data.h0, a) and contains(data.H0, data.h0, b)
                    and self._decides(data, a)
                    and (np.array_equal(a, b) or self._decides(data, b)))

        return self._depth_first(mode, both, strict=False)

    def ray_intervals(self, direction: ArrayLike, origin: ArrayLike | None = None) -> tuple:
        """Every sequence's certified interval along the ray, as the enumeration's
        (:meth:`.feasible_set.MPCFeasibleSet.ray_intervals`), only the prefixes without a
        plan along it dropped (no reach pruning: every interval is returned).

        Parameters
        ----------
        direction, origin : (n,) array_like
            As the enumeration's.
        """
        d, o = self._ray(direction, origin)
        return self._intervals(d, o, reach_pruning=False)
