"""The MPC floor: the online baselines the paper's offline controllers are compared with.

:mod:`.hybrid` is hybrid MPC by mixed-integer QP (:class:`HybridMPC`), its settings in
:mod:`.options` (:class:`MPCOptions`, the formulation and back-end enumerations), its program
in :mod:`.miqp` (big-M or convex-hull formulations), its solver back ends in :mod:`.backends`
and :mod:`.branch_and_bound` (a branch and bound over the mode sequence with QP relaxations),
and its reference optimum by enumeration in :mod:`.brute_force`; :mod:`.certified` is a
short-horizon MPC whose terminal cost is a certified ``V`` (:mod:`.terminal`; its
per-sequence QPs in :mod:`.condense` and :mod:`.qp`; its certified region, the feasible set,
in :mod:`.feasible_set` and :mod:`.sequence_program`), with its
decrease checked on sampled steps of the plant in :mod:`.decrease`.
"""

from .backends import AUTO_ORDER
from .branch_and_bound import ModeBranchAndBound
from .brute_force import BruteForceSolution, brute_force
from .certified import CertifiedMPC, CertifiedMPCSolution
from .decrease import DecreaseCheck, check_decrease
from .feasible_set import MPCFeasibleSet
from .hybrid import HybridMPC, MPCSolution, MPCSolveError
from .miqp import ModeMIQP
from .options import Formulation, MIQPSolver, MPCOptions, RelaxationSolver, mpc_options
from .terminal import (LocalTerminal, PiecewiseQuadraticTerminal, TerminalPiece,
                       certified_terminal, invariant_level, lqr_terminal, subsystem_terminal)

__all__ = [
    "AUTO_ORDER", "BruteForceSolution", "CertifiedMPC", "CertifiedMPCSolution", "DecreaseCheck",
    "Formulation", "HybridMPC", "LocalTerminal", "MIQPSolver", "MPCFeasibleSet", "MPCOptions", "MPCSolution",
    "MPCSolveError", "ModeBranchAndBound", "ModeMIQP", "PiecewiseQuadraticTerminal",
    "RelaxationSolver", "TerminalPiece", "brute_force", "certified_terminal", "check_decrease",
    "invariant_level", "lqr_terminal", "mpc_options", "subsystem_terminal",
]
