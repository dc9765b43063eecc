"""The synthesis floor: certified controllers with their piecewise-quadratic ``V`` by SDP.

:mod:`.methods` names the paper's methods (SDP1-SDP4, starred, ``"stabilize"``);
:mod:`.constraint_lmis` poses input bounds, state constraints and states to contain as LMIs
(sufficient for the certified region of :mod:`pwaqr_drake.analysis.region`); :mod:`.pl` solves them for a PL law ``u = K_i x`` (Section III); :mod:`.gains` certifies given
gains and improves them locally (an SDP in ``P`` alone); :mod:`.pwa_bmi` alternates convex
steps of the BMIs (28)-(29) for a PWA law with a full-form ``V`` (Section IV). Every result is
certified after its solve (:mod:`pwaqr_drake.analysis.certificate`).
"""

from .constraint_lmis import (add_constraint_lmis, cell_multipliers, check_region,
                              synthesis_constraints)
from .gains import (GainCertificateResult, LocalSynthesisResult, certify_gains, lqr_gains,
                    synthesize_local)
from .methods import METHODS, Method, get_method
from .pl import PLSynthesisResult, cost_factor, decoupled_groups, preconditioner, synthesize_pl
from .pwa_bmi import (AlternationStep, IterationRecord, PWASynthesisOptions, PWASynthesisResult,
                      pwa_synthesis_options, synthesize_pwa)
from .pwa_certificate import (PWACertificate, cell_facets, certify_pwa, facet_choices,
                              minimizer_facets, printed_29_block)

__all__ = [
    "METHODS", "AlternationStep", "GainCertificateResult", "IterationRecord", "LocalSynthesisResult", "Method",
    "PLSynthesisResult", "PWACertificate", "PWASynthesisOptions", "PWASynthesisResult",
    "add_constraint_lmis", "cell_facets", "cell_multipliers", "check_region", "certify_gains", "certify_pwa", "cost_factor", "decoupled_groups",
    "facet_choices", "get_method", "lqr_gains", "minimizer_facets", "preconditioner",
    "printed_29_block", "pwa_synthesis_options", "synthesis_constraints", "synthesize_local", "synthesize_pl",
    "synthesize_pwa",
]
