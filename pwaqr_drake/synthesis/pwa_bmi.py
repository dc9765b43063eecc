"""PWA controllers ``u = K_i x + b_i`` with full-form PWQ Lyapunov functions: Section IV.

The paper's BMIs (29) search ``(W, q, r, Y, b)`` for ``V(x) = x'P_i x + 2 q_i'x + r_i`` (27)
satisfying the decrease condition (28). The derivation in ``docs/pwa_controller.md`` shows:

* the first inequality of (29) is exactly (28) *for all* ``x in R^n`` (Schur complement and a
  congruence by ``diag(W_i, 1)``;
  :func:`~pwaqr_drake.synthesis.pwa_certificate.printed_29_block` builds it);
* so, like (17), it is infeasible for every contact system of interest: for a pair
  ``(k, k)`` of a mode with ``c_k != 0`` (or any cycle of ``S`` through it) and ``Q, R > 0``
  no ``(K, b, V)`` satisfies (28) on all of ``R^n`` (iterate the mode's affine map);
* the third and fourth lines of (29) neither imply ``V >= 0`` on the cell (``r_i`` is free)
  nor are needed for it. The exact condition, ``min_{X_i} V_i >= 0``, is by Lagrange duality
  of that convex QP the LMI ``[P_i, q_i + H'nu/2; *, r_i - h'nu] >= 0`` with ``nu >= 0``
  (cell ``H x <= h``), so the disjunction over ``h(i)`` is replaced by one convex condition;
* in P-space, (28) *with* the cell terms (the slab S-procedure of (9)/(20) and half-space
  multipliers) is a BMI in ``(P, q, r, multipliers) x (K, b)``: the domain information that
  the paper's conclusion says "cannot be incorporated" enters the P-space BMI linearly.

:func:`synthesize_pwa` solves that BMI locally by alternating two LMIs (``docs/pwa_controller.md``):
the *V-step* fixes ``(K, b)`` and minimizes the sum of ``V`` over objective points in
``(P, q, r, multipliers)``; the *K-step* fixes ``V`` and minimizes ``theta`` such that
``theta V`` is a certificate, in ``(K, b, multipliers, theta)``
(:mod:`pwaqr_drake.synthesis.pwa_steps`). Both start feasible at the previous iterate, so the
objective never increases; nothing more is claimed. The result is checked after the solve by
:func:`~pwaqr_drake.synthesis.pwa_certificate.certify_pwa`.
"""

import enum
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.common import RandomGenerator

from ..analysis.certificate import sample_cell
from ..errors import MethodError, OutsideDomainError, ShapeError
from ..model.cells import automatic_slabs, validate_slabs
from ..model.control import PiecewiseAffineControlLaw
from ..model.fingerprint import Fingerprint, check_result
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.quadratic import PiecewiseQuadratic
from ..sdp.solvers import make_options, make_solver
from .options import PWASynthesisOptions, pwa_synthesis_options
from .pl import synthesize_pl
from .pwa_certificate import cell_facets, certify_pwa
from .pwa_steps import k_step, v_step
from .results import PLSynthesisResult, PWASynthesisResult


class AlternationStep(str, enum.Enum):
    """The kind of an :class:`IterationRecord` (str values: they appear in reports)."""

    START = "start"
    V = "V"
    K = "K"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class IterationRecord:
    """One step of the alternation.

    Attributes
    ----------
    iteration : int
        0 for the start (the PL solution), then 1, 2, ...
    step : AlternationStep
        ``START``, ``V`` (Lyapunov step) or ``K`` (controller step).
    objective : float
        ``sum_k V(x_k)`` over the objective points after the step.
    theta : float or None
        The K-step's scale (``theta V`` certifies the new ``(K, b)``); None for V-steps.
    seconds : float
        Wall time of the step (build and solve).
    status : str
        Drake's solution result of the step's program.
    """

    iteration: int
    step: AlternationStep
    objective: float
    theta: float | None
    seconds: float
    status: str


def _default_points(pwa, count, seed):
    """``count`` seeded uniform samples of every cell within the domain."""
    generator = RandomGenerator(seed)
    points = [sample_cell(cell, pwa.domain, 1.0, count, generator) for cell in pwa.cells]
    return np.vstack([p for p in points if len(p)])


