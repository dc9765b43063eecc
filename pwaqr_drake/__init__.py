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
                     OutsideDomainError, PwaqrValueError, ShapeError)
from .model.control import LinearQuadraticRegulator, PiecewiseAffineControlLaw, lqr
from .model.polyhedra import box, cell_from_geq, whole_space
from .model.pwa import PiecewiseAffineSystem
from .model.simulation import Trajectory, simulate_closed_loop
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
    "Certificate", "CertificateOptions", "CertifiedController", "CertifiedRegion",
    "ClosedLoop", "CostError", "GainCertificateResult", "LinearQuadraticRegulator",
    "LocalSynthesisOptions", "LocalSynthesisResult", "METHODS", "MPCController", "Method",
    "MethodError", "MismatchError", "ModelError", "OperatingPoint", "OptionError",
    "OutsideDomainError", "PLSynthesisOptions", "PLSynthesisResult", "PWASynthesisOptions",
    "PWASynthesisResult", "PiecewiseAffineControlLaw", "PiecewiseAffinePlant",
    "PiecewiseAffineSystem", "PiecewiseLinearController", "PwaqrValueError", "ShapeError",
    "Trajectory", "box", "build_closed_loop", "cell_from_geq", "certified_region", "certify",
    "certify_gains", "check_partition", "lqr", "lqr_gains", "record_to_html",
    "simulate_closed_loop", "synthesize_local", "synthesize_pl", "synthesize_pwa",
    "taylor_pwa", "whole_space",
]
