"""What the model allows: the largest push that a PWA model can bring back to rest.

For a push ``x_0 = t d`` along a state direction ``d`` and a fixed mode sequence
``s_0 .. s_{K-1}``, :func:`~pwaqr_drake.mpc.push_limit.largest_push` (the program, on the
MPC floor, re-exported here) solves one linear program in ``(t, x_1 .. x_K,
u_0 .. u_{K-1})``::

    maximize t  subject to  x_0 = t d,  x_{k+1} = A_{s_k} x_k + B_{s_k} u_k + c_{s_k},
                            x_k in (cell s_k ∩ domain), tightened by ``margin``,  k < K,
                            x_K = 0 (``at_rest``),  lower <= u_k <= upper (``input_bounds``).

Any admissible plan of the model (open loop, with full knowledge of the push) that follows
the sequence and is at rest after ``K`` steps is feasible for the LP, so the value bounds
every controller that does so; without ``at_rest`` it bounds every controller that merely
keeps the model's assumptions for ``K`` steps along the sequence (for the box Valkyrie
without contact both give the same value: the feet's friction cones bind in the first
steps, not the return to rest). Without a sequence given the model limit is the largest of
these values over all ``num_modes^K`` sequences; the box Valkyrie's :func:`model_limit`
takes the one no-contact sequence (exact: it is the only one) and a structured family of
contact sequences (a lower bound; exact where it reaches the push range of the push state's
own cell, :attr:`ModelLimit.exact`). The LP duals say what binds
(:attr:`PushLimit.binding`).
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from ..model.pwa import as_system
from ..mpc.push_limit import (BindingRow, PushLimit, checked_direction, largest_push,
                              stage_polytopes)
from ..records import CompactRepr, SolveStatus
from ..systems.box_valkyrie.layout import (MODE_CONTACTS, BoxValkyrieParameters, input_names,
                                           push_state, state_names)
from ..systems.box_valkyrie.model import input_bounds as limb_bounds
from ..systems.box_valkyrie.model import make_system
from ..validation import flag, integer, real

__all__ = ["BindingRow", "ModelLimit", "PushLimit", "largest_push", "model_limit",
           "push_range", "stage_polytopes"]

def push_range(pwa, x_direction, modes: Sequence[int] | None = None,
               margin: float = 0.0) -> float:
    """The largest ``t >= 0`` with ``t d`` in the stage polytope of one of ``modes`` (all
    modes when None), or -inf when none holds any ``t d``, ``t >= 0``: an upper bound of
    :func:`largest_push` for every sequence starting in those modes (``x_0 = t d`` must lie
    in the first stage). The model limit equals it where a sequence reaches it.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    x_direction : array_like, shape (n,)
        The push direction ``d`` in the state space.
    modes : sequence of int, optional
        The first modes considered; None: all.
    margin : float, default 0
        The planning margin that tightens the stage polytopes.
    """
    pwa = as_system(pwa)
    d = checked_direction(pwa, x_direction)
    best = -np.inf
    stages = stage_polytopes(pwa, margin)
    for mode in range(pwa.num_modes) if modes is None else sorted(set(modes)):
        H, h = stages[mode]
        slope = H @ d
        # t slope <= h: t is bounded above by the rows with slope > 0, below by those < 0.
        low = max([0.0] + [h[r] / slope[r] for r in np.flatnonzero(slope < 0)])
        high = min([np.inf] + [h[r] / slope[r] for r in np.flatnonzero(slope > 0)])
        if np.all(h[slope == 0] >= 0) and low <= high:
            best = max(best, high)
    return float(best)


#: The contact family of :func:`model_limit`: the pushed side's hand on its wall from step
#: ``a`` in ``CONTACT_STARTS`` for ``CONTACT_LENGTHS`` steps. Step 0 is left out: the push
#: state has the hands at rest, ``hand_gap`` short of their walls, outside every contact cell.
CONTACT_STARTS = range(1, 8)
CONTACT_LENGTHS = range(1, 9)
#: The optional rebound: the other hand from ``REBOUND_DELAYS`` steps after the first window
#: ends, for ``REBOUND_LENGTHS`` steps.
REBOUND_DELAYS = range(0, 10)
REBOUND_LENGTHS = range(1, 6)
#: :attr:`ModelLimit.exact` when the value is within this (relative) of :func:`push_range`.
EXACT_TOLERANCE = 1e-7


@dataclass(frozen=True, eq=False, repr=False)
class ModelLimit(CompactRepr):
    """The box Valkyrie's model limit along one push direction (:func:`model_limit`).

    Attributes
    ----------
    value : float or None
        The largest push speed over the family's sequences (None when no LP is optimal).
    angle : float
        Push direction (degrees from +x,
        :func:`~pwaqr_drake.systems.box_valkyrie.layout.push_direction`).
    contact : bool
        False: the one no-contact sequence (exact). True: the contact family (a lower bound on
        the model limit with contact, exact where ``exact``).
    margin : float
    max_limb_speed : float or None
        The limb speed bound imposed: the layout's
        (:func:`~pwaqr_drake.systems.box_valkyrie.model.input_bounds`).
    best : PushLimit or None
        The LP of the best sequence: its plan and what binds (``best.binding``).
    push_range : float
        The largest push whose state lies in the (tightened) no-contact stage: an upper bound of
        every sequence (:func:`push_range`).
    exact : bool
        True when the value is the model limit: no contact, or the value reaches
        ``push_range`` (the push state's own rows bind, nothing can do better).
    by_contact_start : dict
        Contact only: per first contact step ``a``, the best value of the windows from ``a``.
    num_lps : int
        LPs solved.
    failed : tuple of tuple
        Mode sequences whose LP ended neither optimal nor infeasible (their values are
        missing from the maximum; reported, never read as a number).
    """

    value: float | None
    angle: float
    contact: bool
    margin: float
    max_limb_speed: float | None
    best: PushLimit | None
    push_range: float
    exact: bool
    by_contact_start: dict
    num_lps: int
    failed: tuple


def _contact_mode(left: bool, right: bool) -> int:
    return MODE_CONTACTS.index((left, right))


def _contact_sequences(pushed: int, steps: int):
    """``(a, modes)`` of the family: the pushed side's hand mode ``pushed`` on ``[a, b)``."""
    for a in CONTACT_STARTS:
        for b in (a + length for length in CONTACT_LENGTHS):
            if b <= steps:
                yield a, tuple(pushed if a <= k < b else 0 for k in range(steps))


def model_limit(params: BoxValkyrieParameters, angle: float, contact: bool,
                margin: float = 0.0, steps: int = 60, *, rebound: bool = False) -> ModelLimit:
    """The largest push along ``angle`` that the box Valkyrie's model brings to rest in
    ``steps`` steps, without or with hand contact (module docstring).

    Without contact the only sequence is ``0^steps`` (one LP): the exact model limit of every
    controller that keeps the hands off the walls. With contact the sequences are the hand on
    the pushed side's wall (the right hand for ``cos(angle) > 0``) on ``[a, b)``,
    ``a`` in :data:`CONTACT_STARTS`, ``b - a`` in :data:`CONTACT_LENGTHS` (56 LPs at 60 steps);
    with ``rebound`` also the other hand after the best of them (:data:`REBOUND_DELAYS` x
    :data:`REBOUND_LENGTHS`, 50 LPs more). A structured family gives a **lower bound** on the
    model limit with contact, **exact where it reaches** :attr:`ModelLimit.push_range`: the
    push state itself is then on a row of its stage (the speed range, less the margin), which
    no plan can relax.

    The layout's limb speed limit is imposed (``input_bounds`` of
    :func:`~pwaqr_drake.systems.box_valkyrie.model.input_bounds`); to compare, replace
    ``max_limb_speed`` in ``params``.

    Parameters
    ----------
    params : BoxValkyrieParameters
    angle : float
        The push direction in the plane (radians).
    contact : bool
        Whether hand contact sequences are tried.
    margin : float, default 0
        The planning margin that tightens the cells.
    steps : int, default 60
        The horizon ``K`` (at least 2).
    rebound : bool, default False
        Also try the other hand after the best contact sequence.

    Raises
    ------
    ModelError, OptionError
        ``params`` is not a :class:`BoxValkyrieParameters`; a bad angle, margin or step count.
    """
    if not isinstance(params, BoxValkyrieParameters):
        raise ModelError(f"params must be BoxValkyrieParameters; got {type(params).__name__}")
    angle = real(angle, "angle")
    contact, rebound = flag(contact, "contact"), flag(rebound, "rebound")
    margin = real(margin, "margin", lower=0.0)
    steps = integer(steps, "steps", minimum=2)
    pwa = make_system(params)
    d = push_state(angle, 1.0)
    bounds = limb_bounds(params)

    def solve(modes):
        return largest_push(pwa, d, modes, margin=margin, input_bounds=bounds,
                            state_names=state_names(), input_names=input_names())

    free = _contact_mode(False, False)
    limits, by_start = [], {}
    if not contact:
        limits.append(solve((free,) * steps))
    else:
        right = np.cos(np.deg2rad(angle)) > 0
        pushed = _contact_mode(not right, right)
        other = _contact_mode(right, not right)
        for a, modes in _contact_sequences(pushed, steps):
            limits.append(solve(modes))
            if limits[-1].value is not None:
                by_start[a] = max(by_start.get(a, -np.inf), limits[-1].value)
        if rebound:
            first = _best(limits)
            if first is not None:
                end = max(k for k, s in enumerate(first.modes) if s == pushed) + 1
                for delay in REBOUND_DELAYS:
                    for length in REBOUND_LENGTHS:
                        window = range(end + delay, min(end + delay + length, steps))
                        if window:
                            modes = list(first.modes)
                            for k in window:
                                modes[k] = other
                            limits.append(solve(tuple(modes)))
    best = _best(limits)
    bound = push_range(pwa, d, (free,), margin)
    value = None if best is None else best.value
    exact = value is not None and (not contact or value >= bound - EXACT_TOLERANCE * (1 + bound))
    failed = tuple(lp.modes for lp in limits
                   if lp.status not in (SolveStatus.OPTIMAL, SolveStatus.INFEASIBLE))
    return ModelLimit(value, angle, contact, margin, params.max_limb_speed, best, bound, exact,
                      by_start, len(limits), failed)


def _best(limits) -> PushLimit | None:
    solved = [lp for lp in limits if lp.value is not None]
    return max(solved, key=lambda lp: lp.value) if solved else None
