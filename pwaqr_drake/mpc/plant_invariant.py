"""The plant-side terminal set of robust certified MPC: a polytope the plant itself never
leaves under the terminal law, whatever model of the set and disturbance act.

The terminal polytope of :mod:`.tube_terminal` holds the *nominal* state of the shifted plan,
so it must absorb the first step's error at every step of a receding horizon (``A_T (O ⊕
Delta) ⊆ O``); a model whose equilibrium is not the origin (on the box Valkyrie a stiffer or
lighter body sits higher) then reads as a disturbance of changing sign, and on a wide set no
such ``O`` exists. :func:`plant_invariant` asks instead for the largest polytope ``T`` of
*plant* states with

    (A^v + B^v K) x + c^v + E w ∈ T   for every x ∈ T, every vertex model v, every w ∈ W,

inside the planning cell ``C`` of the law's mode with ``K x ∈ U``: the maximal robust
positively invariant set of the plant under ``u = K x``. The successor is affine in the
model's weights for a fixed ``x``, so the vertex models suffice, and the model may change
from step to step. Each model's offset ``c^v`` stays in its own dynamics: its equilibrium
``(I - A^v - B^v K)^-1 c^v`` lies in ``T`` (a bounded invariant polytope holds the fixed point
of a contraction that maps it into itself), and only the disturbance ``W`` is read as a
disturbance. A plan must put the plant in ``T`` at its last step (the rows of ``T`` moved in
by the tube, :class:`~.problem.TerminalKind` ``PLANT``); the dual-mode controller of
:mod:`.dual_mode` then applies the law for good. The proofs are in ``docs/math.md``,
"Robust certified MPC: the plant-side terminal set".
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from ..errors import MethodError, ShapeError
from ..model.cells import maximize, normalized_rows
from ..model.polyhedra import contains
from ..model.quadratic import PiecewiseQuadratic
from ..model.uncertainty import UncertainPWA
from ..records import CompactRepr
from ..validation import as_array, integer
from .problem import TerminalKind, TerminalPiece
from .tube_terminal import check_terminal_cost, preimage_recursion

__all__ = ["PlantInvariant", "plant_invariant"]

#: The relative slack of the final invariance re-check (in units of a row's bound and of the
#: size of its image), the accuracy of the scale-free LPs of :func:`~pwaqr_drake.model.cells.
#: maximize`.
RECHECK_TOLERANCE = 1e-7
#: The most rows :func:`plant_invariant` builds before it gives up: each row spawns one per
#: vertex model, so a recursion that converges slowly (or toward the empty set) grows them
#: geometrically, and each costs an LP over all of them.
MAX_ROWS = 4000


@dataclass(frozen=True, eq=False, repr=False)
class PlantInvariant(CompactRepr):
    """The plant-side terminal set (:func:`plant_invariant`) and how it was found.

    Attributes
    ----------
    piece : TerminalPiece
        ``V = x'P x`` on ``T`` (no level), the law ``u = K x`` of its mode, kind ``PLANT``.
    steps : int
        Pre-image steps until no row cut.
    rows : int
        The rows of ``T``.
    equilibria : ndarray, shape (v, n)
        The fixed point of each vertex model of the mode under the law (all in ``T``).
    """

    piece: TerminalPiece
    steps: int
    rows: int
    equilibria: np.ndarray

    def contains(self, x: np.ndarray) -> bool:
        """Whether the plant state ``x`` lies in ``T`` (the package's membership rule,
        :func:`~pwaqr_drake.model.polyhedra.contains`).

        Parameters
        ----------
        x : (n,) ndarray
        """
        return contains(self.piece.H, self.piece.h, x)


def _models(uncertain, mode, K):
    """``(A^v + B^v K, c^v)`` of every vertex model of ``mode``."""
    return [(np.asarray(A, float) + np.asarray(B, float) @ K, np.asarray(c, float))
            for A, B, c in uncertain.vertices[mode]]


def _equilibrium(A, c):
    """The fixed point of ``x -> A x + c`` (NaN when ``I - A`` is singular)."""
    try:
        return np.linalg.solve(np.eye(len(c)) - A, c)
    except np.linalg.LinAlgError:
        return np.full(len(c), np.nan)


def _disturbance_support(uncertain, directions):
    """``max_{w in W} a'E w`` per row (zero without a disturbance set)."""
    if uncertain.disturbance is None:
        return np.zeros(len(directions))
    return uncertain.disturbance.support(directions)


def _preimage_rows(models, uncertain, G, g):
    """The rows ``G (A_v x + c_v) <= g - sigma_W(G)`` of every model (stacked)."""
    support = _disturbance_support(uncertain, G)
    return (np.vstack([G @ A for A, _ in models]),
            np.concatenate([g - G @ c - support for _, c in models]))


