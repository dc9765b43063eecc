"""Certified short-horizon MPC: certified terminal pieces, planning margins, the plan's shift.

A terminal piece (:class:`~.terminal.TerminalPiece`) is ``T_j = {x : H_j x <= h_j,
V_j(x) <= c_j}`` with a law ``kappa_j(x) = K_j x + b_j`` of mode ``m_j`` under which ``T_j`` is
invariant, inputs stay in ``U`` and ``V_j`` decreases by the stage cost
``l(x, u) = x'Q_i x + u'R_i u`` of (12) (the certificate (13), (28) of a synthesis result; a
result gives one piece per cell, :func:`~.terminal.subsystem_terminal` one piece from a
controller certified on a one-mode restriction). :class:`CertifiedMPC` solves, from the
measured ``x_0``,

    J_N(x_0) = min  sum_{k<N} l(x_k, u_k) + V_j(x_N)
               over u_0..u_{N-1}, the modes s_1..s_{N-1} and the piece j,
               s.t. x_{k+1} = A_{s_k} x_k + B_{s_k} u_k + c_{s_k}, s_0 = mode_of(x_0),
                    x_k in X_{s_k}^eps (1 <= k <= N-1), u_k in U, x_N in T_j,

with ``X_i^eps`` the planning cell: ``X_i ∩ D`` with every row moved inward by the margin
``eps`` (:func:`~pwaqr_drake.model.tighten.planning_cells`); ``u_0`` is applied. The
certificate is stated for these tightened sets.

Why the closed loop inherits the certificate (``docs/math.md``, "Certified MPC with margins and
the shift", and ``docs/mpc_comparison.md``): for a feasible plan from ``x`` with states
``x_1..x_N``, the shift ``(u_1..u_{N-1}, kappa_j(x_N))`` is feasible from ``x_1`` (with
``eps > 0`` the planning cells are disjoint, so ``x_1``'s plant mode is ``s_1``; ``x_N`` lies
in ``T_j ⊆ X_{m_j}^eps`` and ``T_j`` is invariant) and costs at most ``J - l(x, u_0)``. Any
plan that costs at most the shift keeps that decrease (suboptimal MPC), so
:meth:`CertifiedMPC.solve_receding` stores the applied plan and starts the next step from its
shift, rebuilt at the measured state and accepted only if it is feasible there; a sequence
whose QP has no confirmed answer is skipped, and the shift is the fallback.
:func:`.decrease.check_decrease` checks both inequalities on sampled steps.

The problem is solved exactly by enumeration of the sequences ``(s_0, .., s_{N-1}, j)``
(Section I's approach), each a strictly convex QP in the stacked inputs condensed offline
(:mod:`.condense`), visited in the order of their unconstrained minima (one batched linear map
of ``x_0``) from the shift's cost, and stopped once the bound reaches the best feasible cost;
or by branch and bound over prefixes (:mod:`.sequence_search`). A QP is solved by DAQP, a
terminal level by the bounded first step (:mod:`.first_step`) and what is left by Clarabel
with the level as a cone (:mod:`.qp`), a sequence dropped only on confirmed infeasibility.

Caveat (margin 0): on a face shared by two cells the plan may use either mode, the plant the
lowest index (:meth:`PiecewiseAffineSystem.mode_of`), so the shift may be refused and a
discontinuous model's successor differ; a margin ``> 0`` removes both.

:class:`CertifiedMPC` is a thin online shell (:class:`~.solution.RecedingHorizon`) on an
:class:`~.problem.MPCProblem` (:func:`~.problem.certified_problem`), whose rows every form
reads: the condensed QPs, the feasible set and the phase-1 program.
"""

import sys
import time
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from pydrake.geometry.optimization import HPolyhedron

from ..errors import MethodError, ModelError, ShapeError
from ..model.fingerprint import check_result
from ..model.polyhedra import contains
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.tighten import planning_cells
from ..records import SolveStatus
from ..validation import integer, real
from .condense import CondensedSequence, SequenceGroup, condense
from .farkas_cuts import FarkasCuts, prepare_cuts
from .feasible_set import MPCFeasibleSet
from .first_step import FirstStep, SequenceDecisions
from .options import choice
from .problem import TerminalKind, TerminalPiece, certified_problem, check_piece, input_rows
from .pruned_feasible_set import PrunedFeasibleSet
from .qp import FEASIBILITY_TOLERANCE, feasible, solve_cone
from .sequence_program import ANSWERED, SequenceProgram
from .sequence_search import PrefixBounds, SequenceSearch, branch_and_bound
from .solution import MPCSolution, MPCSolveError, no_plan
from .terminal import LocalTerminal, certified_terminal
from .terminal_level import check_local_terminal, has_room

