"""The settings of the synthesis routes, apart from their problem data.

:class:`PLSynthesisOptions` (for :func:`~pwaqr_drake.synthesis.pl.synthesize_pl`) and
:class:`PWASynthesisOptions` (for :func:`~pwaqr_drake.synthesis.pwa_bmi.synthesize_pwa`) hold
how a problem is solved and checked: the solver and its options, the passes, and the
after-the-solve checks as one :class:`~pwaqr_drake.analysis.certificate.CertificateOptions`.
The problem itself (method, ``x0``, transitions, slabs, constraints, ...) stays in the
routes' keywords. Both routes also take the fields of their options as keyword overrides
(:func:`~pwaqr_drake.validation.with_overrides`), validated like the object.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..analysis.certificate import CertificateOptions, certificate_options
from ..errors import OptionError
from ..records import CompactRepr
from ..validation import flag, integer, real, with_overrides
from .size import memory_limit
from .successor import pair_form

#: Where a flat certificate keyword (``tolerance=``, ...) belongs, for the unknown-option error.
CERTIFICATE_HINT = "the certificate's settings go in certificate=CertificateOptions(...)"

__all__ = ["GainCertificateOptions", "LocalSynthesisOptions", "PLSynthesisOptions",
           "PWASynthesisOptions", "pl_synthesis_options", "pwa_synthesis_options"]


def _check_common(options) -> None:
    """The fields both options share: ``certificate`` and ``solver_options``."""
    if not isinstance(options.certificate, CertificateOptions):
        raise OptionError("certificate must be a CertificateOptions; got "
                          f"{type(options.certificate).__name__}")
    if options.solver_options is not None and not isinstance(options.solver_options, dict):
        raise OptionError("solver_options must be a dict of option names and values; got "
                          f"{type(options.solver_options).__name__}")


@dataclass(frozen=True, eq=False, repr=False)
class PLSynthesisOptions(CompactRepr):
    """The settings of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl`.

    Attributes
    ----------
    solver : {"clarabel", "drake-clarabel", "scs", "csdp", "mosek"} or None
        ``"clarabel"`` (the PyPI build with ``faer``) when None.
    solver_options : dict or None
        The chosen solver's option names and values, applied over
        :data:`pwaqr_drake.sdp.solvers.DEFAULT_OPTIONS`.
    refine : bool
        Apply the recentred second solve where the first is not already well scaled, and
        the gain refinement (:mod:`pwaqr_drake.synthesis.pl`). SDP3, SDP3* and
        ``"stabilize"`` are solved once.
    precondition : bool
        Pose the first pass in the coordinates of
        :func:`~pwaqr_drake.synthesis.coordinates.preconditioner` (each mode's DARE) instead
        of the original ones.
    decouple : bool
        Impose each LMI per group of :func:`~pwaqr_drake.synthesis.coordinates.decoupled_groups`
        (exact); False poses one block per pair over all states (for measurements).
    verbose : bool or float
        Print the solver's iterations to stderr: True from the start, a number of seconds to
        start once a pass has run that long (the command line uses 3).
    certificate : CertificateOptions
        The after-the-solve check (its ``tolerance``, ``samples_per_cell``, ``seed``;
        ``strict`` is set by the method: ``"stabilize"`` checks strict decrease).
    robust_rate : float or None
        For a robust synthesis (an ``UncertainPWA``): the rate ``0 < lambda < 1`` of its
        robust invariance LMIs
        (:func:`~pwaqr_drake.synthesis.robust.add_invariance_lmis`), which make the level
        set of ``V`` absorb the additive terms; None imposes none (the robust region is
        then only checked after the solve).
    pair_form : {"auto", "shared", "hub", "pair"}
        How the pair blocks of the cost methods are posed
        (:class:`~pwaqr_drake.synthesis.successor.PairForm`): ``"pair"`` one block per pair,
        ``"shared"`` one successor bound per mode (exact, smaller:
        :mod:`~pwaqr_drake.synthesis.successor`), ``"hub"`` those bounds through one common
        ``U`` (sufficient, not exact; much smaller on many pairs), ``"auto"`` shared where a
        mode has at least :data:`~pwaqr_drake.synthesis.successor.SHARE_FROM` successors,
        through the hub on complete pair sets of at least
        :data:`~pwaqr_drake.synthesis.successor.HUB_FROM` pairs. A robust synthesis poses one
        block per pair.
    memory_limit : float or None
        Refuse a problem whose estimated memory (:mod:`~pwaqr_drake.synthesis.size`) is above
        this many GB (``inf``: never); None: 75 % of the machine's physical memory.

    Raises
    ------
    OptionError
        ``refine``, ``precondition`` or ``decouple`` not a bool; ``verbose`` neither a bool
        nor a non-negative number of seconds; ``certificate`` not a CertificateOptions;
        ``solver_options`` not a dict; ``robust_rate`` not in (0, 1); ``pair_form`` not one
        of its values; ``memory_limit`` not a positive number.
    """

    solver: str | None = None
    solver_options: dict | None = None
    refine: bool = True
    precondition: bool = True
    decouple: bool = True
    verbose: bool | float = False
    certificate: CertificateOptions = field(default_factory=CertificateOptions)
    robust_rate: float | None = None
    pair_form: str = "auto"
    memory_limit: float | None = None

    def __post_init__(self) -> None:
        _check_common(self)
        if self.robust_rate is not None and not real(
                self.robust_rate, "robust_rate", lower=0.0, upper=1.0, strict=True) < 1.0:
            raise OptionError("robust_rate must be below 1 (a rate of 1 leaves the level no "
                              "room for the additive terms)")
        pair_form(self.pair_form)
        memory_limit(self.memory_limit)
        flag(self.refine, "refine")
        flag(self.precondition, "precondition")
        flag(self.decouple, "decouple")
        if not isinstance(self.verbose, (bool, np.bool_)):
            real(self.verbose, "verbose (True, False or seconds)", lower=0.0)

    @property
    def progress_after(self) -> float | None:
        """Seconds after which a pass prints its iterations; None: never."""
        if isinstance(self.verbose, (bool, np.bool_)):
            return 0.0 if self.verbose else None
        return float(self.verbose)


@dataclass(frozen=True, eq=False, repr=False)
class PWASynthesisOptions(CompactRepr):
    """The settings of :func:`~pwaqr_drake.synthesis.pwa_bmi.synthesize_pwa` (its problem
    data are ``pwa, Q, R``, ``transitions``, ``slabs`` and ``start``).

    Attributes
    ----------
    positivity_facets : dict or None
        ``{mode: (h, ...)}``: the facets (rows of
        :func:`~pwaqr_drake.synthesis.pwa_bmi.cell_facets`) on which ``V >= 0`` is imposed for
        each ``I1`` cell, e.g. one assignment of
        :func:`~pwaqr_drake.synthesis.pwa_bmi.facet_choices` (the paper's ``h(i)``). All
        facets when None, which dominates every assignment.
    objective_points : ndarray, shape (N, n), or None
        States whose ``V`` is summed in the objective; ``points_per_cell`` seeded samples
        of every cell when None.
    check_states : ndarray, shape (N, n), or None
        Initial states of the closed-loop cost check; the objective points when None.
    cell_bounds : bool
        Use the slab S-procedure and half-space multipliers in (28). ``False`` is the printed
        (29): (28) on all of ``R^n``, infeasible for affine modes with self-loops (docs).
    affine : bool
        Search the full form (``q``, ``r``, ``b`` free on ``I1``). ``False`` fixes them at zero:
        the same alternation then returns a PL controller with ``V = x'P_i x``, which
        separates what the full form adds from what the P-space cell terms add.
    max_iterations : int
        K-steps at most.
    rtol : float
        Stop when the objective improves by less than this (relative).
    points_per_cell : int
    seed : int
        Seed of the default objective points.
    solver : str or None
        A name of :func:`pwaqr_drake.sdp.solvers.solver_names` (Clarabel when None).
    solver_options : dict or None
        Drake solver options by name.
    certificate : CertificateOptions
        The after-the-solve checks (:func:`~pwaqr_drake.synthesis.pwa_bmi.certify_pwa`).
    """

    positivity_facets: dict | None = None
    objective_points: np.ndarray | None = None
    check_states: np.ndarray | None = None
    cell_bounds: bool = True
    affine: bool = True
    max_iterations: int = 15
    rtol: float = 1e-4
    points_per_cell: int = 10
    seed: int = 0
    solver: str | None = None
    solver_options: dict | None = None
    certificate: CertificateOptions = field(default_factory=CertificateOptions)

    def __post_init__(self) -> None:
        _check_common(self)
        integer(self.max_iterations, "max_iterations", minimum=0)
        integer(self.points_per_cell, "points_per_cell", minimum=1)
        integer(self.seed, "seed", minimum=0)
        real(self.rtol, "rtol", lower=0.0)
        flag(self.cell_bounds, "cell_bounds")
        flag(self.affine, "affine")


@dataclass(frozen=True, eq=False, repr=False)
class GainCertificateOptions(CompactRepr):
    """The settings of :func:`~pwaqr_drake.synthesis.gains.certify_gains` (its problem data are
    ``pwa``, the gains, ``Q, R``, ``b``, ``x0``, ``transitions`` and ``slabs``).

    Attributes
    ----------
    solver : str or None
        A name of :func:`pwaqr_drake.sdp.solvers.solver_names` (Clarabel when None).
    solver_options : dict or None
        Drake solver options by name.
    certificate : CertificateOptions
        The after-the-solve check (:func:`pwaqr_drake.analysis.certificate.certify`).

    Raises
    ------
    OptionError
        ``certificate`` not a :class:`CertificateOptions`, or ``solver_options`` not a dict.
    """

    solver: str | None = None
    solver_options: dict | None = None
    certificate: CertificateOptions = field(default_factory=CertificateOptions)

    def __post_init__(self) -> None:
        _check_common(self)


@dataclass(frozen=True, eq=False, repr=False)
class LocalSynthesisOptions(CompactRepr):
    """The settings of :func:`synthesize_local` (its problem data are ``pwa, Q, R``, ``x0``,
    ``initial_gains``, ``b``, ``transitions`` and ``slabs``).

    Attributes
    ----------
    solver : str or None
        A name of :func:`pwaqr_drake.sdp.solvers.solver_names` (Clarabel when None).
    solver_options : dict or None
        Drake solver options by name.
    max_iterations : int
        K-steps at discount 1.
    rtol : float
        Stop when an iteration improves the bound by less than this (relative).
    anneal : bool
        Use the discount annealing when the initial gains do not certify.
    certificate : CertificateOptions
        The after-the-solve check (:func:`pwaqr_drake.analysis.certificate.certify`).

    Raises
    ------
    OptionError
        ``max_iterations`` not a non-negative integer, ``rtol`` negative or not finite,
        ``anneal`` not a bool, or ``certificate`` not a :class:`CertificateOptions`.
    """

    solver: str | None = None
    solver_options: dict | None = None
    max_iterations: int = 30
    rtol: float = 1e-6
    anneal: bool = True
    certificate: CertificateOptions = field(default_factory=CertificateOptions)

    def __post_init__(self):
        certificate_options(self.certificate)  # OptionError unless a CertificateOptions
        integer(self.max_iterations, "max_iterations", minimum=0)
        real(self.rtol, "rtol", lower=0.0)
        flag(self.anneal, "anneal")


def pl_synthesis_options(options: PLSynthesisOptions | None = None,
                         **overrides) -> PLSynthesisOptions:
    """``options`` (the defaults when None) with keyword ``overrides``, fields of
    :class:`PLSynthesisOptions` (:func:`~pwaqr_drake.validation.with_overrides`).

    Parameters
    ----------
    options : PLSynthesisOptions, optional
    **overrides
    """
    return with_overrides(PLSynthesisOptions, options, overrides, hint=CERTIFICATE_HINT)


def pwa_synthesis_options(options: PWASynthesisOptions | None = None,
                          **overrides) -> PWASynthesisOptions:
    """``options`` (the defaults when None) with keyword ``overrides``, fields of
    :class:`PWASynthesisOptions` (:func:`~pwaqr_drake.validation.with_overrides`).

    Parameters
    ----------
    options : PWASynthesisOptions, optional
    **overrides
    """
    return with_overrides(PWASynthesisOptions, options, overrides, hint=CERTIFICATE_HINT)
