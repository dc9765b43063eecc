"""Certifying given gains in P alone, and a local P/K alternation for large systems.

The paper's SDPs (17)-(25) search gains and Lyapunov matrices jointly in ``W = P^{-1}``,
``Y = K W``, with blocks of size ``2n + rank(Q) + m`` per pair. When the gains ``K_i`` (and
offsets ``b_i``) are fixed, the decrease condition (16) is *linear in P*, so a certificate
needs only ``n x n`` blocks (``(n + 1) x (n + 1)`` with the S-procedure term of (9)):

* :func:`certify_gains` solves, for given gains, the P-only SDP (docs/math.md, (G1)-(G3)):
  for every pair ``(i, j)`` in ``S``,
  ``A_cl,i' P_j A_cl,i - P_i + Q_i + K_i' R_i K_i <= 0`` (16), or, for a pair whose mode
  needs the S-procedure (an affine mode or law), the ``[x; 1]`` matrix of (15) minus
  ``lambda_ijp`` times each slab matrix of :mod:`pwaqr_drake.model.cells`; ``P_i >= 0``; the
  objective is ``sum_i trace(P_i)`` or, given ``x0``, the bound ``x0' P_{i(x0)} x0`` (14).
  The optimum is the tightest PWQ bound for *these* gains; the result is always checked by
  :func:`pwaqr_drake.analysis.certificate.certify`.
* :func:`synthesize_local` alternates that P-step with a K-step that, for the fixed ``P``,
  minimizes ``trace(X_i)`` over ``X_i <= P_i`` and ``K_i`` subject to the Schur-complement
  LMI of ``X_i >= Q_i + K_i' R_i K_i + A_cl,i' P_j A_cl,i`` for every ``j`` (docs/math.md,
  (G4)). The current ``K_i`` is feasible with ``X_i = P_i`` and any feasible new ``K_i``
  keeps the current ``P`` feasible in the next P-step, so the bound never increases. On a
  single linear mode this is Hewer's policy iteration and converges to the DARE. It starts
  from per-mode LQR gains (:func:`lqr_gains`), discounting the next-step terms when those
  admit no certificate and annealing the discount to 1. It is a local method and claims
  no optimality: its bound is at least the joint optimum of SDP1/SDP1* at ``x0``, and its
  ``sum_i trace(P_i^{-1})`` at most SDP2's optimum.
"""

import dataclasses
import time

import numpy as np
from pydrake.solvers import MathematicalProgram

from ..analysis.certificate import DEFAULT_TOLERANCE, CertificateOptions, certify
from ..errors import MethodError, ModelError, ShapeError
from ..model.cells import automatic_slabs, reachable_transitions, validate_slabs
from ..model.control import PiecewiseAffineControlLaw, lqr
from ..model.fingerprint import Fingerprint
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable
from ..sdp.solvers import SolveReport, make_options, make_solver, solver_status
from ..validation import flag, integer, real
from .results import GainCertificateResult, LocalSynthesisResult


def lqr_gains(pwa, Q, R):
    """Per-mode discrete LQR gains in our sign convention ``u = K_i x``.

    Each linear mode's ``(A_i, B_i, Q_i, R_i)`` goes to :func:`pwaqr_drake.model.control.lqr`
    (Drake's LQR). An affine mode
    (``c_i != 0``: its LQR would ignore the drift that moves its equilibrium off the origin)
    and a mode whose Riccati equation has no stabilizing solution take the gain of the first
    ``I0`` mode.

    Raises
    ------
    ModelError
        The first ``I0`` mode has no stabilizing LQR gain.
    """
    Q, R = pwa.per_mode_costs(Q, R)

    def gain(i):
        try:
            return lqr(pwa.A[i], pwa.B[i], Q[i], R[i]).K
        except ModelError:
            return None

    home = pwa.origin_modes[0]
    fallback = gain(home)
    if fallback is None:
        raise ModelError(f"mode {home} (contains the origin) has no stabilizing LQR gain: "
                         "(A, B) is not stabilizable or (A, Q^1/2) not detectable")
    gains = [None if np.any(pwa.c[i]) else gain(i) for i in range(pwa.num_modes)]
    return tuple(fallback if k is None else k for k in gains)


def _transitions(pwa, transitions):
    if isinstance(transitions, str):
        if transitions != "reachable":
            raise MethodError(f"transitions must be pairs or 'reachable'; got {transitions!r}")
        return reachable_transitions(pwa)
    return pwa.all_transitions() if transitions is None else pwa.check_transitions(transitions)