if TYPE_CHECKING:
    from ..synthesis.pl import PLSynthesisResult
    from ..synthesis.pwa_bmi import PWASynthesisResult

__all__ = ["CertifiedMPC", "FEASIBILITY_TOLERANCE"]


class CertifiedMPC:
    """Short-horizon MPC with a certified terminal set and cost, solved exactly over the mode
    sequences (enumeration, or branch and bound).

    The problem and the proof that the closed loop inherits the certificate are in the
    module docstring (and ``docs/math.md``, ``docs/mpc_comparison.md``).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    result : synthesis result, TerminalPiece, or a sequence of them
        Certified controllers of ``pwa`` for the same ``Q``, ``R``: each gives one ``CELL``
        piece per cell (its ``V`` on the cell's planning polytope, its invariant level); and
        :class:`~pwaqr_drake.mpc.problem.TerminalPiece` s of kind ``INVARIANT`` (e.g. from
        :func:`~pwaqr_drake.mpc.terminal.subsystem_terminal`), whose certificate must be for
        these ``Q``, ``R`` and this margin (they are used as given).
    horizon : int
        ``N`` (the enumeration grows as ``s^(N-1)`` times the pieces).
    Q, R : array_like or sequence of array_like
        Stage costs of (12), shared or per mode: the ones every result certifies.
    input_bounds : (lower, upper) or HPolyhedron, optional
        ``U``.
    level : "invariant", float or None
        ``c`` of the results' terminal sublevel sets (:func:`certified_terminal`); ``None``
        drops that constraint (the solution is then certified only when ``x_N`` happens to
        lie in the invariant set).
    local_terminal : LocalTerminal, optional
        The LQR piece (:func:`lqr_terminal`), with no sublevel constraint.
    max_sequences : int
        Refuse horizons whose enumeration exceeds this many sequences.
    first_step : FirstStep or str
        How a sequence's QP that ends outside its terminal level is decided
        (:class:`~.first_step.FirstStep`: ``"bounded"`` by DAQP QPs and a dual bound first,
        ``"exact"`` by the cone re-solve at once); the same plans and decisions, to
        :data:`~.first_step.GAP`.
    search : SequenceSearch or str
        ``"enumerate"`` (every sequence condensed offline, at most ``max_sequences``) or
        ``"branch-and-bound"`` (:mod:`.sequence_search`: prefixes pruned by valid bounds,
        sequences condensed when first visited; any horizon).
    margin : float
        ``>= 0``: the planning margin. The stage constraints of ``x_1 .. x_{N-1}`` are the
        planning cells (:func:`~pwaqr_drake.model.tighten.planning_cells`) and the results'
        pieces use them as polytopes.

    tightening : TubeTightening, optional
        Rows moved in by an error tube (:mod:`.tube`; built by :mod:`.robust`).
    Attributes
    ----------
    problem : MPCProblem
        The problem (:func:`~pwaqr_drake.mpc.problem.certified_problem`).
    terminals : tuple of PiecewiseQuadraticTerminal
        The results' certified ``V`` with their levels (the bound (14), :meth:`bound`).
    groups : dict or None
        First mode -> the :class:`~pwaqr_drake.mpc.condense.SequenceGroup` of its sequences
        (enumeration only).

    Raises
    ------
    OptionError
        ``horizon``, ``max_sequences`` or ``margin`` out of range; a bad ``level``.
    MethodError
        An unknown ``first_step`` or ``search``; a result is not certified, a TerminalPiece's ``P`` is not positive semidefinite, or
        too many sequences.
    MismatchError
        A result certifies another system, or other ``Q``, ``R``.
    ShapeError
        A TerminalPiece of other dimensions.
    ModelError
        No terminal piece holds a state below its level (the terminal set is empty).
    """

    def __init__(self, pwa: PiecewiseAffineSystem,
                 result: "PLSynthesisResult | PWASynthesisResult | TerminalPiece | list",
                 horizon: int, Q: ArrayLike, R: ArrayLike,
                 input_bounds: tuple | HPolyhedron | None = None,
                 level: str | float | None = "invariant",
                 local_terminal: LocalTerminal | None = None, max_sequences: int = 4096,
                 margin: float = 0.0, first_step: FirstStep | str = FirstStep.BOUNDED,
                 search: SequenceSearch | str = SequenceSearch.ENUMERATE,
                 tightening=None) -> None:
        pwa = as_system(pwa)
        self.first_step = choice(FirstStep, first_step, "first_step")
        self.search = choice(SequenceSearch, search, "search")
        self.pwa, self.horizon = pwa, integer(horizon, "horizon", minimum=1)
        max_sequences = integer(max_sequences, "max_sequences", minimum=1)
        self.margin = real(margin, "margin", lower=0.0)
        Q, R = pwa.per_mode_costs(Q, R)
        items = ([result] if isinstance(result, TerminalPiece) or not isinstance(
            result, (list, tuple)) else list(result))
        results = [each for each in items if not isinstance(each, TerminalPiece)]
        for k, each in enumerate(results):
            check_result(each, pwa, Q, R, what=f"CertifiedMPC: result {k}")
        inputs = input_rows(input_bounds, pwa.num_inputs)
        stage_cells = planning_cells(pwa, self.margin)
        # The level is certified on the pieces' own cells (the tightened ones with a margin).
        self.terminals = tuple(certified_terminal(pwa, r, input_bounds,
                                                  "invariant" if level is None else level,
                                                  stage_cells)
                               for r in results)
        #: False with level=None (no terminal constraint): no certified region.
        self.certified = level is not None or not results
        if local_terminal is not None:
            check_local_terminal(local_terminal, stage_cells)
        pieces = [piece for T in self.terminals for piece in T.pieces(stage_cells,
                                                                      level is not None)]
        if local_terminal is not None:
            pieces.append(local_terminal.piece())
        pieces += [check_piece(pwa, k, each) for k, each in enumerate(items)
                   if isinstance(each, TerminalPiece)]
        # A piece without room below its level holds no plan but those its acceptance slack
        # lets through (mpc/terminal_level.py): dropped, and none left is a named error.
        pieces = [piece for piece in pieces if has_room(piece)]
        if not pieces:
            raise ModelError(f"no terminal piece holds a state below its level (margin "
                             f"{self.margin:g}): the certified terminal set is empty, so no "
                             "plan exists; use a smaller margin or other terminal pieces")
        enumerate_all = self.search is SequenceSearch.ENUMERATE
        self.problem = certified_problem(pwa, self.horizon, Q, R, self.margin, stage_cells,
                                         inputs, pieces,
                                         max_sequences if enumerate_all else sys.maxsize,
                                         tightening)
        self._condensed = {}
        self.groups = {first: SequenceGroup([self.condensed(sequence) for sequence in
                                             self.problem.sequences(first)])
                       for first in range(pwa.num_modes)} if enumerate_all else None
        #: First mode -> its Farkas cuts (:mod:`.farkas_cuts`, found by :meth:`prepare`).
        self.cuts = ({first: FarkasCuts(group) for first, group in self.groups.items()}
                     if enumerate_all else None)
        self.prefixes = None if enumerate_all else PrefixBounds(self)
        self._plan = None
        #: Sequence -> the terminal level's multiplier of its last optimal level search
        #: (:func:`.first_step.level_search`'s warm start).
        self.level_hints = {}

    def condensed(self, sequence: tuple) -> CondensedSequence:
        """The condensed QP of ``sequence`` (:func:`~.condense.condense`, built once).

        Parameters
        ----------
        sequence : tuple of int
            ``(s_0, .., s_{N-1}, j)``.
        """
        if sequence not in self._condensed:
            self._condensed[sequence] = condense(self.problem.rows(sequence))
        return self._condensed[sequence]

    def prepare(self, states: ArrayLike, rollout: int = 0) -> int:
        """Find the Farkas cuts (:mod:`.farkas_cuts`) of the sequences at ``states``
        (offline): lower bounds that see a sequence's rows, valid at every state, which let
        the search skip the sequences whose rows are empty or whose cost is high; returns
        the cuts held. The plans and the optimum are those without them (the bounds are
        weak-duality bounds). With branch and bound the cuts are those of the prefixes and
        sequences its search visits (which it also condenses).

        Parameters
        ----------
        states : (k, n) array_like
            States like those the MPC will start from (e.g. pushes of the envelope).
        rollout : int, default 0
            Also run the MPC's closed loop on its own model from each state for up to this
            many steps and learn at every step that solved more than
            :data:`~.farkas_cuts.ROLLOUT_QPS` QPs (the states met after the first step,
            :func:`.farkas_cuts.prepare_cuts`); the stored plan is forgotten afterwards.

        Raises
        ------
        ShapeError
            A state of the wrong shape.
        OptionError
            ``rollout`` is negative.
        """
        states = [self._checked_state(x) for x in np.atleast_2d(np.asarray(states, float))]
        return prepare_cuts(self, states, integer(rollout, "rollout", minimum=0))

    def feasible_set(self, pruned: bool | None = None) -> MPCFeasibleSet:
        """The certified region of this MPC: its feasible set ``X_N`` (:class:`.MPCFeasibleSet`,
        or with ``pruned`` the same set reached through prefixes, :class:`.PrunedFeasibleSet`).

        Parameters
        ----------
        pruned : bool, optional
            None: pruned when the MPC searches by branch and bound (any horizon).

        Raises
        ------
        MethodError
            The MPC was built with ``level=None`` (no terminal level): recursive
            feasibility is not certified, so its feasible set is no certified region.
        """
        if not self.certified:
            raise MethodError("CertifiedMPC(level=None) imposes no terminal level: its "
                              "feasible set is not certified invariant (build it with "
                              "level='invariant')")
        if pruned is None:
            pruned = self.search is SequenceSearch.BRANCH_AND_BOUND
        return PrunedFeasibleSet(self.problem) if pruned else MPCFeasibleSet(self.problem)

    def bound(self, x: np.ndarray) -> float:
        """``min_t V_t(x)`` over the certified functions whose ``Omega_c`` contains ``x`` (inf
        if none): the cost bound (14) that ``J_N(x)`` never exceeds.

        Parameters
        ----------
        x : (n,) ndarray
        """
        i = self.pwa.mode_of(x)
        values = [T.value(x, i) for T in self.terminals]
        return min((v for v, T in zip(values, self.terminals) if v <= T.level), default=np.inf)

    def reset(self) -> None:
        """Forget the stored plan (the next :meth:`solve_receding` has no shift)."""
        self._plan = None

    def _checked_state(self, x0):
        n = self.pwa.num_states
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (n,) or not np.all(np.isfinite(x0)):
            raise ShapeError(f"x0 must be a finite vector of shape ({n},); got {x0!r}")
        return x0

    def solve(self, x0: ArrayLike, incumbent: tuple | None = None) -> MPCSolution:
        """The exact optimum from ``x0`` (no stored plan is used or changed).

        Parameters
        ----------
        x0 : (n,) array_like
        incumbent : (sequence, U), optional
            A plan to start the search from (e.g. the tail of a longer plan); used only when it
            passes the plan check (:func:`.qp.feasible`) at ``x0``.

        Raises
        ------
        ShapeError
            ``x0`` has the wrong shape.
        OutsideDomainError
            ``x0`` lies outside the domain.
        """
        x0 = self._checked_state(x0)
        if incumbent is not None:
            data = self.condensed(tuple(incumbent[0]))
            U = np.asarray(incumbent[1], dtype=float).reshape(-1)
            incumbent = (data.rows.sequence, U) if (U.shape == (data.H.shape[0],) and feasible(
                data, U, x0, data.rows.piece)) else None
        return self._search(x0, incumbent)

    def shift(self, x: ArrayLike) -> tuple | None:
        """The shift of the stored plan rebuilt at the measured ``x``: ``(sequence, U)``, or
        None without a stored plan or when the shift is not feasible at ``x``.

        The stored inputs ``u_1 .. u_{N-1}`` are re-simulated from ``x`` in the stored modes
        ``s_1 .. s_{N-1}``, and the terminal law of the stored piece ``j`` is appended at the
        resulting ``x_N``; the sequence is ``(s_1, .., s_{N-1}, mode_j, j)``. It is accepted
        only if ``s_1`` is the plant's mode of ``x`` and the whole plan satisfies every
        (tightened) row and the terminal level of ``j`` at ``x``. When ``x`` is the planned
        ``x_1`` this always holds (Claim 1 of ``docs/math.md``) for a piece that is invariant
        in its polytope; on a plant, ``x`` differs slightly and the check decides.

        Parameters
        ----------
        x : (n,) array_like
            The measured state.
        """
        if self._plan is None:
            return None
        x = self._checked_state(x)
        sequence, U = self._plan
        m = self.pwa.num_inputs
        *modes, j = sequence
        piece = self.problem.pieces[j]
        if (modes[1] if len(modes) > 1 else piece.mode) != self.pwa.mode_of(x):
            return None                  # the shift's first mode is not the plant's
        # u_1 .. u_{N-1} re-simulated from x in s_1 .. s_{N-1}, then the law of piece j.
        inputs = np.concatenate([U[m:], np.zeros(m)])
        state = x
        for k, i in enumerate(modes[1:]):
            state = (self.pwa.A[i] @ state + self.pwa.B[i] @ inputs[k * m:(k + 1) * m]
                     + self.pwa.c[i])
        inputs[-m:] = piece.K @ state + piece.b
        # x_{N+1} in any piece: the cheapest feasible one (for piece j's own V, the
        # certificate bounds the cost; another piece can only cost less).
        best, best_cost = None, np.inf
        for other, candidate in enumerate(self.problem.pieces):
            shifted = tuple(modes[1:]) + (piece.mode, other)
            data = self.condensed(shifted)
            if not feasible(data, inputs, x, candidate):
                continue
            cost = data.cost(inputs, x)
            if cost < best_cost:
                best, best_cost = (shifted, inputs), cost
        return best

    def solve_receding(self, x: ArrayLike) -> MPCSolution:
        """One receding-horizon step from the measured ``x``: the shift of the stored plan
        (:meth:`shift`) is the first candidate, and the returned plan costs at most it; the
        plan is stored for the next step (a failed step forgets it).

        Parameters
        ----------
        x : (n,) array_like
            The measured state.
        """
        x = self._checked_state(x)
        solution = self._search(x, self.shift(x))
        self._plan = ((tuple(solution.modes) + (solution.terminal_piece,)),
                      solution.inputs.reshape(-1)) if solution.success else None
        return solution

    def _search(self, x0, shift):
        """The sequences from ``x0`` (enumerated in the order of their bounds, or by the
        branch and bound of :mod:`.sequence_search`), starting from the incumbent ``shift``
        (or none)."""
        pwa, problem, N = self.pwa, self.problem, self.horizon
        start = time.perf_counter()
        shift_cost = np.nan if shift is None else self.condensed(shift[0]).cost(shift[1], x0)
        decisions = SequenceDecisions(x0, self.first_step is FirstStep.BOUNDED,
                                      self._cone_step, shift, shift_cost, self.level_hints)
        if self.prefixes is not None:
            visited = branch_and_bound(self.prefixes, x0, decisions)
        else:
            group = self.groups[pwa.mode_of(x0)]
            bounds = self.cuts[pwa.mode_of(x0)].bounds(x0, group.minima(x0))
            for index in np.argsort(bounds):
                if bounds[index] >= decisions.best_cost:
                    break
                sequence, data = group.sequences[index], group.raw[index]
                free = group.minimizer(index, x0)
                if feasible(data, free, x0, data.rows.piece):
                    decisions.offer(sequence, free, data.cost(free, x0))
                else:
                    decisions.visit(sequence, data, data.F @ x0 + data.f,
                                    data.b + data.E @ x0, bounds[index])
            decisions.settle()
            visited = len(group.sequences)
        seconds = time.perf_counter() - start
        unresolved, best_plan = decisions.unresolved, decisions.best_plan
        record = dict(sequences=visited, qps=decisions.qps, shift_cost=shift_cost,
                      cones=decisions.cones, unresolved=unresolved)
        if best_plan is None:
            # INFEASIBLE only when every sequence was; an unresolved one is not a verdict.
            return no_plan(x0, N, pwa.num_inputs, SolveStatus.UNRESOLVED if unresolved
                           else SolveStatus.INFEASIBLE, seconds, **record)
        sequence, U = best_plan
        inputs = U.reshape(N, pwa.num_inputs)
        states = [x0]
        cost = 0.0
        for k, i in enumerate(sequence[:-1]):
            cost += states[k] @ problem.Q[i] @ states[k] + inputs[k] @ problem.R[i] @ inputs[k]
            states.append(pwa.A[i] @ states[k] + pwa.B[i] @ inputs[k] + pwa.c[i])
        cost += problem.pieces[sequence[-1]].value(states[-1])
        return MPCSolution(
            x0=x0, inputs=inputs, states=np.array(states), modes=np.array(sequence[:-1]),
            cost=float(cost), status=SolveStatus.SUBOPTIMAL if unresolved
            else SolveStatus.OPTIMAL, solve_time=seconds, terminal_piece=int(sequence[-1]),
            gap=np.nan if unresolved else 0.0,
            shift_feasible=self._shift_feasible(states[-1], problem.pieces[sequence[-1]]),
            used_shift=decisions.used_shift, **record)

    def _cone_step(self, data, g, rhs, x0, best_plan):
        """The sequence with the level as a cone (Clarabel): ``(U or None, unresolved)``; a
        sequence is dropped only when its infeasibility is certified."""
        status, U = solve_cone(data, g, rhs, x0, data.rows.piece)
        if status is SolveStatus.OPTIMAL:
            return U, False
        # No plan yet (the first step of a run): the certified region's own phase-1 program
        # may still give a feasible plan, which is admissible (the sequence's optimum stays
        # unresolved: the step is "suboptimal").
        U = (self._phase_one_plan(x0, data)
             if status is SolveStatus.UNRESOLVED and best_plan is None else None)
        return U, status is not SolveStatus.INFEASIBLE

    def _phase_one_plan(self, x0, data):
        """The inputs of the phase-1 plan of the sequence of ``data`` at ``x0``
        (:class:`~pwaqr_drake.mpc.sequence_program.SequenceProgram`, the program that decides
        the certified region), or None. The plan sits as deep inside the rows and the level
        as the sequence allows, so it passes the online acceptance check (:func:`.qp.feasible`)
        where the cost-optimal plan, on the boundary, left Clarabel unresolved; it is
        feasible, not optimal, which is all the decrease argument asks of a first plan."""
        program = SequenceProgram(data.rows)
        if program.empty:
            return None
        status, v, _, _ = program.solve(x0, np.zeros((len(x0), 0)), None, None, 0.0,
                                        elastic=True)
        if status not in ANSWERED:
            return None
        U = np.concatenate([v[program.u(k)] for k in range(self.horizon)])
        return U if feasible(data, U, x0, data.rows.piece) else None

    def _shift_feasible(self, x_N, piece):
        """Whether the terminal law of ``piece`` maps ``x_N`` into the set its kind keeps
        invariant (a ``CELL`` piece: the domain, where the successor lies in another cell's
        piece of the same ``V``; an ``INVARIANT`` piece: its own polytope) with its input in
        ``U``."""
        u = piece.K @ x_N + piece.b
        A, B, c = self.pwa.A[piece.mode], self.pwa.B[piece.mode], self.pwa.c[piece.mode]
        region = (self.problem.state_set if piece.kind is TerminalKind.CELL
                  else (piece.H, piece.h))
        return (contains(*region, A @ x_N + B @ u + c, FEASIBILITY_TOLERANCE)
                and contains(*self.problem.inputs, u, FEASIBILITY_TOLERANCE))

    def control(self, x: ArrayLike) -> np.ndarray:
        """The receding-horizon control ``u_0`` at ``x`` (:meth:`solve_receding`).

        Parameters
        ----------
        x : (n,) array_like
            The measured state.

        Raises
        ------
        MPCSolveError
            No mode sequence is feasible from ``x``.
        """
        solution = self.solve_receding(x)
        if not solution.success:
            raise MPCSolveError(f"certified MPC from x = {solution.x0} has no plan: "
                                f"{solution.status}")
        return solution.inputs[0]
