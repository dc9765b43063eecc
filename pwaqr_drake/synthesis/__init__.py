"""The synthesis floor: certified controllers by SDP and BMI (Sections III and IV).

:mod:`.methods` names the paper's methods (SDP1-SDP4, starred, ``"stabilize"``) and their
objectives; :mod:`.options` holds the solver and certificate settings of the routes;
:mod:`.results` the one type of their answers, :class:`CertifiedController` (a law with its
``V``, certificate and report) and one subclass per route. :mod:`.pl` solves the methods for
a PL law ``u = K_i x`` (Section III), posing each pass with :mod:`.formulation` in the
coordinates of :mod:`.coordinates`, with the constraint LMIs of :mod:`.constraint_lmis`
(sufficient for the certified region of :mod:`pwaqr_drake.analysis.region`); :mod:`.gains`
certifies given gains (an SDP in ``P`` alone) and :mod:`.local` improves them by a local P/K
alternation; :mod:`.pwa_bmi` alternates the convex steps of :mod:`.pwa_steps` for the BMIs
(28)-(29) of a PWA law with a full-form ``V`` (Section IV), checked by
:mod:`.pwa_certificate`. Every result is certified after its solve
(:mod:`pwaqr_drake.analysis.certificate`).
"""

from .constraint_lmis import (add_constraint_lmis, cell_multipliers, check_region,
                              synthesis_constraints)
from .coordinates import decoupled_groups, preconditioner
from .formulation import BlockKind, cost_factor
from .gains import GainProblem, certify_gains
from .local import lqr_gains, synthesize_local
from .methods import METHODS, Method, Objective, get_method
from .options import (GainCertificateOptions, LocalSynthesisOptions, PLSynthesisOptions,
                      PWASynthesisOptions, pl_synthesis_options, pwa_synthesis_options)
from .pl import synthesize_pl
from .pwa_bmi import AlternationStep, IterationRecord, synthesize_pwa
from .pwa_certificate import (PWACertificate, cell_facets, certify_pwa, facet_choices,
                              minimizer_facets, printed_29_block)
from .pwa_steps import k_step, v_step
from .results import (CertifiedController, GainCertificateResult, LocalSynthesisResult,
                      PLSynthesisResult, PWASynthesisResult)

__all__ = [
    "METHODS", "AlternationStep", "BlockKind", "CertifiedController", "GainCertificateOptions",
    "GainCertificateResult",
    "GainProblem", "IterationRecord", "LocalSynthesisOptions", "LocalSynthesisResult", "Method",
    "Objective", "PLSynthesisOptions", "PLSynthesisResult", "PWACertificate",
    "PWASynthesisOptions", "PWASynthesisResult", "add_constraint_lmis", "cell_facets",
    "cell_multipliers", "certify_gains", "certify_pwa", "check_region", "cost_factor",
    "decoupled_groups", "facet_choices", "get_method", "k_step", "lqr_gains",
    "minimizer_facets", "pl_synthesis_options", "preconditioner", "printed_29_block",
    "pwa_synthesis_options", "synthesis_constraints", "synthesize_local", "synthesize_pl",
    "synthesize_pwa", "v_step",
]
