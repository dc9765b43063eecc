"""The robust parts of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl` on an uncertainty set.

Given an :class:`~pwaqr_drake.model.uncertainty.UncertainPWA`, the synthesis imposes the
LMIs of every pair at every vertex model of its mode, sharing ``W_i``, ``Y_i`` and each
slab's multiplier (:class:`~pwaqr_drake.synthesis.formulation.Formulation` with
``models``), and its constraint LMIs at every vertex model with the successor rows
tightened by the additive terms (:func:`~pwaqr_drake.analysis.robust.robust_constraints`).
Why the vertices suffice for the whole polytope, and what the cost bound becomes, is in
``docs/math.md`` ("Robust certificates"). After the solve the certificate is checked at
every vertex and at sampled interior models (:func:`~pwaqr_drake.analysis.robust.
robust_certify`), and a constrained result's region is the robust one
(:func:`~pwaqr_drake.analysis.robust.robust_region`).
"""

from collections.abc import Sequence

import numpy as np

from ..analysis.certificate import Certificate, CertificateOptions, certify
from ..analysis.constraints import RegionConstraints
from ..analysis.region import CertifiedRegion
from ..analysis.robust import RobustRegion, robust_certify, robust_region
from ..errors import MethodError
from ..model.control import PiecewiseAffineControlLaw
from ..model.pwa import PiecewiseAffineSystem
from ..model.uncertainty import UncertainPWA
from . import constraint_lmis

__all__ = ["certify_law", "check_region", "robust_models"]


def certify_law(system: PiecewiseAffineSystem | UncertainPWA, Q, R,
                law: PiecewiseAffineControlLaw, P, transitions, sprocedure: dict | None,
                options: CertificateOptions, *, strict: bool) -> Certificate:
    """The post-solve certificate of the synthesis: :func:`~pwaqr_drake.analysis.certificate.
    certify` on a system, :func:`~pwaqr_drake.analysis.robust.robust_certify` on a set."""
    if isinstance(system, UncertainPWA):
        return robust_certify(system, Q, R, law.K, law.b, P, transitions, sprocedure, options,
                              strict=strict)
    return certify(system, Q, R, law, P, transitions, sprocedure, options, strict=strict)


def check_region(system: PiecewiseAffineSystem | UncertainPWA, law: PiecewiseAffineControlLaw,
                 P: Sequence[np.ndarray], transitions: Sequence[tuple[int, int]],
                 constraints: RegionConstraints, level: float,
                 gaps: tuple = ()) -> tuple[CertifiedRegion | RobustRegion, str]:
    """``(region, shortfall at level)`` of the synthesis: the exact region
    (:func:`~pwaqr_drake.synthesis.constraint_lmis.check_region`) on a system, the robust
    one (:func:`~pwaqr_drake.analysis.robust.robust_region`) on a set."""
    if not isinstance(system, UncertainPWA):
        return constraint_lmis.check_region(system, law, P, transitions, constraints, level,
                                            gaps)
    region = robust_region(system, law.K, P, transitions, constraints, gaps)
    return region, region.shortfall(level)


def _couples(system: PiecewiseAffineSystem, groups: list) -> bool:
    """Whether some mode of ``system`` links two of the decoupled ``groups``."""
    for g, (x, _) in enumerate(groups):
        others_x = np.concatenate([y for h, (y, _) in enumerate(groups) if h != g] or [[]])
        others_u = np.concatenate([v for h, (_, v) in enumerate(groups) if h != g] or [[]])
        others_x, others_u = others_x.astype(int), others_u.astype(int)
        for A, B in zip(system.A, system.B):
            if np.any(A[np.ix_(x, others_x)]) or np.any(B[np.ix_(x, others_u)]):
                return True
    return False


def robust_models(uncertain: UncertainPWA, transitions: Sequence | str | None,
                  groups: list) -> tuple[tuple[PiecewiseAffineSystem, ...], list]:
    """The vertex systems a robust synthesis imposes its LMIs on, and the groups: those
    decoupled on the nominal system if no vertex model links them, else one group.

    Raises
    ------
    MethodError
        ``transitions="reachable"``: one-step reachability of the nominal model says
        nothing about the other models (give the pairs, or all of them).
    """
    if isinstance(transitions, str):
        raise MethodError("a robust synthesis takes the transitions as pairs or all of them "
                          "(None): 'reachable' is computed on the nominal model only")
    models = tuple(uncertain.vertex_systems())
    if len(groups) > 1 and any(_couples(model, groups) for model in models):
        n, m = uncertain.nominal.num_states, uncertain.nominal.num_inputs
        groups = [(np.arange(n), np.arange(m))]
    return models, groups
