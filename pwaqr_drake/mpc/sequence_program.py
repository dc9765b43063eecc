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


#: The least weight of the level in :meth:`SequenceProgram.phase_one_bound` (a weight that
#: small costs the bound at most about that much relative to the level).
LEVEL_WEIGHT = 1e-9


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
        p = D.shape[1]
        status, values, _ = self._program(origin, D, lower, cost, slack, elastic)
        return (status, values[:self.size], values[self.size:self.size + p],
                float(values[self.size + p]) if elastic else None)

    def _program(self, origin, D, lower, cost, slack, elastic):
        """The program of :meth:`solve`, assembled and solved: ``(status, x, z)`` with
        Clarabel's primal ``x`` (``v``, ``tau``, then ``e``) and dual ``z`` (the rows in
        the order of the cones: equalities, inequalities, the level's cone)."""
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
        solution = clarabel.DefaultSolver(sp.csc_matrix((total, total)), c,
                                          sp.csc_matrix(np.vstack(blocks)),
                                          np.concatenate(rhs), cones,
                                          _solver_settings()).solve()
        return (solution.status, np.asarray(solution.x, dtype=float),
                np.asarray(solution.z, dtype=float))

    def phase_one(self, x0):
        """The phase-1 program of :meth:`solve` at ``x0`` (``elastic``, no slack):
        ``(status, v, e, bound)`` with Clarabel's plan ``v`` and least relaxation ``e``, and
        :meth:`phase_one_bound` at Clarabel's multipliers (a lower bound of the optimum
        whatever the status: Clarabel's numbers, re-evaluated here).

        Parameters
        ----------
        x0 : (n,) ndarray
        """
        status, values, duals = self._program(x0, np.zeros((self.n, 0)), None, None, 0.0,
                                              elastic=True)
        # z: the equalities, then the planned rows, the floor e >= -1, then the level's cone,
        # whose first two entries carry the level's multiplier (both read e with -1).
        first = self.n + len(self.beq)
        expected = first + len(self.g) + 1 + (0 if self.cone is None else 2 + len(self.cone[0]))
        if len(duals) != expected:
            duals = np.zeros(expected)      # no multipliers returned: no bound
        rows = duals[first:first + len(self.g)]
        level = (float(duals[first + len(self.g) + 1] + duals[first + len(self.g) + 2])
                 if self.cone is not None else 0.0)
        return (status, values[:self.size], float(values[self.size]),
                self.phase_one_bound(x0, rows, level))

    @functools.cached_property
    def _input_map(self):
        """``T`` with ``v = simulate(x_0, 0) + T U`` for the stacked inputs ``U`` (the
        dynamics' linear part, propagated step by step)."""
        m = self.m
        T = np.zeros((self.size, m * self.N))
        for k, (A, B, _) in enumerate(self.dynamics):
            T[self.x(k + 1)] = A @ T[self.x(k)]
            T[self.x(k + 1), k * m:(k + 1) * m] += B
            T[self.u(k), k * m:(k + 1) * m] = np.eye(m)
        return T

    def phase_one_bound(self, x0, rows, level):
        """A lower bound of the phase-1 optimum ``e*`` at ``x0`` (:meth:`phase_one`) from any
        multipliers, by weak duality: ``-inf`` when none follows.

        Every plan ``v`` (inputs ``U``, states by the dynamics from ``x0``) with relaxation
        ``e`` has ``G_i v - g_i <= e`` and ``f(x_N) - level <= e`` (``f = |C x|^2 + 2 q'x +
        r``, the scaled ``V`` of the cone), so for weights ``y >= 0``, ``lam >= 0`` of sum 1,
        ``e >= y'(G v - g) + lam (f(x_N) - level)``, a convex quadratic in ``U`` whose
        minimum (closed form; ``lam`` at least :data:`LEVEL_WEIGHT`, so that it is strictly
        convex when ``U -> x_N`` is injective) bounds ``e*`` from below. Any weights give a valid
        bound; the solver's multipliers give the tight one (the phase-1 program is strictly
        feasible, so strong duality holds). Without a level the minimum of a linear function
        is finite only for an exact Farkas vector: ``-inf``.

        Parameters
        ----------
        x0 : (n,) ndarray
        rows : (len(g),) ndarray
            Multipliers of the planned rows (negative entries are taken as 0).
        level : float
            Multiplier of the level.
        """
        y = np.clip(np.nan_to_num(rows, nan=0.0), 0.0, None)
        lam = max(float(np.nan_to_num(level, nan=0.0)), 0.0)
        total = float(np.sum(y)) + lam
        if self.cone is None or not np.isfinite(total) or total <= 0.0:
            return -np.inf
        y, lam = y / total, lam / total
        if lam < LEVEL_WEIGHT:
            # Mixed with the level alone (still of sum 1): strictly convex in U.
            y, lam = (1.0 - LEVEL_WEIGHT) * y, (1.0 - LEVEL_WEIGHT) * lam + LEVEL_WEIGHT
        C, q, r, c = self.cone
        base = self.simulate(x0, np.zeros(self.size))
        T, x_N = self._input_map, base[self.x(self.N)]
        CT = C @ T[self.x(self.N)]
        M = lam * CT.T @ CT
        linear = T.T @ (self.G.T @ y) + 2.0 * lam * T[self.x(self.N)].T @ (C.T @ (C @ x_N) + q)
        constant = y @ (self.G @ base - self.g) + lam * (
            float(np.sum((C @ x_N) ** 2) + 2.0 * q @ x_N + r) - c)
        w, W = np.linalg.eigh(M)
        if len(w) and w[0] <= 1e-12 * w[-1]:
            return -np.inf
        along = W.T @ linear
        return float(constant - np.sum(along ** 2 / (4.0 * w)))
