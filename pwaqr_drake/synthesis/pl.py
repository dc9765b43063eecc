"""Piecewise-linear controller synthesis by SDP: Section II-B and Section III.

Every method solves LMIs in ``W_i = P_i^{-1}`` and ``Y_i = K_i W_i`` (one block per pair
``(i, j)`` of the transition set ``S``, and per slab for cell-bounded pairs) and returns the
PL controller ``u = K_i x`` with the piecewise-quadratic Lyapunov function ``V = x' P_i x``:

* ``"SDP1"``, eq. (18): minimize ``gamma`` with ``[gamma, x0'; x0, W_{i(0)}] >= 0`` and (17);
  ``gamma`` bounds the cost from ``x0`` (Lemma 2).
* ``"SDP2"``, eq. (23): maximize ``trace(sum_i W_i)`` subject to (17); independent of ``x0``.
  For a linear system it returns the DARE solution (Conjecture 1).
* ``"SDP3"``, eq. (24): the feasibility problem of (17). Its answer is whatever interior
  point the solver returns, so its cost is solver dependent.
* ``"SDP4"``, eq. (25): ``P_i = gamma W_i^{-1}``, minimize ``gamma`` with (22).
* ``"SDP1*"`` ... ``"SDP4*"``: the same objectives with the cell-bounded LMIs, (19) for pairs
  leaving an ``I0`` cell and (20) for each slab of an ``I1`` cell ((21) for SDP1*).
* ``"stabilize"``: the feasibility SDP of Section II-B, (11) on ``I0`` and (10) on ``I1``,
  with the strict inequalities imposed as ``>= t I``; ``t`` is maximized under the
  normalization ``W_i <= I`` and reported as the margin (``t <= 0`` means no strictly
  feasible point exists). It certifies stability only, not a cost.

(17) has a zero diagonal entry in the row of ``a_i``, so it is infeasible for any pair whose
mode has ``a_i != 0``; the unstarred methods therefore require ``c_i = 0`` in
every mode, and that row and column are dropped. ``Q_i^{1/2}`` is replaced by a factor
``C_i`` with ``C_i' C_i = Q_i`` and ``rank(Q_i)`` rows, which leaves the LMI equivalent and
smaller. (20) prints its (3,3) block as ``*``; it is ``beta (f f' - 1)`` as in (10). With a
one-row ``F`` (a slab, :mod:`pwaqr_drake.model.cells`) (20) is exactly equivalent to the
S-procedure condition (9) with cost, ``M15 - (1/beta) S <= 0``. We give each pair and slab
its own multiplier ``beta_ijp`` (the paper writes ``beta_ip``, shared over ``j``; separate
multipliers are equally valid and less conservative). For SDP4* the multiplier in P-space
is ``gamma / beta``.

Numerics (docs/math.md, "Numerics: how SDP2 reaches the DARE to 1e-8"). The solver's
accuracy is absolute in ``W``, so after a first solve the variables are recentred,
``W_i = T_i W'_i T_i'`` with ``T_i`` the Cholesky factor of the first ``W_i`` (a bijection of
the feasible set: the optimum is unchanged, the new ``W' ~ I`` well conditioned), and each
``K_i`` is refined in P-space from the complementarity condition with the solver's duals,
kept only when its certificate is at least as good. A result whose certificate fails only
its decrease checks, by at most :data:`POLISH_WITHIN` tolerances, is solved once more,
recentred at its own solution, and certified again; a near miss that survives says what to
try in its message.

The SDP of a pass is :class:`~pwaqr_drake.synthesis.formulation.Formulation`; the groups,
the preconditioner and the gain refinement are in :mod:`pwaqr_drake.synthesis.coordinates`;
the robust synthesis on an uncertainty set in :mod:`pwaqr_drake.synthesis.robust`; the
validated problem and its certification in :mod:`pwaqr_drake.synthesis.pl_problem`.

The hub form (:mod:`pwaqr_drake.synthesis.successor`, "A common bound") is sufficient, not
exact: where ``pair_form="auto"`` chose it and the result is not certified, the synthesis is
solved once more in the exact shared form (when its memory estimate is within the limit), and
the message says so.
"""
from __future__ import annotations

import dataclasses

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MethodError, ProblemTooLargeError
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.uncertainty import UncertainPWA
from ..sdp.solvers import make_options, make_solver
from ..validation import real
from .constraint_lmis import cell_multipliers
from .coordinates import condition_number, preconditioner
from .formulation import Passes, ProgressPrinter, SolvedPass, is_positive_definite
from .methods import Method, get_method
from .options import PLSynthesisOptions, pl_synthesis_options
from .pl_problem import PLProblem
from .size import check_memory, estimate_memory
from .successor import PairForm, SharedModes, pair_form
from .results import PLSynthesisResult

