"""The synthesis floor: certified controllers with their piecewise-quadratic ``V`` by SDP.

:mod:`.methods` names the paper's methods (SDP1-SDP4, starred, ``"stabilize"``) and their
objectives; :mod:`.options` holds the solver and certificate settings of the routes;
:mod:`.results` the one type of their answers, :class:`CertifiedController` (a law with its
``V``, certificate and report) and one subclass per route. :mod:`.pl` solves the methods for
a PL law ``u = K_i x`` (Section III), posing each pass with :mod:`.formulation` in the
coordinates of :mod:`.coordinates`; :mod:`.gains` certifies given gains and improves them
locally (an SDP in ``P`` alone); :mod:`.pwa_bmi` alternates convex steps of the BMIs
(28)-(29) for a PWA law with a full-form ``V`` (Section IV). Every result is certified after
its solve (:mod:`pwaqr_drake.analysis.certificate`).
"""

from .coordinates import decoupled_groups, preconditioner
from .formulation import BlockKind, cost_factor
from .gains import certify_gains, lqr_gains, synthesize_local
from .methods import METHODS, Method, Objective, get_method
from .options import (PLSynthesisOptions, PWASynthesisOptions, pl_synthesis_options,
                      pwa_synthesis_options)
from .pl import synthesize_pl
from .pwa_bmi import (IterationRecord, PWACertificate, cell_facets, certify_pwa, facet_choices,
                      minimizer_facets, printed_29_block, synthesize_pwa)
from .results import (CertifiedController, GainCertificateResult, LocalSynthesisResult,
                      PLSynthesisResult, PWASynthesisResult)

__all__ = [
    "METHODS", "BlockKind", "CertifiedController", "GainCertificateResult", "IterationRecord",
    "LocalSynthesisResult", "Method", "Objective", "PLSynthesisOptions", "PLSynthesisResult",
    "PWACertificate", "PWASynthesisOptions", "PWASynthesisResult", "cell_facets",
    "certify_gains", "certify_pwa", "cost_factor", "decoupled_groups", "facet_choices",
    "get_method", "lqr_gains", "minimizer_facets", "pl_synthesis_options", "preconditioner",
    "printed_29_block", "pwa_synthesis_options", "synthesize_local", "synthesize_pl",
    "synthesize_pwa",
]
