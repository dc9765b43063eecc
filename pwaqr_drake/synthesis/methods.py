"""One record per synthesis method of :func:`pwaqr_drake.synthesize_pl`.

The paper's SDPs differ along a few axes: which objective they optimize, whether that
objective depends on the initial state, whether cells that exclude the origin are bounded
by slabs (the S-procedure of (9)), whether the SDP is a pure feasibility problem (its answer
is whatever interior point the solver returns, so it is solved once), and whether the
Lyapunov matrices carry the factor ``gamma`` of SDP4 (``P_i = gamma W_i^{-1}``). Code asks
the record, never the method's name.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from ..errors import MethodError, ShapeError
from ..model.pwa import PiecewiseAffineSystem


class Objective(str, enum.Enum):
    """What a method optimizes (:attr:`Method.objective`)."""

    #: Minimize ``gamma`` with ``[gamma, x0'; x0, W] >= 0`` (18).
    BOUND = "bound"
    #: Maximize ``sum_i trace W_i`` (23).
    TRACE = "trace"
    #: Any feasible point (24).
    FEASIBILITY = "feasibility"
    #: Minimize ``gamma`` with the blocks ``I`` as ``gamma I`` and ``[1, x0'; x0, W] >= 0``
    #: ((22)/(25)).
    SCALED_BOUND = "scaled_bound"
    #: Maximize the margin ``t`` of the strict LMIs (10)/(11) under ``W_i <= I``.
    MARGIN = "margin"


@dataclass(frozen=True)
class Method:
    """What a synthesis method solves.

    Attributes
    ----------
    name : str
        ``"SDP1"`` ... ``"SDP4"``, ``"SDP1*"`` ... ``"SDP4*"`` or ``"stabilize"``.
    equations : str
        The paper's equation numbers.
    objective : Objective
        What the SDP optimizes.
    cell_bounded : bool
        Cells that exclude the origin are bounded by slabs ((19)/(20), or (10)).
    """

    name: str
    equations: str
    objective: Objective
    cell_bounded: bool

    @property
    def needs_x0(self) -> bool:
        """The objective depends on the initial state (SDP1, SDP4 and starred)."""
        return self.objective in (Objective.BOUND, Objective.SCALED_BOUND)

    @property
    def feasibility_only(self) -> bool:
        """Any feasible point will do, so the SDP is solved once and not refined."""
        return self.objective in (Objective.FEASIBILITY, Objective.MARGIN)

    @property
    def gamma_scaling(self) -> bool:
        """``P_i = gamma W_i^{-1}`` (SDP4, SDP4*)."""
        return self.objective is Objective.SCALED_BOUND

    @property
    def certifies_cost(self) -> bool:
        """The certificate bounds the cost (12); ``"stabilize"`` certifies stability only."""
        return self.objective is not Objective.MARGIN

    @property
    def unstarred(self) -> str:
        """The name without the ``*`` of the cell-bounded variants."""
        return self.name.rstrip("*")


def _family(name: str, equations: str, starred_equations: str,
            objective: Objective) -> tuple[Method, Method]:
    return (Method(name, equations, objective, False),
            Method(name + "*", starred_equations, objective, True))


#: Every method by name, with the paper's equation numbers.
METHODS: dict[str, Method] = {
    method.name: method
    for method in (
        *_family("SDP1", "(18)", "(21)", Objective.BOUND),
        *_family("SDP2", "(23)", "(23) on (19)/(20)", Objective.TRACE),
        *_family("SDP3", "(24)", "(24) on (19)/(20)", Objective.FEASIBILITY),
        *_family("SDP4", "(25)", "(25) on (19)/(20)", Objective.SCALED_BOUND),
        Method("stabilize", "(10)/(11)", Objective.MARGIN, True),
    )
}


def get_method(method: str | Method) -> Method:
    """The :class:`Method` record of a name (a record is returned as it is).

    Parameters
    ----------
    method : str or Method

    Raises
    ------
    MethodError
        Unknown method name.
    """
    if isinstance(method, Method):
        return method
    if method not in METHODS:
        raise MethodError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return METHODS[method]


def check_arguments(pwa: PiecewiseAffineSystem, method: Method, x0,
                    slabs) -> np.ndarray | None:
    """The checked ``x0`` of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl` (None for a
    method without one), after refusing what ``method`` cannot certify: an affine mode for
    an unstarred method, slabs without cell bounds, ``x0`` missing, zero or superfluous.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    method : Method
    x0 : array_like or None
    slabs : dict or None

    Raises
    ------
    MethodError, ShapeError
    """
    if not method.cell_bounded:
        for i, c in enumerate(pwa.c):
            if np.any(c):
                raise MethodError(
                    f"mode {i} has an affine term c = {c}; (17) has a zero diagonal entry in the "
                    f"row of a_i and is infeasible for such a mode, so {method.name} cannot "
                    f"certify it. Use the cell-bounded method '{method.name}*' (eqs. (19)/(20)) "
                    "or the PWA controller (29).")
        if slabs is not None:
            raise MethodError(f"{method.name} does not use cell bounds; slabs go with the "
                              "starred methods and 'stabilize'")
    if method.needs_x0:
        if x0 is None:
            raise MethodError(f"{method.name} depends on the initial state: give x0")
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (pwa.num_states,):
            raise ShapeError(f"x0 must have shape ({pwa.num_states},); got {x0.shape}")
        if not np.any(x0):
            # The start block (18)/(22) is [gamma, 0; 0, W] >= 0: it binds nothing, and the
            # bound it gives is 0 whatever the controller.
            raise MethodError(f"{method.name} bounds the cost from x0, and x0 = 0 bounds "
                              "nothing: give a nonzero x0 (or SDP2, which takes none)")
        return x0
    if x0 is not None:
        raise MethodError(f"{method.name} does not depend on the initial state; do not give x0")
    return None
