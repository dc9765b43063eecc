"""Piecewise-linear controller synthesis by SDP: SDP1-SDP4 of Section III.

Every method solves LMIs in ``W_i = P_i^{-1}`` and ``Y_i = K_i W_i`` (one block per pair
``(i, j)`` of the transition set ``S``) and returns the PL controller ``u = K_i x`` with the
piecewise-quadratic Lyapunov function ``V(x) = x' P_i x``:

* ``"SDP1"``, eq. (18): minimize ``gamma`` with ``[gamma, x0'; x0, W_{i(0)}] >= 0`` and (17);
  ``gamma`` bounds the cost from ``x0`` (Lemma 2).
* ``"SDP2"``, eq. (23): maximize ``trace(sum_i W_i)`` subject to (17); independent of ``x0``.
  For a linear system it returns the DARE solution (Conjecture 1).
* ``"SDP3"``, eq. (24): the feasibility problem of (17). Its answer is whatever interior
  point the solver returns, so its cost is solver dependent (NOTES.md).
* ``"SDP4"``, eq. (25): ``P_i = gamma W_i^{-1}``, minimize ``gamma`` with (22).

(17) has a zero diagonal entry in the row of ``a_i``, so it is infeasible for any pair whose
mode has ``a_i != 0`` (NOTES.md); these methods therefore require ``c_i = 0`` in every mode,
and that row and column are dropped. ``Q_i^{1/2}`` is replaced by a factor ``C_i`` with
``C_i' C_i = Q_i`` and ``rank(Q_i)`` rows, which leaves the LMI equivalent and smaller.

Numerics. Interior-point solvers stop at a relative accuracy of about their tolerance,
which in ``W`` is absolute: for an ill-conditioned ``W`` (the cart-pole's DARE solution
has condition number ~6e4) that is a large relative error in ``P = W^{-1}``. After a first
solve we change variables to ``W_i = T_i W'_i T_i'``, ``Y_i = Y'_i T_i'`` with ``T_i`` the
Cholesky factor of the first ``W_i`` and solve again; this is a bijection of the feasible
set that maps the objective to an equivalent linear one, so the optimum is unchanged, but
the new solution ``W' ~ I`` is well conditioned. ``K`` is determined by the LMIs only to
the square root of the solver's accuracy (the feasible ``Y`` around the optimum is a thin
ellipsoid), so finally each ``K_i`` is refined in P-space from the complementarity
condition: with the solver's dual ``Z_ij`` mapped to P-space as ``Omega_ij``, ``K_i``
minimizes ``sum_j <(K - K_ij)' H_ij (K - K_ij), Omega_ij>``, where
``H_ij = R_i + B_i' P_j B_i`` and ``K_ij = -H_ij^{-1} B_i' P_j A_i`` complete the square of
the decrease matrix of pair ``(i, j)``. The refined gains are kept only when their
certificate is at least as good as the unrefined ones.
"""

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import MathematicalProgram

from .certificate import DEFAULT_TOLERANCE, certify
from .control import PiecewiseAffineControlLaw
from .errors import MethodError, ShapeError
from .lmi import AffineBlockMatrix, MatrixVariable, dual_matrix
from .solvers import SolveReport, make_options, make_solver, solver_status

#: The methods of this module, with the paper's equation numbers.
METHODS = {"SDP1": "(18)", "SDP2": "(23)", "SDP3": "(24)", "SDP4": "(25)"}
_NEEDS_X0 = ("SDP1", "SDP4")


