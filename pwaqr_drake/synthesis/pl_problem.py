"""The validated problem of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl`:
:class:`PLProblem` checks the arguments once (:meth:`PLProblem.prepare`), poses the SDP of a
pass (:meth:`PLProblem.formulation`) and turns a solved pass into a certified result or a
failure that says why (:meth:`PLProblem.certified`, :meth:`PLProblem.failure`). The passes
themselves (first, recentred, polish) and the retry of the hub form are in :mod:`.pl`.
"""

from __future__ import annotations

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
from ..model.pwa import PiecewiseAffineSystem
from ..model.quadratic import PiecewiseQuadratic
from ..model.uncertainty import UncertainPWA
from ..sdp.solvers import SolveReport
from .constraint_lmis import cell_multipliers, synthesis_constraints
from .coordinates import decoupled_groups, refine_gains
from .formulation import Formulation, SolvedPass, is_positive_definite, lyapunov_and_gains
from .methods import Method, check_arguments
from .options import PLSynthesisOptions
from .successor import SharedModes, pair_form, shared_modes
from .results import PLSynthesisResult
from .robust import add_invariance_lmis, certify_law, check_region, robust_models

__all__ = ["PLProblem"]


@dataclass(frozen=True, eq=False)
class PLProblem:
    """What :func:`~pwaqr_drake.synthesis.pl.synthesize_pl` solves, validated once: the
    system, per-mode costs, the method record, ``x0``, ``S``, the slabs, the decoupled groups
    and the region constraints with their level (the arguments of that function, checked by
    :meth:`prepare`)."""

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
                gaps: Sequence[tuple], uncertain: UncertainPWA | None = None) -> PLProblem:
        """The problem of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl`'s arguments, each
        checked (the errors of that function).

        Parameters
        ----------
        pwa, Q, R, method, x0, transitions, slabs, options, input_bounds, state_constraints
            As :func:`~pwaqr_drake.synthesis.pl.synthesize_pl` takes them (``method`` a
            :class:`~pwaqr_drake.synthesis.methods.Method`, ``options`` complete).
        must_contain, region_level, gaps
            Likewise.
        uncertain : UncertainPWA, optional
            The uncertainty set of a robust synthesis (``pwa`` its nominal model).
        """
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
        models, shared = (), SharedModes()
        if uncertain is not None:
            # The shared successor bound is written for one model per mode.
            models, groups = robust_models(uncertain, None, groups)
        else:
            shared = shared_modes(pwa, method, transitions, slabs, pair_form(options.pair_form))
        return cls(pwa, Q, R, method, x0, transitions, slabs, groups, constraints, level,
                   check_gaps(pwa, gaps), shared, uncertain, models, options.robust_rate)

    def seeded_multipliers(self, result: PLSynthesisResult | None) -> RegionConstraints | None:
        """The constraints with the cell multipliers of ``result`` (``multipliers_from``),
        or None without it.

        Parameters
        ----------
        result : PLSynthesisResult or None
        """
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
        """The SDP of one pass in the coordinates ``T``.

        Parameters
        ----------
        T : sequence of ndarray
            Per mode, ``W_i = T_i W'_i T_i'``.
        constraints : RegionConstraints, optional
            With cell multipliers; the problem's own when omitted.
        """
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
        """An unsuccessful result that says why.

        Parameters
        ----------
        report : SolveReport
        message : str
        W, Y : sequence of ndarray, optional
            The solver's values, when there are any.
        gamma : float, optional
        """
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
        gains refined where that pays, the certificate (and region) checked.

        Parameters
        ----------
        solved : SolvedPass
        recentred : bool
            Whether ``solved`` is a recentred pass (recorded).
        options : PLSynthesisOptions
        """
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
        """``(region, shortfall at level)``: the exact region, robust on an uncertainty set.

        Parameters
        ----------
        law : PiecewiseAffineControlLaw
        P : sequence of ndarray
        level : float
        """
        return check_region(self.uncertain or self.pwa, law, P, self.transitions,
                            self.constraints, level, self.constraints.gaps)
