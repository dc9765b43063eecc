"""Exceptions raised by pwaqr-drake.

Every error about bad input derives from :class:`PwaqrValueError`, itself a
:class:`ValueError`, so ``except ValueError`` keeps working for callers that do
not care about the detail. Messages name the offending mode, matrix and shape.
"""


class PwaqrValueError(ValueError):
    """Base class of every bad-input error raised by pwaqr-drake."""


class ShapeError(PwaqrValueError):
    """A matrix or vector has the wrong shape, or a list has the wrong length."""


class ModelError(PwaqrValueError):
    """A PWA model violates an assumption of the paper (non-finite data,
    an affine term in a cell that contains the origin, the origin in no cell, ...)."""


class CostError(PwaqrValueError):
    """A cost matrix is not symmetric positive (semi)definite as required by (12)."""


class MethodError(PwaqrValueError):
    """A synthesis method was asked for something it cannot certify."""


class OutsideDomainError(PwaqrValueError):
    """A state lies outside every cell (or outside the domain) of a PWA model."""


class OptionError(PwaqrValueError):
    """An argument or option has an invalid value (a negative step count, an unknown
    policy name, a tolerance that is not positive, ...)."""


class ProblemTooLargeError(PwaqrValueError):
    """A problem would need more memory than its limit allows; refused before anything is
    built (:mod:`pwaqr_drake.synthesis.size`)."""


class MismatchError(PwaqrValueError):
    """A result is used with a system, costs or constraints other than the ones it
    certifies (the message names what differs)."""


class SolverFailure(ModelError):
    """An auxiliary LP or QP (a cell bound, a region or terminal level) ended with a status
    from which no answer can be read: neither optimal nor a confirmed infeasibility."""