def _highs_maximum(G, g, direction):
    """``max direction'x`` over ``{G x <= g}`` by HiGHS (a second solver), or None when it
    does not report an optimum. Its point may miss a row by HiGHS's feasibility tolerance;
    the value then can only overstate the maximum, which makes the re-check stricter."""
    found = linprog(-direction, A_ub=G, b_ub=g, bounds=[(None, None)] * G.shape[1],
                    method="highs")
    return float(direction @ found.x) if found.status == 0 else None


def _recheck(models, uncertain, G, g):
    """The largest relative excess of a successor row over all of ``T``: ``max_x G_k (A_v x +
    c_v) + sigma_W(G_k) - g_k`` per row and model, in units of ``|g_k| + |G_k A_v|``, by two
    solvers (the scale-free LP of :func:`~pwaqr_drake.model.cells.maximize` and HiGHS; the
    larger value counts, since CLP can stop short of the optimum on an elongated polytope);
    ``inf`` when either has no answer (never read as invariant)."""
    moved, bound = _preimage_rows(models, uncertain, G, g)
    worst = -np.inf
    for row, b in zip(moved, bound):
        tops = (maximize(G, g, row), _highs_maximum(G, g, row))
        if any(top is None for top in tops):
            return np.inf
        worst = max(worst, (max(tops) - b) / (abs(b) + float(np.linalg.norm(row)) + 1e-300))
    return worst


def plant_invariant(uncertain: UncertainPWA, K: np.ndarray, P: np.ndarray, mode: int,
                    cell: tuple, inputs: tuple, Q: np.ndarray, R: np.ndarray,
                    source: str = "plant invariant", max_rows: int = MAX_ROWS) -> PlantInvariant:
    """The largest polytope ``T`` of the module docstring for the law ``u = K x`` of ``mode``
    and the terminal cost ``V = x'P x``.

    Found from ``T_0 = C ∩ {K x ∈ U}`` by ``T_{k+1} = T_k ∩ {x : (A^v + B^v K) x + c^v ∈ T_k ⊖
    E W, every v}`` over the rows added at step ``k`` (a row kept only when an LP shows it
    cuts); it stops when no row cuts, and the invariance of every row under every vertex model
    is then re-checked by LPs of its own.

    Parameters
    ----------
    uncertain : UncertainPWA
        The plant's set.
    K : ndarray, shape (m, n)
    P : ndarray, shape (n, n)
        Positive semidefinite, with ``A_T'P A_T - P + Q + K'R K <= 0`` on the nominal model
        (e.g. the LQR's): the terminal cost of the nominal plans.
    mode : int
        A mode of the nominal system with ``c = 0``.
    cell : (H, h)
        The planning cell of ``mode`` (with the MPC's margin, so the plant's mode is ``mode``
        throughout ``T``).
    inputs : (F, f)
    Q, R : ndarray
        The stage cost of ``mode``.
    source : str, default "plant invariant"
    max_rows : int, default MAX_ROWS
        Refuse (``MethodError``) once ``T`` has more rows.

    Raises
    ------
    ShapeError
        ``uncertain`` of the wrong type, ``K`` or ``P`` of the wrong shape.
    MethodError
        ``mode`` has ``c != 0`` on the nominal model, ``V`` does not decrease, ``T`` is empty,
        the recursion does not stop within :data:`~.tube_terminal.MAX_STEPS` steps or
        ``max_rows`` rows, or the re-check
        finds a row that is not invariant (the message names which).
    """
    if not isinstance(uncertain, UncertainPWA):
        raise ShapeError(f"uncertain must be an UncertainPWA; got {type(uncertain).__name__}")
    pwa = uncertain.nominal
    n, m = pwa.num_states, pwa.num_inputs
    s = integer(mode, "mode", minimum=0, maximum=pwa.num_modes - 1)
    K, P = as_array(K, (m, n), "K"), as_array(P, (n, n), "P")
    max_rows = integer(max_rows, "max_rows", minimum=1)
    check_terminal_cost(pwa, s, K, P, Q, R, "plant_invariant")
    models = _models(uncertain, s, K)
    H, h = (np.asarray(part, dtype=float) for part in cell)
    F, f = (np.asarray(part, dtype=float) for part in inputs)
    rows = normalized_rows(np.vstack([H, F @ K]), np.concatenate([h, f]))
    if rows is None or maximize(*rows, np.zeros(n)) is None:
        raise MethodError("plant_invariant: the planning cell with the law's input rows is empty")
    G, g, step = preimage_recursion(
        rows, lambda H, h: _preimage_rows(models, uncertain, H, h), "plant_invariant", max_rows)
    excess = _recheck(models, uncertain, G, g)
    if not excess <= RECHECK_TOLERANCE:
        raise MethodError(f"plant_invariant: the re-check finds a successor row outside T "
                          f"(relative excess {excess:.3g})")
    equilibria = np.array([_equilibrium(A, c) for A, c in models])
    piece = TerminalPiece(V=PiecewiseQuadratic.of(P), H=G, h=g, level=None, K=K,
                          b=np.zeros(m), mode=s, source=source, kind=TerminalKind.PLANT)
    return PlantInvariant(piece, step, len(g), equilibria)
