"""What the model allows: the largest push that a PWA model can bring back to rest.

For a push ``x_0 = t d`` along a state direction ``d`` and a fixed mode sequence
``s_0 .. s_{K-1}``, :func:`largest_push` solves one linear program in ``(t, x_1 .. x_K,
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
import scipy.sparse as sparse
from scipy.optimize import linprog

from ..errors import ModelError, ShapeError
from ..model.pwa import as_system
from ..model.tighten import planning_cells
from ..records import CompactRepr
from ..systems.box_valkyrie.layout import (MODE_CONTACTS, BoxValkyrieParameters, input_names,
                                           push_state, state_names)
from ..systems.box_valkyrie.model import input_bounds as limb_bounds
from ..systems.box_valkyrie.model import make_system
from ..validation import as_array, bound_pair, flag, integer, real

__all__ = ["BindingRow", "ModelLimit", "PushLimit", "largest_push", "model_limit",
           "push_range"]

#: Relative feasibility tolerance of HiGHS (primal and dual) for the plan LPs.
LP_TOLERANCE = 1e-9
#: Relative slack with which the returned plan is re-checked against every row and the
#: dynamics (``|residual| <= PLAN_TOLERANCE * (1 + |rhs|)``); above HiGHS's own tolerance,
#: which it reaches on the LP's scaled rows.
PLAN_TOLERANCE = 1e-7
#: A row binds when its dual (the increase of ``t`` per unit relaxation of the row) exceeds this.
DUAL_TOLERANCE = 1e-9
#: HiGHS's status codes (``scipy.optimize.linprog``) by name.
_STATUS = {0: "optimal", 1: "iteration limit", 2: "infeasible", 3: "unbounded",
           4: "numerical difficulties"}


@dataclass(frozen=True)
class BindingRow:
    """One constraint of the plan LP with a positive dual.

    Attributes
    ----------
    step : int
        The stage ``k`` of the row.
    mode : int
        The mode ``s_k`` whose stage polytope (cell ∩ domain) holds the row; -1 for an input
        bound.
    row : int
        The row's index in that polytope (as :func:`stage_polytopes` returns it), or the
        input's index for an input bound.
    text : str
        The row in state (or input) names, e.g. ``"+1*com_vx <= 2"``.
    dual : float
        ``dt / d(rhs)``: how much the largest push grows per unit relaxation of the row.
    """

    step: int
    mode: int
    row: int
    text: str
    dual: float

    def __str__(self) -> str:
        return f"step {self.step}: {self.text} (dual {self.dual:.3g})"


@dataclass(frozen=True, eq=False, repr=False)
class PushLimit(CompactRepr):
    """The plan LP of one mode sequence (:func:`largest_push`).

    Attributes
    ----------
    value : float or None
        The largest push ``t``; None unless ``status`` is ``"optimal"``: a non-optimal LP is
        never read as a number.
    status : str
        ``"optimal"`` (and the plan passed its re-check), ``"infeasible"``, ``"unbounded"``,
        ``"iteration limit"``, ``"numerical difficulties"`` or ``"inaccurate"`` (HiGHS said
        optimal but the plan violates a row or the dynamics by more than
        :data:`PLAN_TOLERANCE`).
    modes : tuple of int
        The mode sequence ``s_0 .. s_{K-1}``.
    margin : float
    binding : tuple of BindingRow
        The rows with a positive dual, largest first (empty unless optimal).
    states, inputs : ndarray or None
        The plan: ``x_0 .. x_K`` (K + 1, n) and ``u_0 .. u_{K-1}`` (K, m).
    """

    value: float | None
    status: str
    modes: tuple
    margin: float
    binding: tuple = ()
    states: np.ndarray | None = None
    inputs: np.ndarray | None = None

    @property
    def max_input(self) -> float | None:
        """The plan's largest ``|u_i|`` (None without a plan)."""
        return None if self.inputs is None else float(np.max(np.abs(self.inputs)))


