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
the robust synthesis on an uncertainty set in :mod:`pwaqr_drake.synthesis.robust`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..analysis.constraints import RegionConstraints, check_gaps
from ..analysis.robust import robust_constraints
from ..errors import MethodError, ModelError, ShapeError
from ..model.cells import automatic_slabs, reachable_transitions, validate_slabs
from ..model.control import PiecewiseAffineControlLaw
from ..model.fingerprint import Fingerprint, check_result
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.quadratic import PiecewiseQuadratic
from ..model.uncertainty import UncertainPWA
from ..sdp.solvers import SolveReport, make_options, make_solver
from ..validation import real
from .constraint_lmis import cell_multipliers, synthesis_constraints
from .coordinates import condition_number, decoupled_groups, preconditioner, refine_gains
from .formulation import (Formulation, Passes, ProgressPrinter, SolvedPass, is_positive_definite,
                          lyapunov_and_gains)
from .methods import Method, check_arguments, get_method
from .options import PLSynthesisOptions, pl_synthesis_options
from .size import check_memory, estimate_memory
from .successor import pair_form, shared_modes
from .results import PLSynthesisResult
from .robust import add_invariance_lmis, certify_law, check_region, robust_models

__all__ = ["synthesize_pl"]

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
    problem = _Problem.prepare(pwa, Q, R, method, x0, transitions, slabs, options,
                               input_bounds, state_constraints, must_contain, region_level, gaps,
                               uncertain)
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


