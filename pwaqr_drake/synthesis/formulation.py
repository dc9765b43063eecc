"""The SDP of one pass of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl`, and its solve.

:class:`Formulation` poses the LMIs (17)/(19)/(20) (or (10)/(11) for ``"stabilize"``) of a
method in recentred variables, one block per pair and group (:class:`BlockKind` says which
form), with the objective of the method (:class:`~pwaqr_drake.synthesis.methods.Objective`);
:class:`Passes` builds and solves one pass after the other and keeps a
:class:`~pwaqr_drake.sdp.solvers.PassRecord` of each.
"""

from __future__ import annotations

import enum
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import (MathematicalProgram, MathematicalProgramResult, SolutionResult,
                             SolverOptions)

from ..analysis.constraints import RegionConstraints
from ..model.pwa import PiecewiseAffineSystem
from ..sdp.conic import ConicResult
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable
from ..sdp.solvers import PassRecord, SolveReport, solver_status
from .constraint_lmis import add_constraint_lmis
from .methods import Method, Objective
from .successor import SuccessorBounds, checked_dual

__all__ = ["INFEASIBLE", "SPLIT_FROM", "BlockKind", "Formulation", "Passes", "ProgressPrinter",
           "SolvedPass", "cost_factor", "is_positive_definite", "lyapunov_and_gains"]

#: The cost rows of a mode move to its own block ``Z_i`` (:class:`Formulation`) where at least
#: this many pairs leave it; with one pair there is nothing to share and the paper's block is
#: kept (it is also solved a little more accurately: Conjecture 1's gains within 1e-8 rather
#: than 3e-8).
SPLIT_FROM = 2


class BlockKind(enum.Enum):
    """The form of a pair block of :class:`Formulation`."""

    #: (17)/(19) (or (11) for ``"stabilize"``): the decrease of pair ``(i, j)``.
    PAIR = "pair"
    #: (20) (or (10)): the decrease of pair ``(i, j)`` on one slab of an ``I1`` cell, with its
    #: S-procedure multiplier ``beta``.
    SLAB = "slab"


def cost_factor(Q: np.ndarray) -> np.ndarray:
    """``C`` with ``C' C = Q`` and ``rank(Q)`` rows (an eigen-factor of a PSD matrix).

    Parameters
    ----------
    Q : ndarray
    """
    eigenvalues, vectors = np.linalg.eigh(Q)
    keep = eigenvalues > 1e-12 * max(1.0, float(np.max(np.abs(eigenvalues))))
    return (vectors[:, keep] * np.sqrt(eigenvalues[keep])).T



