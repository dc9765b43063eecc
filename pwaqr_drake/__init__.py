"""pwaqr-drake: certified controllers for piecewise-affine systems on Drake.

Implements Han & Tedrake, *Feedback Design for Multi-contact Push Recovery via LMI
Approximation of the Piecewise-Affine Quadratic Regulator* (Humanoids 2017).
"""

from .bmi import PWASynthesisResult, synthesize_pwa
from .certificate import Certificate, certify
from .control import PiecewiseAffineControlLaw
from .drake_systems import (ClosedLoop, OperatingPoint, PiecewiseAffinePlant,
                            PiecewiseLinearController, build_closed_loop)
from .errors import (CostError, MethodError, ModelError, OutsideDomainError, PwaqrValueError,
                     ShapeError)
from .gains import (GainCertificateResult, LocalSynthesisResult, certify_gains, lqr_gains,
                    synthesize_local)
from .meshcat_tools import record_to_html
from .polyhedra import box, cell_from_geq, whole_space
from .pwa import PiecewiseAffineSystem, Trajectory
from .synthesis import METHODS, PLSynthesisResult, synthesize_pl
from .taylor import check_partition, taylor_pwa

__version__ = "0.1.0"

__all__ = [
    "Certificate", "ClosedLoop", "CostError", "GainCertificateResult", "LocalSynthesisResult",
    "METHODS", "MethodError", "ModelError",
    "OperatingPoint", "OutsideDomainError", "PLSynthesisResult", "PWASynthesisResult",
    "PiecewiseAffineControlLaw",
    "PiecewiseAffinePlant", "PiecewiseAffineSystem", "PiecewiseLinearController",
    "PwaqrValueError", "ShapeError", "Trajectory", "box", "build_closed_loop", "cell_from_geq",
    "certify", "certify_gains", "check_partition", "lqr_gains", "record_to_html", "synthesize_local",
    "synthesize_pl", "synthesize_pwa", "taylor_pwa",
    "whole_space",
]