__all__ = ["solve_problem", "synthesize_pl"]

#: Scales ``s`` tried in turn for the first pass, in the variables ``W' = s W``, until the
#: solver reports a solution.
INITIAL_SCALES = (1.0, 10.0, 0.1, 100.0, 0.01)

#: A first pass whose recentred solution ``W'_i`` has a condition number above this is
#: solved again, recentred at its own solution (module docstring): below it the solver's
#: absolute accuracy in ``W'`` is already a relative accuracy in ``P``.
RECENTRE_ABOVE = 100.0


def synthesize_pl(pwa: PiecewiseAffineSystem, Q: ArrayLike, R: ArrayLike,
                  method: str | Method = "SDP2", x0: ArrayLike | None = None,
                  transitions: Sequence[tuple[int, int]] | str | None = None,
                  slabs: dict | None = None, *, input_bounds: tuple | None = None,
                  state_constraints: tuple | None = None, must_contain: ArrayLike | None = None,
                  region_level: float | None = None, gaps: Sequence[tuple] = (),
                  multipliers_from: PLSynthesisResult | None = None,
                  options: PLSynthesisOptions | None = None,
                  **overrides) -> PLSynthesisResult:
    """Synthesize a PL control law ``u = K_i x`` and PWQ Lyapunov function by SDP.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem or UncertainPWA
        For the unstarred methods every mode must have ``c_i = 0`` (module docstring). An
        :class:`~pwaqr_drake.model.uncertainty.UncertainPWA` makes the synthesis robust
        (:mod:`pwaqr_drake.synthesis.robust`): no gain refinement, ``transitions`` pairs or
        None, the certificate checked on the whole set, the region the robust one.
    Q, R : array_like or sequence of array_like
        Cost matrices of (12), shared or one per mode (ignored by ``"stabilize"`` beyond
        their validation).
    method : str or Method
        One of :data:`pwaqr_drake.synthesis.methods.METHODS`: ``"SDP1"``-``"SDP4"``,
        ``"SDP1*"``-``"SDP4*"``, ``"stabilize"``.
    x0 : array_like, optional
        Initial state; required by SDP1/SDP4 (and starred), refused by the others.
    transitions : sequence of (int, int) or "reachable", optional
        The transition set ``S``: all pairs when omitted, or computed by one-step
        reachability (:func:`pwaqr_drake.model.cells.reachable_transitions`).
    slabs : dict, optional
        ``{mode: [(F, f), ...]}`` for every ``I1`` mode (cell-bounded methods only); computed
        by :func:`pwaqr_drake.model.cells.automatic_slabs` when omitted.
    input_bounds : (array_like, array_like), optional
        ``(u_min, u_max)`` (shape ``(m,)`` each, entries may be infinite) to hold on the
        certified region.
    state_constraints : (array_like, array_like), optional
        ``(G, g)``: ``G x <= g`` to hold on the certified region.
    must_contain : array_like, optional
        States, shape ``(p, n)``, that must lie in the certified region. With any of these
        three the constraint LMIs of :func:`pwaqr_drake.synthesis.constraint_lmis.add_constraint_lmis` are
        added (sufficient, not necessary: ``docs/math.md``), the recentred pass is always solved
        (it carries the cell multipliers of :func:`pwaqr_drake.synthesis.constraint_lmis.cell_multipliers`),
        the gain refinement is skipped (its complementarity condition ignores them), and
        ``success`` also requires the exact region
        (:func:`pwaqr_drake.analysis.region.certified_region`, in ``region``) to reach the level
        (``region_level``, or ``gamma`` for SDP4) and to contain ``must_contain``.
    region_level : float, optional
        The level ``rho`` of ``V`` whose sublevel set the constraint LMIs certify, for the
        methods with ``P_i = W_i^{-1}`` (1 when omitted). Refused for SDP4/SDP4*, whose
        level is their ``gamma`` (``P_i = gamma W_i^{-1}``): minimizing ``gamma`` with
        ``x0`` and ``must_contain`` in ``{V <= gamma}`` is the natural constrained problem.
    gaps : sequence of (array_like, array_like), optional
        Polyhedra ``(H, h)`` of the domain that lie in no cell (e.g.
        :func:`pwaqr_drake.systems.box_valkyrie.cone_gaps`): the post-solve region check
        then also bounds the region by them (:func:`pwaqr_drake.analysis.region.certified_region`),
        and the passes that have cell multipliers (the recentred one; the first with
        ``multipliers_from``) keep the successors of each piece out of them
        (:func:`pwaqr_drake.synthesis.constraint_lmis.add_constraint_lmis`). The parts of the domain in no
        cell that the cover check finds
        (:meth:`pwaqr_drake.PiecewiseAffineSystem.uncovered_pieces`) are added to them.
    multipliers_from : PLSynthesisResult, optional
        A previous result on the same system (``MismatchError`` otherwise; e.g. with a
        smaller state to contain) whose ``(W, Y)`` gives the cell multipliers of the *first* pass
        (:func:`pwaqr_drake.synthesis.constraint_lmis.cell_multipliers`; without it the first pass imposes
        every constraint row on the whole ellipsoid of each piece). This is continuation: a
        sequence of growing constraint sets, each seeded by the last certified solution,
        reaches problems whose first pass is infeasible without multipliers
        (``docs/math.md``, "Cell multipliers"). Seeded with its own solution the same
        problem's first pass is feasible at that solution (up to the constraint margin), so its
        optimum can only improve (for a gap row, only where its multipliers' cap does not
        bind: ``docs/math.md``).
        Only with constraints.
    options : PLSynthesisOptions, optional
        How to solve and check: the solver and its options, ``refine``, ``precondition``,
        ``decouple``, ``verbose`` and the ``certificate`` settings (its tolerance, samples per
        cell and seed); the defaults when omitted.
    **overrides
        Fields of :class:`~pwaqr_drake.synthesis.options.PLSynthesisOptions` by keyword
        (``solver="scs"``, ``refine=False``, ``certificate=CertificateOptions(...)``, ...).

    Returns
    -------
    PLSynthesisResult
        ``success`` is True only if the solver succeeded and the certificate passed; a
        failed solve comes back with ``success=False``, the solver status and the reason.

    Raises
    ------
    MethodError
        Unknown method, an affine mode given to an unstarred method, ``x0`` missing, zero or
        superfluous, slabs given to an unstarred method, solver unavailable, constraints
        given to ``"stabilize"`` or with a bound the origin does not satisfy strictly.
    ShapeError, ModelError
        Badly shaped or inconsistent constraints.
    ProblemTooLargeError
        The estimated memory (:mod:`~pwaqr_drake.synthesis.size`) is above
        ``memory_limit``: refused before anything is built.
    OptionError
        An invalid or unknown option
        (:class:`~pwaqr_drake.synthesis.options.PLSynthesisOptions`), ``region_level`` not a
        finite real number, a bad solver option.
    """
    uncertain = pwa if isinstance(pwa, UncertainPWA) else None
    pwa = as_system(pwa if uncertain is None else uncertain.nominal)
    method = get_method(method)
    options = pl_synthesis_options(options, **overrides)
    if uncertain is not None:
        # The refinement completes the square of the nominal model's decrease matrices.
        options = dataclasses.replace(options, refine=False)
    elif options.robust_rate is not None:
        raise MethodError("robust_rate goes with an uncertainty set: give an UncertainPWA")
    if region_level is not None:
        # Its sign is the constraints' check (synthesis_constraints: MethodError).
        region_level = real(region_level, "region_level")
    problem = PLProblem.prepare(pwa, Q, R, method, x0, transitions, slabs, options,
                                input_bounds, state_constraints, must_contain, region_level,
                                gaps, uncertain)
    result = solve_problem(problem, options, multipliers_from)
    if (result.success or not problem.shared.hub
            or pair_form(options.pair_form) is not PairForm.AUTO):
        return result
    # The common U is sufficient only (successor.py): the exact shared form may succeed.
    exact = dataclasses.replace(problem, shared=SharedModes(problem.shared, hub=False))
    said = f"the hub form (pair_form='auto') failed: {result.message}; "
    try:
        retry = solve_problem(exact, options, multipliers_from)
    except ProblemTooLargeError as error:
        return dataclasses.replace(result, message=f"{said}the shared form was not retried: "
                                                   f"{error}")
    return dataclasses.replace(retry, message=f"{said}retried in the shared form: "
                                              f"{retry.message}")


