"""The terminal set of robust certified MPC: a polytope robustly invariant under the shift.

With the error tube of :mod:`.tube`, the shift of a plan made at ``x_0`` is re-made at the
measured ``x_1 = z_1 + e_1``: its states are the old plan's plus the one-step error propagated
along the modes, so its state before the terminal law is ``z_N + delta`` with ``delta`` in
``Delta = {Phi d : d in D_{s_0}}`` (``Phi = A_{s_{N-1}} .. A_{s_1}``, every sequence). The
terminal polytope ``O`` must therefore satisfy, with the law ``u = K x`` of mode ``s``,
``A_T = A_s + B_s K``:

    O ⊆ C ⊖ E_N (every sequence's error set),   K (O ⊕ Delta) ⊆ U,   A_T (O ⊕ Delta) ⊆ O,

``C`` the planning cell of ``s``. :func:`robust_terminal` computes the largest such ``O``
from ``O_0`` (the first two conditions) by the pre-image recursion ``O_{k+1} = O_k ∩ {z :
A_T z ∈ O_k ⊖ A_T Delta}`` until no new row cuts (the maximal robust positively invariant
set of ``z+ = A_T z + A_T delta`` in ``O_0``), with ``Delta`` outer-bounded by a box in an
orthonormal basis ``U`` of the error subspace (:meth:`~.tube.ErrorTube.error_subspace`), its
sides the exact supports of ``Delta`` along ``+-U``: a row the error never reaches keeps its
bound exactly. The cost ``V = x'P x`` must decrease by the stage cost under the law
on the nominal model (re-checked), which gives the cost statement of ``docs/math.md``,
"Robust certified MPC: tubes".
"""

import itertools
from dataclasses import dataclass

import numpy as np

from ..errors import MethodError, ShapeError
from ..model.cells import maximize, normalized_rows
from ..model.quadratic import PiecewiseQuadratic
from ..records import CompactRepr
from ..validation import as_array, integer
from .problem import TerminalKind, TerminalPiece
from .tube import ErrorTube

__all__ = ["RobustTerminal", "check_terminal_cost", "preimage_recursion", "robust_terminal",
           "terminal_demand"]

#: The relative slack of the certified decrease ``A_T'P A_T - P + Q + K'RK <= 0`` (in units of
#: ``||P||``) accepted when the terminal cost is re-checked.
DECREASE_TOLERANCE = 1e-7
#: A pre-image row is kept when it cuts the polytope by more than this (relative to its
#: bound's size); the recursion stops when no row cuts.
CUT_TOLERANCE = 1e-9
#: Pre-image steps before the recursion gives up (the law contracts too slowly for the error).
MAX_STEPS = 400


@dataclass(frozen=True, eq=False, repr=False)
class RobustTerminal(CompactRepr):
    """The robust terminal piece (:func:`robust_terminal`) and how it was found.

    Attributes
    ----------
    piece : TerminalPiece
        ``V = x'P x`` on the polytope ``O`` (no level), with the law ``u = K x`` of its mode.
    basis : ndarray, shape (n, r)
        ``U``: the error subspace.
    lower, upper : ndarray, shape (r,)
        The box of ``Delta`` (the one-step error propagated to step ``N``) in the
        coordinates ``U'd``.
    steps : int
        Pre-image steps until no row cut.
    rows : int
        The rows of ``O``.
    """

    piece: TerminalPiece
    basis: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    steps: int
    rows: int


def check_terminal_cost(pwa, mode: int, K: np.ndarray, P: np.ndarray, Q: np.ndarray,
                        R: np.ndarray, what: str) -> None:
    """Refuse a terminal law whose mode has ``c != 0`` (the origin is not its fixed point) or
    whose cost does not decrease by the stage cost on the nominal model:
    ``A_T'P A_T - P + Q + K'R K <= 0`` to :data:`DECREASE_TOLERANCE` in units of ``||P||``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
        The nominal system.
    mode : int
    K : ndarray, shape (m, n)
    P : ndarray, shape (n, n)
    Q, R : ndarray
    what : str
        The caller, for the message.

    Raises
    ------
    MethodError
        Either condition fails (the message names which).
    """
    if np.any(pwa.c[mode]):
        raise MethodError(f"{what}: mode {mode} has c != 0 (the origin is not its fixed "
                          "point under u = K x)")
    A_T = pwa.A[mode] + pwa.B[mode] @ K
    decrease = A_T.T @ P @ A_T - P + Q + K.T @ R @ K
    worst = float(np.max(np.linalg.eigvalsh(0.5 * (decrease + decrease.T))))
    if worst > DECREASE_TOLERANCE * max(float(np.linalg.norm(P, 2)), 1.0):
        raise MethodError(f"{what}: V does not decrease by the stage cost under the "
                          f"law (largest eigenvalue {worst:.3g})")