def _law(pwa, K, b):
    """The law ``u = K_i x + b_i``, validated (shapes by the law itself)."""
    law = PiecewiseAffineControlLaw(pwa, K, b)
    for i, (k, v) in enumerate(zip(law.K, law.b)):
        if not (np.all(np.isfinite(k)) and np.all(np.isfinite(v))):
            raise ModelError(f"mode {i}: the gain K or offset b has non-finite entries")
        if i in pwa.origin_modes and np.any(v):
            raise MethodError(f"mode {i}: b = {v} is nonzero but cell {i} contains the origin, "
                              "where V(0) = 0 and u(0) != 0 make the decrease condition (15) "
                              "fail; only I1 cells may carry an offset")
    return law


def _slab_modes(pwa, law, slabs):
    """The slabs of the modes certified with the S-procedure (module docstring)."""
    if slabs is not None:
        return validate_slabs(pwa, slabs)
    needed = [i for i in pwa.other_modes if np.any(pwa.c[i]) or np.any(law.b[i])]
    if not needed:
        return {}
    found = automatic_slabs(pwa)
    return {i: found[i] for i in needed}


def _check_x0(pwa, x0):
    if x0 is None:
        return None
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (pwa.num_states,):
        raise ShapeError(f"x0 must have shape ({pwa.num_states},); got {x0.shape}")
    pwa.mode_of(x0)
    return x0


def _lifted_maps(pwa, i, K_i, b_i):
    """``(step, lift, control)`` with ``x+ = step [x; 1]``, ``x = lift [x; 1]``,
    ``u = control [x; 1]``."""
    n = pwa.num_states
    step = np.hstack([pwa.A[i] + pwa.B[i] @ K_i, (pwa.B[i] @ b_i + pwa.c[i])[:, None]])
    lift = np.hstack([np.eye(n), np.zeros((n, 1))])
    return step, lift, np.hstack([K_i, b_i[:, None]])


class _LyapunovProgram:
    """The P-only SDP (G1)-(G3) of docs/math.md for fixed gains; ``discount < 1`` multiplies
    the next-step terms ``P_j`` by it (the annealing of :func:`synthesize_local`)."""

    def __init__(self, pwa, Q, R, law, transitions, slabs, x0, discount=1.0):
        n = pwa.num_states
        prog = MathematicalProgram()
        self.prog = prog
        self.P = [MatrixVariable(prog, n, n, symmetric=True, name=f"P{i}")
                  for i in range(pwa.num_modes)]
        self.multipliers = {}
        for i, P_i in enumerate(self.P):
            positive = AffineBlockMatrix([n])
            positive.add(0, 0, P_i)
            positive.bind(prog)
        for i, j in transitions:
            step, lift, control = _lifted_maps(pwa, i, law.K[i], law.b[i])
            stage = lift.T @ Q[i] @ lift + control.T @ R[i] @ control
            if i not in slabs:
                # (16): linear pair, so the row of the constant is zero; x block only.
                step, lift, stage = step[:, :n], lift[:, :n], stage[:n, :n]
            for p, slab in enumerate(slabs.get(i, (None,))):
                block = AffineBlockMatrix([len(stage)])
                block.add_constant(0, 0, -stage)
                block.add(0, 0, self.P[j], left=-discount * step.T, right=step)
                block.add(0, 0, self.P[i], left=lift.T, right=lift)
                if slab is not None:
                    multiplier = MatrixVariable(prog, 1, 1, name=f"lambda{i}_{j}_{p}")
                    prog.AddBoundingBoxConstraint(0.0, np.inf, multiplier.variables)
                    block.add_scaled(0, 0, multiplier, slab.matrix())
                    self.multipliers[(i, j, p)] = multiplier
                block.bind(prog)
        if x0 is None:
            for P_i in self.P:
                prog.AddLinearCost(P_i.coefficients(np.eye(n)), 0.0, P_i.variables)
        else:
            P_0 = self.P[pwa.mode_of(x0)]
            prog.AddLinearCost(P_0.coefficients(np.outer(x0, x0)), 0.0, P_0.variables)

    def values(self, result):
        P = tuple(0.5 * (v + v.T) for v in (P_i.value(result) for P_i in self.P))
        multipliers = {key: float(v.value(result)[0, 0]) for key, v in self.multipliers.items()}
        return P, multipliers


def _bound(pwa, P, x0):
    if x0 is None:
        return float(sum(np.trace(P_i) for P_i in P))
    return float(x0 @ P[pwa.mode_of(x0)] @ x0)


