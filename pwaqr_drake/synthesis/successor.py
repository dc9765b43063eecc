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

A common bound (the ``"hub"`` form). The bounds ``W_j - L_i >= 0`` still couple every
shared mode with each of its successors: on all ``s^2`` pairs the solver's reduced system in
the unknowns is dense, and its factorization, cubic in ``s``, is what binds from 8 modes
on (measured: (16, 20, 8) 506 s, (64, 12, 4) beyond the memory). With one new symmetric ``U``
the bounds

    L_i <= U  for each shared mode i,    U <= W_j  for each successor j of a shared mode

imply ``L_i <= U <= W_j`` for every pair, so they are *sufficient* for the pair blocks
(not necessary: the Loewner order has no least upper bound, and a feasible point of the
shared form need not have a ``U`` between every ``L_i`` and every ``W_j``). The feasible set
shrinks, so the optimum of (23) can only be lower (and the bound ``gamma`` of SDP1/SDP4 only
higher), and a method may turn infeasible where the shared form is not; every result is
checked after the solve as always.
What it buys: ``2 s`` blocks of ``n`` rows instead of ``|S|``, and each mode's unknowns are
coupled to the others only through ``U`` (an arrow-shaped reduced system, linear in ``s``).
``U`` is posed as ``T_u U' T_u'`` in the coordinates ``T_u`` of the lowest shared mode, so
the bounds read ``U' - R L'_i R' >= 0`` with ``R = T_u^{-1} T_i`` and
``W'_j - S U' S' >= 0`` with ``S = T_j^{-1} T_u``. The hub form gives no pair duals
(:meth:`SuccessorBounds.pair_duals` is None), so the gains are not refined in it.
"""

from __future__ import annotations

import enum

import numpy as np

from ..errors import OptionError
from ..model.pwa import PiecewiseAffineSystem
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable, dual_matrix
from .methods import Method, Objective

__all__ = ["HUB_FROM", "SHARE_FROM", "SHARE_STATES", "PairForm", "SharedModes", "SuccessorBounds",
           "checked_dual", "pair_form", "shared_modes"]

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

#: ... and, in the ``"auto"`` form, through the common bound ``U`` (the ``"hub"`` form) when
#: the shared pairs are all the pairs between their modes and their successors (so ``U``
#: imposes no bound that is not a pair's) and number at least this many.
HUB_FROM = 64


class PairForm(enum.Enum):
    """How :func:`~pwaqr_drake.synthesize_pl` poses the pair blocks of the cost methods."""

    #: One block per pair (17)/(19), the paper's form (with the cost rows in ``Z_i``).
    PAIR = "pair"
    #: A successor bound per mode (module docstring) wherever the mode is eligible.
    SHARED = "shared"
    #: A successor bound per eligible mode, all bounded through one common ``U`` (module
    #: docstring, "A common bound"): sufficient, not equivalent.
    HUB = "hub"
    #: Shared for the eligible modes with at least :data:`SHARE_FROM` successors on systems of
    #: at least :data:`SHARE_STATES` states, through a common ``U`` where :data:`HUB_FROM` says.
    AUTO = "auto"


class SharedModes(frozenset):
    """The modes whose pairs share a successor bound (a frozenset of ints), and ``hub``:
    whether their bounds go through one common ``U`` (module docstring).

    Parameters
    ----------
    modes : iterable of int
    hub : bool, default False
    """

    def __new__(cls, modes=(), hub: bool = False):
        self = super().__new__(cls, modes)
        self.hub = bool(hub) and bool(self)
        return self


def pair_form(value: str | PairForm) -> PairForm:
    """``value`` as a :class:`PairForm`.

    Parameters
    ----------
    value : str or PairForm

    Raises
    ------
    OptionError
        Not one of ``"pair"``, ``"shared"``, ``"hub"``, ``"auto"``.
    """
    if isinstance(value, PairForm):
        return value
    try:
        return PairForm(value)
    except (ValueError, TypeError):
        raise OptionError(f"pair_form must be one of {[f.value for f in PairForm]}; "
                          f"got {value!r}") from None


def shared_modes(pwa: PiecewiseAffineSystem, method: Method, transitions, slabs: dict,
                 form: PairForm) -> SharedModes:
    """The modes whose pairs get a successor bound: those of a cost method (the bound holds
    the cost rows) whose pairs have the block (17)/(19), not the slab blocks (20) of an
    ``I1`` cell, and, in the ``"auto"`` form, with at least :data:`SHARE_FROM` successors on a
    system of at least :data:`SHARE_STATES` states; with ``hub`` in the ``"hub"`` form, and in
    the ``"auto"`` form where the shared pairs are all pairs from their modes to their
    successors and at least :data:`HUB_FROM`.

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
        return SharedModes()
    least = SHARE_FROM if form is PairForm.AUTO else 1
    leaving = [sum(1 for a, _ in transitions if a == i) for i in range(pwa.num_modes)]
    modes = frozenset(i for i in range(pwa.num_modes) if i not in slabs and leaving[i] >= least)
    pairs = {(i, j) for i, j in transitions if i in modes}
    complete = len(pairs) == len(modes) * len({j for _, j in pairs})
    return SharedModes(modes, hub=form is PairForm.HUB or (
        form is PairForm.AUTO and complete and len(pairs) >= HUB_FROM))


