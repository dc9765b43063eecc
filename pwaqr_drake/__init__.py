"""pwaqr-drake: certified controllers for piecewise-affine systems on Drake.

Implements Han & Tedrake, *Feedback Design for Multi-contact Push Recovery via LMI
Approximation of the Piecewise-Affine Quadratic Regulator* (Humanoids 2017).
"""

from .analysis.certificate import Certificate, CertificateOptions, certify
from .analysis.region import CertifiedRegion, certified_region
from .drake.closed_loop import ClosedLoop, build_closed_loop
from .drake.meshcat import record_to_html
from .drake.systems import (MPCController, OperatingPoint, PiecewiseAffinePlant,
                            PiecewiseLinearController)
from .drake.taylor import check_partition, taylor_pwa
from .errors import (CostError, MethodError, MismatchError, ModelError, OptionError,
                     OutsideDomainError, PwaqrValueError, ShapeError, SolverFailure)
from .fileio import load_system, save_system
from .model.control import LinearQuadraticRegulator, PiecewiseAffineControlLaw, lqr
from .model.invariant import maximal_invariant_set
from .model.polyhedra import box, cell_from_geq, whole_space
from .model.pwa import PiecewiseAffineSystem
from .model.simulation import Trajectory, simulate_closed_loop
from .mpc.brute_force import brute_force
from .mpc.certified import CertifiedMPC
from .mpc.decrease import check_decrease
from .mpc.hybrid import HybridMPC
from .mpc.options import MPCOptions
from .mpc.feasible_set import MPCFeasibleSet
from .mpc.problem import TerminalPiece
from .mpc.solution import MPCSolveError
from .mpc.terminal import certified_terminal, lqr_terminal, subsystem_terminal
from .result_file import load_result, save_result
from .synthesis.gains import certify_gains
from .synthesis.local import lqr_gains, synthesize_local
from .synthesis.methods import METHODS, Method
from .synthesis.options import LocalSynthesisOptions, PLSynthesisOptions, PWASynthesisOptions
from .synthesis.pl import synthesize_pl
from .synthesis.pwa_bmi import synthesize_pwa
from .synthesis.results import (CertifiedController, GainCertificateResult, LocalSynthesisResult,
                                PLSynthesisResult, PWASynthesisResult)

__version__ = "0.1.0"

__all__ = [
    "Certificate", "CertificateOptions", "CertifiedController", "CertifiedMPC",
    "CertifiedRegion", "ClosedLoop", "CostError", "GainCertificateResult", "HybridMPC",
    "LinearQuadraticRegulator", "LocalSynthesisOptions", "LocalSynthesisResult", "METHODS",
    "MPCController", "MPCFeasibleSet", "MPCOptions", "MPCSolveError", "Method", "MethodError", "MismatchError",
    "ModelError", "OperatingPoint", "OptionError", "OutsideDomainError", "PLSynthesisOptions",
    "PLSynthesisResult", "PWASynthesisOptions", "PWASynthesisResult",
    "PiecewiseAffineControlLaw", "PiecewiseAffinePlant", "PiecewiseAffineSystem",
    "PiecewiseLinearController", "PwaqrValueError", "ShapeError", "SolverFailure", "TerminalPiece",
    "Trajectory", "box", "brute_force", "build_closed_loop", "cell_from_geq",
    "certified_region", "certified_terminal", "certify", "certify_gains", "check_decrease",
    "check_partition", "load_result", "load_system", "lqr", "lqr_gains", "lqr_terminal",
    "maximal_invariant_set", "record_to_html", "save_result", "save_system",
    "simulate_closed_loop", "subsystem_terminal", "synthesize_local", "synthesize_pl", "synthesize_pwa",
    "taylor_pwa", "whole_space",
]