def stage_polytopes(pwa, margin: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per mode ``(H, h)`` of its cell ∩ domain tightened by ``margin``
    (:func:`~pwaqr_drake.model.tighten.planning_cells`), each row once: a cell that repeats
    a domain row would split that row's dual between the copies.

    Raises
    ------
    OptionError, ModelError
        A bad margin; a margin that empties a cell.
    """
    out = []
    for H, h in planning_cells(as_system(pwa), margin):
        _, first = np.unique(np.column_stack([H, h]), axis=0, return_index=True)
        keep = np.sort(first)
        out.append((H[keep], h[keep]))
    return out


def push_range(pwa, x_direction, modes: Sequence[int] | None = None,
               margin: float = 0.0) -> float:
    """The largest ``t >= 0`` with ``t d`` in the stage polytope of one of ``modes`` (all
    modes when None), or -inf when none holds any ``t d``, ``t >= 0``: an upper bound of
    :func:`largest_push` for every sequence starting in those modes (``x_0 = t d`` must lie
    in the first stage). The model limit equals it where a sequence reaches it."""
    pwa = as_system(pwa)
    d = _direction(pwa, x_direction)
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


def _direction(pwa, x_direction) -> np.ndarray:
    d = as_array(x_direction, (pwa.num_states,), "x_direction")
    if not np.any(d):
        raise ModelError("x_direction must be a nonzero state direction")
    return d


def _names(names, size, prefix, what):
    if names is None:
        return [f"{prefix}{i}" for i in range(size)]
    names = list(names)
    if len(names) != size or not all(isinstance(n, str) for n in names):
        raise ShapeError(f"{what} must be {size} strings; got {names!r}")
    return names


def _row_text(a, b, names) -> str:
    terms = " ".join(f"{a[j]:+.4g}*{names[j]}" for j in np.flatnonzero(a))
    return f"{terms} <= {b:.6g}"


def largest_push(pwa, x_direction, modes: Sequence[int], *, margin: float = 0.0,
                 input_bounds=None, at_rest: bool = True, state_names: Sequence[str] | None = None,
                 input_names: Sequence[str] | None = None) -> PushLimit:
    """The largest push ``x_0 = t d`` that the mode sequence ``modes`` brings back to rest:
    one LP (module docstring), solved by HiGHS.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    x_direction : array_like, shape (n,)
        The push direction ``d`` (nonzero).
    modes : sequence of int
        ``s_0 .. s_{K-1}``, ``K >= 1``: the mode of each stage; state ``x_k`` must lie in
        cell ``s_k`` ∩ domain.
    margin : float
        Every stage row ``a'x <= b`` becomes ``a'x <= b - margin |a|`` (:func:`stage_polytopes`).
    input_bounds : (lower, upper), optional
        Bounds of every ``u_k`` (shape (m,) each; ``-inf`` / ``inf`` for none).
    at_rest : bool
        Require ``x_K = 0``; otherwise the plan only has to stay admissible for ``K`` steps.
    state_names, input_names : sequence of str, optional
        Names for :attr:`PushLimit.binding` (``x0, x1, ...`` and ``u0, ...`` when omitted).

    Returns
    -------
    PushLimit

    Raises
    ------
    ShapeError, ModelError, OptionError
        A bad argument (named in the message).
    """
    pwa = as_system(pwa)
    n, m = pwa.num_states, pwa.num_inputs
    d = _direction(pwa, x_direction)
    if isinstance(modes, (str, bytes)) or not isinstance(modes, Sequence) or not modes:
        raise ShapeError(f"modes must be a nonempty sequence of mode indices; got {modes!r}")
    modes = tuple(integer(s, "modes[k]", minimum=0, maximum=pwa.num_modes - 1) for s in modes)
    margin = real(margin, "margin", lower=0.0)
    at_rest = flag(at_rest, "at_rest")
    lower, upper = ((np.full(m, -np.inf), np.full(m, np.inf)) if input_bounds is None
                    else bound_pair(input_bounds, m, "input_bounds"))
    x_names = _names(state_names, n, "x", "state_names")
    u_names = _names(input_names, m, "u", "input_names")
    stages = stage_polytopes(pwa, margin)
    K = len(modes)

    # Variables z = (t, x_0 .. x_K, u_0 .. u_{K-1}).
    ix, iu = 1, 1 + n * (K + 1)
    size = iu + m * K
    eye = sparse.identity(n, format="csr")
    A_blocks = sparse.block_diag([pwa.A[s] for s in modes], format="csr")
    B_blocks = sparse.block_diag([pwa.B[s] for s in modes], format="csr")
    # x_{k+1} - A x_k - B u_k = c for every k: columns of x_0..x_K then u.
    shift = sparse.hstack([sparse.csr_matrix((n * K, n)), sparse.identity(n * K)])
    keep_x = sparse.hstack([sparse.identity(n * K), sparse.csr_matrix((n * K, n))])
    dynamics = sparse.hstack([sparse.csr_matrix((n * K, 1)), shift - A_blocks @ keep_x,
                              -B_blocks])
    start = sparse.hstack([sparse.csr_matrix(-d.reshape(n, 1)), eye,
                           sparse.csr_matrix((n, size - ix - n))])
    rows = [start, dynamics]
    rhs = [np.zeros(n), np.concatenate([pwa.c[s] for s in modes])]
    if at_rest:
        rows.append(sparse.hstack([sparse.csr_matrix((n, iu - n)), eye,
                                   sparse.csr_matrix((n, m * K))]))
        rhs.append(np.zeros(n))
    A_eq, b_eq = sparse.vstack(rows, format="csr"), np.concatenate(rhs)
    H_all = sparse.block_diag([stages[s][0] for s in modes], format="csr")
    A_ub = sparse.hstack([sparse.csr_matrix((H_all.shape[0], 1)), H_all,
                          sparse.csr_matrix((H_all.shape[0], n + m * K))], format="csr")
    b_ub = np.concatenate([stages[s][1] for s in modes])
    bounds = np.zeros((size, 2))
    bounds[:, 0], bounds[:, 1] = -np.inf, np.inf
    bounds[0, 0] = 0.0
    bounds[iu:, 0], bounds[iu:, 1] = np.tile(lower, K), np.tile(upper, K)
    cost = np.zeros(size)
    cost[0] = -1.0
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds,
                  method="highs", options={"primal_feasibility_tolerance": LP_TOLERANCE,
                                           "dual_feasibility_tolerance": LP_TOLERANCE})
    status = _STATUS.get(res.status, f"status {res.status}")
    if status != "optimal":
        return PushLimit(None, status, modes, margin)
    z = res.x
    x, u = z[ix:iu].reshape(K + 1, n), z[iu:].reshape(K, m)
    if not _plan_holds(pwa, modes, stages, d, z[0], x, u, lower, upper, at_rest):
        return PushLimit(None, "inaccurate", modes, margin)
    binding = []
    duals = -res.ineqlin.marginals   # d(-t)/d(b_ub) <= 0 for a minimization
    offsets = np.cumsum([0] + [len(stages[s][1]) for s in modes])
    for index in np.flatnonzero(duals > DUAL_TOLERANCE):
        k = int(np.searchsorted(offsets, index, side="right") - 1)
        row = int(index - offsets[k])
        H, h = stages[modes[k]]
        binding.append(BindingRow(k, modes[k], row, _row_text(H[row], h[row], x_names),
                                  float(duals[index])))
    for side, marginals, sign in (("<=", res.upper.marginals, -1.0),
                                  (">=", res.lower.marginals, 1.0)):
        per_input = sign * marginals[iu:]
        for index in np.flatnonzero(per_input > DUAL_TOLERANCE):
            k, i = divmod(int(index), m)
            bound = upper[i] if side == "<=" else lower[i]
            binding.append(BindingRow(k, -1, i, f"{u_names[i]} {side} {bound:.6g}",
                                      float(per_input[index])))
    binding.sort(key=lambda b: -b.dual)
    return PushLimit(float(z[0]), status, modes, margin, tuple(binding), x, u)


def _plan_holds(pwa, modes, stages, d, t, x, u, lower, upper, at_rest) -> bool:
    """The plan re-checked, scale-free (:data:`PLAN_TOLERANCE`): start, dynamics, every stage
    row, the input bounds and the rest condition."""
    def close(value, target):
        return np.all(np.abs(value - target) <= PLAN_TOLERANCE * (1.0 + np.abs(target)))
    ok = close(x[0], t * d) and (not at_rest or close(x[-1], 0.0))
    for k, s in enumerate(modes):
        H, h = stages[s]
        ok = ok and close(x[k + 1], pwa.A[s] @ x[k] + pwa.B[s] @ u[k] + pwa.c[s])
        ok = ok and np.all(H @ x[k] <= h + PLAN_TOLERANCE * (1.0 + np.abs(h)))
    ok = ok and np.all(u <= upper + PLAN_TOLERANCE * (1.0 + np.abs(upper)))
    ok = ok and np.all(u >= lower - PLAN_TOLERANCE * (1.0 + np.abs(lower)))
    return bool(ok)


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
        Push direction (degrees from +x, :func:`~pwaqr_drake.systems.box_valkyrie.layout.push_direction`).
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
    failed = tuple(lp.modes for lp in limits if lp.status not in ("optimal", "infeasible"))
    return ModelLimit(value, angle, contact, margin, params.max_limb_speed, best, bound, exact,
                      by_start, len(limits), failed)


def _best(limits) -> PushLimit | None:
    solved = [lp for lp in limits if lp.value is not None]
    return max(solved, key=lambda lp: lp.value) if solved else None