def solve_problem(problem: PLProblem, options: PLSynthesisOptions,
                  multipliers_from: PLSynthesisResult | None = None) -> PLSynthesisResult:
    """The passes of :func:`synthesize_pl` on a prepared problem: the first (rescaled until
    the solver reports a solution), the recentred one where it pays, and the polish of a
    near miss (module docstring); the certified result or the failure that says why.

    Parameters
    ----------
    problem : PLProblem
    options : PLSynthesisOptions
    multipliers_from : PLSynthesisResult, optional
        As :func:`synthesize_pl` takes it.

    Raises
    ------
    ProblemTooLargeError
        The estimated memory is above ``options.memory_limit``.
    """
    pwa, method = problem.pwa, problem.method
    check_memory(estimate_memory(pwa, method, problem.transitions, problem.slabs, problem.groups,
                                 problem.shared), options.memory_limit,
                 f"{method.name} on {len(problem.transitions)} transitions")
    after = options.progress_after
    printer = None if after is None else ProgressPrinter(after)
    solver_name, solver_instance = make_solver(options.solver, progress=printer)
    passes = Passes(problem, solver_name, solver_instance,
                    make_options(solver_name, solver_instance, options.solver_options), printer)

    T0 = (preconditioner(problem.pwa, problem.Q, problem.R, problem.groups)
          if options.precondition else [np.eye(pwa.num_states)] * pwa.num_modes)
    # Interior-point solvers are sensitive to the scale of W (the SDP1* pendulum fails at
    # W' = W and solves at W' = 100 W); on a failed pass, rescale and retry. A pass that is
    # solved but flagged inaccurate is kept: the recentred pass sharpens it and the
    # certificate judges it (retrying it cost the box Valkyrie 5x for nothing).
    first = problem.seeded_multipliers(multipliers_from)
    for scale in INITIAL_SCALES:
        solved = passes.solve("first", [t / np.sqrt(scale) for t in T0], scale=scale,
                              constraints=first)
        if solved.report.solved:
            break
    if not solved.report.solved:
        note = ("; the constraint LMIs (input_bounds, state_constraints, must_contain) are "
                "sufficient conditions and may make the problem infeasible"
                if problem.constraints.active and solved.infeasible
                else "")
        return problem.failure(solved.report, f"solver {solver_name} failed: "
                                              f"{solved.report.solution_result} "
                                              f"({solved.report.status}){note}")
    recentred = False
    refine = options.refine and not method.feasibility_only
    if (refine and all(is_positive_definite(w) for w in solved.W)
            and (problem.constraints.active
                 or max(condition_number(w) for w in solved.Wp) > RECENTRE_ABOVE)):
        solved, recentred = _recentre(passes, problem, solved, "recentred")
    result = problem.certified(solved, recentred, options)
    if not (refine and _near_miss(result, options.certificate.tolerance)):
        return result
    # A near miss: one more pass recentred at the solution, whose coordinates make the
    # solver's absolute accuracy a relative one in P (module docstring, "Polish").
    polished, again = _recentre(passes, problem, solved, "polish")
    if again:
        result = problem.certified(polished, True, options)
    if result.success:
        return result
    return dataclasses.replace(result, message=result.message + POLISH_ADVICE)


