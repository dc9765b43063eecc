"""What every synthesis returns: a certified law with its piecewise-quadratic ``V``.

:class:`CertifiedController` holds what the four synthesis routes share: the law, the
Lyapunov function ``V(x) = x'P_i x + 2 q_i'x + r_i`` of (27) (``q = 0``, ``r = 0`` for the PL
methods, ``V = x'P_i x``), the transition set, the certificate, the solver report, the
outcome and the fingerprint. Its :meth:`~CertifiedController.cost_bound` is the bound (14)
of Lemma 1/2 (``V(x0)``, (27) with (28) for the PWA law). Consumers (the certified region,
the certified MPC's terminal cost, the result files) read these attributes, never guess.
Each subclass adds its own route's details.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..analysis.certificate import Certificate
from ..analysis.region import CertifiedRegion
from ..errors import MethodError, OutsideDomainError
from ..model.control import PiecewiseAffineControlLaw
from ..model.fingerprint import Fingerprint
from ..model.quadratic import PiecewiseQuadratic, QuadraticParts
from ..sdp.solvers import SolveReport
from .methods import get_method

__all__ = ["CertifiedController", "GainCertificateResult", "LocalSynthesisResult",
           "PLSynthesisResult", "PWASynthesisResult"]


@dataclass(frozen=True, eq=False, repr=False, kw_only=True)
class CertifiedController(QuadraticParts):
    """A control law certified by a piecewise-quadratic Lyapunov function (27).

    Identity equality (``eq=False``: the fields hold arrays) and a short ``repr``.

    Attributes
    ----------
    method : str
        The route: a method of :data:`pwaqr_drake.synthesis.methods.METHODS`,
        ``"certify_gains"``, ``"local P/K alternation"`` or ``"PWA (29)"``.
    law : PiecewiseAffineControlLaw or None
        The certified law; None unless ``success``.
    K, b : tuple of ndarray
        ``u = K_i x + b_i`` on cell ``i`` (kept when not certified, for inspection; ``b`` is
        zeros when not given, the PL routes).
    V : PiecewiseQuadratic
        ``V(x) = x'P_i x + 2 q_i'x + r_i`` per mode (``q`` and ``r`` zeros for the PL routes,
        :meth:`~pwaqr_drake.model.quadratic.PiecewiseQuadratic.lyapunov`); no pieces when the
        solver returned nothing usable. :attr:`P`, :attr:`q`, :attr:`r` are its parts.
    transitions : tuple of (int, int)
        The transition set ``S`` certified.
    slabs : dict
        ``{mode: (Slab, ...)}`` of the ``I1`` cells bounded by the S-procedure (9).
    certificate : Certificate or PWACertificate or None
        The after-the-solve check; None only when the solver returned no usable solution.
    report : SolveReport or None
        The solver's report (None for :func:`~pwaqr_drake.synthesis.pwa_bmi.synthesize_pwa`,
        whose steps are in ``iterations``).
    success : bool
        True only when the solves succeeded and the certificate passed.
    message : str
        Why ``success`` is False, or a summary of the certificate.
    fingerprint : Fingerprint or None
        The system, costs, constraints and gaps certified (:mod:`pwaqr_drake.model.fingerprint`).
    """

    method: str
    law: PiecewiseAffineControlLaw | None
    K: tuple
    b: tuple | None = None
    V: PiecewiseQuadratic
    transitions: tuple
    slabs: dict
    certificate: Certificate | None
    report: SolveReport | None = None
    success: bool
    message: str
    fingerprint: Fingerprint | None = None

    def __post_init__(self) -> None:
        # The PL routes have u = K_i x: their b is zeros, stored so that consumers read one
        # form.
        if self.b is None:
            object.__setattr__(self, "b", tuple(np.zeros(len(k)) for k in self.K))

    def __repr__(self) -> str:
        message = self.message if len(self.message) <= 80 else self.message[:77] + "..."
        return (f"{type(self).__name__}(method={self.method!r}, success={self.success}, "
                f"modes={len(self.P)}, message={message!r})")

    @property
    def certifies_cost(self) -> bool:
        """Whether ``V`` bounds the cost (12) (``"stabilize"`` certifies stability only)."""
        return True

    def value(self, x: ArrayLike, mode: int | None = None) -> float:
        """``V(x)`` of (27) on ``mode`` (the cell of ``x`` by the law's tie rule when omitted).

        Parameters
        ----------
        x : (n,) array_like
        mode : int, optional

        Raises
        ------
        MethodError
            No certified law (``success`` is False), and no ``mode`` given.
        """
        x = np.asarray(x, dtype=float)
        if mode is None:
            self._require_law()
            mode = self.law.mode_of(x)
        return self.V.value(x, mode)

    def cost_bound(self, x0: ArrayLike) -> float:
        """``V(x0)``: the bound (14) of Lemma 1/2 (with (27)/(28) for a PWA law) on the
        cost (12) from ``x0``.

        Parameters
        ----------
        x0 : (n,) array_like

        Raises
        ------
        MethodError
            No certified law, or a method that certifies stability only.
        """
        self._require_law()
        if not self.certifies_cost:
            raise MethodError(f"{self.method!r} certifies stability only; it bounds no cost")
        return self.value(x0)

    def _require_law(self) -> None:
        if self.law is None:
            raise MethodError(f"{self.method} returned no certified controller (the law is "
                              f"not certified): {self.message}")


@dataclass(frozen=True, eq=False, repr=False, kw_only=True)
class PLSynthesisResult(CertifiedController):
    """A PL law ``u = K_i x`` of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl` with
    ``V = x'P_i x`` and its certificate.

    Attributes
    ----------
    method, law, V, transitions, certificate, report, success, message, fingerprint
        As in :class:`CertifiedController` (``V = x'P_i x``). ``report`` has one
        :class:`~pwaqr_drake.sdp.solvers.PassRecord` per pass; ``fingerprint`` includes the
        constraints and gaps (none of the costs for ``"stabilize"``). The controller *System*
        that runs ``law`` in a Diagram is :class:`pwaqr_drake.PiecewiseLinearController`.
    W, Y : tuple of ndarray
        Per mode: the SDP variables (``P_i = W_i^{-1}``, or ``gamma W_i^{-1}`` for
        SDP4/SDP4*; ``K_i = Y_i W_i^{-1}``).
    gamma : float or None
        The optimal ``gamma`` of SDP1/SDP4 (a bound on the cost from ``x0``), else None.
    multipliers : dict
        ``{(i, j, p): lambda}``: the P-space S-procedure multiplier of (9) for pair ``(i, j)``
        and slab ``p`` (``1 / beta``, or ``gamma / beta`` for SDP4*).
    margin : float or None
        For ``"stabilize"``, the maximized margin ``t`` of the strict LMIs (``W_i <= I``).
    recentred : bool
        Whether the recentred second solve was applied.
    gains_refined : bool
        Whether the dual-based gain refinement was applied to some mode and kept.
    region : CertifiedRegion or None
        With constraints, or where the cells leave parts of the domain uncovered (or gaps
        were given): the certified region of :mod:`pwaqr_drake.analysis.region`, checked
        after the solve; the guarantee holds from its states.
    """

    W: tuple
    Y: tuple
    gamma: float | None
    multipliers: dict
    margin: float | None
    recentred: bool
    gains_refined: bool
    region: CertifiedRegion | None = None

    def __repr__(self) -> str:
        return (f"PLSynthesisResult(method={self.method!r}, success={self.success}, "
                f"modes={len(self.K)}, gamma={self.gamma}, message={self.message[:80]!r})")

    @property
    def certifies_cost(self) -> bool:
        """False for ``"stabilize"``
        (:attr:`~pwaqr_drake.synthesis.methods.Method.certifies_cost`)."""
        return get_method(self.method).certifies_cost

    def cost_bound(self, x0: ArrayLike) -> float:
        """``V(x0)``, the bound (14) on the cost (12) from ``x0``; with a certified
        :attr:`region`, only for ``x0`` in it (outside it a trajectory may leave the cells).

        Parameters
        ----------
        x0 : (n,) array_like

        Raises
        ------
        MethodError
            No certified law, or a method that certifies stability only.
        OutsideDomainError
            ``x0`` lies outside the certified region.
        """
        if self.region is not None and self.law is not None and not self.region.contains(x0):
            raise OutsideDomainError(f"x0 = {np.asarray(x0).tolist()} lies outside the certified "
                                     f"region ({self.region.summary()}): the cost bound holds "
                                     "only from its states")
        return super().cost_bound(x0)


@dataclass(frozen=True, eq=False, repr=False, kw_only=True)
class GainCertificateResult(CertifiedController):
    """The tightest PWQ certificate of given gains, from
    :func:`~pwaqr_drake.synthesis.gains.certify_gains` (``method`` ``"certify_gains"``).

    Attributes
    ----------
    objective : str
        ``"trace"`` (minimize ``sum_i trace(P_i)``) or ``"x0"`` (minimize ``x0' P x0``).
    bound : float or None
        The objective's value at ``P`` (for ``"x0"``, the cost bound (14) from ``x0``).
    multipliers : dict
        ``{(i, j, p): lambda}``: the S-procedure multiplier of pair ``(i, j)`` and slab ``p``.
    """

    method: str = "certify_gains"
    objective: str
    bound: float | None
    multipliers: dict


@dataclass(frozen=True, eq=False, repr=False, kw_only=True)
class LocalSynthesisResult(GainCertificateResult):
    """A law found by the local P/K alternation of
    :func:`~pwaqr_drake.synthesis.gains.synthesize_local` (``method``
    ``"local P/K alternation"``); the fields of :class:`GainCertificateResult` are those of
    the last certified iterate.

    Attributes
    ----------
    local : bool
        Always True: a local method; its bound is not claimed optimal.
    history : tuple of float
        The P-step bound (discount 1) of every iterate, starting with the first gains that
        certify; non-increasing up to the solver's tolerance.
    iterations : int
        Number of K-steps taken at discount 1.
    converged : bool
        The last iteration decreased the bound by less than ``rtol`` (relative).
    discounts : tuple of float
        The discounts whose P-steps the annealing tried, in order.
    """

    method: str = "local P/K alternation"
    local: bool = True
    history: tuple
    iterations: int
    converged: bool
    discounts: tuple


@dataclass(frozen=True, eq=False, repr=False, kw_only=True)
class PWASynthesisResult(CertifiedController):
    """A PWA controller (26) of :func:`~pwaqr_drake.synthesis.pwa_bmi.synthesize_pwa` with
    its full-form Lyapunov function (27) (``method`` ``"PWA (29)"``, ``report`` None).

    Attributes
    ----------
    facets : dict
        ``{mode: (H, h)}``: the irredundant facets of each cell within the domain.
    sprocedure : dict
        ``{(i, j): [T, ...]}``: the P-space cell terms of each pair at the solution.
    objective_points : ndarray
    iterations : tuple of IterationRecord
    start : PLSynthesisResult
        The PL solution the alternation started from (SDP2 or SDP2*).
    solve_time : float
        Total wall time of the alternation (excluding the start and the certificate).
    """

    method: str = "PWA (29)"
    facets: dict
    sprocedure: dict
    objective_points: np.ndarray
    iterations: tuple
    start: PLSynthesisResult
    solve_time: float

    def __repr__(self) -> str:
        return (f"PWASynthesisResult(success={self.success}, num_modes={len(self.K)}, "
                f"iterations={len(self.iterations)}, message={self.message[:80]!r})")