def _solve(prog, solver_name, solver, options, build_time):
    start = time.perf_counter()
    result = solver.Solve(prog, None, options)
    report = SolveReport(solver=solver_name, solution_result=result.get_solution_result().name,
                         status=solver_status(result), build_time=build_time,
                         solve_time=time.perf_counter() - start)
    return result, report


def _unsolved_message(report):
    return (f"solver {report.solver} found no PWQ certificate for these gains: "
            f"{report.solution_result} ({report.status}); infeasibility means no V = x'P_i x "
            "certifies them within S (the gains may not stabilize the switched closed loop)")


def _prepare(pwa, Q, R, K, b, transitions, slabs, x0, solver, solver_options, certificate):
    """The checked problem data; ``certificate`` (tolerance, samples_per_cell, seed) is
    checked here, before any solve, by :class:`CertificateOptions`."""
    CertificateOptions(**certificate)
    Q, R = pwa.per_mode_costs(Q, R)
    law = _law(pwa, K, b)
    x0 = _check_x0(pwa, x0)
    transitions = _transitions(pwa, transitions)
    slabs = _slab_modes(pwa, law, slabs)
    solver_name, solver_instance = make_solver(solver)
    options = make_options(solver_name, solver_instance, solver_options)
    return Q, R, law, x0, transitions, slabs, (solver_name, solver_instance, options)


def certify_gains(pwa, K, Q, R, b=None, x0=None, transitions=None, slabs=None, solver=None,
                  solver_options=None, tolerance=DEFAULT_TOLERANCE, samples_per_cell=200,
                  seed=0):
    """The tightest PWQ certificate ``V = x' P_i x`` of given gains, by an SDP in ``P`` alone.

    Solves (G1)-(G3) of docs/math.md: the decrease condition (16) for every pair of ``S``
    (for S-procedure modes the ``[x; 1]`` matrix of (15) minus ``lambda`` times each slab
    matrix of (9)), ``P_i >= 0``, minimizing ``sum_i trace(P_i)`` or, given ``x0``, the cost
    bound (14) ``x0' P_{i(x0)} x0``. Blocks are ``n x n`` (or ``(n + 1) x (n + 1)``). The
    result is checked by :func:`pwaqr_drake.analysis.certificate.certify`.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    K : sequence of (m, n) arrays
        One gain per mode, ``u = K_i x + b_i`` (the paper's sign).
    Q, R : array_like or sequence of array_like
        Cost matrices of (12), shared or one per mode.
    b : sequence of (m,) arrays, optional
        Offsets of a PWA law (26); zero when omitted; must be zero on ``I0`` cells.
    x0 : array_like, optional
        Minimize the bound from ``x0`` instead of ``sum_i trace(P_i)``.
    transitions : sequence of (int, int) or "reachable", optional
        The transition set ``S`` (all pairs when omitted).
    slabs : dict, optional
        ``{mode: [(F, f), ...]}`` for every ``I1`` mode (as
        :func:`pwaqr_drake.model.cells.validate_slabs`), applied to every ``I1`` mode. When
        omitted, the S-procedure is used only where (16) cannot hold, on the ``I1`` modes
        with an affine term ``c_i`` or offset ``b_i``, with
        :func:`pwaqr_drake.model.cells.automatic_slabs`.
    solver, solver_options
        As for :func:`pwaqr_drake.synthesize_pl` (through :mod:`pwaqr_drake.sdp.solvers`).
    tolerance, samples_per_cell, seed
        Of the certificate (:func:`pwaqr_drake.analysis.certificate.certify`).

    Returns
    -------
    GainCertificateResult
        ``success=False`` with the solver status when no certificate exists or the solve
        failed, or with the certificate's failures when it does not pass.

    Raises
    ------
    ShapeError
        A gain, offset, cost or ``x0`` has the wrong shape (naming the mode and matrix).
    ModelError
        Non-finite gains; no slab bounds an ``I1`` cell that needs one.
    MethodError
        An offset on an ``I0`` cell; an unknown solver or transition keyword.
    OptionError
        ``tolerance``, ``samples_per_cell`` or ``seed`` invalid
        (:class:`~pwaqr_drake.analysis.certificate.CertificateOptions`), or a bad solver option.
    """
    context = _Context(pwa, *_prepare(pwa, Q, R, K, b, transitions, slabs, x0, solver,
                                        solver_options, dict(tolerance=tolerance,
                                                             samples_per_cell=samples_per_cell,
                                                             seed=seed)))
    law, x0, transitions, slabs = context.law, context.x0, context.transitions, context.slabs
    P, multipliers, report = context.lyapunov_step(law)
    objective = "trace" if x0 is None else "x0"
    if P is None:
        return GainCertificateResult(
            K=law.K, b=law.b, P=(), objective=objective, bound=None, transitions=transitions,
            slabs=slabs, multipliers={}, report=report, certificate=None, success=False,
            message=_unsolved_message(report), law=None,
            fingerprint=Fingerprint.of(pwa, context.Q, context.R))
    certificate, success, message = context.judge(law, P, multipliers, report, tolerance,
                                                  samples_per_cell, seed)
    return GainCertificateResult(
        K=law.K, b=law.b, P=P, objective=objective, bound=_bound(pwa, P, x0),
        transitions=transitions, slabs=slabs, multipliers=multipliers, report=report,
        certificate=certificate, success=success, message=message,
        law=law if success else None, fingerprint=Fingerprint.of(pwa, context.Q, context.R))