@dataclass(frozen=True)
class PLSynthesisResult:
    """A synthesized PL controller with its Lyapunov function and certificate.

    Attributes
    ----------
    method : str
    K, P, W, Y : tuple of ndarray
        Per mode: gains (``u = K_i x``), Lyapunov matrices, and the SDP variables
        (``P_i = W_i^{-1}``, or ``gamma W_i^{-1}`` for SDP4; ``K_i = Y_i W_i^{-1}``).
    gamma : float or None
        The optimal ``gamma`` of SDP1/SDP4 (a bound on the cost from ``x0``), else None.
    transitions : tuple of (int, int)
        The transition set ``S`` used.
    report : SolveReport
        Solver name, Drake's and the solver's status, build and solve times (summed
        over the passes).
    certificate : Certificate or None
        None only when the solver returned no usable solution.
    controller : PiecewiseAffineControlLaw or None
        The certified control law; None unless ``success`` (``K`` and ``P`` stay available
        for inspection).
    refined : bool
        Whether the recentred second solve was applied (module docstring).
    gains_refined : bool
        Whether the dual-based gain refinement was applied and kept (it is kept only when
        its certificate is at least as good; it needs a solver that returns duals).
    success : bool
        True only when the solver succeeded and the certificate passed.
    message : str
        Why ``success`` is False, or a summary of the certificate.
    """

    method: str
    K: tuple
    P: tuple
    W: tuple
    Y: tuple
    gamma: float | None
    transitions: tuple
    report: SolveReport
    certificate: object
    refined: bool
    gains_refined: bool
    success: bool
    message: str
    controller: PiecewiseAffineControlLaw | None

    def cost_bound(self, x0):
        """``x0' P_{i(0)} x0``: the bound (14) of Lemma 1/2 on the cost (12) from ``x0``."""
        if self.controller is None:
            raise MethodError(f"{self.method} returned no certified controller: {self.message}")
        x0 = np.asarray(x0, dtype=float)
        i = self.controller.mode_of(x0)
        return float(x0 @ self.P[i] @ x0)


def _cost_factor(Q):
    """``C`` with ``C' C = Q`` and ``rank(Q)`` rows (an eigen-factor of a PSD matrix)."""
    eigenvalues, vectors = np.linalg.eigh(Q)
    keep = eigenvalues > 1e-12 * max(1.0, float(np.max(np.abs(eigenvalues))))
    return (vectors[:, keep] * np.sqrt(eigenvalues[keep])).T


class _Formulation:
    """One pass of SDP1-SDP4 in recentred variables ``W_i = T_i W'_i T_i'``."""

    def __init__(self, pwa, Q, R, method, x0, transitions, T):
        self.pwa, self.method, self.transitions, self.T = pwa, method, transitions, T
        n, m = pwa.num_states, pwa.num_inputs
        prog = MathematicalProgram()
        self.prog = prog
        self.W = [MatrixVariable(prog, n, n, symmetric=True, name=f"W{i}")
                  for i in range(pwa.num_modes)]
        self.Y = [MatrixVariable(prog, m, n, name=f"Y{i}") for i in range(pwa.num_modes)]
        self.gamma = MatrixVariable(prog, 1, 1, name="gamma") if method in _NEEDS_X0 else None
        T_inv = [np.linalg.inv(t) for t in T]
        self.blocks = {}
        for i, j in transitions:
            C, R_half = _cost_factor(Q[i]), np.linalg.cholesky(R[i]).T
            block = AffineBlockMatrix([n, n, C.shape[0], m])
            block.add(0, 0, self.W[i])
            block.add(1, 0, self.W[i], left=T_inv[j] @ pwa.A[i] @ T[i])
            block.add(1, 0, self.Y[i], left=T_inv[j] @ pwa.B[i])
            block.add(1, 1, self.W[j])
            block.add(2, 0, self.W[i], left=C @ T[i])
            block.add(3, 0, self.Y[i], left=R_half)
            if method == "SDP4":
                block.add_scaled(2, 2, self.gamma, np.eye(C.shape[0]))
                block.add_scaled(3, 3, self.gamma, np.eye(m))
            else:
                block.add_constant(2, 2, np.eye(C.shape[0]))
                block.add_constant(3, 3, np.eye(m))
            self.blocks[(i, j)] = (block, block.bind(prog))
        if method in _NEEDS_X0:
            i0 = pwa.mode_of(x0)
            start = AffineBlockMatrix([1, n])
            if method == "SDP1":
                start.add_scaled(0, 0, self.gamma, np.ones((1, 1)))
            else:
                start.add_constant(0, 0, np.ones((1, 1)))
            start.add_constant(1, 0, (T_inv[i0] @ x0)[:, None])
            start.add(1, 1, self.W[i0])
            start.bind(prog)
            prog.AddLinearCost(self.gamma.coefficients(np.ones((1, 1))), 0.0, self.gamma.variables)
        elif method == "SDP2":
            for i, W in enumerate(self.W):
                prog.AddLinearCost(-W.coefficients(T[i].T @ T[i]), 0.0, W.variables)

    def solve(self, solver, options):
        start = time.perf_counter()
        result = solver.Solve(self.prog, None, options)
        return result, time.perf_counter() - start

    def values(self, result):
        """Original-coordinate ``(W, Y, Wp, gamma)`` at a solution."""
        Wp = [v.value(result) for v in self.W]
        W = [t @ w @ t.T for t, w in zip(self.T, Wp)]
        Y = [v.value(result) @ t.T for t, v in zip(self.T, self.Y)]
        gamma = float(self.gamma.value(result)[0, 0]) if self.gamma is not None else None
        return W, Y, Wp, gamma

    def gain_weights(self, result, Wp):
        """P-space complementarity weights ``Omega_ij = W_i Z11_ij W_i`` from the duals."""
        weights = {}
        n = self.pwa.num_states
        for (i, j), (block, binding) in self.blocks.items():
            dual = dual_matrix(result, binding, block.size)
            if dual is None:
                return None
            value = block.evaluate(result)
            # A dual that does not annihilate the LMI (wrong convention, no dual) is unusable.
            if np.linalg.norm(value @ dual) > 1e-3 * np.linalg.norm(value) * np.linalg.norm(dual):
                return None
            embed = self.T[i] @ Wp[i]
            weights[(i, j)] = embed @ dual[:n, :n] @ embed.T
        return weights


