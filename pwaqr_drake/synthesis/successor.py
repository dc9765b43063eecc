"""Shared successor bounds: the pair blocks of a mode with many successors, posed once.

In the original coordinates the block (17) of a pair ``(i, j)`` is

    [W_i, M_i', N_i'; M_i, W_j, 0; N_i, 0, I] >= 0,
    M_i = A_i W_i + B_i Y_i,   N_i = [C_i W_i; R_i^{1/2} Y_i],

and only its corner ``W_j`` depends on ``j``. With one new symmetric ``L_i`` per mode, the
*successor bound* of the mode,

    [W_i, M_i', N_i'; M_i, L_i, 0; N_i, 0, I] >= 0   and   W_j - L_i >= 0 for each (i, j) in S

is equivalent to the blocks of all pairs leaving ``i``. Sufficient: each pair block is the sum
of the first block and ``diag(0, W_j - L_i, 0) >= 0``. Necessary: the pair blocks say (Schur
complement on ``I``) ``X_i = W_i - N_i' N_i >= 0``, ``range(M_i') in range(X_i)`` and
``W_j >= M_i X_i^+ M_i'`` for every ``j``, so ``L_i = M_i X_i^+ M_i'`` is feasible. The optimum
of every method is therefore unchanged; what changes is the size of the SDP: a mode with ``d``
successors has one block of ``2n + rank(Q_i) + m`` rows and ``d`` blocks of ``n`` rows
instead of ``d`` blocks of ``2n`` rows (and one cost block ``Z_i``,
:class:`~pwaqr_drake.synthesis.formulation.Formulation`). An interior-point iteration pays
about the square of a block's ``n(n+1)/2`` entries for each block, so the dense scaling
blocks of the pairs get about 16 times smaller (measured on whole syntheses: 3.5 to 5.6 times
less CPU time, :mod:`pwaqr_drake.experiments.synthesis_growth`).

In the recentred variables of a pass (``W_i = T_i W'_i T_i'``, and ``L_i = T_i L'_i T_i'``)
the first block is the congruence by ``diag(T_i^{-1}, T_i^{-1}, I)``, i.e. the pair block of
``(i, i)`` with ``W'_i`` in the corner replaced by ``L'_i``, and the bound of ``(i, j)`` is
``W'_j - S L'_i S' >= 0`` with ``S = T_j^{-1} T_i``. Both are imposed per decoupled group, as
every block of a pass.

The gain refinement of :func:`~pwaqr_drake.synthesize_pl` weighs pair ``(i, j)`` by the
``W_i`` corner of the dual of its block. Here there is no such block; a dual of the pair
blocks consistent with the duals ``Xi_i`` (first block) and ``Gamma_ij`` (bounds) is
``[E' S'; I] Gamma_ij [S E, I]`` with ``E = Xi_22^+ Xi_21`` (exact when ``Xi_i`` has the rank
of ``Xi_22``, as at a complementary solution: then the duals of the pairs sum to ``Xi_i``). Its
``W_i`` corner ``E' S' Gamma_ij S E`` is the weight; the refined gains are kept only when their
certificate is at least as good, as always.
"""

from __future__ import annotations

import enum

import numpy as np

from ..errors import OptionError
from ..model.pwa import PiecewiseAffineSystem
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable, dual_matrix
from .methods import Method, Objective

__all__ = ["SHARE_FROM", "SHARE_STATES", "PairForm", "SuccessorBounds", "checked_dual", "pair_form",
           "shared_modes"]

#: In the ``"auto"`` form a mode shares its successor bound from this many successors on:
#: with two the shared form is already smaller (one ``2n + rank(Q) + m`` block and two of ``n``
#: rows against two of ``2n`` and the cost block of ``Z_i``).
SHARE_FROM = 2

#: ... and on systems with at least this many states. Below, a pass takes well under a
#: second either way and the paper's form is kept (the same optimum; on the four-cell system
#: the SDP2 bound from the paper's ``x0`` moves by 1e-7 relative, the solver's accuracy).
#: Measured on the certifiable family (4 modes, 12 states, 4 inputs, 16 pairs) the whole
#: synthesis is 3.4 times faster shared, (4, 20, 8) 4.3 times.
SHARE_STATES = 8


class PairForm(enum.Enum):
    """How :func:`~pwaqr_drake.synthesize_pl` poses the pair blocks of the cost methods."""

    #: One block per pair (17)/(19), the paper's form (with the cost rows in ``Z_i``).
    PAIR = "pair"
    #: A successor bound per mode (module docstring) wherever the mode is eligible.
    SHARED = "shared"
    #: Shared for the eligible modes with at least :data:`SHARE_FROM` successors on systems of
    #: at least :data:`SHARE_STATES` states.
    AUTO = "auto"


def pair_form(value: str | PairForm) -> PairForm:
    """``value`` as a :class:`PairForm`.

    Parameters
    ----------
    value : str or PairForm

    Raises
    ------
    OptionError
        Not one of ``"pair"``, ``"shared"``, ``"auto"``.
    """
    if isinstance(value, PairForm):
        return value
    try:
        return PairForm(value)
    except (ValueError, TypeError):
        raise OptionError(f"pair_form must be one of {[f.value for f in PairForm]}; "
                          f"got {value!r}") from None