#: A certificate that fails only its decrease checks, by at most this many times its
#: tolerance, is a near miss that a recentred pass usually removes (the spring-wall SDP1*
#: from x0 = (-0.617, 0.605) misses by 65 tolerances and passes, recentred, at 5e-11).
POLISH_WITHIN = 100.0

#: What the message of a near miss that the polish did not remove suggests.
POLISH_ADVICE = ("; a polishing pass recentred at the solution did not remove this near "
                 "miss: try precondition=False (or True), another solver (solver=), "
                 "another method (SDP2 and the starred methods are better conditioned), or "
                 "fewer transitions (transitions='reachable')")


def _near_miss(result: PLSynthesisResult, tolerance: float) -> bool:
    """Whether ``result`` failed only its certificate's decrease checks, by at most
    :data:`POLISH_WITHIN` tolerances (and ``P_i > 0``)."""
    certificate = result.certificate
    if result.success or certificate is None or certificate.passed:
        return False
    worst = max(certificate.worst_pair_margin, np.nan_to_num(certificate.worst_sample,
                                                              nan=-np.inf))
    return (all(ratio > 0 for ratio in certificate.lyapunov)
            and worst <= POLISH_WITHIN * max(tolerance, np.finfo(float).eps))


def _recentre(passes: Passes, problem: PLProblem, solved: SolvedPass,
              kind: str) -> tuple[SolvedPass, bool]:
    """A pass posed in the coordinates of ``solved`` (``T_i = chol(W_i)``), with the cell
    multipliers of ``solved`` where there are constraints: ``(pass, True)`` when it is
    solved, else ``(solved, False)`` with the new pass's record in the report."""
    if not all(is_positive_definite(w) for w in solved.W):
        return solved, False
    constraints = (cell_multipliers(problem.pwa, problem.constraints, solved.W, solved.Y,
                                    problem.level)
                   if problem.constraints.active else None)
    second = passes.solve(kind, [np.linalg.cholesky(0.5 * (w + w.T)) for w in solved.W],
                          constraints=constraints)
    if second.report.solved:
        return second, True
    # A failed pass leaves the previous, still valid, solution in place; the report keeps
    # that pass's status and lists all passes.
    return dataclasses.replace(solved, report=dataclasses.replace(
        second.report, solution_result=solved.report.solution_result,
        status=solved.report.status)), False


