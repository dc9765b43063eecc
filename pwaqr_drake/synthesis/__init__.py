"""The synthesis floor: certified controllers with their piecewise-quadratic ``V`` by SDP.

:mod:`.methods` names the paper's methods (SDP1-SDP4, starred, ``"stabilize"``);
:mod:`.pl` solves them for a PL law ``u = K_i x`` (Section III), with the constraint LMIs
of :mod:`.constraint_lmis` (sufficient for the certified region of
:mod:`pwaqr_drake.analysis.region`); :mod:`.gains` certifies given gains (an SDP in ``P``
alone) and :mod:`.local` improves them by a local P/K alternation; :mod:`.pwa_bmi`
alternates the convex steps of :mod:`.pwa_steps` for the BMIs (28)-(29) of a PWA law with a
full-form ``V`` (Section IV), checked by :mod:`.pwa_certificate`. Every result is certified
after its solve (:mod:`pwaqr_drake.analysis.certificate`).
"""

from .constraint_lmis import (add_constraint_lmis, cell_multipliers, check_region,
                              synthesis_constraints)
from .gains import GainCertificateResult, GainProblem, LocalSynthesisResult, certify_gains
from .local import LocalSynthesisOptions, lqr_gains, synthesize_local
from .methods import METHODS, Method, get_method
from .pl import PLSynthesisResult, cost_factor, decoupled_groups, preconditioner, synthesize_pl
from .pwa_bmi import (AlternationStep, IterationRecord, PWASynthesisOptions, PWASynthesisResult,
                      pwa_synthesis_options, synthesize_pwa)
from .pwa_certificate import (PWACertificate, cell_facets, certify_pwa, facet_choices,
                              minimizer_facets, printed_29_block)
from .pwa_steps import k_step, v_step

__all__ = [
    "METHODS", "AlternationStep", "GainCertificateResult", "GainProblem", "IterationRecord",
    "LocalSynthesisOptions", "LocalSynthesisResult", "Method", "PLSynthesisResult",
    "PWACertificate", "PWASynthesisOptions", "PWASynthesisResult", "add_constraint_lmis",
    "cell_facets", "cell_multipliers", "certify_gains", "certify_pwa", "check_region",
    "cost_factor", "decoupled_groups", "facet_choices", "get_method", "k_step", "lqr_gains",
    "minimizer_facets", "preconditioner", "printed_29_block", "pwa_synthesis_options",
    "synthesis_constraints", "synthesize_local", "synthesize_pl", "synthesize_pwa", "v_step",
]