def _recentre(passes: Passes, problem: _Problem, solved: SolvedPass,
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


@dataclass(frozen=True, eq=False)
class _Problem:
    """What :func:`synthesize_pl` solves, validated once: the system, per-mode costs, the
    method record, ``x0``, ``S``, the slabs, the decoupled groups and the region
    constraints with their level."""

    pwa: PiecewiseAffineSystem
    Q: tuple
    R: tuple
    method: Method
    x0: np.ndarray | None
    transitions: tuple
    slabs: dict
    groups: list
    constraints: RegionConstraints
    level: float
    #: The gaps the user gave (checked): what the result records; ``constraints.gaps`` adds
    #: the parts of the domain in no cell (:func:`~pwaqr_drake.analysis.constraints.all_gaps`).
    gaps: tuple
    #: The modes whose pairs share a successor bound (:mod:`~pwaqr_drake.synthesis.successor`).
    shared: frozenset
    #: The uncertainty set of a robust synthesis and its vertex systems (else None, ()).
    uncertain: UncertainPWA | None = None
    models: tuple = ()
    rate: float | None = None

    @classmethod
    def prepare(cls, pwa: PiecewiseAffineSystem, Q: ArrayLike, R: ArrayLike, method: Method,
                x0: ArrayLike | None, transitions: Sequence | str | None, slabs: dict | None,
                options: PLSynthesisOptions, input_bounds: tuple | None,
                state_constraints: tuple | None,
                must_contain: ArrayLike | None, region_level: float | None,
                gaps: Sequence[tuple], uncertain: UncertainPWA | None = None) -> _Problem:
        x0 = check_arguments(pwa, method, x0, slabs)
        constraints, level = synthesis_constraints(pwa, method, x0, input_bounds,
                                                   state_constraints, must_contain, region_level,
                                                   gaps)
        Q, R = pwa.per_mode_costs(Q, R)
        if uncertain is not None and isinstance(transitions, str):
            robust_models(uncertain, transitions, [])      # refuses "reachable"
        if isinstance(transitions, str):
            if transitions != "reachable":
                raise MethodError(f"transitions must be pairs or 'reachable'; got {transitions!r}")
            transitions = reachable_transitions(pwa)
        transitions = (pwa.all_transitions() if transitions is None
                       else pwa.check_transitions(transitions))
        if method.cell_bounded:
            slabs = automatic_slabs(pwa) if slabs is None else validate_slabs(pwa, slabs)
        else:
            slabs = {}
        groups = (decoupled_groups(pwa, Q, R, x0, slabs, constraints.coupled_states(pwa))
                  if options.decouple else [(np.arange(pwa.num_states),
                                             np.arange(pwa.num_inputs))])
        models, shared = (), frozenset()
        if uncertain is not None:
            # The shared successor bound is written for one model per mode.
            models, groups = robust_models(uncertain, None, groups)
        else:
            shared = shared_modes(pwa, method, transitions, slabs, pair_form(options.pair_form))
        return cls(pwa, Q, R, method, x0, transitions, slabs, groups, constraints, level,
                   check_gaps(pwa, gaps), shared, uncertain, models, options.robust_rate)

    def seeded_multipliers(self, result: PLSynthesisResult | None) -> RegionConstraints | None:
        """The constraints with the cell multipliers of ``result`` (``multipliers_from``),
        or None without it."""
        if result is None:
            return None
        if not self.constraints.active:
            raise MethodError("multipliers_from seeds the cell multipliers of the constraint "
                              "LMIs; give input_bounds, state_constraints or must_contain")
        n, m, s = self.pwa.num_states, self.pwa.num_inputs, self.pwa.num_modes
        if not isinstance(result, PLSynthesisResult) or len(result.W) != s or len(result.Y) != s:
            raise ShapeError(f"multipliers_from must be a PLSynthesisResult with W and Y for "
                             f"each of the {s} modes")
        W, Y = result.W, result.Y
        for i, (w, y) in enumerate(zip(W, Y)):
            if np.shape(w) != (n, n) or np.shape(y) != (m, n):
                raise ShapeError(f"multipliers_from: mode {i} has W of shape {np.shape(w)} and "
                                 f"Y of shape {np.shape(y)}; this system needs ({n}, {n}) and "
                                 f"({m}, {n})")
            if not is_positive_definite(w):
                raise ModelError(f"multipliers_from: W of mode {i} is not positive definite")
        check_result(result, self.uncertain or self.pwa, what="multipliers_from")
        return cell_multipliers(self.pwa, self.constraints, W, Y, self.level)

    def formulation(self, T: Sequence[np.ndarray],
                    constraints: RegionConstraints | None = None) -> Formulation:
        constraints = constraints or self.constraints
        if self.uncertain is not None:
            constraints = robust_constraints(self.uncertain, constraints)
        formulation = Formulation(self.pwa, self.Q, self.R, self.method, self.x0,
                                  self.transitions, self.slabs, T, self.groups, constraints,
                                  self.level, self.models, self.shared)
        if self.uncertain is not None and self.rate is not None:
            add_invariance_lmis(formulation, self.uncertain, self.transitions, self.rate,
                                self.level)
        return formulation

    def failure(self, report: SolveReport, message: str, W: Sequence = (), Y: Sequence = (),
                gamma: float | None = None) -> PLSynthesisResult:
        return PLSynthesisResult(
            method=self.method.name, K=(), V=PiecewiseQuadratic.lyapunov(()), W=tuple(W),
            Y=tuple(Y), gamma=gamma,
            transitions=self.transitions, slabs=self.slabs, multipliers={}, margin=None,
            report=report, certificate=None, recentred=False, gains_refined=False,
            success=False, message=message, law=None, fingerprint=self.fingerprint())

    def fingerprint(self) -> Fingerprint:
        """What a result of this problem certifies: the system, the costs where the method
        certifies one, the constraints and the gaps."""
        costs = (self.Q, self.R) if self.method.certifies_cost else (None, None)
        c = self.constraints
        return Fingerprint.of(self.uncertain or self.pwa, *costs, input_bounds=(c.input_lower, c.input_upper),
                              state_constraints=(c.G, c.g), gaps=self.gaps)

    def certified(self, solved: SolvedPass, recentred: bool,
                  options: PLSynthesisOptions) -> PLSynthesisResult:
        """The result of a solved pass: its values checked, ``P`` and ``K`` recovered, the
        gains refined where that pays, the certificate (and region) checked."""
        method, report = self.method, solved.report
        W, Y, gamma = solved.W, solved.Y, solved.gamma
        said = f"solver {report.solver} reported {report.solution_result} ({report.status})"
        singular = [i for i, w in enumerate(W) if not is_positive_definite(w)]
        if singular:
            return self.failure(report, f"{said} but W_i is not (numerically) positive definite "
                                        f"for modes {singular}, so there is no P = W^-1: the "
                                        "solve is inaccurate, or the optimum sits at a singular "
                                        "W (is every mode stabilizable within S?)", W, Y, gamma)
        small = [key for key, value in solved.beta.items() if not value > 0]
        if small:
            return self.failure(report, f"{said} but the S-procedure multipliers beta of {small} "
                                        "are not positive", W, Y, gamma)
        if solved.margin is not None and not solved.margin > 0:
            return self.failure(report, f"{said} but the largest margin of the strict LMIs "
                                        f"(10)/(11) is t = {solved.margin:.3g} <= 0: no strictly "
                                        "feasible point exists", W, Y)
        scale = gamma if method.gamma_scaling else 1.0
        P, K = lyapunov_and_gains(scale, W, Y, solved.Wp, solved.formulation.T)
        multipliers = {key: scale / value for key, value in solved.beta.items()}
        sprocedure = {}
        for (i, j, p), value in multipliers.items():
            sprocedure.setdefault((i, j), []).append(value * self.slabs[i][p].matrix())
        if method.certifies_cost:
            check_Q, check_R = self.Q, self.R
        else:
            check_Q = tuple(np.zeros_like(q) for q in self.Q)
            check_R = tuple(np.zeros_like(r) for r in self.R)

        def check(gains):
            law = PiecewiseAffineControlLaw(self.pwa, gains)
            return law, certify_law(self.uncertain or self.pwa, check_Q, check_R, law, P,
                                    self.transitions, sprocedure, options.certificate,
                                    strict=not method.certifies_cost)

        law, certificate = check(K)
        gains_refined = False
        weights = (solved.formulation.gain_weights(solved.result, solved.Wp)
                   if options.refine and not method.feasibility_only
                   and not self.constraints.active
                   else None)
        if weights:
            refined_law, refined_certificate = check(
                refine_gains(self.pwa, self.R, K, P, self.transitions, weights))
            if refined_certificate.worst_pair_margin <= max(certificate.worst_pair_margin,
                                                            options.certificate.tolerance):
                law, certificate, gains_refined = refined_law, refined_certificate, True
                K = list(law.K)
                Y = [k @ w for k, w in zip(K, W)]
        success = certificate.passed
        message = certificate.summary() if success else f"{said} but the {certificate.summary()}"
        region = None
        if self.constraints.active and success:
            region, shortfall = self.region(law, P, self.level * scale)
            success = not shortfall
            message = (f"{message}; {region.summary()}" if success else
                       f"{said} and the {certificate.summary()}, but {shortfall}")
        elif self.constraints.gaps and success:
            # Parts of the domain lie in no cell (or gaps were given): V decreases only while
            # the state stays in the cells, so what is certified is the sublevel set of V whose
            # successors avoid every gap and stay in the domain.
            region, shortfall = self.region(law, P, 0.0)
            if not shortfall and not region.rho > 0:
                shortfall = ("every sublevel set of V has states whose successor lies in no cell "
                             f"(binding: cell {region.binding.mode}, {region.binding.row})")
            success = not shortfall
            message = (f"{message}; the cells leave parts of the domain uncovered, "
                       f"{region.summary()}" if success else
                       f"{said} and the {certificate.summary()}, but {shortfall}")
        return PLSynthesisResult(
            method=method.name, K=tuple(K), V=PiecewiseQuadratic.lyapunov(P), W=tuple(W),
            Y=tuple(Y), gamma=gamma,
            transitions=self.transitions, slabs=self.slabs, multipliers=multipliers,
            margin=solved.margin, report=report, certificate=certificate, recentred=recentred,
            gains_refined=gains_refined, success=success, message=message,
            law=law if success else None, region=region, fingerprint=self.fingerprint())

    def region(self, law: PiecewiseAffineControlLaw, P: Sequence[np.ndarray], level: float):
        """``(region, shortfall at level)``: the exact region, robust on an uncertainty set."""
        return check_region(self.uncertain or self.pwa, law, P, self.transitions,
                            self.constraints, level, self.constraints.gaps)
