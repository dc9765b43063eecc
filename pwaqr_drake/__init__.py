"""pwaqr-drake: certified controllers for piecewise-affine systems on Drake.

Implements Han & Tedrake, *Feedback Design for Multi-contact Push Recovery via LMI
Approximation of the Piecewise-Affine Quadratic Regulator* (Humanoids 2017).
"""

from .certificate import Certificate, certify
from .control import PiecewiseAffineControlLaw
from .errors import (CostError, MethodError, ModelError, OutsideDomainError, PwaqrValueError,
                     ShapeError)
from .polyhedra import box, cell_from_geq, whole_space
from .pwa import PiecewiseAffineSystem, Trajectory
from .synthesis import METHODS, PLSynthesisResult, synthesize_pl

__version__ = "0.1.0"

__all__ = [
    "Certificate", "CostError", "METHODS", "MethodError", "ModelError", "OutsideDomainError",
    "PLSynthesisResult", "PiecewiseAffineControlLaw", "PiecewiseAffineSystem", "PwaqrValueError",
    "ShapeError", "Trajectory", "box", "cell_from_geq", "certify", "synthesize_pl", "whole_space",
]