def preimage_recursion(rows: tuple, successor_rows, what: str,
                       max_rows: float = np.inf) -> tuple:
    """The largest subset of ``{G x <= g}`` (``rows``, unit rows) that contains the pre-image
    of itself: from the rows added at each step, ``successor_rows(H, h)`` gives the rows
    ``(M, b)`` whose half-spaces ``{x : M x <= b}`` the set must lie in; a row is kept only
    when an LP shows it cuts, and the recursion stops when none does. Returns ``(G, g, steps)``.

    Parameters
    ----------
    rows : (G, g)
        The first set, unit rows.
    successor_rows : callable
        ``(H, h) -> (M, b)`` for the newest rows.
    what : str
        The caller, for the messages.
    max_rows : float, default inf
        Refuse once the set has more rows.

    Raises
    ------
    MethodError
        The set becomes empty, has not stopped within :data:`MAX_STEPS`, has more than
        ``max_rows`` rows, or a zero row of the image exceeds its bound.
    """
    G, g = rows
    n = G.shape[1]
    newest = rows
    for step in range(1, MAX_STEPS + 1):
        added_G, added_g = [], []
        for row, b in zip(*successor_rows(*newest)):
            size = float(np.linalg.norm(row))
            if size == 0.0:
                if b < 0:
                    raise MethodError(f"{what}: no polytope is robustly invariant (an offset "
                                      "or the error alone leaves a row)")
                continue
            top = maximize(G, g, row)
            if top is None:
                raise MethodError(f"{what}: the invariant polytope is empty at pre-image "
                                  f"step {step}")
            if top > b + CUT_TOLERANCE * (abs(b) + size):
                added_G.append(row / size)
                added_g.append(b / size)
        if not added_G:
            return G, g, step
        newest = (np.array(added_G), np.array(added_g))
        G, g = np.vstack([G, newest[0]]), np.concatenate([g, newest[1]])
        if len(g) > max_rows:
            raise MethodError(f"{what}: more than {max_rows} rows after {step} pre-image steps "
                              "(the recursion converges too slowly, or toward the empty set: "
                              "a smaller set, or a faster law)")
        if maximize(G, g, np.zeros(n)) is None:
            raise MethodError(f"{what}: the invariant polytope is empty at pre-image step "
                              f"{step}")
    raise MethodError(f"{what}: the pre-image recursion still cuts after {MAX_STEPS} steps "
                      "(the law contracts too slowly for the error)")


def _box_support(box, directions):
    """``max`` of ``a'd`` over ``d = U y``, ``lower <= y <= upper`` per row ``a``."""
    basis, lower, upper = box
    coordinates = np.atleast_2d(directions) @ basis
    return np.maximum(coordinates * lower, coordinates * upper).sum(axis=1)


def _first_polytope(tube, K, N, cell, inputs, mode):
    """The box of ``Delta`` and ``O_0``: the cell's rows moved in by the strictest ``E_N``,
    the law's input rows by ``K Delta``, and with a model error bound the law's model error
    rows (:meth:`~.tube.ErrorTube.error_rows` at ``(z, K z)``, ``z`` in ``O ⊕ Delta``, after
    the strictest ``E_{N-1}``); with the moves of the cell's rows."""
    pwa = tube.uncertain.nominal
    basis = tube.error_subspace()
    box = (basis, -np.array([tube.propagated_support(N, -e) for e in basis.T]),
           np.array([tube.propagated_support(N, e) for e in basis.T]))
    H, h = (np.asarray(part, dtype=float) for part in cell)
    worst_error = np.max([tube.support(prefix, H) for prefix in
                          itertools.product(range(pwa.num_modes), repeat=N)], axis=0)
    F, f = (np.asarray(part, dtype=float) for part in inputs)
    G = np.vstack([H, F @ K])
    g = np.concatenate([h - worst_error, f - _box_support(box, F @ K)])
    if tube.bound is not None:
        # The terminal law's step of the shifted plan starts at z + delta after N - 1 steps
        # of error: its model error must stay in D-bar like every planned step's.
        Hx, Hu, _ = tube.error_rows((), mode)
        bound = np.min([tube.error_rows(prefix, mode)[2] for prefix in
                        itertools.product(range(pwa.num_modes), repeat=N - 1)], axis=0)
        rows = Hx + Hu @ K
        G, g = np.vstack([G, rows]), np.concatenate([g, bound - _box_support(box, rows)])
    return box, G, g, np.concatenate([worst_error, np.zeros(len(g) - len(worst_error))])