def _is_positive_definite(W):
    """``W > 0`` with a condition number a double can invert (below 1e12)."""
    eigenvalues = np.linalg.eigvalsh(0.5 * (W + W.T))
    return bool(eigenvalues[-1] > 0 and eigenvalues[0] > 1e-12 * eigenvalues[-1])


def _lyapunov_and_gains(method, W, Y, Wp, T, gamma):
    P, K = [], []
    for w, y, wp, t in zip(W, Y, Wp, T):
        t_inv = np.linalg.inv(t)
        p = t_inv.T @ np.linalg.solve(wp, t_inv)
        P.append(0.5 * (p + p.T) * (gamma if method == "SDP4" else 1.0))
        K.append(np.linalg.solve(w, y.T).T)
    return P, K


def _refine_gains(pwa, R, K, P, transitions, weights):
    """Minimize ``sum_j <(K - K_ij)' H_ij (K - K_ij), Omega_ij>`` per mode (module docstring)."""
    refined = []
    for i, K_i in enumerate(K):
        m, n = K_i.shape
        lhs, rhs = np.zeros((m * n, m * n)), np.zeros(m * n)
        for (a, j), omega in weights.items():
            if a != i:
                continue
            BP = pwa.B[i].T @ P[j]
            H = R[i] + BP @ pwa.B[i]
            K_ij = -np.linalg.solve(H, BP @ pwa.A[i])
            lhs += np.kron(omega, H)
            rhs += (H @ (K_ij - K_i) @ omega).reshape(-1, order="F")
        delta = np.linalg.lstsq(lhs, rhs, rcond=1e-12)[0].reshape((m, n), order="F")
        refined.append(K_i + delta)
    return refined


