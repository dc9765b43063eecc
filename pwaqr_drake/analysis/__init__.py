"""The analysis floor: what a given law and ``V`` are worth, checked after any solve.

:mod:`.certificate` re-checks the decrease (16) and positivity of a PWQ ``V`` scale-free;
:mod:`.constraints` holds the input bounds, state constraints and gaps as rows of each cell;
:mod:`.region` turns a certified ``V`` into the certified region (a sublevel set inside the
cells and within those rows); :mod:`.evaluation` runs closed loops from sampled initial
states and summarizes their costs (12).
"""

from .certificate import (CellSamples, Certificate, CertificateOptions, PairCheck,
                          certificate_options, certify, decrease_matrix, decrease_terms,
                          lyapunov_matrix, sample_cell, strict_margin)
from .evaluation import (ClosedLoopRuns, initial_states_in_box, initial_states_in_domain,
                         run_closed_loop)
from .constraints import ConstraintRow, RegionConstraints, RowKind, all_gaps, check_gaps
from .region import CertifiedRegion, LevelCandidate, certified_region, region_from_parts

__all__ = [
    "CellSamples", "Certificate", "CertificateOptions", "CertifiedRegion", "ClosedLoopRuns",
    "ConstraintRow", "LevelCandidate", "PairCheck", "RegionConstraints", "RowKind", "all_gaps",
    "certificate_options", "certified_region", "certify", "check_gaps", "decrease_matrix",
    "decrease_terms", "initial_states_in_box", "initial_states_in_domain", "lyapunov_matrix",
    "region_from_parts", "run_closed_loop", "sample_cell", "strict_margin",
]