def _gain_program(pwa, Q, R, i, P, successors, slabs, b_i, discount=1.0):
    """The K-step SDP (G4) of docs/math.md for mode ``i``: ``(prog, K)``.

    Completing the square in ``K`` turns each pair's condition into one LMI of size
    ``n + m`` (``n + 1 + m`` with a slab): ``H_j = R_i + B_i' P_j B_i`` carries the whole
    dependence on ``K``, so no ``n``-sized block for ``P_j`` is needed.
    """
    n, m = pwa.num_states, pwa.num_inputs
    prog = MathematicalProgram()
    X = MatrixVariable(prog, n, n, symmetric=True, name="X")
    K = MatrixVariable(prog, m, n, name="K")
    bound = AffineBlockMatrix([n])
    bound.add_constant(0, 0, P[i])
    bound.add(0, 0, X, left=-np.eye(n))
    bound.bind(prog)
    lifted = i in slabs
    size = n + 1 if lifted else n
    # Maps of [x; 1] (or x): gain_map z = x, so K~ = K gain_map + b offset_map.
    gain_map = np.eye(n, size)
    offset = np.outer(b_i, np.eye(1, size, n)) if lifted else np.zeros((m, n))
    drift = np.hstack([pwa.A[i], pwa.c[i][:, None]])[:, :size]
    B = pwa.B[i]
    for j in successors:
        next_value = discount * P[j]
        H = R[i] + B.T @ next_value @ B
        G = B.T @ next_value @ drift
        # (G4): [X~ + lambda S - N_j, *; H^1/2 (K~ - K*_j), I] >= 0
        K_star = -np.linalg.solve(H, G)
        N = gain_map.T @ Q[i] @ gain_map + drift.T @ next_value @ drift + G.T @ K_star
        H_half = np.linalg.cholesky(H).T
        for p, slab in enumerate(slabs.get(i, (None,))):
            block = AffineBlockMatrix([size, m])
            block.add(0, 0, X, left=gain_map.T, right=gain_map)
            block.add_constant(0, 0, -N)
            block.add(1, 0, K, left=H_half, right=gain_map)
            block.add_constant(1, 0, H_half @ (offset - K_star))
            block.add_constant(1, 1, np.eye(m))
            if slab is not None:
                multiplier = MatrixVariable(prog, 1, 1, name=f"lambda{j}_{p}")
                prog.AddBoundingBoxConstraint(0.0, np.inf, multiplier.variables)
                block.add_scaled(0, 0, multiplier, slab.matrix())
            block.bind(prog)
    prog.AddLinearCost(X.coefficients(np.eye(n)), 0.0, X.variables)
    return prog, K