def terminal_demand(tube: ErrorTube, K: np.ndarray, mode: int, horizon: int, cell: tuple,
                    inputs: tuple, steps: int = MAX_STEPS) -> list[tuple]:
    """Why a robust terminal polytope is small or empty: per row of ``O_0``, its bound after
    the tube, the tube's move, and the least room the error needs under the law,
    ``sum_{k=1..steps} max_{delta in box} a' A_T^k delta`` (the support of the minimal robust
    invariant set's outer bound), sorted by need over bound (the worst first).

    Parameters
    ----------
    tube : ErrorTube
    K : ndarray, shape (m, n)
    mode : int
    horizon : int
    cell : (H, h)
    inputs : (F, f)
    steps : int, default MAX_STEPS

    Returns
    -------
    list of (row, bound, tube, need)
        ``row`` an ndarray; the rest floats.
    """
    pwa = tube.uncertain.nominal
    s = integer(mode, "mode", minimum=0, maximum=pwa.num_modes - 1)
    N = integer(horizon, "horizon", minimum=1)
    K = as_array(K, (pwa.num_inputs, pwa.num_states), "K")
    box, G, g, moved = _first_polytope(tube, K, N, cell, inputs, s)
    A_T = pwa.A[s] + pwa.B[s] @ K
    need, power = np.zeros(len(g)), A_T.copy()
    for _ in range(steps):
        need += _box_support(box, G @ power)
        power = A_T @ power
    ratio = need / np.maximum(np.abs(g), 1e-300) * np.sign(g + (g == 0))
    order = np.argsort(-np.where(g > 0, ratio, np.inf))
    return [(G[i], float(g[i]), float(moved[i]), float(need[i])) for i in order]


def robust_terminal(tube: ErrorTube, K: np.ndarray, P: np.ndarray, mode: int, horizon: int,
                    cell: tuple, inputs: tuple, Q: np.ndarray, R: np.ndarray,
                    source: str = "robust terminal") -> RobustTerminal:
    """The largest polytope ``O`` of the module docstring for the law ``u = K x`` of ``mode``
    and the terminal cost ``V = x'P x``.

    Parameters
    ----------
    tube : ErrorTube
    K : ndarray, shape (m, n)
    P : ndarray, shape (n, n)
        Positive semidefinite, with ``A_T'P A_T - P + Q + K'R K <= 0`` (e.g. the LQR's).
    mode : int
        A mode with ``c = 0``.
    horizon : int
        ``N``.
    cell : (H, h)
        The planning cell of ``mode`` (with the MPC's margin).
    inputs : (F, f)
    Q, R : ndarray
        The stage cost of ``mode``.
    source : str, default "robust terminal"

    Raises
    ------
    MethodError
        ``mode`` has ``c != 0``, ``V`` does not decrease, ``O`` is empty or the recursion does
        not stop within :data:`MAX_STEPS` (the message names which).
    """
    if not isinstance(tube, ErrorTube):
        raise ShapeError(f"tube must be an ErrorTube; got {type(tube).__name__}")
    pwa = tube.uncertain.nominal
    n, m = pwa.num_states, pwa.num_inputs
    s = integer(mode, "mode", minimum=0, maximum=pwa.num_modes - 1)
    N = integer(horizon, "horizon", minimum=1)
    K, P = as_array(K, (m, n), "K"), as_array(P, (n, n), "P")
    if tube.feedback is not None:
        raise MethodError("robust_terminal: the shift's terminal polytope is for plans applied "
                          "as planned (u = v); a tube with a feedback needs the plant-side "
                          "terminal set (mpc.dual_mode.DualModeMPC)")
    check_terminal_cost(pwa, s, K, P, Q, R, "robust_terminal")
    A_T = pwa.A[s] + pwa.B[s] @ K
    box, G, g, _ = _first_polytope(tube, K, N, cell, inputs, s)
    rows = normalized_rows(G, g)
    if rows is None or maximize(*rows, np.zeros(n)) is None:
        raise MethodError("robust_terminal: the planning cell moved in by the error sets "
                          "(and the law's inputs) is empty")
    # A_T (z + delta) in {G x <= g} for every delta: G A_T z <= g - max_delta G A_T delta.
    G, g, step = preimage_recursion(
        rows, lambda H, h: (H @ A_T, h - _box_support(box, H @ A_T)), "robust_terminal")
    piece = TerminalPiece(V=PiecewiseQuadratic.of(P), H=G, h=g, level=None, K=K,
                          b=np.zeros(m), mode=s, source=source, kind=TerminalKind.INVARIANT)
    return RobustTerminal(piece, *box, step, len(g))