class SuccessorBounds:
    """The successor bounds of a :class:`~pwaqr_drake.synthesis.formulation.Formulation`'s
    shared modes (module docstring), added to its program.

    Parameters
    ----------
    formulation : Formulation
        Its program, variables ``W``, ``Y``, coordinates ``T`` and groups; its
        ``add_cost_rows`` places the cost rows.
    pairs : sequence of (int, int)
        The pairs leaving the shared modes; they are bounded through one common ``U``
        (module docstring, "A common bound") when the formulation's ``shared`` is a
        :class:`SharedModes` with ``hub``.
    """

    def __init__(self, formulation, pairs) -> None:
        self.formulation = formulation
        self.pairs = tuple(pairs)
        self.hub = getattr(formulation.shared, "hub", False) and bool(self.pairs)
        self.L, self.first, self.bounds = {}, {}, {}
        sources = sorted({i for i, _ in self.pairs})
        for i in sources:
            self._add_first(i)
        if self.hub:
            self._add_hub(sources, sorted({j for _, j in self.pairs}))
            return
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

    def _add_hub(self, sources, targets) -> None:
        """``U' - R L'_i R' >= 0`` per source and ``W'_j - S U' S' >= 0`` per target, per
        group, with ``U = T_u U' T_u'`` in the coordinates of the lowest source."""
        f = self.formulation
        T_u = f.T[sources[0]]
        for g, (x, _) in enumerate(f.groups):
            n = len(x)
            U = MatrixVariable(f.prog, n, n, symmetric=True, name=f"U_{g}")
            for i in sources:
                R = (np.linalg.inv(T_u) @ f.T[i])[np.ix_(x, x)]
                block = AffineBlockMatrix([n])
                block.add(0, 0, U)
                block.add(0, 0, self.L[i][g], left=-R, right=R.T)
                block.bind(f.prog)
            for j in targets:
                S = (f.T_inv[j] @ T_u)[np.ix_(x, x)]
                block = AffineBlockMatrix([n])
                block.add(0, 0, f.W[j][g])
                block.add(0, 0, U, left=-S, right=S.T)
                block.bind(f.prog)

    def pair_duals(self, result) -> dict | None:
        """``{(i, j, g): E' S' Gamma_ij S E}``, the ``W'_i`` corner of a dual of each pair
        block (module docstring); None when the solver gives no usable dual.

        Parameters
        ----------
        result : MathematicalProgramResult
            The solve of the formulation's program.
        """
        if self.hub:
            return None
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