class _Context:
    """The data of one problem and its solver, and the P-step and K-step on them; every
    solve's report is kept in ``spent``."""

    def __init__(self, pwa, Q, R, law, x0, transitions, slabs, solver):
        self.pwa, self.Q, self.R, self.law, self.x0 = pwa, Q, R, law, x0
        self.transitions, self.slabs = transitions, slabs
        self.solver_name, self.solver, self.options = solver
        self.spent = []

    def _solve(self, prog, start):
        result, report = _solve(prog, self.solver_name, self.solver, self.options,
                                time.perf_counter() - start)
        self.spent.append(report)
        return result, report

    def lyapunov_step(self, law, discount=1.0):
        """The P-only SDP: ``(P, multipliers, report)``, ``P`` None when unsolved."""
        start = time.perf_counter()
        program = _LyapunovProgram(self.pwa, self.Q, self.R, law, self.transitions, self.slabs,
                                   self.x0, discount)
        result, report = self._solve(program.prog, start)
        if not report.solved:
            return None, {}, report
        return (*program.values(result), report)

    def gain_step(self, law, P, discount=1.0):
        """New gains by (G4) for every mode; a mode whose SDP fails keeps its gain."""
        gains = []
        for i in range(self.pwa.num_modes):
            start = time.perf_counter()
            prog, K = _gain_program(self.pwa, self.Q, self.R, i, P,
                                    [j for a, j in self.transitions if a == i], self.slabs,
                                    law.b[i], discount)
            result, report = self._solve(prog, start)
            gains.append(K.value(result) if report.solved else law.K[i])
        return PiecewiseAffineControlLaw(self.pwa, gains, law.b)

    def bound(self, P):
        return _bound(self.pwa, P, self.x0)

    def judge(self, law, P, multipliers, report, tolerance, samples_per_cell, seed):
        """Certificate, success and message of a solved P-step (always checked)."""
        said = f"solver {report.solver} reported {report.solution_result} ({report.status})"
        sprocedure = {}
        for (i, j, p), value in multipliers.items():
            sprocedure.setdefault((i, j), []).append(value * self.slabs[i][p].matrix())
        certificate = certify(self.pwa, self.Q, self.R, law, P, self.transitions, sprocedure,
                              tolerance=tolerance, samples_per_cell=samples_per_cell, seed=seed)
        success = certificate.passed
        message = certificate.summary() if success else f"{said} but the {certificate.summary()}"
        return certificate, success, message

    def alternate(self, law, P, multipliers, report, discount, max_iterations, rtol, history):
        """K-step/P-step pairs from a solved P-step until the bound improves by less than
        ``rtol``; appends the bounds to ``history``. Returns the kept iterate and
        ``(iterations, converged)``."""
        iterations, converged = 0, False
        while iterations < max_iterations and not converged:
            candidate = self.gain_step(law, P, discount)
            new_P, new_multipliers, new_report = self.lyapunov_step(candidate, discount)
            iterations += 1
            if new_P is None:
                # The last P is feasible for the new gains, so this is a solver failure:
                # keep the last solved iterate.
                break
            last, bound = self.bound(P), self.bound(new_P)
            history.append(bound)
            converged = last - bound <= rtol * abs(last)
            # A bound above the last one is the solver's rounding; keep the better iterate.
            if bound <= last:
                law, P, multipliers, report = candidate, new_P, new_multipliers, new_report
        return (law, P, multipliers, report), (iterations, converged)

    def anneal(self, law):
        """A discount schedule from a certifiable discounted problem up to 1 (module
        docstring of :func:`synthesize_local`): the last iterate at discount 1 and the
        discounts used, or None and the discounts tried."""
        discounts = []
        discount = 0.5
        while True:
            discounts.append(discount)
            P, multipliers, report = self.lyapunov_step(law, discount)
            if P is not None:
                break
            if discount < MIN_DISCOUNT:
                return None, tuple(discounts)
            discount /= 2.0
        while discount < 1.0 and len(discounts) < MAX_DISCOUNTS:
            (law, P, multipliers, report), _ = self.alternate(
                law, P, multipliers, report, discount, ANNEAL_STEPS, ANNEAL_RTOL, [])
            for candidate in (1.0, discount + 0.5 * (1.0 - discount),
                              discount + 0.25 * (1.0 - discount)):
                discounts.append(candidate)
                found = self.lyapunov_step(law, candidate)
                if found[0] is not None:
                    P, multipliers, report = found
                    discount = candidate
                    break
            else:
                return None, tuple(discounts)
        if discount < 1.0:
            return None, tuple(discounts)
        return (law, P, multipliers, report), tuple(discounts)


#: Discounts of the annealing: it starts at 0.5 and halves down to MIN_DISCOUNT until the
#: start certifies; each level takes up to ANNEAL_STEPS K-steps (to ANNEAL_RTOL) before the
#: discount is raised, and at most MAX_DISCOUNTS P-steps are tried in all.
MIN_DISCOUNT = 1e-3
ANNEAL_STEPS = 5
ANNEAL_RTOL = 1e-3
MAX_DISCOUNTS = 40


