"""Certified short-horizon MPC: a certified PWQ Lyapunov function as the terminal cost.

A certified controller ``kappa(x) = K_i x + b_i`` comes with a piecewise-quadratic ``V``
(:mod:`pwaqr_drake.mpc.terminal`) whose certificate is the decrease condition (13) with
cost, (28) for the full form:

    V(f(x, kappa(x))) - V(x) + l(x, kappa(x)) <= 0     for x in the domain D,

with ``l(x, u) = x'Q_i x + u'R_i u`` the stage cost of (12). :class:`CertifiedMPC` solves,
from the measured ``x_0``,

    J_N(x_0) = min  sum_{k<N} l(x_k, u_k) + V_j(x_N)
               over u_0..u_{N-1}, the modes s_1..s_{N-1} and the terminal cell j,
               s.t. x_{k+1} = A_{s_k} x_k + B_{s_k} u_k + c_{s_k}, x_k in X_{s_k} ∩ D,
                    x_N in X_j ∩ D, u_k in U, and x_N in Omega_c,

with ``s_0`` the plant's mode of ``x_0`` and ``Omega_c = {x in D : V(x) <= c}`` a sublevel set
that ``kappa`` keeps in ``D`` with inputs in ``U`` (:func:`.terminal.invariant_level`); ``u_0`` is
applied (receding horizon).

Why the closed loop inherits the certificate (``docs/mpc_comparison.md`` has the full
argument): let ``(u_0*, .., u_{N-1}*)`` be optimal from ``x`` and ``x^+ = x_1*``. The shifted
plan ``(u_1*, .., u_{N-1}*, kappa(x_N*))`` is feasible from ``x^+``: ``x_N*`` lies in
``Omega_c``, so ``x_{N+1} = f(x_N*, kappa(x_N*))`` lies in ``D`` with
``V(x_{N+1}) <= V(x_N*) - l(x_N*, kappa(x_N*)) <= c``, and ``kappa(x_N*)`` lies in ``U``. Its
cost is ``J_N(x) - l(x, u_0*) - V(x_N*) + l(x_N*, kappa(x_N*)) + V(x_{N+1}) <= J_N(x) -
l(x, u_0*)``. Hence ``J_N(x^+) <= J_N(x) - l(x, u_0*)``: ``J_N`` is a Lyapunov function, the
closed-loop cost (12) from ``x_0`` is at most ``J_N(x_0)``, and for ``x_0`` in ``Omega_c``
(where the rollout of ``kappa`` is a feasible plan) ``J_N(x_0) <= V(x_0)``, the bound (14) of
the synthesized controller. :func:`.decrease.check_decrease` checks the inequality on
sampled steps.

The problem is solved exactly by enumeration of the mode sequences ``(s_1..s_{N-1}, j)``
(the "enumerate all mode switch sequences" approach of Section I, affordable for N = 1..3).
Each sequence is a strictly convex QP in the stacked inputs ``U``, condensed offline to
``U'H U + 2 U'(F x_0 + f) + const`` with the constraints ``A U <= b + E x_0``. Online, the
unconstrained minimizers of every sequence (lower bounds on their QPs) are one batched
linear map of ``x_0``; the sequences are visited in the order of their bounds and stop once
the bound reaches the best feasible cost, so most steps solve no or few QPs. A constrained
QP is solved as a least-distance program by non-negative least squares (Lawson and Hanson's
LDP; ``scipy.optimize.nnls``), exact for these small dense problems; only when its terminal
state misses ``Omega_c`` is the sequence re-solved with the quadratic terminal constraint
(Clarabel, a second-order cone program).

Caveat (a measure-zero set): on a boundary shared by two cells the plan may use either
mode, while the plant uses the lowest index (:meth:`PiecewiseAffineSystem.mode_of`). Where the
PWA model is discontinuous there, the plant's successor may differ from the plan's; the
first mode is always the plant's, and :func:`.decrease.check_decrease` measures the
inequality on the actual plant.
"""

import itertools
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
import scipy.linalg
import scipy.optimize
from pydrake.geometry.optimization import HPolyhedron
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from ..errors import MethodError, ShapeError
from ..model.cells import cell_region
from ..model.fingerprint import check_result
from ..model.invariant import bounds_polyhedron
from ..model.polyhedra import contains
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..records import CompactRepr
from ..validation import integer
from .hybrid import MPCSolveError
from .terminal import LocalTerminal, certified_terminal