def _objective(pwa, points, P, q, r):
    V = PiecewiseQuadratic.lyapunov(P, q, r)
    return float(sum(V.value(x, i) for x, i in zip(points, pwa.modes_of(points))))


def synthesize_pwa(pwa: PiecewiseAffineSystem, Q: ArrayLike | Sequence[ArrayLike],
                   R: ArrayLike | Sequence[ArrayLike],
                   transitions: Sequence[tuple[int, int]] | None = None,
                   slabs: dict | None = None, *,
                   start: PLSynthesisResult | None = None,
                   options: PWASynthesisOptions | None = None,
                   **overrides) -> PWASynthesisResult:
    """Synthesize a PWA controller (26) with a full-form PWQ Lyapunov function (27).

    A local method for the BMI of (28) (module docstring, ``docs/pwa_controller.md``):
    starting from the PL solution ``start`` (``q = 0``, ``r = 0``, ``b = 0``), alternate the
    V-step and the K-step until the objective ``sum_k V(x_k)`` over the objective points
    improves by less than ``rtol`` (relative) or ``max_iterations`` K-steps were made. The
    objective never increases; the result is certified after the solve.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : array_like or sequence of array_like
        Cost matrices of (12), shared or one per mode.
    transitions : sequence of (int, int), optional
        ``S``; all pairs when omitted.
    slabs : dict, optional
        Slabs of the ``I1`` cells (as for :func:`synthesize_pl`); automatic when omitted.
    start : PLSynthesisResult, optional
        A certified PL solution; SDP2 (every ``c_i = 0``) or SDP2* otherwise when omitted.
    options : PWASynthesisOptions, optional
        The settings; the defaults when omitted.
    **overrides
        Fields of :class:`PWASynthesisOptions` by keyword (``cell_bounds=False``,
        ``affine=False``, ``max_iterations=``, ``objective_points=``, ``check_states=``,
        ``solver=``, ``certificate=CertificateOptions(...)``, ...; :func:`pwa_synthesis_options`).

    Returns
    -------
    PWASynthesisResult
        ``success`` only when every step solved and the certificate passed.

    Raises
    ------
    ShapeError
        ``objective_points`` or ``check_states`` of the wrong shape, or a
        ``positivity_facets`` entry naming a mode outside ``I1`` or a facet that does not exist.
    OutsideDomainError
        An objective point lies outside the domain.
    MethodError
        ``start`` is not a certified PL result, or the solver is unavailable.
    OptionError
        An invalid option.
    """
    pwa = as_system(pwa)
    settings = pwa_synthesis_options(options, **overrides)
    cell_bounds, affine = settings.cell_bounds, settings.affine
    max_iterations, rtol, solver = settings.max_iterations, settings.rtol, settings.solver
    Q, R = pwa.per_mode_costs(Q, R)
    n = pwa.num_states
    transitions = (pwa.all_transitions() if transitions is None
                   else pwa.check_transitions(transitions))
    facets = cell_facets(pwa)
    positivity = _check_positivity_facets(pwa, settings.positivity_facets, facets)
    if settings.objective_points is None:
        points = _default_points(pwa, settings.points_per_cell, settings.seed)
    else:
        points = _check_states(settings.objective_points, n, "objective_points")
        outside = np.flatnonzero(pwa.modes_of(points) < 0)
        if outside.size:
            raise OutsideDomainError(f"objective point {int(outside[0])} "
                                     f"({points[outside[0]]}) lies outside the domain")
    checks = (points if settings.check_states is None
              else _check_states(settings.check_states, n, "check_states"))
    if cell_bounds:
        slabs = automatic_slabs(pwa) if slabs is None else validate_slabs(pwa, slabs)
    else:
        slabs = {}
    solver_name, solver_instance = make_solver(solver)
    options = make_options(solver_name, solver_instance, settings.solver_options)
    if start is None:
        start = synthesize_pl(pwa, Q, R, method="SDP2" if pwa.is_linear else "SDP2*",
                              transitions=transitions, solver=solver)
    if getattr(start, "law", None) is None:
        raise MethodError("start must be a certified PLSynthesisResult "
                          f"({getattr(start, 'message', type(start).__name__)})")
    check_result(start, pwa, what="start")

    s = pwa.num_modes
    K, b = list(start.law.K), [np.zeros(pwa.num_inputs)] * s
    P, q, r = list(start.P), [np.zeros(n)] * s, [0.0] * s
    log = [IterationRecord(0, AlternationStep.START, _objective(pwa, points, P, q, r), None,
                           0.0, "start")]
    clock = time.perf_counter()

    def finish(message, sprocedure=None, success_possible=True):
        elapsed = time.perf_counter() - clock
        if not success_possible:
            return PWASynthesisResult(
                K=tuple(K), b=tuple(b), V=PiecewiseQuadratic.lyapunov(P, q, r),
                transitions=transitions, slabs=slabs, facets=facets, sprocedure={},
                objective_points=points, iterations=tuple(log), start=start,
                solve_time=elapsed, certificate=None, success=False, message=message,
                law=None, fingerprint=Fingerprint.of(pwa, Q, R))
        law = PiecewiseAffineControlLaw(pwa, K, b)
        certificate = certify_pwa(pwa, Q, R, law, P, q, r, transitions, sprocedure, facets,
                                  checks, settings.certificate)
        success = certificate.passed
        return PWASynthesisResult(
            K=tuple(K), b=tuple(b), V=PiecewiseQuadratic.lyapunov(P, q, r), transitions=transitions,
            slabs=slabs, facets=facets, sprocedure=sprocedure, objective_points=points,
            iterations=tuple(log), start=start, solve_time=elapsed, certificate=certificate,
            success=success, message=f"{message}; {certificate.summary()}",
            law=law if success else None, fingerprint=Fingerprint.of(pwa, Q, R))

    sprocedure = None
    # The gains the last successful V-step certified (restored if a later V-step fails).
    previous = (K, b)
    for iteration in range(1, max_iterations + 2):
        began = time.perf_counter()
        status, values = v_step(pwa, Q, R, K, b, transitions, slabs, facets, positivity,
                                 points, cell_bounds, affine, solver_instance, options)
        if values is None:
            log.append(IterationRecord(iteration, AlternationStep.V, float("nan"), None,
                                       time.perf_counter() - began, status))
            if sprocedure is None:
                return finish(f"the first V-step is infeasible ({status}): (28) has no "
                              "full-form certificate for the start controller"
                              + ("" if cell_bounds else " on all of R^n (printed (29))"),
                              success_possible=False)
            K, b = previous
            break
        P, q, r, sprocedure = values
        log.append(IterationRecord(iteration, AlternationStep.V, _objective(pwa, points, P, q, r), None,
                                   time.perf_counter() - began, status))
        improvement = log[-3].objective - log[-1].objective if len(log) >= 3 else np.inf
        if iteration > max_iterations or improvement <= rtol * abs(log[-1].objective):
            break
        began = time.perf_counter()
        status, values = k_step(pwa, Q, R, P, q, r, transitions, slabs, facets, cell_bounds,
                                 affine, solver_instance, options)
        theta = values[2] if values is not None else float("nan")
        log.append(IterationRecord(iteration, AlternationStep.K, log[-1].objective * theta
                                   if values is not None else float("nan"), theta,
                                   time.perf_counter() - began, status))
        if values is None or not theta < 1.0 - rtol:
            break
        previous = (K, b)
        K, b = values[0], values[1]
    return finish(f"{sum(1 for e in log if e.step is AlternationStep.K)} K-steps, objective "
                  f"{log[0].objective:.6g} -> {min(e.objective for e in log if e.step is AlternationStep.V):.6g}",
                  sprocedure)


def _check_states(states, n, name):
    states = np.atleast_2d(np.asarray(states, dtype=float))
    if states.ndim != 2 or states.shape[1] != n or not len(states):
        raise ShapeError(f"{name} must have shape (N, {n}); got {np.shape(states)}")
    return states


def _check_positivity_facets(pwa, chosen, facets):
    if chosen is None:
        return {}
    unknown = set(chosen) - set(pwa.other_modes)
    if unknown:
        raise ShapeError(f"positivity_facets names modes {sorted(unknown)}, which are not in "
                         f"I1 = {pwa.other_modes}")
    checked = {}
    for i, rows in chosen.items():
        rows = tuple(int(k) for k in rows)
        count = len(facets[i][1])
        if not rows or any(not 0 <= k < count for k in rows):
            raise ShapeError(f"mode {i}: positivity facets {rows} must be a nonempty subset of "
                             f"0..{count - 1} (the rows of cell_facets)")
        checked[i] = rows
    return checked
