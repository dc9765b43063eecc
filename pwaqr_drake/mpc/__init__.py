"""The MPC floor: the online baselines the paper's offline controllers are compared with.

Every MPC is one problem value, :class:`MPCProblem` (:mod:`.problem`: system, horizon, costs,
planning cells, inputs, terminal pieces with their :class:`TerminalKind` and ``V``), whose
:meth:`~MPCProblem.rows` is the one writer of a mode sequence's rows; the solver forms read
it. :mod:`.hybrid` is hybrid MPC by mixed-integer QP (:class:`HybridMPC`), its settings in
:mod:`.options` (:class:`MPCOptions`, the formulation and back-end enumerations), its program
in :mod:`.miqp` (big-M or convex-hull formulations), its solver back ends in :mod:`.backends`
and :mod:`.branch_and_bound` (a branch and bound over the mode sequence with QP relaxations),
and its reference optimum by enumeration in :mod:`.brute_force`; :mod:`.certified` is a
short-horizon MPC whose terminal cost is a certified ``V`` (:mod:`.terminal`; its
per-sequence QPs in :mod:`.condense` and :mod:`.qp`; its certified region, the feasible set,
in :mod:`.feasible_set` and :mod:`.sequence_program`; the terminal level by DAQP QPs and
dual bounds, the bounded first step, in :mod:`.first_step`; the branch and bound over
mode-sequence prefixes for longer horizons in :mod:`.sequence_search`), with its
decrease checked on sampled steps of the plant in :mod:`.decrease`. Both MPCs return an
:class:`MPCSolution` with a :class:`~pwaqr_drake.records.SolveStatus` and meet the
receding-horizon protocol :class:`RecedingHorizon` (:mod:`.solution`). :mod:`.push_limit` is
the model-limit program: the largest push a mode sequence brings back to rest.
:mod:`.robust` is certified MPC robust to an uncertainty set (:class:`RobustCertifiedMPC`): the
problem's rows moved in by the error tube of :mod:`.tube`, its terminal polytope from
:mod:`.tube_terminal`.
"""

from .backends import AUTO_ORDER
from .branch_and_bound import ModeBranchAndBound
from .brute_force import BruteForceSolution, brute_force
from .certified import CertifiedMPC
from .decrease import DecreaseCheck, check_decrease
from .feasible_set import MPCFeasibleSet
from .first_step import FirstStep
from .hybrid import HybridMPC
from .miqp import ModeMIQP
from .options import Formulation, MIQPSolver, MPCOptions, RelaxationSolver, mpc_options
from .problem import MPCProblem, SequenceRows, TerminalKind, TerminalPiece
from .robust import RobustCertifiedMPC
from .sequence_search import SequenceSearch
from .solution import MPCSolution, MPCSolveError, RecedingHorizon
from .terminal import (LocalTerminal, PiecewiseQuadraticTerminal, certified_terminal,
                       invariant_level, lqr_terminal, subsystem_terminal)
from .tube import ErrorTube, TubeTightening
from .tube_terminal import RobustTerminal, robust_terminal, terminal_demand

__all__ = [
    "AUTO_ORDER", "BruteForceSolution", "CertifiedMPC", "DecreaseCheck", "ErrorTube",
    "FirstStep", "Formulation", "HybridMPC", "LocalTerminal", "MIQPSolver", "MPCFeasibleSet", "MPCOptions",
    "MPCProblem", "MPCSolution", "MPCSolveError", "ModeBranchAndBound", "ModeMIQP",
    "PiecewiseQuadraticTerminal", "RecedingHorizon", "RelaxationSolver",
    "RobustCertifiedMPC", "RobustTerminal", "SequenceRows", "SequenceSearch", "TerminalKind",
    "TerminalPiece", "TubeTightening", "brute_force", "certified_terminal", "check_decrease",
    "invariant_level", "lqr_terminal", "mpc_options", "robust_terminal", "subsystem_terminal",
    "terminal_demand",
]