class Formulation:
    """One pass of a method in recentred variables ``W_i = T_i W'_i T_i'``, ``Y_i = Y'_i T_i'``.

    Recentring is a congruence of every block by ``diag(T_i^{-1}, T_j^{-1}, 1, I, I)``, so
    each block keeps the paper's form with the data ``T_j^{-1} A_i T_i``, ``T_j^{-1} B_i``,
    ``T_j^{-1} c_i``, ``F T_i`` and ``C_i T_i``. ``W_i`` and ``Y_i`` are block diagonal in the
    :func:`~pwaqr_drake.synthesis.coordinates.decoupled_groups` (so is every ``T_i``), and
    every block of the paper is imposed as one LMI per group.

    The cost rows of (17)/(19)/(20), ``C_i W_i`` and ``R_i^{1/2} Y_i``, depend on the mode
    ``i`` only, yet the paper repeats them in the block of every pair ``(i, j)``. By a Schur
    complement on their identity blocks a pair block says
    ``[W_i - N_i' N_i, M_ij'; M_ij, W_j] >= 0`` (plus the slab row of (20)) with
    ``N_i = [C_i W_i; R_i^{1/2} Y_i]``; we impose it as
    ``[W_i - Z_i, M_ij'; M_ij, W_j] >= 0`` with one new symmetric ``Z_i`` per mode and
    ``[Z_i, N_i'; N_i, I] >= 0`` (``gamma I`` for SDP4). This is exact: given a feasible
    point of the paper's LMIs, ``Z_i = N_i' N_i`` is feasible, and conversely
    ``Z_i >= N_i' N_i`` makes each paper block the sum of the new pair block and
    ``diag(Z_i - N_i' N_i, 0) >= 0``. The pair blocks shrink from ``2n + rank(Q_i) + m`` to
    ``2n`` rows, and an interior-point iteration, whose cost grows with the sixth power of
    the block size in Clarabel, gets several times cheaper.

    The pairs leaving the modes in ``shared`` get no block of their own: their mode's
    successor bound (:class:`~pwaqr_drake.synthesis.successor.SuccessorBounds`, exact) holds
    the cost rows, and no ``Z_i`` is made for it.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : Sequence[ndarray]
    method : Method
    x0 : ndarray
    transitions : Sequence[tuple[int, int]]
    slabs : dict
    T : Sequence[ndarray]
    groups : list
    constraints : RegionConstraints
    level : float
    models : Sequence[PiecewiseAffineSystem], optional
        The vertex systems of a robust synthesis; the system itself when empty.
    shared : frozenset of int, optional
        The modes whose pairs share a successor bound (a ``SharedModes``: maybe via a hub).
    """

    def __init__(self, pwa: PiecewiseAffineSystem, Q: Sequence[np.ndarray],
                 R: Sequence[np.ndarray], method: Method, x0: np.ndarray | None,
                 transitions: Sequence[tuple[int, int]], slabs: dict, T: Sequence[np.ndarray],
                 groups: list, constraints: RegionConstraints, level: float,
                 models: Sequence[PiecewiseAffineSystem] = (),
                 shared: frozenset = frozenset()) -> None:
        self.pwa, self.method, self.T, self.groups = pwa, method, T, groups
        # The systems whose pair blocks are imposed: the vertex models of a robust synthesis
        # (pwaqr_drake.synthesis.robust), else the system itself.
        self.models = tuple(models) or (pwa,)
        self.slab_modes, self.shared = set(slabs), shared
        self.T_inv = [np.linalg.inv(t) for t in T]
        self.prog = MathematicalProgram()
        self.beta, self.blocks = {}, {}
        self._add_variables()
        self.costs = self._cost_factors(Q, R) if method.certifies_cost else {}
        self._add_cost_blocks(transitions)
        for i, j in transitions:
            if i not in shared:
                self._add_pair(i, j, slabs)
        self.successors = SuccessorBounds(self, [(i, j) for i, j in transitions if i in shared])
        if method.needs_x0:
            self._add_start_block(x0)
        elif method.objective is Objective.TRACE:
            self._add_trace_objective()
        elif method.objective is Objective.MARGIN:
            self._add_margin_objective()
        if constraints.active:
            for model in self.models:
                add_constraint_lmis(self.prog, model, constraints, self.W, self.Y, T, groups,
                                    level)

    def _add_variables(self) -> None:
        """``W_i``, ``Y_i`` per mode and group; ``gamma`` or the margin ``t`` by the method."""
        prog, s = self.prog, self.pwa.num_modes
        self.W = [[MatrixVariable(prog, len(x), len(x), symmetric=True, name=f"W{i}_{g}")
                   for g, (x, _) in enumerate(self.groups)] for i in range(s)]
        self.Y = [[MatrixVariable(prog, len(u), len(x), name=f"Y{i}_{g}")
                   for g, (x, u) in enumerate(self.groups)] for i in range(s)]
        self.gamma = MatrixVariable(prog, 1, 1, name="gamma") if self.method.needs_x0 else None
        self.margin = (MatrixVariable(prog, 1, 1, name="t")
                       if self.method.objective is Objective.MARGIN else None)

    def _cost_factors(self, Q, R) -> dict:
        """``{mode: [(C_i T_i, R_i^{1/2}), ...]}`` per group: the recentred cost rows."""
        return {i: [(cost_factor(Q[i][np.ix_(x, x)]) @ self.T[i][np.ix_(x, x)],
                     np.linalg.cholesky(R[i][np.ix_(u, u)]).T) for x, u in self.groups]
                for i in range(self.pwa.num_modes)}

    def _add_cost_blocks(self, transitions) -> None:
        """``[Z_i, N_i'; N_i, I] >= 0`` for the modes that at least :data:`SPLIT_FROM` pairs
        leave (class docstring)."""
        leaving = [sum(1 for a, _ in transitions if a == i) for i in range(self.pwa.num_modes)]
        self.Z = {}
        for i in self.costs:
            if leaving[i] < SPLIT_FROM or i in self.shared:
                continue
            self.Z[i] = [MatrixVariable(self.prog, len(x), len(x), symmetric=True,
                                        name=f"Z{i}_{g}") for g, (x, _) in enumerate(self.groups)]
            for g, (C, R_half) in enumerate(self.costs[i]):
                block = AffineBlockMatrix([C.shape[1], C.shape[0], R_half.shape[0]])
                block.add(0, 0, self.Z[i][g])
                self.add_cost_rows(block, 1, i, g, C, R_half)
                block.bind(self.prog)

    def _add_pair(self, i, j, slabs) -> None:
        """The blocks of pair ``(i, j)`` per group and model: one per slab where the group
        meets the slabs of an ``I1`` cell ((20)), else one ((17)/(19)). The models share
        each slab's multiplier ``beta`` (``docs/math.md``, "Robust certificates"); the key
        of a block of model ``v > 0`` ends in ``v``."""
        T, T_inv = self.T, self.T_inv
        for v, model in enumerate(self.models):
            A = T_inv[j] @ model.A[i] @ T[i]
            B = T_inv[j] @ model.B[i]
            c = T_inv[j] @ model.c[i]
            tail = (v,) if v else ()
            for g, (x, u) in enumerate(self.groups):
                args = (i, j, g, A[np.ix_(x, x)], B[np.ix_(x, u)])
                if i in slabs and np.any(slabs[i][0].F[x]):
                    for p, slab in enumerate(slabs[i]):
                        beta = self.beta.get((i, j, p))
                        if beta is None:
                            beta = MatrixVariable(self.prog, 1, 1, name=f"beta{i}_{j}_{p}")
                            self.beta[(i, j, p)] = beta
                        self._add_block((i, j, p, g) + tail, BlockKind.SLAB, *args,
                                        slab=((slab.F @ T[i])[x], slab.f, c[x], beta))
                else:
                    self._add_block((i, j, g) + tail, BlockKind.PAIR, *args)

    def _add_start_block(self, x0) -> None:
        """``[gamma, x0'; x0, W_{i(0)}] >= 0`` ((18); ``[1, x0'; ...]`` for SDP4, (22)), on
        the group of ``x0``, and the objective ``min gamma``."""
        i0 = self.pwa.mode_of(x0)
        groups = self.groups
        g0 = next(g for g, (x, _) in enumerate(groups) if np.any(x0[x]) or len(groups) == 1)
        x = groups[g0][0]
        start = AffineBlockMatrix([1, len(x)])
        if self.method.objective is Objective.BOUND:
            start.add_scaled(0, 0, self.gamma, np.ones((1, 1)))
        else:
            start.add_constant(0, 0, np.ones((1, 1)))
        start.add_constant(1, 0, (self.T_inv[i0] @ x0)[x][:, None])
        start.add(1, 1, self.W[i0][g0])
        start.bind(self.prog)
        self.prog.AddLinearCost(self.gamma.coefficients(np.ones((1, 1))), 0.0,
                                self.gamma.variables)

    def _add_trace_objective(self) -> None:
        """``max sum_i trace W_i`` (23), in the recentred variables."""
        for i in range(self.pwa.num_modes):
            weight = self.T[i].T @ self.T[i]
            for (x, _), W in zip(self.groups, self.W[i]):
                self.prog.AddLinearCost(-W.coefficients(weight[np.ix_(x, x)]), 0.0, W.variables)

    def _add_margin_objective(self) -> None:
        """``max t`` under the normalization ``W_i <= I`` (``"stabilize"``)."""
        for i in range(self.pwa.num_modes):
            bound_matrix = self.T_inv[i] @ self.T_inv[i].T
            for (x, _), W in zip(self.groups, self.W[i]):
                bound = AffineBlockMatrix([len(x)])
                bound.add_constant(0, 0, bound_matrix[np.ix_(x, x)])
                bound.add(0, 0, W, left=-np.eye(len(x)))
                bound.bind(self.prog)
        self.prog.AddLinearCost(-np.ones(1), 0.0, self.margin.variables)

    def add_cost_rows(self, block, first, i, g, C, R_half) -> None:
        """Rows ``C_i W_i`` and ``R_i^{1/2} Y_i`` with their identity (``gamma I`` for SDP4)
        diagonal blocks at block rows ``first``, ``first + 1`` of ``block``.

        Parameters
        ----------
        block : AffineBlockMatrix
        first, i, g : int
            The block row, the mode and the group.
        C, R_half : ndarray
        """
        block.add(first, 0, self.W[i][g], left=C)
        block.add(first + 1, 0, self.Y[i][g], left=R_half)
        for k, size in ((first, C.shape[0]), (first + 1, R_half.shape[0])):
            if self.method.gamma_scaling:
                block.add_scaled(k, k, self.gamma, np.eye(size))
            else:
                block.add_constant(k, k, np.eye(size))

    def _add_block(self, key, kind, i, j, g, A, B, slab=None) -> None:
        """The pair block of (17)/(19) (``slab`` None) or (20), with its cost rows moved to
        ``Z_i`` where that mode has one (class docstring), or (11)/(10) for
        ``"stabilize"``, for the states and inputs of group ``g``."""
        n, m = B.shape
        W_i, W_j, Y_i = self.W[i][g], self.W[j][g], self.Y[i][g]
        sizes = [n, n] + ([1] if slab is not None else [])
        inline = i in self.costs and i not in self.Z
        if inline:
            C, R_half = self.costs[i][g]
            sizes += [C.shape[0], m]
        block = AffineBlockMatrix(sizes)
        block.add(0, 0, W_i)
        block.add(1, 0, W_i, left=A)
        block.add(1, 0, Y_i, left=B)
        block.add(1, 1, W_j)
        if slab is not None:
            F, f, c, beta = slab
            block.add_scaled(1, 1, beta, np.outer(c, c))
            block.add(2, 0, W_i, left=F[None, :])
            block.add_scaled(2, 1, beta, f * c[None, :])
            block.add_scaled(2, 2, beta, np.array([[f * f - 1.0]]))
        if inline:
            self.add_cost_rows(block, len(sizes) - 2, i, g, C, R_half)
        elif i in self.Z:
            block.add(0, 0, self.Z[i][g], left=-np.eye(n))
        else:
            for k, size in enumerate(sizes):
                block.add_scaled(k, k, self.margin, -np.eye(size))
        self.blocks[key] = (kind, block, block.bind(self.prog))

    def _assemble(self, result, variables, shape):
        """The full per-mode matrices from the group blocks of ``variables``."""
        full = []
        for blocks in variables:
            value = np.zeros(shape)
            for (x, u), block in zip(self.groups, blocks):
                rows = x if shape[0] == shape[1] else u
                value[np.ix_(rows, x)] = block.value(result)
            full.append(value)
        return full

    def values(self, result: MathematicalProgramResult | ConicResult) -> tuple:
        """Original-coordinate ``W``, ``Y``, recentred ``W'``, ``gamma`` and ``beta``.

        Parameters
        ----------
        result : MathematicalProgramResult or ConicResult
        """
        n, m = self.pwa.num_states, self.pwa.num_inputs
        Wp = self._assemble(result, self.W, (n, n))
        W = [t @ w @ t.T for t, w in zip(self.T, Wp)]
        Y = [y @ t.T for t, y in zip(self.T, self._assemble(result, self.Y, (m, n)))]
        gamma = float(self.gamma.value(result)[0, 0]) if self.gamma is not None else None
        beta = {key: float(v.value(result)[0, 0]) for key, v in self.beta.items()}
        return W, Y, Wp, gamma, beta

    def gain_weights(self, result: MathematicalProgramResult | ConicResult,
                     Wp: Sequence[np.ndarray]) -> dict | None:
        """P-space complementarity weights ``Omega_ij = W_i Z11_ij W_i`` of the (17)/(19)
        blocks, from the solver's duals; None when the solver gives no usable dual.

        Parameters
        ----------
        result : MathematicalProgramResult or ConicResult
        Wp : Sequence[ndarray]
        """
        duals = {}
        n = self.pwa.num_states
        for key, (kind, block, binding) in self.blocks.items():
            if kind is BlockKind.SLAB:
                continue
            dual = checked_dual(result, block, binding)
            if dual is None:
                return None
            x = self.groups[key[2]][0]
            full = duals.setdefault(key[:2], np.zeros((n, n)))
            full[np.ix_(x, x)] = dual[:len(x), :len(x)]
        shared = self.successors.pair_duals(result)
        if shared is None:
            return None
        for (i, j, g), corner in shared.items():
            x = self.groups[g][0]
            duals.setdefault((i, j), np.zeros((n, n)))[np.ix_(x, x)] = corner
        weights = {}
        for (i, j), dual in duals.items():
            # Pairs of slab modes have (20) blocks, which the refinement does not use.
            if i in self.slab_modes:
                continue
            embed = self.T[i] @ Wp[i]
            weights[(i, j)] = embed @ dual @ embed.T
        return weights


