"""The analysis floor: what a given law and ``V`` are worth, checked after any solve.

:mod:`.certificate` re-checks the decrease (16) and positivity of a PWQ ``V`` scale-free;
:mod:`.region` turns a certified ``V`` into the certified region (a sublevel set inside the
cells, the input bounds and the state constraints) and poses those constraints as LMIs for
synthesis; :mod:`.evaluation` runs closed loops from sampled initial states and summarizes
their costs (12).
"""

from .certificate import (CellSamples, Certificate, CertificateOptions, PairCheck,
                          certificate_options, certify, decrease_matrix, decrease_terms,
                          lyapunov_matrix, sample_cell, strict_margin)
from .evaluation import (ClosedLoopRuns, initial_states_in_box, initial_states_in_domain,
                         run_closed_loop)
from .region import (CertifiedRegion, ConstraintRow, LevelCandidate, RegionConstraints,
                     add_constraint_lmis, cell_multipliers, certified_region, check_gaps,
                     check_region, region_from_parts, synthesis_constraints)

__all__ = [
    "CellSamples", "Certificate", "CertificateOptions", "CertifiedRegion", "ClosedLoopRuns",
    "ConstraintRow", "LevelCandidate", "PairCheck", "RegionConstraints", "add_constraint_lmis",
    "cell_multipliers", "certificate_options", "certified_region", "certify", "check_gaps",
    "check_region", "decrease_matrix", "decrease_terms", "initial_states_in_box",
    "initial_states_in_domain", "lyapunov_matrix", "region_from_parts", "run_closed_loop",
    "sample_cell", "strict_margin", "synthesis_constraints",
]