def synthesize_local(pwa, Q, R, x0=None, initial_gains=None, b=None, transitions=None,
                     slabs=None, solver=None, solver_options=None, max_iterations=30, rtol=1e-6,
                     anneal=True, tolerance=DEFAULT_TOLERANCE, samples_per_cell=200, seed=0):
    """A PL (or PWA with fixed offsets) law by alternating P-steps and K-steps: local.

    Each iteration solves, for the current ``P``, the K-step SDP (G4) of docs/math.md per
    mode, then the P-only SDP (G1)-(G3) of :func:`certify_gains` for the new gains. The
    bound is non-increasing; the method stops when an iteration improves it by less than
    ``rtol`` (relative) or after ``max_iterations`` K-steps, and the last iterate is
    certified by :func:`pwaqr_drake.analysis.certificate.certify`. It is a *local* method
    (``local=True``): its bound is at least the joint optimum of SDP1/SDP1* from ``x0``, and
    no optimality is claimed. Each step needs only blocks of size ``n`` (P-step) and
    ``n + m`` (K-step, one small SDP per mode).

    *Annealing.* When the initial gains admit no certificate (per-mode LQR gains often do
    not survive the switching), the next-step terms are discounted by ``gamma < 1`` in both
    steps (docs/math.md): the start is certified at ``gamma = 0.5`` (halved until it is),
    the alternation runs a few K-steps at that discount, and ``gamma`` is raised (to 1, or
    half or a quarter of the way) as soon as the current gains certify there, until
    ``gamma = 1``. Only the certificate at ``gamma = 1`` counts.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : array_like or sequence of array_like
    x0 : array_like, optional
        Minimize the bound from ``x0`` (P-step objective) instead of ``sum_i trace(P_i)``.
    initial_gains : sequence of (m, n) arrays, optional
        Starting gains; :func:`lqr_gains` when omitted.
    b : sequence of (m,) arrays, optional
        Fixed offsets (zero on ``I0``), kept through the iteration.
    transitions, slabs, solver, solver_options, tolerance, samples_per_cell, seed
        As for :func:`certify_gains`.
    max_iterations : int
        K-steps at discount 1.
    rtol : float
    anneal : bool
        Use the discount annealing when the initial gains do not certify.

    Returns
    -------
    LocalSynthesisResult
        ``success=False`` when neither the initial gains nor the annealing give a
        certificate (give other ``initial_gains``), or the final certificate fails.

    Raises
    ------
    OptionError
        ``max_iterations`` not a non-negative integer, ``rtol`` negative or not finite,
        ``anneal`` not a bool, or a bad certificate option; and as :func:`certify_gains`.
    """
    max_iterations = integer(max_iterations, "max_iterations", minimum=0)
    rtol = real(rtol, "rtol", lower=0.0)
    anneal = flag(anneal, "anneal")
    if initial_gains is None:
        initial_gains = lqr_gains(pwa, Q, R)
    context = _Context(pwa, *_prepare(pwa, Q, R, initial_gains, b, transitions, slabs, x0,
                                        solver, solver_options,
                                        dict(tolerance=tolerance, samples_per_cell=samples_per_cell,
                                             seed=seed)))
    law = context.law
    P, multipliers, report = context.lyapunov_step(law)
    discounts = ()
    if P is None and anneal:
        found, discounts = context.anneal(law)
        if found is not None:
            law, P, multipliers, report = found
    history, iterations, converged = [], 0, False
    if P is not None:
        history.append(context.bound(P))
        (law, P, multipliers, report), (iterations, converged) = context.alternate(
            law, P, multipliers, report, 1.0, max_iterations, rtol, history)
    report = dataclasses.replace(report, build_time=sum(r.build_time for r in context.spent),
                                 solve_time=sum(r.solve_time for r in context.spent))

    def result(P, certificate, success, message):
        return LocalSynthesisResult(
            method="local P/K alternation", local=True, K=law.K, b=law.b, P=P,
            multipliers=multipliers, transitions=context.transitions, slabs=context.slabs,
            objective="trace" if x0 is None else "x0", bound=context.bound(P) if P else None,
            history=tuple(history), iterations=iterations, converged=converged,
            discounts=discounts, report=report, certificate=certificate, success=success,
            message=message, law=law if success else None,
            fingerprint=Fingerprint.of(pwa, context.Q, context.R))

    if P is None:
        reason = _unsolved_message(report)
        if discounts:
            reason += (f"; the discount annealing found no certifiable schedule (tried "
                       f"{', '.join(f'{d:.4g}' for d in discounts)})")
        return result((), None, False, "the initial gains: " + reason)
    certificate, success, message = context.judge(law, P, multipliers, report, tolerance,
                                                  samples_per_cell, seed)
    return result(P, certificate, success, message)