def is_positive_definite(W: np.ndarray) -> bool:
    """``W > 0`` with a condition number a double can invert (below 1e12).

    Parameters
    ----------
    W : ndarray
    """
    eigenvalues = np.linalg.eigvalsh(0.5 * (W + W.T))
    return bool(eigenvalues[-1] > 0 and eigenvalues[0] > 1e-12 * eigenvalues[-1])


def lyapunov_and_gains(scale: float, W: Sequence[np.ndarray], Y: Sequence[np.ndarray],
                       Wp: Sequence[np.ndarray], T: Sequence[np.ndarray]) -> tuple[list, list]:
    """``P_i = scale W_i^{-1}`` (from the recentred ``W'_i``, better conditioned) and
    ``K_i = Y_i W_i^{-1}``.

    Parameters
    ----------
    scale : float
    W, Y, Wp, T : Sequence[ndarray]
    """
    P, K = [], []
    for w, y, wp, t in zip(W, Y, Wp, T):
        t_inv = np.linalg.inv(t)
        p = t_inv.T @ np.linalg.solve(wp, t_inv)
        P.append(0.5 * (p + p.T) * scale)
        K.append(np.linalg.solve(w, y.T).T)
    return P, K


class ProgressPrinter:
    """Prints ``label: iteration k, t s`` to stderr, in place, once a pass runs longer than
    ``after`` seconds (at once when ``after`` is 0).

    Parameters
    ----------
    after : float
    """

    def __init__(self, after: float) -> None:
        self.after = after
        self.label = ""
        self.shown = False

    def __call__(self, iteration: int, seconds: float) -> None:
        """Print the iteration once the pass has run ``after`` seconds.

        Parameters
        ----------
        iteration : int
        seconds : float
            Since the pass started.
        """
        if seconds >= self.after:
            self.shown = True
            print(f"\r  {self.label}: iteration {iteration}, {seconds:.1f} s", end="",
                  file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.shown:
            print(file=sys.stderr, flush=True)
        self.shown = False


#: The statuses whose pass found the problem infeasible (primal or dual).
INFEASIBLE = frozenset({SolutionResult.kInfeasibleConstraints,
                        SolutionResult.kInfeasibleOrUnbounded, SolutionResult.kDualInfeasible})


@dataclass(frozen=True, eq=False)
class SolvedPass:
    """One pass: its formulation, the solver's result, the report so far and the values."""

    formulation: Formulation
    result: MathematicalProgramResult | ConicResult
    report: SolveReport
    W: list
    Y: list
    Wp: list
    gamma: float | None
    beta: dict
    margin: float | None

    @property
    def infeasible(self) -> bool:
        """The solver reported the pass infeasible (:data:`INFEASIBLE`)."""
        return self.result.get_solution_result() in INFEASIBLE


class Passes:
    """Builds and solves the passes of one synthesis and keeps a :class:`PassRecord` of each.

    ``problem`` poses a pass: it has ``method`` and ``formulation(T, constraints)`` (the
    problem of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl`).

    Parameters
    ----------
    problem : object
    solver_name : str
    solver : object
    options : SolverOptions
    printer : ProgressPrinter
    """

    def __init__(self, problem: object, solver_name: str, solver: object,
                 options: SolverOptions, printer: ProgressPrinter | None) -> None:
        self.problem, self.solver_name, self.solver = problem, solver_name, solver
        self.options, self.printer = options, printer
        self.records = []

    def solve(self, kind: str, T: list, scale: float = 1.0,
              constraints: RegionConstraints | None = None) -> SolvedPass:
        """Build and solve the pass ``kind`` in the coordinates ``T`` (with the cell
        multipliers of ``constraints`` when given).

        Parameters
        ----------
        kind : str
        T : list
        scale : float, default 1.0
        constraints : RegionConstraints, optional
        """
        start = time.perf_counter()
        formulation = self.problem.formulation(T, constraints)
        build = time.perf_counter() - start
        if self.printer is not None:
            self.printer.label = f"{self.problem.method.name} {kind} pass"
        start = time.perf_counter()
        result = self.solver.Solve(formulation.prog, None, self.options)
        seconds = time.perf_counter() - start
        if self.printer is not None:
            self.printer.done()
        details = result.get_solver_details()
        self.records.append(PassRecord(
            kind=kind, scale=scale, solution_result=result.get_solution_result().name,
            status=solver_status(result), iterations=getattr(details, "iterations", None),
            build_time=build, solve_time=seconds))
        report = SolveReport(solver=self.solver_name,
                             solution_result=self.records[-1].solution_result,
                             status=self.records[-1].status,
                             build_time=sum(p.build_time for p in self.records),
                             solve_time=sum(p.solve_time for p in self.records),
                             passes=tuple(self.records))
        if not report.solved:
            return SolvedPass(formulation, result, report, [], [], [], None, {}, None)
        W, Y, Wp, gamma, beta = formulation.values(result)
        margin = (float(formulation.margin.value(result)[0, 0])
                  if formulation.margin is not None else None)
        return SolvedPass(formulation, result, report, W, Y, Wp, gamma, beta, margin)