def shared_modes(pwa: PiecewiseAffineSystem, method: Method, transitions, slabs: dict,
                 form: PairForm) -> frozenset:
    """The modes whose pairs get a successor bound: those of a cost method (the bound holds
    the cost rows) whose pairs have the block (17)/(19), not the slab blocks (20) of an
    ``I1`` cell, and, in the ``"auto"`` form, with at least :data:`SHARE_FROM` successors on a
    system of at least :data:`SHARE_STATES` states.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    method : Method
    transitions : sequence of (int, int)
    slabs : dict
        The slabs per ``I1`` cell (mode -> its slabs); those modes are never shared.
    form : PairForm
    """
    if (form is PairForm.PAIR or not method.certifies_cost or method.objective is Objective.MARGIN
            or (form is PairForm.AUTO and pwa.num_states < SHARE_STATES)):
        return frozenset()
    least = SHARE_FROM if form is PairForm.AUTO else 1
    leaving = [sum(1 for a, _ in transitions if a == i) for i in range(pwa.num_modes)]
    return frozenset(i for i in range(pwa.num_modes) if i not in slabs and leaving[i] >= least)


class SuccessorBounds:
    """The successor bounds of a :class:`~pwaqr_drake.synthesis.formulation.Formulation`'s
    shared modes (module docstring), added to its program.

    Parameters
    ----------
    formulation : Formulation
        Its program, variables ``W``, ``Y``, coordinates ``T`` and groups; its
        ``add_cost_rows`` places the cost rows.
    pairs : sequence of (int, int)
        The pairs leaving the shared modes.
    """

    def __init__(self, formulation, pairs) -> None:
        self.formulation = formulation
        self.pairs = tuple(pairs)
        self.L, self.first, self.bounds = {}, {}, {}
        for i in sorted({i for i, _ in self.pairs}):
            self._add_first(i)
        for i, j in self.pairs:
            self._add_bounds(i, j)

    def _add_first(self, i: int) -> None:
        """``[W'_i, M'; M, L'_i, 0; N, 0, I] >= 0`` per group, with a new ``L'_i``."""
        f = self.formulation
        A = f.T_inv[i] @ f.pwa.A[i] @ f.T[i]
        B = f.T_inv[i] @ f.pwa.B[i]
        self.L[i] = []
        for g, (x, u) in enumerate(f.groups):
            n = len(x)
            L = MatrixVariable(f.prog, n, n, symmetric=True, name=f"L{i}_{g}")
            self.L[i].append(L)
            C, R_half = f.costs[i][g]
            block = AffineBlockMatrix([n, n, C.shape[0], R_half.shape[0]])
            block.add(0, 0, f.W[i][g])
            block.add(1, 0, f.W[i][g], left=A[np.ix_(x, x)])
            block.add(1, 0, f.Y[i][g], left=B[np.ix_(x, u)])
            block.add(1, 1, L)
            f.add_cost_rows(block, 2, i, g, C, R_half)
            self.first[(i, g)] = (block, block.bind(f.prog))

    def _add_bounds(self, i: int, j: int) -> None:
        """``W'_j - S L'_i S' >= 0`` per group, ``S = T_j^{-1} T_i``."""
        f = self.formulation
        S = f.T_inv[j] @ f.T[i]
        for g, (x, _) in enumerate(f.groups):
            S_g = S[np.ix_(x, x)]
            block = AffineBlockMatrix([len(x)])
            block.add(0, 0, f.W[j][g])
            block.add(0, 0, self.L[i][g], left=-S_g, right=S_g.T)
            self.bounds[(i, j, g)] = (block, block.bind(f.prog), S_g)

    def pair_duals(self, result) -> dict | None:
        """``{(i, j, g): E' S' Gamma_ij S E}``, the ``W'_i`` corner of a dual of each pair
        block (module docstring); None when the solver gives no usable dual.

        Parameters
        ----------
        result : MathematicalProgramResult
            The solve of the formulation's program.
        """
        duals = {}
        for (i, g), (block, binding) in self.first.items():
            Xi = checked_dual(result, block, binding)
            if Xi is None:
                return None
            n = len(self.formulation.groups[g][0])
            duals[(i, g)] = np.linalg.pinv(Xi[n:2 * n, n:2 * n], rcond=1e-10, hermitian=True) \
                @ Xi[n:2 * n, :n]
        corners = {}
        for (i, j, g), (block, binding, S) in self.bounds.items():
            Gamma = checked_dual(result, block, binding)
            if Gamma is None:
                return None
            SE = S @ duals[(i, g)]
            corners[(i, j, g)] = SE.T @ Gamma @ SE
        return corners


def checked_dual(result, block: AffineBlockMatrix, binding) -> np.ndarray | None:
    """The dual matrix of ``block`` when it annihilates the block's value (a dual that does
    not, of a wrong convention or none at all, is unusable), else None.

    Parameters
    ----------
    result : MathematicalProgramResult
    block : AffineBlockMatrix
    binding : Binding
        The LMI's constraint binding.
    """
    dual = dual_matrix(result, binding, block.size)
    if dual is None:
        return None
    value = block.evaluate(result)
    if np.linalg.norm(value @ dual) > 1e-3 * np.linalg.norm(value) * np.linalg.norm(dual):
        return None
    return dual
