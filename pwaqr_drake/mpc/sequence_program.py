"""The convex program of one mode sequence of a certified MPC, for the questions of
:mod:`pwaqr_drake.mpc.feasible_set`: the sparse form of the sequence's rows
(:meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows`).

For ``sigma = (s_0, .., s_{N-1}, j)`` the variables are ``v = (x_0 .. x_N, u_0 .. u_{N-1})``,
with ``x_0 = origin + D tau`` for a few free coordinates ``tau`` (none to test one state, the
ray parameter ``t``, or a plane for a slice): the dynamics of the modes as equalities, the
planned rows (planning cells of ``x_1 .. x_{N-1}``, the input polytope, the terminal piece's
polytope) normalized to unit length, the plant's cell of ``s_0`` on ``x_0`` and the terminal
sublevel set as one second-order cone. Clarabel (the PyPI package, called directly) solves
it; a solution is only a candidate until :meth:`SequenceProgram.room` of its re-simulated
plan confirms it.
"""

import functools

import clarabel
import numpy as np
import scipy.sparse as sp

from ..model.cells import normalized_rows
from ..model.polyhedra import state_norm
from ..model.quadratic import PiecewiseQuadratic
from ..sdp.conic import clarabel_settings
from .problem import SequenceRows

__all__ = ["ANSWERED", "SequenceProgram"]

#: Clarabel's gap and feasibility tolerances (the answers are re-checked anyway).
SOLVER_TOLERANCE = 1e-9


@functools.cache
def _solver_settings():
    """Clarabel's settings, built (and checked) once: the solver copies them."""
    return clarabel_settings({"verbose": False, "tol_gap_abs": SOLVER_TOLERANCE,
                              "tol_gap_rel": SOLVER_TOLERANCE, "tol_feas": SOLVER_TOLERANCE})


#: Statuses whose solution is worth re-checking; "AlmostSolved" solutions count only when the
#: re-simulated plan passes the check (it is then a proof of feasibility on its own).
ANSWERED = (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)