if TYPE_CHECKING:
    from ..synthesis.pl import PLSynthesisResult
    from ..synthesis.pwa_bmi import PWASynthesisResult

__all__ = ["CertifiedMPC", "CertifiedMPCSolution", "FEASIBILITY_TOLERANCE"]

#: Relative tolerance of the constraint checks of a QP solution.
FEASIBILITY_TOLERANCE = 1e-7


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
        The terminal piece of ``x_N`` (index into :attr:`CertifiedMPC.pieces`: cell ``j``
        of the ``t``-th certified ``V`` is ``t * num_modes + j``, the local LQR piece last).
    cost : float
        ``J_N(x0)``, evaluated from the plan (stage costs plus ``V_j(x_N)``).
    success : bool
        A feasible plan was found (it is then the exact optimum over all sequences).
    shift_feasible : bool
        The terminal law's step from ``x_N`` stays in ``D`` with its input in ``U``, so the
        shifted plan is feasible at the next step and ``J_N`` will decrease by at least
        this step's stage cost (always True with the invariant terminal constraint; checked
        per step where ``level=None`` drops it).
    status : str
    sequences : int
        Mode sequences whose first mode is the plant's.
    qps : int
        Constrained QPs solved (the other visited sequences had a feasible unconstrained
        minimizer, or were pruned by their bound).
    solve_time : float
        Wall-clock seconds of the whole online step.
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


class _Sequences:
    """The condensed QPs of every mode sequence that starts in one mode, with the data of
    the batched unconstrained step stacked (constraint rows padded with the trivial 0 <= 1)."""

    def __init__(self, sequences, data):
        self.sequences, self.raw = sequences, data
        rows = max(len(d["b"]) for d in data)
        for key in ("Hinv", "F", "f", "Y", "y", "w"):
            setattr(self, key, np.array([d[key] for d in data]))
        pad = [rows - len(d["b"]) for d in data]
        self.A = np.array([np.vstack([d["A"], np.zeros((p, d["A"].shape[1]))])
                           for d, p in zip(data, pad)])
        self.E = np.array([np.vstack([d["E"], np.zeros((p, d["E"].shape[1]))])
                           for d, p in zip(data, pad)])
        self.b = np.array([np.concatenate([d["b"], np.ones(p)]) for d, p in zip(data, pad)])


