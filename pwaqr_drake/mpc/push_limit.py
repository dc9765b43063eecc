"""The model-limit program: the largest push that a mode sequence brings back to rest.

For a push ``x_0 = t d`` along a state direction ``d`` and a fixed mode sequence
``s_0 .. s_{K-1}``, :func:`largest_push` solves one linear program in ``(t, x_0 .. x_K,
u_0 .. u_{K-1})``::

    maximize t  subject to  x_0 = t d,  x_{k+1} = A_{s_k} x_k + B_{s_k} u_k + c_{s_k},
                            x_k in (cell s_k ∩ domain), tightened by ``margin``,  k < K,
                            x_K = 0 (``at_rest``),  u_k in U (``input_bounds``).

The rows are those of an :class:`~pwaqr_drake.mpc.problem.MPCProblem` (:func:`push_problem`:
every stage, ``x_0`` included, in its tightened cell, each row once; one terminal piece of
kind ``REST`` or ``FREE``), read by :meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows`. Any
admissible plan of the model (open loop, with full knowledge of the push) that follows the
sequence and is at rest after ``K`` steps is feasible for the LP, so the value bounds every
controller that does so; without ``at_rest`` it bounds every controller that merely keeps
the model's assumptions for ``K`` steps along the sequence. The LP duals say what binds
(:attr:`PushLimit.binding`). The box Valkyrie's experiment over sequence families is
:mod:`pwaqr_drake.experiments.model_limit`.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sparse
from scipy.optimize import linprog

from ..errors import ModelError, ShapeError
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.quadratic import PiecewiseQuadratic
from ..model.tighten import planning_cells
from ..records import CompactRepr, SolveStatus
from ..validation import as_array, flag, integer, real
from .plan_check import plan_violations
from .problem import MPCProblem, TerminalKind, TerminalPiece, input_rows

__all__ = ["BindingRow", "PushLimit", "checked_direction", "largest_push", "push_problem",
           "stage_polytopes"]

#: Relative feasibility tolerance of HiGHS (primal and dual) for the plan LPs.
LP_TOLERANCE = 1e-9
#: A row binds when its dual (the increase of ``t`` per unit relaxation of the row) exceeds this.
DUAL_TOLERANCE = 1e-9
#: HiGHS's status codes (``scipy.optimize.linprog``): the verdicts, and the names of the others.
_VERDICTS = {0: SolveStatus.OPTIMAL, 2: SolveStatus.INFEASIBLE, 3: SolveStatus.UNBOUNDED}
_REASONS = {1: "iteration limit", 4: "numerical difficulties"}


@dataclass(frozen=True)
class BindingRow:
    """One constraint of the plan LP with a positive dual.

    Attributes
    ----------
    step : int
        The stage ``k`` of the row.
    mode : int
        The mode ``s_k`` whose stage polytope (cell ∩ domain) holds the row; -1 for an input
        row.
    row : int
        The row's index in that polytope (as :func:`stage_polytopes` returns it), or the
        input's index for an input bound (the row's index in ``U`` for another input row).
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
        The largest push ``t``; None unless ``status`` is ``OPTIMAL``: a non-optimal LP is
        never read as a number.
    status : SolveStatus
        ``OPTIMAL`` (and the plan passed its re-check), ``INFEASIBLE``, ``UNBOUNDED`` or
        ``UNRESOLVED`` (with the ``reason``).
    modes : tuple of int
        The mode sequence ``s_0 .. s_{K-1}``.
    margin : float
    binding : tuple of BindingRow
        The rows with a positive dual, largest first (empty unless optimal).
    states, inputs : ndarray or None
        The plan: ``x_0 .. x_K`` (K + 1, n) and ``u_0 .. u_{K-1}`` (K, m).
    reason : str
        Why it is ``UNRESOLVED``: ``"iteration limit"``, ``"numerical difficulties"`` or
        ``"inaccurate"`` (HiGHS said optimal but the plan, re-simulated from ``t d`` with the
        modes' matrices, violates a row: :func:`~pwaqr_drake.mpc.plan_check.plan_violations`,
        relative :data:`~pwaqr_drake.mpc.plan_check.PLAN_TOLERANCE`); empty otherwise.
    """

    value: float | None
    status: SolveStatus
    modes: tuple
    margin: float
    binding: tuple = ()
    states: np.ndarray | None = None
    inputs: np.ndarray | None = None
    reason: str = ""

    @property
    def max_input(self) -> float | None:
        """The plan's largest ``|u_i|`` (None without a plan)."""
        return None if self.inputs is None else float(np.max(np.abs(self.inputs)))


