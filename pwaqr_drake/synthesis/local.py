"""A local P/K alternation for large systems: certified gains without the joint SDP.

:func:`synthesize_local` alternates the P-only SDP of :mod:`pwaqr_drake.synthesis.gains`
(the P-step) with a K-step that, for the fixed ``P``, minimizes ``trace(X_i)`` over
``X_i <= P_i`` and ``K_i`` subject to the Schur-complement LMI of
``X_i >= Q_i + K_i' R_i K_i + A_cl,i' P_j A_cl,i`` for every ``j`` (docs/math.md, (G4)). The
current ``K_i`` is feasible with ``X_i = P_i`` and any feasible new ``K_i`` keeps the current
``P`` feasible in the next P-step, so the bound never increases. On a single linear mode
this is Hewer's policy iteration and converges to the DARE. It starts from per-mode LQR
gains (:func:`lqr_gains`), discounting the next-step terms when those admit no certificate
and annealing the discount to 1. It is a local method and claims no optimality: its bound
is at least the joint optimum of SDP1/SDP1* at ``x0``, and its ``sum_i trace(P_i^{-1})`` at
most SDP2's optimum.
"""

import dataclasses
import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from pydrake.solvers import MathematicalProgram

from ..errors import ModelError
from ..model.control import PiecewiseAffineControlLaw, lqr
from ..model.fingerprint import Fingerprint
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.quadratic import PiecewiseQuadratic
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable
from ..sdp.solvers import SolveReport
from ..validation import with_overrides
from .cones import cross_terms
from .gains import GainProblem, unsolved_message
from .options import CERTIFICATE_HINT, LocalSynthesisOptions
from .results import LocalSynthesisResult