class CertifiedMPC:
    """Short-horizon MPC with a certified PWQ terminal cost, solved by enumeration.

    The problem and the proof that the closed loop inherits the certificate are in the
    module docstring (and ``docs/mpc_comparison.md``).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    result : PLSynthesisResult or PWASynthesisResult, or a sequence of them
        Certified controllers of ``pwa`` for the same ``Q``, ``R``; their ``V`` is the
        terminal cost (the least of them where several are given: each decreases under its
        own law, so their minimum does under the law achieving it) and their law the
        certificate of the shifted plan.
    horizon : int
        ``N`` (1..3 is the intended use; the enumeration grows as ``s^N``).
    Q, R : array_like or sequence of array_like
        Stage costs of (12), shared or per mode: the ones every result certifies (its
        decrease condition with this stage cost is what makes ``J_N`` decrease); other
        costs raise ``MismatchError``.
    input_bounds : (lower, upper) or HPolyhedron, optional
        ``U``.
    level : "invariant", float or None
        ``c`` of the terminal constraint ``x_N in Omega_c`` (:func:`certified_terminal`).
        ``None`` drops the constraint: the solution is then certified only when its
        ``x_N`` happens to lie in the invariant ``Omega_c``.
    local_terminal : LocalTerminal, optional
        A second terminal piece (:func:`lqr_terminal`): the terminal cost becomes the least
        of the certified ``V`` and the exact LQR cost-to-go where the latter is certified.
    max_sequences : int
        Refuse horizons whose enumeration exceeds this many sequences.

    Raises
    ------
    OptionError
        ``horizon`` or ``max_sequences`` is not a positive integer; a bad ``level``
        (:func:`certified_terminal`).
    MethodError
        The result is not certified (:func:`certified_terminal`), or too many sequences.
    MismatchError
        A result certifies another system, or other ``Q``, ``R``
        (:mod:`pwaqr_drake.model.fingerprint`).
    """

    def __init__(self, pwa: PiecewiseAffineSystem,
                 result: "PLSynthesisResult | PWASynthesisResult | list", horizon: int,
                 Q: ArrayLike, R: ArrayLike,
                 input_bounds: tuple | HPolyhedron | None = None,
                 level: str | float | None = "invariant",
                 local_terminal: LocalTerminal | None = None, max_sequences: int = 4096) -> None:
        pwa = as_system(pwa)
        self.pwa, self.horizon = pwa, integer(horizon, "horizon", minimum=1)
        max_sequences = integer(max_sequences, "max_sequences", minimum=1)
        self.Q, self.R = pwa.per_mode_costs(Q, R)
        results = list(result) if isinstance(result, (list, tuple)) else [result]
        for k, each in enumerate(results):
            check_result(each, pwa, self.Q, self.R, what=f"CertifiedMPC: result {k}")
        self.terminals = tuple(certified_terminal(pwa, r, input_bounds,
                                                  "invariant" if level is None else level)
                               for r in results)
        n, m = pwa.num_states, pwa.num_inputs
        if input_bounds is None:
            self.Fu, self.fu = np.zeros((0, m)), np.zeros(0)
        else:
            U = bounds_polyhedron(input_bounds, m, "input_bounds")
            self.Fu, self.fu = U.A(), U.b()
        self.regions = [cell_region(pwa, i) for i in range(pwa.num_modes)]
        self.local = local_terminal
        s = pwa.num_modes
        # Terminal pieces (P, q, r, H, h, level): one per certified V and cell, and the
        # local LQR piece, with no sublevel constraint (level None) where none is needed.
        self.pieces = []
        for T in self.terminals:
            bound = T.level if level is not None and np.isfinite(T.level) else None
            self.pieces += [(T.P[j], T.q[j], T.r[j]) + self.regions[j] + (bound,)
                            for j in range(s)]
        if local_terminal is not None:
            self.pieces.append((local_terminal.P, np.zeros(n), 0.0, local_terminal.region.A(),
                                local_terminal.region.b(), None))
        pieces = len(self.pieces)
        # s^(N-1) pieces, counted only up to the cap (a long horizon's count has more digits
        # than Python formats).
        count = pieces
        for _ in range(self.horizon - 1):
            if count > max_sequences:
                break
            count *= s
        if count > max_sequences:
            raise MethodError(f"certified MPC would enumerate {s}^{self.horizon - 1} x {pieces} "
                              f"mode sequences (> max_sequences={max_sequences}); use a "
                              "shorter horizon")
        self.groups = {}
        for first in range(s):
            sequences = [(first,) + middle + (j,)
                         for middle in itertools.product(range(s), repeat=self.horizon - 1)
                         for j in range(pieces)]
            self.groups[first] = _Sequences(sequences, [self._condense(q) for q in sequences])

    def _condense(self, sequence):
        """The QP of one sequence ``(s_0 .. s_{N-1}, j)`` in the stacked inputs ``U``."""
        pwa, N = self.pwa, self.horizon
        n, m = pwa.num_states, pwa.num_inputs
        *modes, j = sequence
        Phi, Gam, phi = np.eye(n), np.zeros((n, N * m)), np.zeros(n)
        H = np.zeros((N * m, N * m))
        F, f = np.zeros((N * m, n)), np.zeros(N * m)
        Y, y, w = np.zeros((n, n)), np.zeros(n), 0.0
        A_rows, b_rows, E_rows = [], [], []
        for k, i in enumerate(modes):
            Qi, Ri = self.Q[i], self.R[i]
            H += Gam.T @ Qi @ Gam
            H[k * m:(k + 1) * m, k * m:(k + 1) * m] += Ri
            F += Gam.T @ Qi @ Phi
            f += Gam.T @ Qi @ phi
            Y += Phi.T @ Qi @ Phi
            y += Phi.T @ Qi @ phi
            w += phi @ Qi @ phi
            if k > 0:
                Hc, hc = self.regions[i]
                A_rows.append(Hc @ Gam), b_rows.append(hc - Hc @ phi), E_rows.append(-Hc @ Phi)
            select = np.zeros((m, N * m))
            select[:, k * m:(k + 1) * m] = np.eye(m)
            A_rows.append(self.Fu @ select), b_rows.append(self.fu)
            E_rows.append(np.zeros((len(self.fu), n)))
            Phi, Gam, phi = (pwa.A[i] @ Phi, pwa.A[i] @ Gam + pwa.B[i] @ select,
                             pwa.A[i] @ phi + pwa.c[i])
        P, q, r, Hc, hc, _ = self.pieces[j]
        A_rows.append(Hc @ Gam), b_rows.append(hc - Hc @ phi), E_rows.append(-Hc @ Phi)
        H += Gam.T @ P @ Gam
        F += Gam.T @ P @ Phi
        f += Gam.T @ (P @ phi + q)
        Y += Phi.T @ P @ Phi
        y += Phi.T @ (P @ phi + q)
        w += phi @ P @ phi + 2.0 * q @ phi + r
        H = 0.5 * (H + H.T)
        L = np.linalg.cholesky(H)
        Linv_T = scipy.linalg.solve_triangular(L, np.eye(N * m), lower=True).T
        A = np.vstack(A_rows)
        return {"H": H, "Hinv": Linv_T @ Linv_T.T, "F": F, "f": f, "Y": Y, "y": y,
                "w": np.array(w), "A": A, "b": np.concatenate(b_rows), "E": np.vstack(E_rows),
                "M": A @ Linv_T, "Linv_T": Linv_T, "Phi": Phi, "Gam": Gam, "phi": phi}

    def terminal_value(self, x: np.ndarray, piece: int) -> float:
        """The terminal cost of piece ``piece`` at ``x``."""
        P, q, r, *_ = self.pieces[piece]
        return float(x @ P @ x + 2.0 * q @ x + r)

    def bound(self, x: np.ndarray) -> float:
        """``min_t V_t(x)`` over the certified functions whose ``Omega_c`` contains ``x`` (inf
        if none): the cost bound (14) that ``J_N(x)`` never exceeds."""
        i = self.pwa.mode_of(x)
        values = [T.value(x, i) for T in self.terminals]
        return min((v for v, T in zip(values, self.terminals) if v <= T.level), default=np.inf)

    def _terminal_ok(self, sequence, x_N):
        level = self.pieces[sequence[-1]][-1]
        if level is None:
            return True
        return self.terminal_value(x_N, sequence[-1]) <= level * (
            1.0 + FEASIBILITY_TOLERANCE) + FEASIBILITY_TOLERANCE

    def _solve_ldp(self, data, g, rhs):
        """``min U'H U + 2 g'U`` s.t. ``A U <= rhs`` by Lawson and Hanson's LDP via NNLS.

        With ``z = L'U + L^{-1} g`` the problem is ``min |z|^2`` s.t. ``M z <= rhs - A U_free``
        (``M = A L^{-T}``, ``U_free = -H^{-1} g``); its solution is ``z = -r_{1..p} / r_{p+1}``
        with ``r`` the residual of ``nnls([-M, -(rhs - A U_free)]', e_{p+1})``. Returns ``U``
        or None when infeasible (or when the NNLS answer fails the constraint check).
        """
        free = -data["Hinv"] @ g
        d = rhs - data["A"] @ free
        dim = data["M"].shape[1]
        E = np.vstack([-data["M"].T, -d[None, :]])
        target = np.zeros(dim + 1)
        target[-1] = 1.0
        weights, _ = scipy.optimize.nnls(E, target, maxiter=50 * (len(d) + dim + 1))
        residual = E @ weights - target
        if abs(residual[-1]) < 1e-12:
            return None
        U = data["Linv_T"] @ (-residual[:-1] / residual[-1]) + free
        violation = data["A"] @ U - rhs
        if np.max(violation, initial=-np.inf) > FEASIBILITY_TOLERANCE * (
                1.0 + np.max(np.abs(rhs), initial=0.0)):
            return None
        return U

    def _solve_with_level(self, sequence, data, g, rhs, x0):
        """The sequence's QP with the terminal constraint ``V_j(x_N) <= c`` (Clarabel)."""
        dim = len(g)
        P, q, r, _, _, level = self.pieces[sequence[-1]]
        prog = MathematicalProgram()
        U = prog.NewContinuousVariables(dim, "U")
        prog.AddQuadraticCost(2.0 * data["H"], 2.0 * g, U, True)
        prog.AddLinearConstraint(data["A"], np.full(len(rhs), -np.inf), rhs, U)
        # x_N = Gam U + (Phi x0 + phi); V_j(x_N) <= c as (c - r - 2q'x_N) * 1 >= |C x_N|^2.
        eigenvalues, vectors = np.linalg.eigh(P)
        C = (vectors * np.sqrt(np.clip(eigenvalues, 0.0, None))).T
        base = data["Phi"] @ x0 + data["phi"]
        A_cone = np.vstack([-2.0 * q @ data["Gam"], np.zeros(dim), C @ data["Gam"]])
        b_cone = np.concatenate([[level - r - 2.0 * q @ base], [1.0], C @ base])
        prog.AddRotatedLorentzConeConstraint(A_cone, b_cone, U)
        result = ClarabelSolver().Solve(prog)
        return result.GetSolution(U) if result.is_success() else None

    def solve(self, x0: ArrayLike) -> CertifiedMPCSolution:
        """Solve the problem of the module docstring from ``x0`` (exactly, by enumeration).

        Raises
        ------
        ShapeError
            ``x0`` has the wrong shape.
        OutsideDomainError
            ``x0`` lies outside the domain.
        """
        pwa, N = self.pwa, self.horizon
        n, m = pwa.num_states, pwa.num_inputs
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (n,) or not np.all(np.isfinite(x0)):
            raise ShapeError(f"x0 must be a finite vector of shape ({n},); got {x0!r}")
        start = time.perf_counter()
        group = self.groups[pwa.mode_of(x0)]
        g_all = group.F @ x0 + group.f
        free = -np.einsum("sij,sj->si", group.Hinv, g_all)
        bounds = (np.einsum("ij,sij->s", np.outer(x0, x0), group.Y) + 2.0 * group.y @ x0
                  + group.w + np.einsum("si,si->s", g_all, free))
        rhs_all = group.b + group.E @ x0
        feasible = np.all(np.einsum("sij,sj->si", group.A, free) <= rhs_all
                          + FEASIBILITY_TOLERANCE * (1.0 + np.abs(rhs_all)), axis=1)
        best_cost, best_plan, qps = np.inf, None, 0
        for index in np.argsort(bounds):
            if bounds[index] >= best_cost:
                break
            sequence, data = group.sequences[index], group.raw[index]
            rhs = rhs_all[index][:len(data["b"])]
            x_N = data["Phi"] @ x0 + data["Gam"] @ free[index] + data["phi"]
            if feasible[index] and self._terminal_ok(sequence, x_N):
                best_cost, best_plan = bounds[index], (sequence, free[index])
                continue
            qps += 1
            U = self._solve_ldp(data, g_all[index], rhs)
            if U is not None and not self._terminal_ok(
                    sequence, data["Phi"] @ x0 + data["Gam"] @ U + data["phi"]):
                U = self._solve_with_level(sequence, data, g_all[index], rhs, x0)
            if U is None:
                continue
            cost = (U @ data["H"] @ U + 2.0 * U @ g_all[index] + x0 @ data["Y"] @ x0
                    + 2.0 * data["y"] @ x0 + float(data["w"]))
            if cost < best_cost:
                best_cost, best_plan = cost, (sequence, U)
        seconds = time.perf_counter() - start
        if best_plan is None:
            return CertifiedMPCSolution(
                x0=x0, inputs=np.full((N, m), np.nan), states=np.full((N + 1, n), np.nan),
                modes=np.full(N, -1), terminal_piece=-1, cost=np.nan, success=False,
                shift_feasible=False, status="infeasible", sequences=len(group.sequences), qps=qps,
                solve_time=seconds)
        sequence, U = best_plan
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
            shift_feasible=self._shift_feasible(states[-1], sequence[-1]), status="optimal",
            sequences=len(group.sequences), qps=qps, solve_time=seconds)

    def _shift_feasible(self, x_N, piece):
        """Whether the terminal law of ``piece`` maps ``x_N`` into ``D`` with input in ``U``."""
        s = self.pwa.num_modes
        if piece >= len(self.terminals) * s:
            return True  # the local LQR piece: its region is invariant by construction
        T, j = self.terminals[piece // s], piece % s
        u = T.K[j] @ x_N + T.b[j]
        successor = self.pwa.A[j] @ x_N + self.pwa.B[j] @ u + self.pwa.c[j]
        return (contains(self.pwa.domain.A(), self.pwa.domain.b(), successor,
                         FEASIBILITY_TOLERANCE)
                and contains(self.Fu, self.fu, u, FEASIBILITY_TOLERANCE))

    def control(self, x: ArrayLike) -> np.ndarray:
        """The receding-horizon control ``u_0`` at ``x``.

        Raises
        ------
        MPCSolveError
            No mode sequence is feasible from ``x``.
        """
        solution = self.solve(x)
        if not solution.success:
            raise MPCSolveError(f"certified MPC from x = {solution.x0} is infeasible")
        return solution.inputs[0]
