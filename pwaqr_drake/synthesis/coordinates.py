"""The coordinates of the SDPs of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl`.

Which states and inputs the data couple (:func:`decoupled_groups`: the LMIs split into one
block per group), the first pass's recentring from each mode's DARE (:func:`preconditioner`),
and the P-space refinement of the gains from the solver's duals (:func:`refine_gains`;
:mod:`pwaqr_drake.synthesis.pl` says why each is exact and what it buys).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from ..errors import ModelError
from ..model.control import lqr
from ..model.pwa import PiecewiseAffineSystem
from .formulation import is_positive_definite

__all__ = ["condition_number", "decoupled_groups", "preconditioner", "refine_gains"]


def decoupled_groups(pwa: PiecewiseAffineSystem, Q: Sequence[np.ndarray], R: Sequence[np.ndarray],
                     x0: np.ndarray | None = None, slabs: dict | None = None,
                     coupled: Iterable[Iterable[int]] = ()) -> list:
    """Partition the states and inputs into groups that no data of the SDP couples.

    Two states (or a state and an input) are coupled when an entry of some ``A_i``,
    ``B_i``, ``Q_i`` or ``R_i`` links them, when both carry an affine term ``c_i`` or a
    slab row ``F`` of the same mode (they share the constant row of (19)/(20)), or when
    both are nonzero in ``x0`` (the start block of (18)/(25)), or when both are in one set of
    ``coupled`` (the states a constraint row links: a row's LMI over several groups is one
    condition on their sum,
    :meth:`~pwaqr_drake.analysis.constraints.RegionConstraints.coupled_states`). The groups are the
    connected components. If every datum is block diagonal in them, the LMIs of every
    method are permutation-similar to block-diagonal matrices once ``W_i`` and ``Y_i`` are
    restricted to the same blocks, and the restriction loses nothing: the principal
    submatrices of a feasible ``(W, Y)`` are feasible and carry the same objective
    (``trace W`` and ``gamma`` are unchanged). So one big block per pair becomes several
    small ones, and an interior-point solver's work per iteration (cubic in the block
    size) drops accordingly.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : Sequence[ndarray]
    x0 : ndarray, optional
    slabs : dict, optional
    coupled : Iterable[Iterable[int]], default ()

    Returns
    -------
    list of (ndarray, ndarray)
        ``(states, inputs)`` index arrays per group; inputs that act on no state join the
        first group.
    """
    n, m = pwa.num_states, pwa.num_inputs
    parent = list(range(n + m))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def join(indices):
        indices = [int(k) for k in indices]
        for k in indices[1:]:
            parent[find(k)] = find(indices[0])

    for i in range(pwa.num_modes):
        for a, b in zip(*np.nonzero(pwa.A[i])):
            join([a, b])
        for a, u in zip(*np.nonzero(pwa.B[i])):
            join([a, n + u])
        for a, b in zip(*np.nonzero(Q[i])):
            join([a, b])
        for u, v in zip(*np.nonzero(R[i])):
            join([n + u, n + v])
        shared = list(np.flatnonzero(pwa.c[i]))
        for slab in (slabs or {}).get(i, ()):
            shared += list(np.flatnonzero(slab.F))
        join(shared)
    if x0 is not None:
        join(np.flatnonzero(x0))
    for states in coupled:
        join(states)
    roots = [find(a) for a in range(n)]
    groups = [(np.array([a for a in range(n) if roots[a] == r]),
               np.array([u for u in range(m) if find(n + u) == r], dtype=int))
              for r in dict.fromkeys(roots)]
    free = [u for u in range(m) if find(n + u) not in roots]
    if free:
        groups[0] = (groups[0][0], np.sort(np.concatenate([groups[0][1], free])).astype(int))
    return groups


def refine_gains(pwa: PiecewiseAffineSystem, R: Sequence[np.ndarray], K: Sequence[np.ndarray],
                 P: Sequence[np.ndarray], transitions: Sequence[tuple[int, int]],
                 weights: dict) -> list:
    """Minimize ``sum_j <(K - K_ij)' H_ij (K - K_ij), Omega_ij>`` for each mode all of whose
    pairs have weights (:mod:`pwaqr_drake.synthesis.pl`, "Numerics"); other modes keep
    their gains.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    R, K, P : Sequence[ndarray]
    transitions : Sequence[tuple[int, int]]
    weights : dict
    """
    refined = []
    for i, K_i in enumerate(K):
        pairs = [(a, j) for a, j in transitions if a == i]
        if not all(pair in weights for pair in pairs):
            refined.append(K_i)
            continue
        m, n = K_i.shape
        lhs, rhs = np.zeros((m * n, m * n)), np.zeros(m * n)
        for pair in pairs:
            BP = pwa.B[i].T @ P[pair[1]]
            H = R[i] + BP @ pwa.B[i]
            K_ij = -np.linalg.solve(H, BP @ pwa.A[i])
            lhs += np.kron(weights[pair], H)
            rhs += (H @ (K_ij - K_i) @ weights[pair]).reshape(-1, order="F")
        delta = np.linalg.lstsq(lhs, rhs, rcond=1e-12)[0].reshape((m, n), order="F")
        refined.append(K_i + delta)
    return refined


def _dare_solution(A, B, Q, R):
    """The stabilizing Riccati solution, or None where there is none."""
    if B.shape[1] == 0:
        return None
    try:
        P = lqr(A, B, Q, R).P
    except ModelError:
        return None
    return P if is_positive_definite(P) else None


def preconditioner(pwa: PiecewiseAffineSystem, Q: Sequence[np.ndarray], R: Sequence[np.ndarray],
                   groups: list) -> list:
    """Recentring factors ``T_i`` for the first pass, from each mode's DARE.

    For a linear system the SDP2 optimum is the DARE solution (Conjecture 1), and for a
    PWA system each mode's ``P_i`` is near its own mode's Riccati solution. So the first
    pass is posed in ``W_i = T_i W'_i T_i'`` with ``T_i T_i' = P_dare,i^{-1}`` (per decoupled
    group; the affine terms are ignored), where the solution ``W'`` is near a multiple of
    ``I``: already well scaled, so that the solver's absolute accuracy is a relative one
    in ``P``, and often no second, recentred pass is needed. A mode or group with no
    stabilizing Riccati solution borrows another mode's factor for that group, or ``I``.
    The optimum does not depend on ``T`` (a change of variables); only the conditioning does.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : Sequence[ndarray]
    groups : list

    Returns
    -------
    list of ndarray
        ``T_i`` per mode, lower triangular and block diagonal in the groups.
    """
    n = pwa.num_states
    factors = [[None] * len(groups) for _ in range(pwa.num_modes)]
    for g, (x, u) in enumerate(groups):
        for i in range(pwa.num_modes):
            P = _dare_solution(pwa.A[i][np.ix_(x, x)], pwa.B[i][np.ix_(x, u)],
                               Q[i][np.ix_(x, x)], R[i][np.ix_(u, u)])
            if P is not None:
                factors[i][g] = np.linalg.cholesky(np.linalg.inv(0.5 * (P + P.T)))
        fallback = next((f[g] for f in factors if f[g] is not None), np.eye(len(x)))
        for f in factors:
            if f[g] is None:
                f[g] = fallback
    T = []
    for blocks in factors:
        t = np.zeros((n, n))
        for (x, _), block in zip(groups, blocks):
            t[np.ix_(x, x)] = block
        T.append(t)
    return T


def condition_number(W: np.ndarray) -> float:
    """The condition number of the symmetric part of ``W`` (inf unless it is positive).

    Parameters
    ----------
    W : ndarray
    """
    eigenvalues = np.linalg.eigvalsh(0.5 * (W + W.T))
    return float(eigenvalues[-1] / eigenvalues[0]) if eigenvalues[0] > 0 else np.inf