def stage_polytopes(pwa, margin: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per mode ``(H, h)`` of its cell ∩ domain tightened by ``margin``
    (:func:`~pwaqr_drake.model.tighten.planning_cells`), each row once: a cell that repeats
    a domain row would split that row's dual between the copies.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    margin : float
        ``>= 0``: every row ``a'x <= b`` becomes ``a'x <= b - margin |a|``.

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


def checked_direction(pwa: PiecewiseAffineSystem, x_direction) -> np.ndarray:
    """``x_direction`` as a nonzero ``(n,)`` array.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    x_direction : array_like, shape (n,)

    Raises
    ------
    ShapeError, ModelError
        Not ``n`` finite numbers, or zero.
    """
    d = as_array(x_direction, (pwa.num_states,), "x_direction")
    if not np.any(d):
        raise ModelError("x_direction must be a nonzero state direction")
    return d


def push_problem(pwa: PiecewiseAffineSystem, steps: int, margin: float = 0.0,
                 input_bounds=None, at_rest: bool = True) -> MPCProblem:
    """The problem of the plan LP: ``steps`` stages, each (``x_0`` included) in its cell ∩
    domain tightened by ``margin`` (:func:`stage_polytopes`), inputs in ``U``, and one
    terminal piece: ``x_K = 0`` (``REST``) or nothing (``FREE``); no cost.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    steps : int
        ``K``.
    margin : float
    input_bounds : (lower, upper) or HPolyhedron, optional
    at_rest : bool

    Raises
    ------
    OptionError, ModelError, ShapeError
        A bad margin, step count or input bounds.
    """
    pwa = as_system(pwa)
    n, m, s = pwa.num_states, pwa.num_inputs, pwa.num_modes
    steps = integer(steps, "steps", minimum=1)
    stages = tuple(stage_polytopes(pwa, margin))
    zero = PiecewiseQuadratic((np.zeros((n, n)),), (np.zeros(n),), (0.0,))
    if at_rest:
        piece = TerminalPiece(zero, np.vstack([np.eye(n), -np.eye(n)]), np.zeros(2 * n), None,
                              None, None, None, "rest", TerminalKind.REST)
    else:
        piece = TerminalPiece(zero, np.zeros((0, n)), np.zeros(0), None, None, None, None,
                              "free", TerminalKind.FREE)
    return MPCProblem(system=pwa, horizon=steps, Q=(np.zeros((n, n)),) * s,
                      R=(np.zeros((m, m)),) * s, margin=float(margin), modes=tuple(range(s)),
                      start_cells=stages, stage_cells=stages,
                      inputs=input_rows(input_bounds, m),
                      state_set=(pwa.domain.A(), pwa.domain.b()), pieces=(piece,))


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
    one LP (module docstring) on the rows of :func:`push_problem`, solved by HiGHS.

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
    input_bounds : (lower, upper) or HPolyhedron, optional
        ``U``, imposed on every ``u_k`` (``-inf`` / ``inf`` entries for none).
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
    d = checked_direction(pwa, x_direction)
    if isinstance(modes, (str, bytes)) or not isinstance(modes, Sequence) or not modes:
        raise ShapeError(f"modes must be a nonempty sequence of mode indices; got {modes!r}")
    modes = tuple(integer(s, "modes[k]", minimum=0, maximum=pwa.num_modes - 1) for s in modes)
    margin = real(margin, "margin", lower=0.0)
    at_rest = flag(at_rest, "at_rest")
    problem = push_problem(pwa, len(modes), margin, input_bounds, at_rest)
    rows = problem.rows(modes + (0,))
    x_names = _names(state_names, n, "x", "state_names")
    u_names = _names(input_names, m, "u", "input_names")
    K = len(modes)
    stages = (rows.start,) + rows.stages  # the polytopes of x_0 .. x_{K-1}
    F, f = rows.inputs

    # Variables z = (t, x_0 .. x_K, u_0 .. u_{K-1}).
    ix, iu = 1, 1 + n * (K + 1)
    size = iu + m * K
    eye = sparse.identity(n, format="csr")
    A_blocks = sparse.block_diag([A for A, _, _ in rows.dynamics], format="csr")
    B_blocks = sparse.block_diag([B for _, B, _ in rows.dynamics], format="csr")
    # x_{k+1} - A x_k - B u_k = c for every k: columns of x_0..x_K then u.
    shift = sparse.hstack([sparse.csr_matrix((n * K, n)), sparse.identity(n * K)])
    keep_x = sparse.hstack([sparse.identity(n * K), sparse.csr_matrix((n * K, n))])
    dynamics = sparse.hstack([sparse.csr_matrix((n * K, 1)), shift - A_blocks @ keep_x,
                              -B_blocks])
    start = sparse.hstack([sparse.csr_matrix(-d.reshape(n, 1)), eye,
                           sparse.csr_matrix((n, size - ix - n))])
    A_eq = sparse.vstack([start, dynamics], format="csr")
    b_eq = np.concatenate([np.zeros(n), np.concatenate([c for _, _, c in rows.dynamics])])
    # Stage rows of x_0 .. x_{K-1}, the terminal rows of x_K, the input rows of every u_k.
    H_all = sparse.block_diag([H for H, _ in stages] + [rows.terminal[0]], format="csr")
    F_all = sparse.block_diag([F] * K, format="csr")
    A_ub = sparse.vstack([
        sparse.hstack([sparse.csr_matrix((H_all.shape[0], 1)), H_all,
                       sparse.csr_matrix((H_all.shape[0], m * K))]),
        sparse.hstack([sparse.csr_matrix((F_all.shape[0], iu)), F_all])], format="csr")
    b_ub = np.concatenate([h for _, h in stages] + [rows.terminal[1]] + [f] * K)
    bounds = np.zeros((size, 2))
    bounds[:, 0], bounds[:, 1] = -np.inf, np.inf
    bounds[0, 0] = 0.0
    cost = np.zeros(size)
    cost[0] = -1.0
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds,
                  method="highs", options={"primal_feasibility_tolerance": LP_TOLERANCE,
                                           "dual_feasibility_tolerance": LP_TOLERANCE})
    status = _VERDICTS.get(res.status, SolveStatus.UNRESOLVED)
    if status is not SolveStatus.OPTIMAL:
        return PushLimit(None, status, modes, margin,
                         reason=_REASONS.get(res.status, "") if status is
                         SolveStatus.UNRESOLVED else "")
    z = res.x
    x, u = z[ix:iu].reshape(K + 1, n), z[iu:].reshape(K, m)
    if plan_violations(problem, z[0] * d, u, modes):
        return PushLimit(None, SolveStatus.UNRESOLVED, modes, margin, reason="inaccurate")
    binding = []
    duals = -res.ineqlin.marginals   # d(-t)/d(b_ub) <= 0 for a minimization
    offsets = np.cumsum([0] + [len(h) for _, h in stages])
    for index in np.flatnonzero(duals[:offsets[-1]] > DUAL_TOLERANCE):
        k = int(np.searchsorted(offsets, index, side="right") - 1)
        row = int(index - offsets[k])
        H, h = stages[k]
        binding.append(BindingRow(k, modes[k], row, _row_text(H[row], h[row], x_names),
                                  float(duals[index])))
    first_input = len(b_ub) - len(f) * K
    for index in np.flatnonzero(duals[first_input:] > DUAL_TOLERANCE):
        k, r = divmod(int(index), len(f))
        binding.append(BindingRow(k, -1, *_input_row(F[r], f[r], r, u_names),
                                  float(duals[first_input + index])))
    binding.sort(key=lambda b: -b.dual)
    return PushLimit(float(z[0]), status, modes, margin, tuple(binding), x, u)


def _input_row(row, bound, r, names) -> tuple[int, str]:
    """``(index, text)`` of an input row: a bound ``u_i <= b`` or ``u_i >= b`` by the input's
    index, another row by its index in ``U``."""
    (nonzero,) = np.nonzero(row)
    if len(nonzero) == 1 and abs(row[nonzero[0]]) == 1.0:
        i = int(nonzero[0])
        side, value = ("<=", bound) if row[i] > 0 else (">=", -bound)
        return i, f"{names[i]} {side} {value:.6g}"
    return r, _row_text(row, bound, names)
