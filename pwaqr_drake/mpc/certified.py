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

The problem is solved exactly by enumeration of the sequences ``(s_0, .., s_{N-1}, j)`` (the
"enumerate all mode switch sequences" approach of Section I). Each is a strictly convex QP in
the stacked inputs, condensed offline (:mod:`.condense`). Online, the unconstrained minimizers
of every sequence (lower bounds on their QPs) are one batched linear map of ``x_0``; the
sequences are visited in the order of their bounds, from the shift's cost or none, and stop
once the bound reaches the best feasible cost. A constrained QP is solved by DAQP; a sequence
whose terminal state misses the level by DAQP QPs over a multiplier of the level, pruned by a
dual bound (:mod:`.first_step`, the bounded first step); what that leaves, or DAQP does not
solve, after every other sequence, unless a dual bound prunes it, by Clarabel with the level
as a cone (:mod:`.qp`), which drops a sequence as infeasible only when the least terminal
value over its rows (a separate QP) confirms it.

Caveat (margin 0): on a boundary shared by two cells the plan may use either mode, while the
plant uses the lowest index (:meth:`PiecewiseAffineSystem.mode_of`); the shift may then be
refused at the next step (the exact solve decides), and where the PWA model is discontinuous
there the plant's successor may differ from the plan's. A margin ``> 0`` removes both.
"""

import itertools
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from pydrake.geometry.optimization import HPolyhedron

from ..errors import MethodError, ShapeError
from ..model.fingerprint import check_result
from ..model.polyhedra import contains
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.tighten import planning_cells
from ..records import CompactRepr
from ..validation import integer, real
from .condense import SequenceGroup, condense, plan_cost
from .feasible_set import MPCFeasibleSet
from .first_step import FirstStep, SequenceDecisions
from .sequence_search import PrefixBounds, SequenceSearch, branch_and_bound
from .hybrid import MPCSolveError
from .options import choice
from .qp import FEASIBILITY_TOLERANCE, INFEASIBLE, OPTIMAL, UNRESOLVED, feasible, solve_cone
from .sequence_program import ANSWERED, SequenceProgram
from .terminal import (LocalTerminal, TerminalPiece, certified_terminal, checked_piece,
                       input_rows)

if TYPE_CHECKING:
    from ..synthesis.pl import PLSynthesisResult
    from ..synthesis.pwa_bmi import PWASynthesisResult

__all__ = ["CertifiedMPC", "CertifiedMPCSolution", "FEASIBILITY_TOLERANCE"]


@dataclass(frozen=True, eq=False, repr=False)
class CertifiedMPCSolution(CompactRepr):
    """One solve of :class:`CertifiedMPC` from ``x0``.

    Attributes
    ----------
    x0 : ndarray, shape (n,)
    inputs : ndarray, shape (N, m)
    states : ndarray, shape (N + 1, n)
        The plan, re-simulated with the plan's modes from ``x0``.
    modes : ndarray of int, shape (N,)
        ``s_0 .. s_{N-1}`` (``s_0`` the plant's mode of ``x0``).
    terminal_piece : int
        The terminal piece of ``x_N`` (index into :attr:`CertifiedMPC.pieces`).
    cost : float
        ``J_N(x0)`` of the plan (stage costs plus the piece's ``V(x_N)``).
    success : bool
        A feasible plan was found.
    shift_feasible : bool
        The terminal law's step from ``x_N`` stays in its piece's polytope with the input in
        ``U``, so the shifted plan is a candidate at the next step.
    status : str
        ``"optimal"`` (every sequence decided: the plan is the exact optimum),
        ``"suboptimal"`` (a sequence's QP stayed unresolved; the plan costs at most the
        shift where there was one, else it may be that sequence's phase-1 plan, feasible but
        not optimal), ``"infeasible"`` (every sequence certified infeasible) or
        ``"unresolved"`` (no plan, and some sequence undecided: not a verdict).
    sequences : int
        Mode sequences whose first mode is the plant's (enumeration), or the full sequences
        the branch and bound visited.
    qps : int
        Constrained QPs solved.
    solve_time : float
        Wall-clock seconds of the whole online step.
    used_shift : bool
        The plan is the shift of the stored plan (:meth:`CertifiedMPC.solve_receding`).
    shift_cost : float
        The shift's cost at ``x0`` (NaN without a feasible shift).
    cones : int
        Clarabel solves (terminal ellipsoid, or a QP DAQP did not decide).
    unresolved : int
        Sequences whose solves gave no confirmed answer (skipped).
    """

    x0: np.ndarray
    inputs: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    terminal_piece: int
    cost: float
    success: bool
    shift_feasible: bool
    status: str
    sequences: int
    qps: int
    solve_time: float
    used_shift: bool = False
    shift_cost: float = np.nan
    cones: int = 0
    unresolved: int = 0


class CertifiedMPC:
    """Short-horizon MPC with a certified terminal set and cost, solved by enumeration.

    The problem and the proof that the closed loop inherits the certificate are in the
    module docstring (and ``docs/math.md``, ``docs/mpc_comparison.md``).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    result : synthesis result, TerminalPiece, or a sequence of them
        Certified controllers of ``pwa`` for the same ``Q``, ``R``: each gives one piece per
        cell (its ``V`` on the cell's planning polytope, its invariant level); and
        :class:`~pwaqr_drake.mpc.terminal.TerminalPiece` s (e.g. from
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

    Raises
    ------
    OptionError
        ``horizon``, ``max_sequences`` or ``margin`` out of range; a bad ``level``.
    MethodError
        An unknown ``first_step``.
    MethodError
        A result is not certified, a TerminalPiece's ``P`` is not positive semidefinite, or
        too many sequences.
    MismatchError
        A result certifies another system, or other ``Q``, ``R``.
    ShapeError
        A TerminalPiece of other dimensions.
    """

    def __init__(self, pwa: PiecewiseAffineSystem,
                 result: "PLSynthesisResult | PWASynthesisResult | TerminalPiece | list",
                 horizon: int, Q: ArrayLike, R: ArrayLike,
                 input_bounds: tuple | HPolyhedron | None = None,
                 level: str | float | None = "invariant",
                 local_terminal: LocalTerminal | None = None, max_sequences: int = 4096,
                 margin: float = 0.0, first_step: FirstStep | str = FirstStep.BOUNDED,
                 search: "SequenceSearch | str" = "enumerate") -> None:
        pwa = as_system(pwa)
        self.first_step = choice(FirstStep, first_step, "first_step")
        self.pwa, self.horizon = pwa, integer(horizon, "horizon", minimum=1)
        max_sequences = integer(max_sequences, "max_sequences", minimum=1)
        self.margin = real(margin, "margin", lower=0.0)
        self.Q, self.R = pwa.per_mode_costs(Q, R)
        items = ([result] if isinstance(result, TerminalPiece) or not isinstance(
            result, (list, tuple)) else list(result))
        results = [each for each in items if not isinstance(each, TerminalPiece)]
        for k, each in enumerate(results):
            check_result(each, pwa, self.Q, self.R, what=f"CertifiedMPC: result {k}")
        self.terminals = tuple(certified_terminal(pwa, r, input_bounds,
                                                  "invariant" if level is None else level)
                               for r in results)
        n, m, s = pwa.num_states, pwa.num_inputs, pwa.num_modes
        self.Fu, self.fu = input_rows(input_bounds, m)
        self.stage_cells = planning_cells(pwa, self.margin)
        self.local = local_terminal
        self.pieces = []
        for T in self.terminals:
            bound = T.level if level is not None and np.isfinite(T.level) else None
            self.pieces += [TerminalPiece(T.P[j], T.q[j], T.r[j], *self.stage_cells[j], bound,
                                          T.K[j], T.b[j], j, T.source) for j in range(s)]
        if local_terminal is not None:
            self.pieces.append(TerminalPiece(
                local_terminal.P, np.zeros(n), 0.0, local_terminal.region.A(),
                local_terminal.region.b(), None, local_terminal.K, np.zeros(m),
                local_terminal.mode, "lqr"))
        self.pieces += [checked_piece(pwa, each, f"CertifiedMPC: terminal piece {k}")
                        for k, each in enumerate(items) if isinstance(each, TerminalPiece)]
        if not self.pieces:
            raise MethodError("CertifiedMPC needs at least one certified result or terminal piece")
        self.search = choice(SequenceSearch, search, "search")
        self._condensed = {}
        self.groups = None
        self.prefixes = (PrefixBounds(self) if self.search is SequenceSearch.BRANCH_AND_BOUND
                         else None)
        if self.search is SequenceSearch.ENUMERATE:
            count = len(self.pieces)
            # s^(N-1) pieces, counted only up to the cap (a long horizon's count has more
            # digits than Python formats).
            for _ in range(self.horizon - 1):
                if count > max_sequences:
                    break
                count *= s
            if count > max_sequences:
                raise MethodError(f"certified MPC would enumerate {s}^{self.horizon - 1} x "
                                  f"{len(self.pieces)} mode sequences (> max_sequences="
                                  f"{max_sequences}); use a shorter horizon or "
                                  "search='branch-and-bound'")
            self.groups = {first: SequenceGroup(self.sequences(first), [
                self.condensed(q) for q in self.sequences(first)]) for first in range(s)}
        self._plan = None

    def sequences(self, first: int) -> list[tuple]:
        """Every sequence ``(s_0, .., s_{N-1}, piece)`` with ``s_0 = first`` (enumerated)."""
        first = integer(first, "first", minimum=0, maximum=self.pwa.num_modes - 1)
        return [(first,) + middle + (j,)
                for middle in itertools.product(range(self.pwa.num_modes), repeat=self.horizon - 1)
                for j in range(len(self.pieces))]

    def condensed(self, sequence: tuple) -> dict:
        """The condensed QP of ``sequence`` (:func:`~.condense.condense`, built once)."""
        if sequence not in self._condensed:
            self._condensed[sequence] = condense(self.pwa, self.Q, self.R, sequence,
                                                 self.stage_cells, self.pieces[sequence[-1]],
                                                 self.Fu, self.fu)
        return self._condensed[sequence]

    def feasible_set(self) -> MPCFeasibleSet:
        """The certified region of this MPC: its feasible set ``X_N``
        (:class:`~pwaqr_drake.mpc.feasible_set.MPCFeasibleSet`)."""
        return MPCFeasibleSet(self)

    def terminal_value(self, x: np.ndarray, piece: int) -> float:
        """The terminal cost of piece ``piece`` at ``x``."""
        return self.pieces[piece].value(x)

    def bound(self, x: np.ndarray) -> float:
        """``min_t V_t(x)`` over the certified functions whose ``Omega_c`` contains ``x`` (inf
        if none): the cost bound (14) that ``J_N(x)`` never exceeds."""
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

    def solve(self, x0: ArrayLike) -> CertifiedMPCSolution:
        """The exact optimum from ``x0`` by enumeration (no stored plan is used or changed).

        Raises
        ------
        ShapeError
            ``x0`` has the wrong shape.
        OutsideDomainError
            ``x0`` lies outside the domain.
        """
        return self._search(self._checked_state(x0), None)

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
        """
        if self._plan is None:
            return None
        x = self._checked_state(x)
        sequence, U = self._plan
        m = self.pwa.num_inputs
        *modes, j = sequence
        piece = self.pieces[j]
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
        for other in range(len(self.pieces)):
            shifted = tuple(modes[1:]) + (piece.mode, other)
            data = self.condensed(shifted)
            if not feasible(data, inputs, x, self.pieces[other]):
                continue
            cost = plan_cost(data, inputs, x)
            if cost < best_cost:
                best, best_cost = (shifted, inputs), cost
        return best

    def solve_receding(self, x: ArrayLike) -> CertifiedMPCSolution:
        """One receding-horizon step from the measured ``x``: the shift of the stored plan
        (:meth:`shift`) is the first candidate, and the returned plan costs at most it; the
        plan is stored for the next step (a failed step forgets it)."""
        x = self._checked_state(x)
        solution = self._search(x, self.shift(x))
        self._plan = ((tuple(solution.modes) + (solution.terminal_piece,)),
                      solution.inputs.reshape(-1)) if solution.success else None
        return solution

    def _search(self, x0, shift):
        """The sequences from ``x0`` (enumerated in the order of their bounds, or by the
        branch and bound of :mod:`.sequence_search`), starting from the incumbent ``shift``
        (or none)."""
        pwa, N = self.pwa, self.horizon
        n, m = pwa.num_states, pwa.num_inputs
        start = time.perf_counter()
        shift_cost = np.nan if shift is None else plan_cost(self.condensed(shift[0]), shift[1],
                                                            x0)
        decisions = SequenceDecisions(x0, self.pieces, self.first_step is FirstStep.BOUNDED,
                                      self._cone_step, shift, shift_cost)
        if self.search is SequenceSearch.BRANCH_AND_BOUND:
            visited = branch_and_bound(self.prefixes, x0, decisions)
        else:
            group = self.groups[pwa.mode_of(x0)]
            g_all = group.F @ x0 + group.f
            free = -np.einsum("sij,sj->si", group.Hinv, g_all)
            bounds = (np.einsum("ij,sij->s", np.outer(x0, x0), group.Y) + 2.0 * group.y @ x0
                      + group.w + np.einsum("si,si->s", g_all, free))
            rhs_all = group.b + group.E @ x0
            inside = np.all(np.einsum("sij,sj->si", group.A, free) <= rhs_all
                            + FEASIBILITY_TOLERANCE * (1.0 + np.abs(rhs_all)), axis=1)
            for index in np.argsort(bounds):
                if bounds[index] >= decisions.best_cost:
                    break
                sequence, data = group.sequences[index], group.raw[index]
                rhs = rhs_all[index][:len(data["b"])]
                if inside[index] and feasible(data, free[index], x0, self.pieces[sequence[-1]]):
                    decisions.offer(sequence, free[index], bounds[index])
                else:
                    decisions.visit(sequence, data, g_all[index], rhs, bounds[index])
            decisions.settle()
            visited = len(group.sequences)
        record = dict(sequences=visited, qps=decisions.qps, solve_time=time.perf_counter() - start,
                      shift_cost=shift_cost, cones=decisions.cones,
                      unresolved=decisions.unresolved)
        if decisions.best_plan is None:
            # "infeasible" only when every sequence was; an unresolved one is not a verdict.
            return CertifiedMPCSolution(
                x0=x0, inputs=np.full((N, m), np.nan), states=np.full((N + 1, n), np.nan),
                modes=np.full(N, -1), terminal_piece=-1, cost=np.nan, success=False,
                shift_feasible=False,
                status="unresolved" if decisions.unresolved else "infeasible", **record)
        sequence, U = decisions.best_plan
        inputs = U.reshape(N, m)
        states = [x0]
        cost = 0.0
        for k, i in enumerate(sequence[:-1]):
            cost += states[k] @ self.Q[i] @ states[k] + inputs[k] @ self.R[i] @ inputs[k]
            states.append(pwa.A[i] @ states[k] + pwa.B[i] @ inputs[k] + pwa.c[i])
        cost += self.terminal_value(states[-1], sequence[-1])
        return CertifiedMPCSolution(
            x0=x0, inputs=inputs, states=np.array(states), modes=np.array(sequence[:-1]),
            terminal_piece=int(sequence[-1]), cost=float(cost), success=True,
            shift_feasible=self._shift_feasible(states[-1], sequence[-1]),
            status="suboptimal" if decisions.unresolved else "optimal",
            used_shift=decisions.used_shift, **record)

    def _cone_step(self, sequence, data, g, rhs, x0, piece, best_plan):
        """The sequence with the level as a cone (Clarabel): ``(U or None, unresolved)``; a
        sequence is dropped only when its infeasibility is certified."""
        status, U = solve_cone(data, g, rhs, x0, piece)
        if status == OPTIMAL:
            return U, False
        # No plan yet (the first step of a run): the certified region's own phase-1 program
        # may still give a feasible plan, which is admissible (the sequence's optimum stays
        # unresolved: the step is "suboptimal").
        U = (self._phase_one_plan(sequence, x0, data, piece)
             if status == UNRESOLVED and best_plan is None else None)
        return U, status != INFEASIBLE

    def _phase_one_plan(self, sequence, x0, data, piece):
        """The inputs of the phase-1 plan of ``sequence`` at ``x0``
        (:class:`~pwaqr_drake.mpc.sequence_program.SequenceProgram`, the program that decides
        the certified region), or None. The plan sits as deep inside the rows and the level
        as the sequence allows, so it passes the online acceptance check (:func:`.qp.feasible`)
        where the cost-optimal plan, on the boundary, left Clarabel unresolved; it is
        feasible, not optimal, which is all the decrease argument asks of a first plan."""
        program = SequenceProgram(self, sequence)
        if program.empty:
            return None
        status, v, _, _ = program.solve(x0, np.zeros((len(x0), 0)), None, None, 0.0,
                                        elastic=True)
        if status not in ANSWERED:
            return None
        U = np.concatenate([v[program.u(k)] for k in range(self.horizon)])
        return U if feasible(data, U, x0, piece) else None

    def _shift_feasible(self, x_N, index):
        """Whether the terminal law of piece ``index`` maps ``x_N`` into the piece's polytope
        (and, for a results' piece, the domain) with its input in ``U``."""
        piece = self.pieces[index]
        u = piece.K @ x_N + piece.b
        successor = self.pwa.A[piece.mode] @ x_N + self.pwa.B[piece.mode] @ u + \
            self.pwa.c[piece.mode]
        if index < len(self.terminals) * self.pwa.num_modes:
            # A results' piece: its successor may lie in another cell's piece of the same V.
            region = (self.pwa.domain.A(), self.pwa.domain.b())
        else:
            region = (piece.H, piece.h)
        return (contains(*region, successor, FEASIBILITY_TOLERANCE)
                and contains(self.Fu, self.fu, u, FEASIBILITY_TOLERANCE))

    def control(self, x: ArrayLike) -> np.ndarray:
        """The receding-horizon control ``u_0`` at ``x`` (:meth:`solve_receding`).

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
