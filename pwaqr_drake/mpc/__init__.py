"""The MPC floor: the online baselines the paper's offline controllers are compared with.

:mod:`.hybrid` is hybrid MPC by mixed-integer QP (big-M or convex-hull formulations, several
solver back ends, the polytope tools of its terminal sets, a brute-force reference);
:mod:`.branch_and_bound` a branch and bound over the mode sequence with QP relaxations;
:mod:`.certified` a short-horizon MPC whose terminal cost is a certified ``V``, with its
decrease checked along closed loops.
"""

from .branch_and_bound import ModeBranchAndBound
from .certified import (CertifiedMPC, CertifiedMPCSolution, DecreaseCheck, LocalTerminal,
                        PiecewiseQuadraticTerminal, certified_terminal, check_decrease,
                        invariant_level, lqr_terminal)
from .hybrid import (BruteForceSolution, HybridMPC, MPCSolution, MPCSolveError, bounds_polyhedron,
                     brute_force, checked_polyhedron, maximal_invariant_set)

__all__ = [
    "BruteForceSolution", "CertifiedMPC", "CertifiedMPCSolution", "DecreaseCheck", "HybridMPC",
    "LocalTerminal", "MPCSolution", "MPCSolveError", "ModeBranchAndBound",
    "PiecewiseQuadraticTerminal", "bounds_polyhedron", "brute_force", "certified_terminal",
    "check_decrease", "checked_polyhedron", "invariant_level", "lqr_terminal",
    "maximal_invariant_set",
]