class SequenceProgram:
    """The rows of one sequence's program in ``v = (x_0 .. x_N, u_0 .. u_{N-1})``: dynamics
    (equalities), planned rows ``G v <= g`` (unit rows), the rows ``H0 x_0 <= h0`` of the
    plant's cell, and the terminal sublevel set as ``V(x_N) / c <= 1`` (``C``, ``q``, ``r``
    scaled by the level), or None.

    Parameters
    ----------
    rows : SequenceRows
        The sequence's rows (:meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows`).
    """

    def __init__(self, rows: SequenceRows) -> None:
        N, n, m = rows.horizon, rows.num_states, rows.num_inputs
        self.sequence, self.n, self.m, self.N = rows.sequence, n, m, N
        self.size = n * (N + 1) + m * N
        self.dynamics = list(rows.dynamics)
        x, u = self.x, self.u
        self.Aeq = np.zeros((n * N, self.size))
        self.beq = np.concatenate([c for _, _, c in self.dynamics])
        blocks, bounds = [], []

        def add(H, h, where, G=None, other=None):
            block = np.zeros((len(h), self.size))
            block[:, where] = H
            if G is not None:
                block[:, other] = G
            blocks.append(block)
            bounds.append(h)

        for k, (A, B, _) in enumerate(self.dynamics):
            step = slice(k * n, (k + 1) * n)
            self.Aeq[step, x(k + 1)] = np.eye(n)
            self.Aeq[step, x(k)] = -A
            self.Aeq[step, u(k)] = -B
            if k > 0:
                add(*rows.stages[k - 1], x(k))
            add(*rows.inputs, u(k))
            if rows.couplings:
                Hx, Hu, hk = rows.couplings[k]
                add(Hx, hk, x(k), Hu, u(k))
        piece = rows.piece
        add(*rows.terminal, x(N))
        unit = normalized_rows(np.vstack(blocks), np.concatenate(bounds))
        self.empty = unit is None
        self.G, self.g = unit if unit is not None else (np.zeros((0, self.size)), np.zeros(0))
        unit = normalized_rows(*rows.start)
        self.empty = self.empty or unit is None
        self.H0, self.h0 = unit if unit is not None else (np.zeros((0, n)), np.zeros(0))
        self.cone = None
        if piece.level is not None:
            # V / c <= 1 keeps the cone's data of order 1 whatever the size of V.
            level = float(piece.level)
            scale = level if level > 0 else 1.0
            P = piece.P / scale
            w, vectors = np.linalg.eigh(P)
            C = (vectors * np.sqrt(np.clip(w, 0.0, None))).T
            self.cone = (C, piece.q / scale, piece.r / scale, level / scale)
            # V / c, evaluated from P / c itself (not the cone's factor).
            self.scaled = PiecewiseQuadratic((P,), (self.cone[1],), (self.cone[2],))

    def x(self, k):
        """The columns of ``x_k`` in ``v``.

        Parameters
        ----------
        k : int
            The step, ``0 <= k <= N``.
        """
        return slice(k * self.n, (k + 1) * self.n)

    def u(self, k):
        """The columns of ``u_k`` in ``v``.

        Parameters
        ----------
        k : int
            The step, ``0 <= k < N``.
        """
        start = self.n * (self.N + 1) + k * self.m
        return slice(start, start + self.m)

    def value(self, x_N):
        """``V(x_N) / c`` (from ``V`` itself, not the cone's factor) and the scaled level.

        Parameters
        ----------
        x_N : (n,) ndarray
        """
        return self.scaled.value(x_N), self.cone[3]

    def simulate(self, x0, v):
        """The plan of ``v``'s inputs re-simulated from ``x0`` with the modes' dynamics (the
        plan's own states are not trusted), in the layout of ``v``.

        Parameters
        ----------
        x0 : (n,) ndarray
        v : ndarray
            A plan in the program's layout (its inputs are read).
        """
        plan = v.copy()
        plan[self.x(0)] = x0
        for k, (A, B, c) in enumerate(self.dynamics):
            plan[self.x(k + 1)] = A @ plan[self.x(k)] + B @ plan[self.u(k)] + c
        return plan

    def room(self, plan):
        """The least relative room ``(g - G v) / (|g| + |x_0|)`` of the planned rows (unit
        rows: the membership rule's unit, scale-free), and ``level - V(x_N)/c`` (inf without
        a level), on a re-simulated plan.

        Parameters
        ----------
        plan : ndarray
            A re-simulated plan in the layout of ``v``.
        """
        size = float(state_norm(plan[self.x(0)]))
        if size == 0.0:
            # From x_0 = 0 the rounding's scale is the plan's own (its largest entry).
            size = float(np.max(np.abs(plan), initial=0.0))
        scale = np.abs(self.g) + size
        excess = self.g - self.G @ plan
        with np.errstate(divide="ignore", invalid="ignore"):
            relative = np.where(scale > 0, excess / scale, np.where(excess >= 0, np.inf, -np.inf))
        rows = np.min(relative, initial=np.inf)
        if self.cone is None:
            return rows, np.inf
        value, level = self.value(plan[self.x(self.N)])
        return rows, level - value

    def solve(self, origin, D, lower, cost, slack, elastic):
        """Clarabel on ``x_0 = origin + D tau`` (``tau`` of size ``p = D.shape[1]``,
        ``tau >= lower`` entrywise when ``lower`` is not None) with the plant's cell rows on
        ``x_0`` when ``p > 0``, the planned rows tightened by ``slack`` relative (:meth:`room`)
        and the level by
        ``10 slack``; ``elastic`` adds a variable ``e >= -1`` that relaxes every planned row
        by ``e`` and the level by ``e`` (the phase-1 program, minimized). ``cost`` is the
        linear cost on ``tau`` (ignored with ``elastic``). Returns ``(status, v, tau, e)``.

        Parameters
        ----------
        origin : (n,) ndarray
        D : (n, p) ndarray
        lower : (p,) ndarray or None
        cost : (p,) ndarray or None
        slack : float
        elastic : bool
        """
        n, size = self.n, self.size
        p = D.shape[1]
        total = size + p + (1 if elastic else 0)
        e = size + p  # column of the elastic variable
        blocks, rhs, cones = [], [], []
        # x_0 - D tau = origin, then the dynamics.
        first = np.zeros((n, total))
        first[:, self.x(0)] = np.eye(n)
        first[:, size:size + p] = -D
        blocks += [first, np.hstack([self.Aeq, np.zeros((len(self.beq), total - size))])]
        rhs += [origin, self.beq]
        cones.append(clarabel.ZeroConeT(n + len(self.beq)))
        inequalities = [np.hstack([self.G, np.zeros((len(self.g), total - size))])]
        # Relative room (room()): slack (|g| + |x_0|), with |x_0| <= |origin| + |D| tau for
        # tau >= 0 (the rays), linear in tau.
        bounds = [self.g - slack * (np.abs(self.g) + float(np.linalg.norm(origin)))]
        if slack and lower is not None:
            inequalities[0][:, size:size + p] = slack * np.linalg.norm(D, axis=0)[None, :]
        if elastic:
            inequalities[0][:, e] = -1.0
            floor = np.zeros((1, total))
            floor[0, e] = -1.0
            inequalities.append(floor)
            bounds.append(np.ones(1))
        if p:
            rows = np.zeros((len(self.h0), total))
            rows[:, self.x(0)] = self.H0
            inequalities.append(rows)
            bounds.append(self.h0)
        if lower is not None:
            rows = np.zeros((p, total))
            rows[:, size:size + p] = -np.eye(p)
            inequalities.append(rows)
            bounds.append(-np.asarray(lower, dtype=float))
        count = sum(len(b) for b in bounds)
        blocks += inequalities
        rhs += bounds
        cones.append(clarabel.NonnegativeConeT(count))
        if self.cone is not None:
            # V/c <= level: (level - r - 2 q'x_N) * 1 >= |C x_N|^2, as the SOC
            # |(2 C x_N, a - 1)| <= a + 1 with a = level (1 - 10 slack) [+ e] - r - 2 q'x_N.
            C, q, r, level = self.cone
            a_row = np.zeros(total)
            a_row[self.x(self.N)] = -2.0 * q
            if elastic:
                a_row[e] = 1.0
            a0 = level * (1.0 - 10.0 * slack) - r
            soc = np.zeros((2 + len(C), total))
            soc[0], soc[1] = -a_row, -a_row
            soc[2:, self.x(self.N)] = -2.0 * C
            blocks.append(soc)
            rhs.append(np.concatenate([[a0 + 1.0, a0 - 1.0], np.zeros(len(C))]))
            cones.append(clarabel.SecondOrderConeT(2 + len(C)))
        c = np.zeros(total)
        if elastic:
            c[e] = 1.0
        elif cost is not None:
            c[size:size + p] = cost
        A = sp.csc_matrix(np.vstack(blocks))
        P = sp.csc_matrix((total, total))
        solution = clarabel.DefaultSolver(P, c, A, np.concatenate(rhs), cones,
                                          _solver_settings()).solve()
        status = solution.status
        values = np.asarray(solution.x, dtype=float)
        return (status, values[:size], values[size:size + p],
                float(values[e]) if elastic else None)