def lqr_gains(pwa: PiecewiseAffineSystem, Q: ArrayLike | Sequence[ArrayLike],
              R: ArrayLike | Sequence[ArrayLike]) -> tuple:
    """Per-mode discrete LQR gains in our sign convention ``u = K_i x``.

    Each linear mode's ``(A_i, B_i, Q_i, R_i)`` goes to :func:`pwaqr_drake.model.control.lqr`
    (Drake's LQR). An affine mode
    (``c_i != 0``: its LQR would ignore the drift that moves its equilibrium off the origin)
    and a mode whose Riccati equation has no stabilizing solution take the gain of the first
    ``I0`` mode.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : array_like or Sequence[array_like]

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


def _gain_program(pwa, Q, R, i, P, successors, slabs, b_i, discount=1.0, cone=None):
    """The K-step SDP (G4) of docs/math.md for mode ``i``: ``(prog, K)``.

    Completing the square in ``K`` turns each pair's condition into one LMI of size
    ``n + m`` (``n + 1 + m`` with a slab): ``H_j = R_i + B_i' P_j B_i`` carries the whole
    dependence on ``K``, so no ``n``-sized block for ``P_j`` is needed.

    ``cone = (G_i, {j: C_j})`` adds the cone S-procedure of docs/math.md ("Cone synthesis
    by alternation"): a new entrywise non-negative ``Lambda_j`` on the own cone's rows
    ``G_i`` and the cross term ``C_j (A_i + B_i K) + (.)'`` held at the P-step's multipliers
    (:func:`~pwaqr_drake.synthesis.cones.cross_terms`), linear in ``K``.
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
            elif cone is not None:
                rows, cross = cone
                multiplier = MatrixVariable(prog, len(rows), len(rows), symmetric=True,
                                            name=f"cone{j}")
                prog.AddBoundingBoxConstraint(0.0, np.inf, multiplier.variables)
                block.add(0, 0, multiplier, left=-rows.T, right=rows)
                if j in cross:
                    # The held cross term sym(C_j (A_i + B_i K)), C_j = G_i' Lambda_os G_j:
                    # a diagonal block is symmetrized with a factor 1/2, hence the 2.
                    block.add_constant(0, 0, -2.0 * cross[j] @ pwa.A[i])
                    block.add(0, 0, K, left=-2.0 * cross[j] @ B)
            block.bind(prog)
    prog.AddLinearCost(X.coefficients(np.eye(n)), 0.0, X.variables)
    return prog, K


class _Alternation(GainProblem):
    """A :class:`~pwaqr_drake.synthesis.gains.GainProblem` with the K-step (G4), the
    alternation of K-steps and P-steps, and the discount annealing."""

    successor_products = False

    def gain_step(self, law: PiecewiseAffineControlLaw, P: Sequence[np.ndarray],
                  discount: float = 1.0, multipliers: dict | None = None,
                  ) -> PiecewiseAffineControlLaw:
        """New gains by (G4) for every mode; a mode whose SDP fails keeps its gain."""
        gains = []
        for i in range(self.pwa.num_modes):
            start = time.perf_counter()
            cone = (None if i not in self.cones else
                    (self.cones[i], cross_terms(self.cones, i, multipliers or {})))
            prog, K = _gain_program(self.pwa, self.Q, self.R, i, P,
                                    [j for a, j in self.transitions if a == i], self.slabs,
                                    law.b[i], discount, cone)
            result, report = self.solve(prog, start)
            gains.append(K.value(result) if report.solved else law.K[i])
        return PiecewiseAffineControlLaw(self.pwa, gains, law.b)

    def alternate(self, law: PiecewiseAffineControlLaw, P: Sequence[np.ndarray], multipliers: dict,
                  report: SolveReport, discount: float, max_iterations: int, rtol: float,
                  history: list) -> tuple[tuple, tuple[int, bool]]:
        """K-step/P-step pairs from a solved P-step until the bound improves by less than
        ``rtol``; appends the bounds to ``history``. Returns the kept iterate and
        ``(iterations, converged)``."""
        iterations, converged = 0, False
        while iterations < max_iterations and not converged:
            candidate = self.gain_step(law, P, discount, multipliers)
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

    def anneal(self, law: PiecewiseAffineControlLaw) -> tuple[tuple | None, tuple]:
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


def synthesize_local(pwa: PiecewiseAffineSystem, Q: ArrayLike | Sequence[ArrayLike],
                     R: ArrayLike | Sequence[ArrayLike], x0: ArrayLike | None = None,
                     initial_gains: Sequence[ArrayLike] | None = None,
                     b: Sequence[ArrayLike] | None = None,
                     transitions: Sequence | str | None = None, slabs: dict | None = None, *,
                     cones: bool = False, options: LocalSynthesisOptions | None = None,
                     **overrides) -> LocalSynthesisResult:
    """A PL (or PWA with fixed offsets) law by alternating P-steps and K-steps: local.

    Each iteration solves, for the current ``P``, the K-step SDP (G4) of docs/math.md per
    mode, then the P-only SDP (G1)-(G3) of :func:`~pwaqr_drake.synthesis.gains.certify_gains`
    for the new gains. The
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
    transitions, slabs
        As for :func:`~pwaqr_drake.synthesis.gains.certify_gains`.
    cones : bool, optional
        The cone S-procedure of :func:`~pwaqr_drake.synthesis.gains.certify_gains` on every
        linear mode whose cell has facets through the origin (the modes of a complementarity
        system with ``c = 0``): the P-step pairs the own cone's rows with themselves and with
        the successor's, and the K-step holds the cross part fixed (docs/math.md, "Cone
        synthesis by alternation"), so the bound still never increases. This is the convex
        route to such laws: in the joint variables ``(W_i, Y_i)`` of
        :func:`~pwaqr_drake.synthesize_pl` the cone term ``W_i G' Lambda G W_i`` is bilinear.
    options : LocalSynthesisOptions, optional
        The settings (solver, iterations, annealing, certificate); the defaults when omitted.
    **overrides
        Fields of :class:`LocalSynthesisOptions` by keyword (``max_iterations=``, ``rtol=``,
        ``anneal=False``, ``solver=``, ``certificate=CertificateOptions(...)``, ...).

    Returns
    -------
    LocalSynthesisResult
        ``success=False`` when neither the initial gains nor the annealing give a
        certificate (give other ``initial_gains``), or the final certificate fails.

    Raises
    ------
    OptionError
        ``options`` is not a :class:`LocalSynthesisOptions` or an option is invalid
        (:class:`LocalSynthesisOptions`); and as
        :func:`~pwaqr_drake.synthesis.gains.certify_gains`.
    """
    pwa = as_system(pwa)
    settings = with_overrides(LocalSynthesisOptions, options, overrides, hint=CERTIFICATE_HINT)
    if initial_gains is None:
        initial_gains = lqr_gains(pwa, Q, R)
    context = _Alternation.prepare(pwa, Q, R, initial_gains, b, transitions, slabs, x0,
                                   settings.solver, settings.solver_options, cones=cones)
    law = context.law
    P, multipliers, report = context.lyapunov_step(law)
    discounts = ()
    if P is None and settings.anneal:
        found, discounts = context.anneal(law)
        if found is not None:
            law, P, multipliers, report = found
    history, iterations, converged = [], 0, False
    if P is not None:
        history.append(context.bound(P))
        (law, P, multipliers, report), (iterations, converged) = context.alternate(
            law, P, multipliers, report, 1.0, settings.max_iterations, settings.rtol, history)
    report = dataclasses.replace(report, build_time=sum(r.build_time for r in context.spent),
                                 solve_time=sum(r.solve_time for r in context.spent))

    def result(P, certificate, success, message):
        return LocalSynthesisResult(
            method="local P/K alternation", local=True, K=law.K, b=law.b,
            V=PiecewiseQuadratic.lyapunov(P),
            multipliers=multipliers, transitions=context.transitions, slabs=context.slabs,
            objective="trace" if x0 is None else "x0", bound=context.bound(P) if P else None,
            history=tuple(history), iterations=iterations, converged=converged,
            discounts=discounts, report=report, certificate=certificate, success=success,
            message=message, law=law if success else None,
            fingerprint=Fingerprint.of(pwa, context.Q, context.R))

    if P is None:
        reason = unsolved_message(report)
        if discounts:
            reason += (f"; the discount annealing found no certifiable schedule (tried "
                       f"{', '.join(f'{d:.4g}' for d in discounts)})")
        return result((), None, False, "the initial gains: " + reason)
    certificate, success, message = context.judge(law, P, multipliers, report,
                                                  settings.certificate)
    return result(P, certificate, success, message)