def synthesize_pl(pwa, Q, R, method="SDP2", x0=None, transitions=None, solver=None,
                  solver_options=None, refine=True, tolerance=DEFAULT_TOLERANCE,
                  samples_per_cell=200, seed=0):
    """Synthesize a PL controller ``u = K_i x`` and PWQ Lyapunov function by SDP.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
        Every mode must have ``c_i = 0`` (see the module docstring).
    Q, R : array_like or sequence of array_like
        Cost matrices of (12), shared or one per mode.
    method : {"SDP1", "SDP2", "SDP3", "SDP4"}
    x0 : array_like, optional
        Initial state; required by SDP1 and SDP4, refused by the others.
    transitions : sequence of (int, int), optional
        The transition set ``S``; all pairs when omitted.
    solver : {"clarabel", "scs", "csdp", "mosek"}, optional
        Clarabel when omitted.
    solver_options : dict, optional
        Drake option names and values for the chosen solver, applied over
        :data:`pwaqr_drake.solvers.DEFAULT_OPTIONS`.
    refine : bool
        Apply the recentred second solve and the gain refinement (module docstring).
        SDP3 is a feasibility problem and is always solved once.
    tolerance : float
        Relative tolerance of the certificate (:mod:`pwaqr_drake.certificate`).
    samples_per_cell : int
        States sampled per cell by the certificate.
    seed : int
        Seed of the certificate's sampling.

    Returns
    -------
    PLSynthesisResult
        ``success`` is True only if the solver succeeded and the certificate passed; a
        failed solve comes back with ``success=False``, the solver status and the reason.

    Raises
    ------
    MethodError
        Unknown method, an affine mode, ``x0`` missing or superfluous, solver unavailable.
    """
    if method not in METHODS:
        starred = method.endswith("*")
        hint = (" (the cell-bounded methods SDP1*-SDP4* are not available in this version)"
                if starred else "")
        raise MethodError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}{hint}")
    for i, c in enumerate(pwa.c):
        if np.any(c):
            raise MethodError(
                f"mode {i} has an affine term c = {c}; (17) has a zero diagonal entry in the row "
                f"of a_i and is infeasible for such a mode, so {method} cannot certify it. Use a "
                "cell-bounded method (SDP1*-SDP4*, eqs. (19)/(20)) or the PWA controller (29).")
    if method in _NEEDS_X0:
        if x0 is None:
            raise MethodError(f"{method} depends on the initial state: give x0")
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (pwa.num_states,):
            raise ShapeError(f"x0 must have shape ({pwa.num_states},); got {x0.shape}")
    elif x0 is not None:
        raise MethodError(f"{method} does not depend on the initial state; do not give x0")
    Q, R = pwa.per_mode_costs(Q, R)
    transitions = (pwa.all_transitions() if transitions is None
                   else pwa.check_transitions(transitions))
    solver_name, solver_instance = make_solver(solver)
    options = make_options(solver_name, solver_instance, solver_options)

    times = {"build": 0.0, "solve": 0.0}

    def solve_pass(T):
        start = time.perf_counter()
        formulation = _Formulation(pwa, Q, R, method, x0, transitions, T)
        times["build"] += time.perf_counter() - start
        result, seconds = formulation.solve(solver_instance, options)
        times["solve"] += seconds
        report = SolveReport(solver=solver_name, solution_result=result.get_solution_result().name,
                             status=solver_status(result), build_time=times["build"],
                             solve_time=times["solve"])
        return formulation, result, report

    formulation, result, report = solve_pass([np.eye(pwa.num_states)] * pwa.num_modes)
    if not report.solved:
        return PLSynthesisResult(
            method=method, K=(), P=(), W=(), Y=(), gamma=None, transitions=transitions,
            report=report, certificate=None, refined=False, gains_refined=False, success=False,
            message=f"solver {solver_name} failed: {report.solution_result} ({report.status})",
            controller=None)
    W, Y, Wp, gamma = formulation.values(result)
    refined = False
    if refine and method != "SDP3" and all(_is_positive_definite(w) for w in W):
        second = solve_pass([np.linalg.cholesky(0.5 * (w + w.T)) for w in W])
        # A failed recentred pass leaves the first, still valid, solution in place.
        if second[2].solved:
            formulation, result, report = second
            W, Y, Wp, gamma = formulation.values(result)
            refined = True
        else:
            report = dataclasses.replace(report, build_time=times["build"],
                                         solve_time=times["solve"])

    singular = [i for i, w in enumerate(W) if not _is_positive_definite(w)]
    if singular:
        return PLSynthesisResult(
            method=method, K=(), P=(), W=tuple(W), Y=tuple(Y), gamma=gamma,
            transitions=transitions, report=report, certificate=None, refined=False,
            gains_refined=False, success=False, controller=None,
            message=(f"solver {solver_name} reported {report.solution_result} ({report.status}) "
                     f"but W_i is not (numerically) positive definite for modes {singular}, so "
                     "there is no P = W^-1: the solve is inaccurate, or the optimum sits at a "
                     "singular W (is every mode stabilizable within S?)"))
    P, K = _lyapunov_and_gains(method, W, Y, Wp, formulation.T, gamma)

    def check(gains):
        law = PiecewiseAffineControlLaw(pwa, gains)
        return law, certify(pwa, Q, R, law, P, transitions, tolerance=tolerance,
                            samples_per_cell=samples_per_cell, seed=seed)

    law, certificate = check(K)
    gains_refined = False
    weights = formulation.gain_weights(result, Wp) if refine else None
    if weights is not None:
        refined_law, refined_certificate = check(_refine_gains(pwa, R, K, P, transitions, weights))
        if refined_certificate.worst_pair_margin <= max(certificate.worst_pair_margin, tolerance):
            law, certificate, gains_refined = refined_law, refined_certificate, True
            K = list(law.K)
            Y = [k @ w for k, w in zip(K, W)]
    success = certificate.passed
    message = certificate.summary() if success else (
        f"solver {solver_name} reported {report.solution_result} ({report.status}) but the "
        f"{certificate.summary()}")
    return PLSynthesisResult(
        method=method, K=tuple(K), P=tuple(P), W=tuple(W), Y=tuple(Y), gamma=gamma,
        transitions=transitions, report=report, certificate=certificate, refined=refined,
        gains_refined=gains_refined, success=success, message=message, controller=law if success else None)
