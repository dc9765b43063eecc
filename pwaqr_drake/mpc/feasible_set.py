"""The exact certified region of a certified MPC problem (an :class:`~pwaqr_drake.mpc.problem.
MPCProblem`, ``CertifiedMPC.problem``): its feasible set ``X_N``.

The closed loop of a certified MPC is certified from every state that has an admissible plan
(``docs/certified_regions.md``, "The feasible set of certified MPC"): once one plan exists, its
shift is admissible at the next state and the cost decreases. For a mode sequence
``sigma = (s_0, .., s_{N-1}, j)`` of :meth:`MPCProblem.sequences`, ``X_N(sigma)`` is the set
of ``x_0`` with inputs ``u_0 .. u_{N-1}`` such that, with
``x_{k+1} = A_{s_k} x_k + B_{s_k} u_k + c_{s_k}``,

* ``x_0`` lies in cell ``s_0`` of the plant, intersected with the domain (not tightened: ``x_0``
  is measured, not planned);
* ``x_k`` lies in the planning cell ``problem.stage_cells[s_k]`` for ``1 <= k < N``;
* every ``u_k`` lies in ``U = {Fu u <= fu}``;
* ``x_N`` lies in the polytope of terminal piece ``j`` and, where the piece has a level, in
  its sublevel set ``V_j(x_N) <= c_j``.

``X_N(sigma)`` is the projection of a convex set (linear rows and one second-order cone), so it
is convex; ``X_N`` is the union over the sequences whose ``s_0`` is the plant's mode of
``x_0``. Every question below is one convex program per sequence, solved by Clarabel called
directly (not the online QP's solver, so that the answers are an independent check of it),
on rows normalized to unit length; each answer is re-checked on the plan re-simulated from
its inputs before it is believed.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING

import clarabel
import numpy as np
from numpy.typing import ArrayLike

from ..errors import OutsideDomainError, ShapeError, SolverFailure
from ..model.cells import cell_region
from ..model.polyhedra import contains
from ..model.rays import first_exit, ray_interval, ray_pieces, row_breakpoints
from ..records import CompactRepr
from ..validation import as_array, index_pair, integer, real
from .problem import MPCProblem
from .qp import FEASIBILITY_TOLERANCE
from .sequence_program import ANSWERED, SequenceProgram

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["CERTIFICATION_SLACK", "MPCFeasibleSet", "SequenceInterval"]

#: Extra tightening of every planned row (in the unit of its normalized row), and relative
#: tightening ``10 x`` this of every terminal level, in the programs that certify a ray: a
#: push certified by :meth:`MPCFeasibleSet.largest_scaling` has a plan with this much room
#: in every row, more than the online solver's residuals.
CERTIFICATION_SLACK = 1e-7


@dataclass(frozen=True, eq=False, repr=False)
class SequenceInterval(CompactRepr):
    """``{t >= 0 : origin + t d in X_N(sigma)}`` for one mode sequence, ``[low, high]``.

    Both ends are certified points (their plans re-checked with room
    :data:`CERTIFICATION_SLACK` / 2 in every row), so the whole interval is (convexity).
    ``high`` is ``inf`` when the ray never leaves ``X_N(sigma)``.
    """

    sequence: tuple
    low: float
    high: float


class MPCFeasibleSet:
    """The feasible set ``X_N`` of a certified MPC problem: its exact certified region
    (module docstring), in the form of :class:`~pwaqr_drake.analysis.region.CertifiedRegion`.

    Parameters
    ----------
    problem : MPCProblem
        ``CertifiedMPC.problem``: every sequence of :meth:`MPCProblem.sequences` is read by
        its rows (:meth:`MPCProblem.rows`).
    slack : float
        :data:`CERTIFICATION_SLACK` by default: the extra tightening of the programs that
        certify a ray (:meth:`ray_intervals`).
    """

    def __init__(self, problem: MPCProblem, slack: float = CERTIFICATION_SLACK) -> None:
        self.problem, self.pwa = problem, problem.system
        self.slack = real(slack, "slack", lower=0.0)
        #: The sequences the last ray left out, with the reason (:meth:`ray_intervals`).
        self.left_out = []
        self.data = {first: [SequenceProgram(problem.rows(q)) for q in problem.sequences(first)]
                     for first in range(self.pwa.num_modes)}

    # --- membership -------------------------------------------------------------------

    def contains(self, x: ArrayLike) -> bool:
        """True when ``x`` has an admissible plan: some sequence whose ``s_0`` is the plant's
        mode of ``x`` is feasible (False outside the domain).

        Each sequence is decided by its phase-1 program: the least ``e`` by which every
        planned row (and the scaled level) must be relaxed for a plan to exist; it is always
        feasible. A plan whose re-simulation meets every row to within
        :data:`~pwaqr_drake.mpc.qp.FEASIBILITY_TOLERANCE` (the online solver's own
        acceptance) proves the sequence feasible. It is infeasible when the lower bound of
        the phase-1 optimum that Clarabel's multipliers give by weak duality
        (:meth:`~.sequence_program.SequenceProgram.phase_one_bound`, evaluated here, whatever
        the status) exceeds that tolerance, or when the optimum exceeds it and Clarabel
        reports it solved, or almost solved and certifies the unrelaxed program infeasible.
        Anything else is a failure, never a verdict.

        Parameters
        ----------
        x : (n,) array_like

        Raises
        ------
        ShapeError, ModelError
            ``x`` is not ``n`` finite numbers.
        SolverFailure
            A sequence could not be decided.
        """
        x = as_array(x, (self.pwa.num_states,), "state x")
        try:
            first = self.pwa.mode_of(x)
        except OutsideDomainError:
            return False
        return self._any_plan(first, x)

    def _any_plan(self, first, x):
        """Whether a sequence of first mode ``first`` has a plan from ``x`` (the hook of
        :class:`~.pruned_feasible_set.PrunedFeasibleSet`)."""
        return any(self._decides(data, x) for data in self.data[first] if not data.empty)

    def _decides(self, data, x):
        """Whether sequence ``data`` has a plan from ``x`` (the rule of :meth:`contains`).

        Raises
        ------
        SolverFailure
            The sequence could not be decided.
        """
        status, v, e, bound = data.phase_one(x)
        if status in ANSWERED:
            rows, level = data.room(data.simulate(x, v))
            # The re-simulated plan is the proof; the status only says it is worth checking.
            if min(rows, level) >= -FEASIBILITY_TOLERANCE:
                return True
        if bound > FEASIBILITY_TOLERANCE:
            # Infeasible by weak duality: Clarabel's multipliers, evaluated here, bound the
            # phase-1 optimum above the tolerance (whatever its status said).
            return False
        if status in ANSWERED and e > FEASIBILITY_TOLERANCE and (
                status == clarabel.SolverStatus.Solved
                or data.solve(x, np.zeros((len(x), 0)), None, None, 0.0, elastic=False)[0]
                == clarabel.SolverStatus.PrimalInfeasible):
            # Infeasible: the phase-1 optimum is positive, and when that optimum is only
            # "almost" solved, the program itself is certified infeasible.
            return False
        raise SolverFailure(f"MPCFeasibleSet.contains: the phase-1 program of sequence "
                            f"{data.sequence} at x = {x} ended with status {status} and no "
                            f"verdict (its plan fails the re-check, or e = {e:.3g} is within "
                            f"the tolerance, and its multipliers bound e only by {bound:.3g})")

    # --- rays ---------------------------------------------------------------------------

    def _ray(self, direction, origin):
        n = self.pwa.num_states
        d = as_array(direction, (n,), "direction")
        if not np.any(d):
            raise ShapeError("direction must be nonzero")
        o = np.zeros(n) if origin is None else as_array(origin, (n,), "origin")
        try:
            self.pwa.mode_of(o)
        except OutsideDomainError:
            raise OutsideDomainError(f"origin {o} lies outside the domain or in no cell") from None
        return d, o

    def _endpoint(self, data, o, d, sense):
        """``min`` (sense +1) or ``max`` (-1) ``t`` over the sequence's certified program:
        the value, ``inf`` when unbounded, or None when infeasible."""
        status, v, tau, _ = data.solve(o, d[:, None], [0.0], [float(sense)], self.slack,
                                       elastic=False)
        if status == clarabel.SolverStatus.PrimalInfeasible:
            return None
        if status == clarabel.SolverStatus.DualInfeasible and sense < 0:
            return np.inf
        if status not in ANSWERED:
            raise SolverFailure(f"MPCFeasibleSet: the {'min' if sense > 0 else 'max'}-t "
                                f"program of sequence {data.sequence} ended with status {status}")
        t = max(float(tau[0]), 0.0)
        if sense > 0 and t > 0 and self._starts_at_origin(data, o):
            return 0.0
        rows, level = data.room(data.simulate(o + t * d, v))
        # The certified end must leave the online problem strict room in every row (an
        # inaccurate but checked end only shortens the interval).
        if min(rows, level) < 0.5 * self.slack:
            raise SolverFailure(f"MPCFeasibleSet: the plan at t = {t:.9g} of sequence "
                                f"{data.sequence} fails the re-check (room {rows:.3g}, level "
                                f"room {level:.3g} < {0.5 * self.slack:.3g}; status {status})")
        return t

    def _starts_at_origin(self, data, o):
        """Whether the ray's own origin has a plan of the sequence, exactly (the phase-1 rule
        of :meth:`contains`): then the interval starts at 0, although the min-``t`` program
        returns a ``t`` of the solver's accuracy. At a vertex where cells meet, the relative
        room of the other points vanishes there, so only the exact plan can certify it."""
        if not contains(data.H0, data.h0, o):
            return False
        status, v, _, _ = data.solve(o, np.zeros((len(o), 0)), None, None, 0.0, elastic=False)
        if status not in ANSWERED:
            return False
        return min(data.room(data.simulate(o, v))) >= -FEASIBILITY_TOLERANCE

    def ray_intervals(self, direction: ArrayLike, origin: ArrayLike | None = None) -> tuple:
        """Per sequence (every first mode), ``{t >= 0 : origin + t d in X_N(sigma)}``, the
        sequences whose interval is empty left out.

        Two programs per sequence in ``(t, x, u)``: min ``t`` and max ``t``. They are solved
        on the set tightened by :attr:`slack` (every planned row by ``slack``, the level by
        ``10 slack``), and both ends are re-checked on the re-simulated plan with room
        ``slack / 2``: every point of an interval has a plan with that much room in every
        row. A sequence reported infeasible by Clarabel, or whose programs end without a
        confirmed answer, is left out (that can only shrink the union, never certify a
        state); :attr:`left_out` says which and why.

        Parameters
        ----------
        direction : (n,) array_like
        origin : (n,) array_like, optional
            None: the zero state.

        Returns
        -------
        tuple of SequenceInterval
            Sorted by ``low``.

        Raises
        ------
        ShapeError, ModelError
            ``direction`` or ``origin`` is not ``n`` finite numbers, or ``direction`` is zero.
        OutsideDomainError
            ``origin`` lies outside the domain.
        """
        d, o = self._ray(direction, origin)
        return self._intervals(d, o)

    def _meets(self, data, d, o):
        """Whether the ray meets the plant's cell of the sequence's first mode, by the
        membership rule (:func:`~pwaqr_drake.model.rays.ray_interval`)."""
        return bool(ray_interval(data.H0, data.h0, d, o))

    def _intervals(self, d, o):
        """The certified interval of every sequence the ray meets; a sequence whose programs
        end without a confirmed answer (or whose plan fails its re-check) is left out, which
        can only shrink the union, never certify a state (:attr:`left_out` counts them)."""
        intervals, self.left_out = [], []
        for group in self.data.values():
            for data in group:
                if data.empty or not self._meets(data, d, o):
                    continue
                try:
                    high = self._endpoint(data, o, d, -1)
                    low = None if high is None else self._endpoint(data, o, d, +1)
                except SolverFailure as error:
                    high = None
                    self.left_out.append(f"{data.sequence}: {error}")
                if high is None:
                    # The programs with room see nothing, but the origin itself may have an
                    # exact plan (a ray that only touches the cell there).
                    if self._starts_at_origin(data, o):
                        intervals.append(SequenceInterval(data.sequence, 0.0, 0.0))
                    continue
                if low is None:
                    self.left_out.append(f"{data.sequence}: a feasible max-t program but an "
                                         "infeasible min-t one")
                    continue
                intervals.append(SequenceInterval(data.sequence, low, max(low, high)))
        return tuple(sorted(intervals, key=lambda iv: iv.low))

    def _cover(self, intervals, d, o):
        """The sweep of :meth:`largest_scaling`: the chain of intervals used and the reach.

        The ray is cut wherever a row of a plant cell changes its verdict under the
        membership rule and at every interval's end (:mod:`pwaqr_drake.model.rays`); between
        two cuts the plant's mode (lowest index on a shared face, as
        :meth:`~pwaqr_drake.PiecewiseAffineSystem.mode_of`) and the intervals that hold the
        point are constant, so one point of each piece decides it: a point is certified when
        an interval of a sequence whose first mode is the plant's mode there holds it."""
        cuts = [row_breakpoints(*cell_region(self.pwa, i), d, o)
                for i in range(self.pwa.num_modes)]
        cuts.append(np.array([t for iv in intervals for t in (iv.low, iv.high)]))
        chain = []

        def holds(t, lo, hi):
            try:
                mode = self.pwa.mode_of(o + t * d)
            except OutsideDomainError:
                return False
            found = [iv for iv in intervals if iv.sequence[0] == mode and iv.low <= t <= iv.high]
            if found:
                best = max(found, key=lambda iv: iv.high)
                if not chain or chain[-1] is not best:
                    chain.append(best)
                return True
            # An unbounded piece is not decided by its ends (a conservative stop).
            return np.isfinite(hi) and self._segment_holds(mode, o + lo * d, o + hi * d)

        reach = first_exit(ray_pieces(np.concatenate(cuts)), holds)
        return chain, float(reach)

    def _segment_holds(self, mode, a, b):
        """Whether every point of the segment ``[a, b]`` (in the plant's cell ``mode``) has a
        plan: some sequence of first mode ``mode`` has exact plans (:meth:`_decides`) at both
        ends, both in its cell, so at every point between (``X_N(sigma)`` is convex). Decides
        the short pieces that the certified intervals leave at a junction of cells, where
        their room shrinks them."""
        for data in self.data[mode]:
            if data.empty or not (contains(data.H0, data.h0, a) and contains(data.H0, data.h0, b)):
                continue
            if self._decides(data, a) and (np.array_equal(a, b) or self._decides(data, b)):
                return True
        return False

    def largest_scaling(self, direction: ArrayLike, origin: ArrayLike | None = None) -> float:
        """``sup {t : origin + s d in X_N for every 0 <= s < t}``, certified with room.

        The intervals of :meth:`ray_intervals` are swept from ``t = 0`` by the plant's tie
        rule (:meth:`_cover`: a ray along a face shared with a lower-index cell is read in
        that cell). Every push ``origin + s d`` before the returned value has a plan of a
        sequence whose first mode is the plant's mode there, with room
        :data:`CERTIFICATION_SLACK` / 2 in every planned row and relative room in the
        terminal level. The value is a certified lower bound of the exact supremum, short
        of it by about ``slack`` (divided by the rows' rate along ``d``). 0 when the origin
        has no certified plan; ``inf`` when the ray never leaves ``X_N``.

        Parameters
        ----------
        direction, origin : (n,) array_like
            As :meth:`ray_intervals`.

        Raises
        ------
        As :meth:`ray_intervals`.
        """
        d, o = self._ray(direction, origin)
        return self._cover(self._intervals(d, o), d, o)[1]

    def covering_sequences(self, direction: ArrayLike,
                           origin: ArrayLike | None = None) -> tuple:
        """The chain of :class:`SequenceInterval` that the sweep of :meth:`largest_scaling`
        uses to cover ``[0, largest_scaling(direction)]`` (greedy: at each junction the
        interval that reaches farthest), e.g. an offline library of plans for the pushes
        along ``d``.

        Parameters
        ----------
        direction, origin : (n,) array_like
            As :meth:`ray_intervals`.

        Returns
        -------
        tuple of SequenceInterval
            Empty when the origin has no certified plan.

        Raises
        ------
        As :meth:`ray_intervals`.
        """
        d, o = self._ray(direction, origin)
        return tuple(self._cover(self._intervals(d, o), d, o)[0])

    # --- pictures and reports -----------------------------------------------------------

    def plot_slice(self, dims: tuple = (0, 1), point: ArrayLike | None = None,
                   ax: "Axes | None" = None, directions: int = 48, names=None,
                   mode_names=None, **fill_options) -> "Axes":
        """Draw the 2-D slice of ``X_N`` through ``point`` (the origin by default) in the
        coordinates ``dims``, as the union of one polygon per sequence, one colour (and one
        legend entry) per group of sequences with the same first mode.

        Each sequence's slice is convex: it is drawn as the convex hull of its support points
        in ``directions`` evenly spaced directions of the plane (one program each, the
        exact set, no slack), which is inside the true slice and touches its boundary at
        every support point. The plant's tie rule on cell boundaries is not drawn.

        Parameters
        ----------
        dims : (int, int)
            The two state coordinates of the plane.
        point : array_like, optional
            The state the plane passes through (its other coordinates).
        ax : matplotlib.axes.Axes, optional
            Where to draw (the current axes by default).
        directions : int
            Support directions per sequence.
        names : sequence of str, optional
            The ``n`` state names for the axis labels; ``x[k]`` when omitted.
        mode_names : sequence of str, optional
            The modes' names for the legend (beside the mode's number).
        **fill_options
            Passed to ``Axes.fill`` (by default the group's colour, half transparent, so that
            where groups overlap both show, without edges).

        Returns
        -------
        matplotlib.axes.Axes

        Raises
        ------
        OptionError
            ``dims`` is not two distinct state indices, or ``directions`` not an integer
            >= 3.
        ShapeError, ModelError
            ``point`` is not ``n`` finite numbers, or ``names`` not ``n`` names.
        SolverFailure
            A support program ended with a status other than (almost) solved or
            infeasible (e.g. an unbounded slice).
        """
        import matplotlib.pyplot as plt

        from ..plotting import legend_outside

        n = self.pwa.num_states
        dims = index_pair(dims, n)
        directions = integer(directions, "directions", minimum=3)
        base = np.zeros(n) if point is None else as_array(point, (n,), "point")
        if names is not None and len(names) != n:
            raise ShapeError(f"names must list the {n} state names; got {len(names)}")
        labels = [names[k] if names is not None else f"x[{k}]" for k in dims]
        D = np.zeros((n, 2))
        D[dims[0], 0] = D[dims[1], 1] = 1.0
        ax = plt.gca() if ax is None else ax
        angles = np.linspace(0.0, 2.0 * np.pi, directions, endpoint=False)
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for k, (first, group) in enumerate(self.data.items()):
            name = "" if mode_names is None else f" ({mode_names[first]})"
            options = {"color": colours[k % len(colours)], "alpha": 0.45, "linewidth": 0,
                       "label": f"first mode {first}{name}"} | fill_options
            for data in group:
                if data.empty:
                    continue
                corners = []
                for angle in angles:
                    status, _, tau, _ = data.solve(base, D, None,
                                                   [-np.cos(angle), -np.sin(angle)], 0.0,
                                                   elastic=False)
                    if status == clarabel.SolverStatus.PrimalInfeasible:
                        break
                    if status not in ANSWERED:
                        raise SolverFailure(f"MPCFeasibleSet.plot_slice: a support program of "
                                            f"sequence {data.sequence} ended with {status}")
                    corners.append(base[list(dims)] + tau)
                if corners:
                    corners = np.array(corners)
                    ax.fill(corners[:, 0], corners[:, 1], **options)
                    options["label"] = "_nolegend_"     # one entry per group
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        legend_outside(ax, title="mode sequences", fontsize="small")
        return ax

    def summary(self) -> str:
        """One line for reports."""
        counts = [len(group) for group in self.data.values()]
        return (f"MPC feasible set X_{self.problem.horizon}: {sum(counts)} mode sequences "
                f"({', '.join(str(c) for c in counts)} per first mode), "
                f"{len(self.problem.pieces)} terminal pieces, certification slack {self.slack:g}")
