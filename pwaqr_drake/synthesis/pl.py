"""Piecewise-linear controller synthesis by SDP: Section II-B and Section III.

Every method solves LMIs in ``W_i = P_i^{-1}`` and ``Y_i = K_i W_i`` (one block per pair
``(i, j)`` of the transition set ``S``, and per slab for cell-bounded pairs) and returns the
PL controller ``u = K_i x`` with the piecewise-quadratic Lyapunov function ``V = x' P_i x``:

* ``"SDP1"``, eq. (18): minimize ``gamma`` with ``[gamma, x0'; x0, W_{i(0)}] >= 0`` and (17);
  ``gamma`` bounds the cost from ``x0`` (Lemma 2).
* ``"SDP2"``, eq. (23): maximize ``trace(sum_i W_i)`` subject to (17); independent of ``x0``.
  For a linear system it returns the DARE solution (Conjecture 1).
* ``"SDP3"``, eq. (24): the feasibility problem of (17). Its answer is whatever interior
  point the solver returns, so its cost is solver dependent (NOTES.md).
* ``"SDP4"``, eq. (25): ``P_i = gamma W_i^{-1}``, minimize ``gamma`` with (22).
* ``"SDP1*"`` ... ``"SDP4*"``: the same objectives with the cell-bounded LMIs, (19) for pairs
  leaving an ``I0`` cell and (20) for each slab of an ``I1`` cell ((21) for SDP1*).
* ``"stabilize"``: the feasibility SDP of Section II-B, (11) on ``I0`` and (10) on ``I1``,
  with the strict inequalities imposed as ``>= t I``; ``t`` is maximized under the
  normalization ``W_i <= I`` and reported as the margin (``t <= 0`` means no strictly
  feasible point exists). It certifies stability only, not a cost.

(17) has a zero diagonal entry in the row of ``a_i``, so it is infeasible for any pair whose
mode has ``a_i != 0`` (NOTES.md); the unstarred methods therefore require ``c_i = 0`` in
every mode, and that row and column are dropped. ``Q_i^{1/2}`` is replaced by a factor
``C_i`` with ``C_i' C_i = Q_i`` and ``rank(Q_i)`` rows, which leaves the LMI equivalent and
smaller. (20) prints its (3,3) block as ``*``; it is ``beta (f f' - 1)`` as in (10). With a
one-row ``F`` (a slab, :mod:`pwaqr_drake.model.cells`) (20) is exactly equivalent to the
S-procedure condition (9) with cost, ``M15 - (1/beta) S <= 0``. We give each pair and slab
its own multiplier ``beta_ijp`` (the paper writes ``beta_ip``, shared over ``j``; separate
multipliers are equally valid and less conservative). For SDP4* the multiplier in P-space
is ``gamma / beta``.

Numerics. Interior-point solvers stop at a relative accuracy of about their tolerance,
which in ``W`` is absolute: for an ill-conditioned ``W`` (the cart-pole's DARE solution
has condition number ~6e4) that is a large relative error in ``P = W^{-1}``. After a first
solve we change variables to ``W_i = T_i W'_i T_i'``, ``Y_i = Y'_i T_i'`` with ``T_i`` the
Cholesky factor of the first ``W_i`` and solve again; this is a bijection of the feasible
set that maps the objective to an equivalent linear one, so the optimum is unchanged, but
the new solution ``W' ~ I`` is well conditioned. ``K`` is determined by the LMIs only to
the square root of the solver's accuracy (the feasible ``Y`` around the optimum is a thin
ellipsoid), so finally each ``K_i`` is refined in P-space from the complementarity
condition: with the solver's dual ``Z_ij`` mapped to P-space as ``Omega_ij``, ``K_i``
minimizes ``sum_j <(K - K_ij)' H_ij (K - K_ij), Omega_ij>``, where
``H_ij = R_i + B_i' P_j B_i`` and ``K_ij = -H_ij^{-1} B_i' P_j A_i`` complete the square of
the decrease matrix of pair ``(i, j)``. The refined gains are kept only when their
certificate is at least as good as the unrefined ones.

Polish. A result whose certificate fails only its decrease checks, by at most
:data:`POLISH_WITHIN` tolerances, is solved once more, recentred at its own solution (also
when the first pass was well scaled enough to skip the recentred pass), and certified
again; a near miss that survives says what to try in its message.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import MathematicalProgram, MathematicalProgramResult

from ..analysis.certificate import DEFAULT_TOLERANCE, Certificate, CertificateOptions, certify
from ..analysis.constraints import RegionConstraints, check_gaps
from ..analysis.region import CertifiedRegion
from ..errors import MethodError, ModelError, ShapeError
from ..model.cells import automatic_slabs, reachable_transitions, validate_slabs
from ..model.control import PiecewiseAffineControlLaw, lqr
from ..model.fingerprint import Fingerprint, check_result
from ..model.pwa import PiecewiseAffineSystem
from ..sdp.conic import ConicResult
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable, dual_matrix
from ..sdp.solvers import PassRecord, SolveReport, make_options, make_solver, solver_status
from ..validation import flag, real
from .constraint_lmis import (add_constraint_lmis, cell_multipliers, check_region,
                              synthesis_constraints)
from .methods import Method, get_method

__all__ = ["PLSynthesisResult", "cost_factor", "decoupled_groups", "preconditioner",
           "synthesize_pl"]

#: Scales ``s`` tried in turn for the first pass, in the variables ``W' = s W``, until the
#: solver reports a solution.
INITIAL_SCALES = (1.0, 10.0, 0.1, 100.0, 0.01)

#: A first pass whose recentred solution ``W'_i`` has a condition number above this is
#: solved again, recentred at its own solution (module docstring): below it the solver's
#: absolute accuracy in ``W'`` is already a relative accuracy in ``P``.
RECENTRE_ABOVE = 100.0
_SPLIT_FROM = 2


@dataclass(frozen=True, eq=False, repr=False)
class PLSynthesisResult:
    """A synthesized PL control law with its Lyapunov function and certificate.

    Attributes
    ----------
    method : str
    K, P, W, Y : tuple of ndarray
        Per mode: gains (``u = K_i x``), Lyapunov matrices, and the SDP variables
        (``P_i = W_i^{-1}``, or ``gamma W_i^{-1}`` for SDP4/SDP4*; ``K_i = Y_i W_i^{-1}``).
    gamma : float or None
        The optimal ``gamma`` of SDP1/SDP4 (a bound on the cost from ``x0``), else None.
    transitions : tuple of (int, int)
        The transition set ``S`` used.
    slabs : dict
        ``{mode: (Slab, ...)}`` bounding the ``I1`` cells (cell-bounded methods only).
    multipliers : dict
        ``{(i, j, p): lambda}``: the P-space S-procedure multiplier of (9) for pair ``(i, j)``
        and slab ``p`` (``1 / beta``, or ``gamma / beta`` for SDP4*).
    margin : float or None
        For ``"stabilize"``, the maximized margin ``t`` of the strict LMIs (``W_i <= I``).
    report : SolveReport
        Solver name, Drake's and the solver's status of the last pass, build and solve
        times summed over the passes, and one :class:`~pwaqr_drake.sdp.solvers.PassRecord`
        per pass.
    certificate : Certificate or None
        None only when the solver returned no usable solution.
    recentred : bool
        Whether the recentred second solve was applied (module docstring).
    gains_refined : bool
        Whether the dual-based gain refinement was applied to some mode and kept (it is
        kept only when its certificate is at least as good; it needs a solver that returns
        duals, and applies to modes whose pairs are all (17)/(19) blocks).
    success : bool
        True only when the solver succeeded and the certificate passed.
    message : str
        Why ``success`` is False, or a summary of the certificate.
    law : PiecewiseAffineControlLaw or None
        The certified control law ``u = K_i x``; None unless ``success`` (``K`` and ``P``
        stay available for inspection). The controller *System* that runs it in a Diagram
        is :class:`pwaqr_drake.PiecewiseLinearController`.
    region : CertifiedRegion or None
        With ``input_bounds``, ``state_constraints`` or ``must_contain``: the certified region
        of :mod:`pwaqr_drake.analysis.region` under those constraints, checked after the solve.
    fingerprint : Fingerprint
        The system, the costs (none for ``"stabilize"``) and the constraints and gaps this
        result certifies (:mod:`pwaqr_drake.model.fingerprint`); consumers refuse other ones.
    """

    method: str
    K: tuple
    P: tuple
    W: tuple
    Y: tuple
    gamma: float | None
    transitions: tuple
    slabs: dict
    multipliers: dict
    margin: float | None
    report: SolveReport
    certificate: Certificate | None
    recentred: bool
    gains_refined: bool
    success: bool
    message: str
    law: PiecewiseAffineControlLaw | None
    region: CertifiedRegion | None = None
    fingerprint: Fingerprint | None = None

    def __repr__(self) -> str:
        return (f"PLSynthesisResult(method={self.method!r}, success={self.success}, "
                f"modes={len(self.K)}, gamma={self.gamma}, message={self.message!r})")


    def cost_bound(self, x0) -> float:
        """``x0' P_{i(0)} x0``: the bound (14) of Lemma 1/2 on the cost (12) from ``x0``."""
        if self.law is None:
            raise MethodError(f"{self.method} returned no certified controller: {self.message}")
        if not get_method(self.method).certifies_cost:
            raise MethodError(f"{self.method!r} certifies stability only; it bounds no cost")
        x0 = np.asarray(x0, dtype=float)
        i = self.law.mode_of(x0)
        return float(x0 @ self.P[i] @ x0)


def cost_factor(Q):
    """``C`` with ``C' C = Q`` and ``rank(Q)`` rows (an eigen-factor of a PSD matrix)."""
    eigenvalues, vectors = np.linalg.eigh(Q)
    keep = eigenvalues > 1e-12 * max(1.0, float(np.max(np.abs(eigenvalues))))
    return (vectors[:, keep] * np.sqrt(eigenvalues[keep])).T


def decoupled_groups(pwa, Q, R, x0=None, slabs=None, coupled=()):
    """Partition the states and inputs into groups that no data of the SDP couples.

    Two states (or a state and an input) are coupled when an entry of some ``A_i``,
    ``B_i``, ``Q_i`` or ``R_i`` links them, when both carry an affine term ``c_i`` or a
    slab row ``F`` of the same mode (they share the constant row of (19)/(20)), or when
    both are nonzero in ``x0`` (the start block of (18)/(25)), or when both are in one set of
    ``coupled`` (the states a constraint row links: a row's LMI over several groups is one
    condition on their sum, :meth:`~pwaqr_drake.analysis.region.RegionConstraints.coupled_states`).
    The groups are the connected components. If every datum is block diagonal in them, the LMIs of every
    method are permutation-similar to block-diagonal matrices once ``W_i`` and ``Y_i`` are
    restricted to the same blocks, and the restriction loses nothing: the principal
    submatrices of a feasible ``(W, Y)`` are feasible and carry the same objective
    (``trace W`` and ``gamma`` are unchanged). So one big block per pair becomes several
    small ones, and an interior-point solver's work per iteration (cubic in the block
    size) drops accordingly.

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


class _Formulation:
    """One pass of a method in recentred variables ``W_i = T_i W'_i T_i'``, ``Y_i = Y'_i T_i'``.

    Recentring is a congruence of every block by ``diag(T_i^{-1}, T_j^{-1}, 1, I, I)``, so
    each block keeps the paper's form with the data ``T_j^{-1} A_i T_i``, ``T_j^{-1} B_i``,
    ``T_j^{-1} c_i``, ``F T_i`` and ``C_i T_i``. ``W_i`` and ``Y_i`` are block diagonal in the
    :func:`decoupled_groups` (so is every ``T_i``), and every block of the paper is imposed
    as one LMI per group.

    The cost rows of (17)/(19)/(20), ``C_i W_i`` and ``R_i^{1/2} Y_i``, depend on the mode
    ``i`` only, yet the paper repeats them in the block of every pair ``(i, j)``. By a Schur
    complement on their identity blocks a pair block says
    ``[W_i - N_i' N_i, M_ij'; M_ij, W_j] >= 0`` (plus the slab row of (20)) with
    ``N_i = [C_i W_i; R_i^{1/2} Y_i]``; we impose it as
    ``[W_i - Z_i, M_ij'; M_ij, W_j] >= 0`` with one new symmetric ``Z_i`` per mode and
    ``[Z_i, N_i'; N_i, I] >= 0`` (``gamma I`` for SDP4). This is exact: given a feasible
    point of the paper's LMIs, ``Z_i = N_i' N_i`` is feasible, and conversely
    ``Z_i >= N_i' N_i`` makes each paper block the sum of the new pair block and
    ``diag(Z_i - N_i' N_i, 0) >= 0``. The pair blocks shrink from ``2n + rank(Q_i) + m`` to
    ``2n`` rows, and an interior-point iteration, whose cost grows with the sixth power of
    the block size in Clarabel, gets several times cheaper.
    """

    def __init__(self, pwa, Q, R, method, x0, transitions, slabs, T, groups, constraints,
                 level):
        self.pwa, self.method, self.T, self.groups = pwa, method, T, groups
        self.slab_modes = set(slabs)
        prog = MathematicalProgram()
        self.prog = prog
        s = pwa.num_modes
        self.W = [[MatrixVariable(prog, len(x), len(x), symmetric=True, name=f"W{i}_{g}")
                   for g, (x, _) in enumerate(groups)] for i in range(s)]
        self.Y = [[MatrixVariable(prog, len(u), len(x), name=f"Y{i}_{g}")
                   for g, (x, u) in enumerate(groups)] for i in range(s)]
        self.gamma = MatrixVariable(prog, 1, 1, name="gamma") if method.needs_x0 else None
        self.margin = (MatrixVariable(prog, 1, 1, name="t") if method.objective == "margin"
                       else None)
        self.beta = {}
        T_inv = [np.linalg.inv(t) for t in T]
        self.blocks = {}
        costs = {}
        if method.certifies_cost:
            for i in range(s):
                costs[i] = [(cost_factor(Q[i][np.ix_(x, x)]) @ T[i][np.ix_(x, x)],
                             np.linalg.cholesky(R[i][np.ix_(u, u)]).T) for x, u in groups]
        # The cost rows move to Z_i where two or more pairs leave mode i; with one pair
        # there is nothing to share, and the paper's block is kept (it is also solved a
        # little more accurately: Conjecture 1's gains within 1e-8 rather than 3e-8).
        leaving = [sum(1 for a, _ in transitions if a == i) for i in range(s)]
        self.Z = {}
        for i in costs:
            if leaving[i] >= _SPLIT_FROM:
                self.Z[i] = [MatrixVariable(prog, len(x), len(x), symmetric=True,
                                            name=f"Z{i}_{g}") for g, (x, _) in enumerate(groups)]
                for g, (C, R_half) in enumerate(costs[i]):
                    block = AffineBlockMatrix([C.shape[1], C.shape[0], R_half.shape[0]])
                    block.add(0, 0, self.Z[i][g])
                    self._add_cost_rows(block, 1, i, g, C, R_half)
                    block.bind(prog)
        self.costs = costs
        for i, j in transitions:
            A = T_inv[j] @ pwa.A[i] @ T[i]
            B = T_inv[j] @ pwa.B[i]
            c = T_inv[j] @ pwa.c[i]
            for g, (x, u) in enumerate(groups):
                args = (i, j, g, A[np.ix_(x, x)], B[np.ix_(x, u)])
                if i in slabs and np.any(slabs[i][0].F[x]):
                    for p, slab in enumerate(slabs[i]):
                        beta = MatrixVariable(prog, 1, 1, name=f"beta{i}_{j}_{p}")
                        self.beta[(i, j, p)] = beta
                        self._add_block((i, j, p, g), *args,
                                        slab=((slab.F @ T[i])[x], slab.f, c[x], beta))
                else:
                    self._add_block((i, j, g), *args)
        if method.needs_x0:
            i0 = pwa.mode_of(x0)
            g0 = next(g for g, (x, _) in enumerate(groups) if np.any(x0[x]) or len(groups) == 1)
            x = groups[g0][0]
            start = AffineBlockMatrix([1, len(x)])
            if method.objective == "bound":
                start.add_scaled(0, 0, self.gamma, np.ones((1, 1)))
            else:
                start.add_constant(0, 0, np.ones((1, 1)))
            start.add_constant(1, 0, (T_inv[i0] @ x0)[x][:, None])
            start.add(1, 1, self.W[i0][g0])
            start.bind(prog)
            prog.AddLinearCost(self.gamma.coefficients(np.ones((1, 1))), 0.0, self.gamma.variables)
        elif method.objective == "trace":
            for i in range(s):
                weight = T[i].T @ T[i]
                for (x, _), W in zip(groups, self.W[i]):
                    prog.AddLinearCost(-W.coefficients(weight[np.ix_(x, x)]), 0.0, W.variables)
        elif method.objective == "margin":
            for i in range(s):
                bound_matrix = T_inv[i] @ T_inv[i].T
                for (x, _), W in zip(groups, self.W[i]):
                    bound = AffineBlockMatrix([len(x)])
                    bound.add_constant(0, 0, bound_matrix[np.ix_(x, x)])
                    bound.add(0, 0, W, left=-np.eye(len(x)))
                    bound.bind(prog)
            prog.AddLinearCost(-np.ones(1), 0.0, self.margin.variables)
        if constraints.active:
            add_constraint_lmis(prog, pwa, constraints, self.W, self.Y, T, groups, level)

    def _add_cost_rows(self, block, first, i, g, C, R_half):
        """Rows ``C_i W_i`` and ``R_i^{1/2} Y_i`` with their identity (``gamma I`` for SDP4)
        diagonal blocks at block rows ``first``, ``first + 1`` of ``block``."""
        block.add(first, 0, self.W[i][g], left=C)
        block.add(first + 1, 0, self.Y[i][g], left=R_half)
        for k, size in ((first, C.shape[0]), (first + 1, R_half.shape[0])):
            if self.method.gamma_scaling:
                block.add_scaled(k, k, self.gamma, np.eye(size))
            else:
                block.add_constant(k, k, np.eye(size))

    def _add_block(self, key, i, j, g, A, B, slab=None):
        """The pair block of (17)/(19) (``slab`` None) or (20), with its cost rows moved to
        ``Z_i`` where that mode has one (class docstring), or (11)/(10) for
        ``"stabilize"``, for the states and inputs of group ``g``."""
        n, m = B.shape
        W_i, W_j, Y_i = self.W[i][g], self.W[j][g], self.Y[i][g]
        sizes = [n, n] + ([1] if slab is not None else [])
        inline = i in self.costs and i not in self.Z
        if inline:
            C, R_half = self.costs[i][g]
            sizes += [C.shape[0], m]
        block = AffineBlockMatrix(sizes)
        block.add(0, 0, W_i)
        block.add(1, 0, W_i, left=A)
        block.add(1, 0, Y_i, left=B)
        block.add(1, 1, W_j)
        if slab is not None:
            F, f, c, beta = slab
            block.add_scaled(1, 1, beta, np.outer(c, c))
            block.add(2, 0, W_i, left=F[None, :])
            block.add_scaled(2, 1, beta, f * c[None, :])
            block.add_scaled(2, 2, beta, np.array([[f * f - 1.0]]))
        if inline:
            self._add_cost_rows(block, len(sizes) - 2, i, g, C, R_half)
        elif i in self.Z:
            block.add(0, 0, self.Z[i][g], left=-np.eye(n))
        else:
            for k, size in enumerate(sizes):
                block.add_scaled(k, k, self.margin, -np.eye(size))
        self.blocks[key] = (block, block.bind(self.prog))

    def _assemble(self, result, variables, shape):
        """The full per-mode matrices from the group blocks of ``variables``."""
        full = []
        for blocks in variables:
            value = np.zeros(shape)
            for (x, u), block in zip(self.groups, blocks):
                rows = x if shape[0] == shape[1] else u
                value[np.ix_(rows, x)] = block.value(result)
            full.append(value)
        return full

    def values(self, result):
        """Original-coordinate ``W``, ``Y``, recentred ``W'``, ``gamma`` and ``beta``."""
        n, m = self.pwa.num_states, self.pwa.num_inputs
        Wp = self._assemble(result, self.W, (n, n))
        W = [t @ w @ t.T for t, w in zip(self.T, Wp)]
        Y = [y @ t.T for t, y in zip(self.T, self._assemble(result, self.Y, (m, n)))]
        gamma = float(self.gamma.value(result)[0, 0]) if self.gamma is not None else None
        beta = {key: float(v.value(result)[0, 0]) for key, v in self.beta.items()}
        return W, Y, Wp, gamma, beta

    def gain_weights(self, result, Wp):
        """P-space complementarity weights ``Omega_ij = W_i Z11_ij W_i`` of the (17)/(19)
        blocks, from the solver's duals; None when the solver gives no usable dual."""
        duals = {}
        n = self.pwa.num_states
        for key, (block, binding) in self.blocks.items():
            if len(key) == 4:
                continue
            dual = dual_matrix(result, binding, block.size)
            if dual is None:
                return None
            value = block.evaluate(result)
            # A dual that does not annihilate the LMI (wrong convention, no dual) is unusable.
            if np.linalg.norm(value @ dual) > 1e-3 * np.linalg.norm(value) * np.linalg.norm(dual):
                return None
            x = self.groups[key[2]][0]
            full = duals.setdefault(key[:2], np.zeros((n, n)))
            full[np.ix_(x, x)] = dual[:len(x), :len(x)]
        weights = {}
        for (i, j), dual in duals.items():
            # Pairs of slab modes have (20) blocks, which the refinement does not use.
            if i in self.slab_modes:
                continue
            embed = self.T[i] @ Wp[i]
            weights[(i, j)] = embed @ dual @ embed.T
        return weights


def _is_positive_definite(W):
    """``W > 0`` with a condition number a double can invert (below 1e12)."""
    eigenvalues = np.linalg.eigvalsh(0.5 * (W + W.T))
    return bool(eigenvalues[-1] > 0 and eigenvalues[0] > 1e-12 * eigenvalues[-1])


def _lyapunov_and_gains(scale, W, Y, Wp, T):
    P, K = [], []
    for w, y, wp, t in zip(W, Y, Wp, T):
        t_inv = np.linalg.inv(t)
        p = t_inv.T @ np.linalg.solve(wp, t_inv)
        P.append(0.5 * (p + p.T) * scale)
        K.append(np.linalg.solve(w, y.T).T)
    return P, K


def _refine_gains(pwa, R, K, P, transitions, weights):
    """Minimize ``sum_j <(K - K_ij)' H_ij (K - K_ij), Omega_ij>`` for each mode all of whose
    pairs have weights (module docstring); other modes keep their gains."""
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


def _check_arguments(pwa, method: Method, x0, slabs):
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
        return x0
    if x0 is not None:
        raise MethodError(f"{method.name} does not depend on the initial state; do not give x0")
    return None


def _dare_solution(A, B, Q, R):
    """The stabilizing Riccati solution, or None where there is none."""
    if B.shape[1] == 0:
        return None
    try:
        P = lqr(A, B, Q, R).P
    except ModelError:
        return None
    return P if _is_positive_definite(P) else None


def preconditioner(pwa, Q, R, groups):
    """Recentring factors ``T_i`` for the first pass, from each mode's DARE.

    For a linear system the SDP2 optimum is the DARE solution (Conjecture 1), and for a
    PWA system each mode's ``P_i`` is near its own mode's Riccati solution. So the first
    pass is posed in ``W_i = T_i W'_i T_i'`` with ``T_i T_i' = P_dare,i^{-1}`` (per decoupled
    group; the affine terms are ignored), where the solution ``W'`` is near a multiple of
    ``I``: already well scaled, so that the solver's absolute accuracy is a relative one
    in ``P``, and often no second, recentred pass is needed. A mode or group with no
    stabilizing Riccati solution borrows another mode's factor for that group, or ``I``.
    The optimum does not depend on ``T`` (a change of variables); only the conditioning does.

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


def _condition(W):
    eigenvalues = np.linalg.eigvalsh(0.5 * (W + W.T))
    return float(eigenvalues[-1] / eigenvalues[0]) if eigenvalues[0] > 0 else np.inf


class _ProgressPrinter:
    """Prints ``label: iteration k, t s`` to stderr, in place, once a pass runs longer than
    ``after`` seconds (at once when ``after`` is 0)."""

    def __init__(self, after):
        self.after = after
        self.label = ""
        self.shown = False

    def __call__(self, iteration, seconds):
        if seconds >= self.after:
            self.shown = True
            print(f"\r  {self.label}: iteration {iteration}, {seconds:.1f} s", end="",
                  file=sys.stderr, flush=True)

    def done(self):
        if self.shown:
            print(file=sys.stderr, flush=True)
        self.shown = False


def synthesize_pl(pwa, Q, R, method="SDP2", x0=None, transitions=None, slabs=None,
                  solver=None, solver_options=None, refine=True, precondition=True,
                  decouple=True, tolerance=DEFAULT_TOLERANCE, samples_per_cell=200, seed=0,
                  verbose=False, input_bounds=None, state_constraints=None, must_contain=None,
                  region_level=None, gaps=(), multipliers_from=None) -> PLSynthesisResult:
    """Synthesize a PL control law ``u = K_i x`` and PWQ Lyapunov function by SDP.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
        For the unstarred methods every mode must have ``c_i = 0`` (module docstring).
    Q, R : array_like or sequence of array_like
        Cost matrices of (12), shared or one per mode (ignored by ``"stabilize"`` beyond
        their validation).
    method : str or Method
        One of :data:`pwaqr_drake.synthesis.methods.METHODS`: ``"SDP1"``-``"SDP4"``,
        ``"SDP1*"``-``"SDP4*"``, ``"stabilize"``.
    x0 : array_like, optional
        Initial state; required by SDP1/SDP4 (and starred), refused by the others.
    transitions : sequence of (int, int) or "reachable", optional
        The transition set ``S``: all pairs when omitted, or computed by one-step
        reachability (:func:`pwaqr_drake.model.cells.reachable_transitions`).
    slabs : dict, optional
        ``{mode: [(F, f), ...]}`` for every ``I1`` mode (cell-bounded methods only); computed
        by :func:`pwaqr_drake.model.cells.automatic_slabs` when omitted.
    solver : {"clarabel", "drake-clarabel", "scs", "csdp", "mosek"}, optional
        ``"clarabel"`` (the PyPI build with ``faer``) when omitted.
    solver_options : dict, optional
        The chosen solver's option names and values, applied over
        :data:`pwaqr_drake.sdp.solvers.DEFAULT_OPTIONS`.
    refine : bool
        Apply the recentred second solve where the first is not already well scaled, and
        the gain refinement (module docstring). SDP3, SDP3* and ``"stabilize"`` are solved
        once.
    precondition : bool
        Pose the first pass in the coordinates of :func:`preconditioner` (each mode's DARE)
        instead of the original ones.
    decouple : bool
        Impose each LMI per group of :func:`decoupled_groups` (exact); False poses one
        block per pair over all states (for measurements).
    tolerance : float
        Relative tolerance of the certificate (:mod:`pwaqr_drake.analysis.certificate`).
    samples_per_cell : int
        States sampled per cell by the certificate.
    seed : int
        Seed of the certificate's sampling.
    verbose : bool or float
        Print the solver's iterations to stderr: ``True`` from the start, a number of
        seconds to start once a pass has run that long (the command line uses 3).
    input_bounds : (array_like, array_like), optional
        ``(u_min, u_max)`` (shape ``(m,)`` each, entries may be infinite) to hold on the
        certified region.
    state_constraints : (array_like, array_like), optional
        ``(G, g)``: ``G x <= g`` to hold on the certified region.
    must_contain : array_like, optional
        States, shape ``(p, n)``, that must lie in the certified region. With any of these
        three the constraint LMIs of :func:`pwaqr_drake.analysis.region.add_constraint_lmis` are
        added (sufficient, not necessary: ``docs/math.md``), the recentred pass is always solved
        (it carries the cell multipliers of :func:`pwaqr_drake.analysis.region.cell_multipliers`),
        the gain refinement is skipped (its complementarity condition ignores them), and
        ``success`` also requires the exact region
        (:func:`pwaqr_drake.analysis.region.certified_region`, in ``region``) to reach the level
        (``region_level``, or ``gamma`` for SDP4) and to contain ``must_contain``.
    region_level : float, optional
        The level ``rho`` of ``V`` whose sublevel set the constraint LMIs certify, for the
        methods with ``P_i = W_i^{-1}`` (1 when omitted). Refused for SDP4/SDP4*, whose
        level is their ``gamma`` (``P_i = gamma W_i^{-1}``): minimizing ``gamma`` with
        ``x0`` and ``must_contain`` in ``{V <= gamma}`` is the natural constrained problem.
    gaps : sequence of (array_like, array_like), optional
        Polyhedra ``(H, h)`` of the domain that lie in no cell (e.g.
        :func:`pwaqr_drake.systems.box_valkyrie.cone_gaps`): the post-solve region check
        then also bounds the region by them (:func:`pwaqr_drake.analysis.region.certified_region`),
        and the passes that have cell multipliers (the recentred one; the first with
        ``multipliers_from``) keep the successors of each piece out of them
        (:func:`pwaqr_drake.analysis.region.add_constraint_lmis`). The parts of the domain in no
        cell that the cover check finds
        (:meth:`pwaqr_drake.PiecewiseAffineSystem.uncovered_pieces`) are added to them.
    multipliers_from : PLSynthesisResult, optional
        A previous result on the same system (``MismatchError`` otherwise; e.g. with a
        smaller state to contain) whose ``(W, Y)`` gives the cell multipliers of the *first* pass
        (:func:`pwaqr_drake.analysis.region.cell_multipliers`; without it the first pass imposes
        every constraint row on the whole ellipsoid of each piece). This is continuation: a
        sequence of growing constraint sets, each seeded by the last certified solution,
        reaches problems whose first pass is infeasible without multipliers
        (``docs/math.md``, "Cell multipliers"). Seeded with its own solution the same
        problem's first pass is feasible at that solution (up to the constraint margin), so its
        optimum can only improve (for a gap row, only where its multipliers' cap does not
        bind: ``docs/math.md``).
        Only with constraints.

    Returns
    -------
    PLSynthesisResult
        ``success`` is True only if the solver succeeded and the certificate passed; a
        failed solve comes back with ``success=False``, the solver status and the reason.

    Raises
    ------
    MethodError
        Unknown method, an affine mode given to an unstarred method, ``x0`` missing or
        superfluous, slabs given to an unstarred method, solver unavailable, constraints
        given to ``"stabilize"`` or with a bound the origin does not satisfy strictly.
    ShapeError, ModelError
        Badly shaped or inconsistent constraints.
    OptionError
        ``refine``, ``precondition`` or ``decouple`` not a bool; ``verbose`` neither a bool
        nor a non-negative number of seconds; ``region_level`` not a finite real number;
        a bad ``tolerance``, ``samples_per_cell`` or ``seed``
        (:class:`~pwaqr_drake.analysis.certificate.CertificateOptions`); a bad solver option.
    """
    method = get_method(method)
    refine, precondition, decouple = (flag(refine, "refine"), flag(precondition, "precondition"),
                                      flag(decouple, "decouple"))
    CertificateOptions(tolerance=tolerance, samples_per_cell=samples_per_cell, seed=seed)
    if region_level is not None:
        # Its sign is the constraints' check (synthesis_constraints: MethodError).
        region_level = real(region_level, "region_level")
    problem = _Problem.prepare(pwa, Q, R, method, x0, transitions, slabs, decouple,
                               input_bounds, state_constraints, must_contain, region_level, gaps)
    printer = None
    if isinstance(verbose, (bool, np.bool_)) or verbose is None:
        if verbose:
            printer = _ProgressPrinter(0.0)
    else:
        printer = _ProgressPrinter(real(verbose, "verbose (True, False or seconds)", lower=0.0))
    solver_name, solver_instance = make_solver(solver, progress=printer)
    passes = _Passes(problem, solver_name, solver_instance,
                     make_options(solver_name, solver_instance, solver_options), printer)

    T0 = (preconditioner(problem.pwa, problem.Q, problem.R, problem.groups) if precondition
          else [np.eye(pwa.num_states)] * pwa.num_modes)
    # Interior-point solvers are sensitive to the scale of W (the SDP1* pendulum fails at
    # W' = W and solves at W' = 100 W); on a failed pass, rescale and retry. A pass that is
    # solved but flagged inaccurate is kept: the recentred pass sharpens it and the
    # certificate judges it (retrying it cost the box Valkyrie 5x for nothing).
    first = problem.seeded_multipliers(multipliers_from)
    for scale in INITIAL_SCALES:
        solved = passes.solve("first", [t / np.sqrt(scale) for t in T0], scale=scale,
                              constraints=first)
        if solved.report.solved:
            break
    if not solved.report.solved:
        note = ("; the constraint LMIs (input_bounds, state_constraints, must_contain) are "
                "sufficient conditions and may make the problem infeasible"
                if problem.constraints.active and "Infeasible" in solved.report.solution_result
                else "")
        return problem.failure(solved.report, f"solver {solver_name} failed: "
                                              f"{solved.report.solution_result} "
                                              f"({solved.report.status}){note}")
    recentred = False
    if (refine and not method.feasibility_only and all(_is_positive_definite(w) for w in solved.W)
            and (problem.constraints.active
                 or max(_condition(w) for w in solved.Wp) > RECENTRE_ABOVE)):
        solved, recentred = _recentre(passes, problem, solved, "recentred")
    result = problem.certified(solved, recentred, refine, tolerance, samples_per_cell, seed)
    if not (refine and not method.feasibility_only and _near_miss(result, tolerance)):
        return result
    # A near miss: one more pass recentred at the solution, whose coordinates make the
    # solver's absolute accuracy a relative one in P (module docstring, "Polish").
    polished, again = _recentre(passes, problem, solved, "polish")
    if again:
        result = problem.certified(polished, True, refine, tolerance, samples_per_cell, seed)
    if result.success:
        return result
    return dataclasses.replace(result, message=result.message + POLISH_ADVICE)


#: A certificate that fails only its decrease checks, by at most this many times its
#: tolerance, is a near miss that a recentred pass usually removes (the spring-wall SDP1*
#: from x0 = (-0.617, 0.605) misses by 65 tolerances and passes, recentred, at 5e-11).
POLISH_WITHIN = 100.0

#: What the message of a near miss that the polish did not remove suggests.
POLISH_ADVICE = ("; a polishing pass recentred at the solution did not remove this near "
                 "miss: try precondition=False (or True), another solver (solver=), "
                 "another method (SDP2 and the starred methods are better conditioned), or "
                 "fewer transitions (transitions='reachable')")


def _near_miss(result, tolerance) -> bool:
    """Whether ``result`` failed only its certificate's decrease checks, by at most
    :data:`POLISH_WITHIN` tolerances (and ``P_i > 0``)."""
    certificate = result.certificate
    if result.success or certificate is None or certificate.passed:
        return False
    worst = max(certificate.worst_pair_margin, np.nan_to_num(certificate.worst_sample,
                                                              nan=-np.inf))
    return (all(ratio > 0 for ratio in certificate.lyapunov)
            and worst <= POLISH_WITHIN * max(tolerance, np.finfo(float).eps))


def _recentre(passes, problem, solved, kind):
    """A pass posed in the coordinates of ``solved`` (``T_i = chol(W_i)``), with the cell
    multipliers of ``solved`` where there are constraints: ``(pass, True)`` when it is
    solved, else ``(solved, False)`` with the new pass's record in the report."""
    if not all(_is_positive_definite(w) for w in solved.W):
        return solved, False
    constraints = (cell_multipliers(problem.pwa, problem.constraints, solved.W, solved.Y,
                                    problem.level)
                   if problem.constraints.active else None)
    second = passes.solve(kind, [np.linalg.cholesky(0.5 * (w + w.T)) for w in solved.W],
                          constraints=constraints)
    if second.report.solved:
        return second, True
    # A failed pass leaves the previous, still valid, solution in place; the report keeps
    # that pass's status and lists all passes.
    return dataclasses.replace(solved, report=dataclasses.replace(
        second.report, solution_result=solved.report.solution_result,
        status=solved.report.status)), False


@dataclass(frozen=True, eq=False)
class _Problem:
    """What :func:`synthesize_pl` solves, validated once: the system, per-mode costs, the
    method record, ``x0``, ``S``, the slabs, the decoupled groups and the region
    constraints with their level."""

    pwa: PiecewiseAffineSystem
    Q: tuple
    R: tuple
    method: Method
    x0: np.ndarray | None
    transitions: tuple
    slabs: dict
    groups: list
    constraints: RegionConstraints
    level: float
    #: The gaps the user gave (checked): what the result records; ``constraints.gaps`` adds
    #: the parts of the domain in no cell (:func:`~pwaqr_drake.analysis.region.all_gaps`).
    gaps: tuple

    @classmethod
    def prepare(cls, pwa, Q, R, method, x0, transitions, slabs, decouple, input_bounds,
                state_constraints, must_contain, region_level, gaps):
        x0 = _check_arguments(pwa, method, x0, slabs)
        constraints, level = synthesis_constraints(pwa, method, x0, input_bounds,
                                                   state_constraints, must_contain, region_level,
                                                   gaps)
        Q, R = pwa.per_mode_costs(Q, R)
        if isinstance(transitions, str):
            if transitions != "reachable":
                raise MethodError(f"transitions must be pairs or 'reachable'; got {transitions!r}")
            transitions = reachable_transitions(pwa)
        transitions = (pwa.all_transitions() if transitions is None
                       else pwa.check_transitions(transitions))
        if method.cell_bounded:
            slabs = automatic_slabs(pwa) if slabs is None else validate_slabs(pwa, slabs)
        else:
            slabs = {}
        groups = (decoupled_groups(pwa, Q, R, x0, slabs, constraints.coupled_states(pwa))
                  if decouple else [(np.arange(pwa.num_states), np.arange(pwa.num_inputs))])
        return cls(pwa, Q, R, method, x0, transitions, slabs, groups, constraints, level,
                   check_gaps(pwa, gaps))

    def seeded_multipliers(self, result) -> RegionConstraints | None:
        """The constraints with the cell multipliers of ``result`` (``multipliers_from``),
        or None without it."""
        if result is None:
            return None
        if not self.constraints.active:
            raise MethodError("multipliers_from seeds the cell multipliers of the constraint "
                              "LMIs; give input_bounds, state_constraints or must_contain")
        W, Y = getattr(result, "W", None), getattr(result, "Y", None)
        n, m, s = self.pwa.num_states, self.pwa.num_inputs, self.pwa.num_modes
        if W is None or Y is None or len(W) != s or len(Y) != s:
            raise ShapeError(f"multipliers_from must be a PLSynthesisResult with W and Y for "
                             f"each of the {s} modes")
        for i, (w, y) in enumerate(zip(W, Y)):
            if np.shape(w) != (n, n) or np.shape(y) != (m, n):
                raise ShapeError(f"multipliers_from: mode {i} has W of shape {np.shape(w)} and "
                                 f"Y of shape {np.shape(y)}; this system needs ({n}, {n}) and "
                                 f"({m}, {n})")
            if not _is_positive_definite(w):
                raise ModelError(f"multipliers_from: W of mode {i} is not positive definite")
        check_result(result, self.pwa, what="multipliers_from")
        return cell_multipliers(self.pwa, self.constraints, W, Y, self.level)

    def formulation(self, T, constraints=None) -> _Formulation:
        return _Formulation(self.pwa, self.Q, self.R, self.method, self.x0, self.transitions,
                            self.slabs, T, self.groups, constraints or self.constraints,
                            self.level)

    def failure(self, report, message, W=(), Y=(), gamma=None) -> PLSynthesisResult:
        return PLSynthesisResult(
            method=self.method.name, K=(), P=(), W=tuple(W), Y=tuple(Y), gamma=gamma,
            transitions=self.transitions, slabs=self.slabs, multipliers={}, margin=None,
            report=report, certificate=None, recentred=False, gains_refined=False,
            success=False, message=message, law=None, fingerprint=self.fingerprint())

    def fingerprint(self) -> Fingerprint:
        """What a result of this problem certifies: the system, the costs where the method
        certifies one, the constraints and the gaps."""
        costs = (self.Q, self.R) if self.method.certifies_cost else (None, None)
        c = self.constraints
        return Fingerprint.of(self.pwa, *costs, input_bounds=(c.input_lower, c.input_upper),
                              state_constraints=(c.G, c.g), gaps=self.gaps)

    def certified(self, solved, recentred, refine, tolerance, samples_per_cell, seed
                  ) -> PLSynthesisResult:
        """The result of a solved pass: its values checked, ``P`` and ``K`` recovered, the
        gains refined where that pays, the certificate (and region) checked."""
        method, report = self.method, solved.report
        W, Y, gamma = solved.W, solved.Y, solved.gamma
        said = f"solver {report.solver} reported {report.solution_result} ({report.status})"
        singular = [i for i, w in enumerate(W) if not _is_positive_definite(w)]
        if singular:
            return self.failure(report, f"{said} but W_i is not (numerically) positive definite "
                                        f"for modes {singular}, so there is no P = W^-1: the "
                                        "solve is inaccurate, or the optimum sits at a singular "
                                        "W (is every mode stabilizable within S?)", W, Y, gamma)
        small = [key for key, value in solved.beta.items() if not value > 0]
        if small:
            return self.failure(report, f"{said} but the S-procedure multipliers beta of {small} "
                                        "are not positive", W, Y, gamma)
        if solved.margin is not None and not solved.margin > 0:
            return self.failure(report, f"{said} but the largest margin of the strict LMIs "
                                        f"(10)/(11) is t = {solved.margin:.3g} <= 0: no strictly "
                                        "feasible point exists", W, Y)
        scale = gamma if method.gamma_scaling else 1.0
        P, K = _lyapunov_and_gains(scale, W, Y, solved.Wp, solved.formulation.T)
        multipliers = {key: scale / value for key, value in solved.beta.items()}
        sprocedure = {}
        for (i, j, p), value in multipliers.items():
            sprocedure.setdefault((i, j), []).append(value * self.slabs[i][p].matrix())
        if method.certifies_cost:
            check_Q, check_R = self.Q, self.R
        else:
            check_Q = tuple(np.zeros_like(q) for q in self.Q)
            check_R = tuple(np.zeros_like(r) for r in self.R)

        def check(gains):
            law = PiecewiseAffineControlLaw(self.pwa, gains)
            return law, certify(self.pwa, check_Q, check_R, law, P, self.transitions, sprocedure,
                                tolerance=tolerance, strict=not method.certifies_cost,
                                samples_per_cell=samples_per_cell, seed=seed)

        law, certificate = check(K)
        gains_refined = False
        weights = (solved.formulation.gain_weights(solved.result, solved.Wp)
                   if refine and not method.feasibility_only and not self.constraints.active
                   else None)
        if weights:
            refined_law, refined_certificate = check(
                _refine_gains(self.pwa, self.R, K, P, self.transitions, weights))
            if refined_certificate.worst_pair_margin <= max(certificate.worst_pair_margin,
                                                            tolerance):
                law, certificate, gains_refined = refined_law, refined_certificate, True
                K = list(law.K)
                Y = [k @ w for k, w in zip(K, W)]
        success = certificate.passed
        message = certificate.summary() if success else f"{said} but the {certificate.summary()}"
        region = None
        if self.constraints.active and success:
            region, shortfall = check_region(self.pwa, law, P, self.transitions,
                                             self.constraints, self.level * scale,
                                             self.constraints.gaps)
            success = not shortfall
            message = (f"{message}; {region.summary()}" if success else
                       f"{said} and the {certificate.summary()}, but {shortfall}")
        return PLSynthesisResult(
            method=method.name, K=tuple(K), P=tuple(P), W=tuple(W), Y=tuple(Y), gamma=gamma,
            transitions=self.transitions, slabs=self.slabs, multipliers=multipliers,
            margin=solved.margin, report=report, certificate=certificate, recentred=recentred,
            gains_refined=gains_refined, success=success, message=message,
            law=law if success else None, region=region, fingerprint=self.fingerprint())


@dataclass(frozen=True, eq=False)
class _Solved:
    """One pass: its formulation, the solver's result, the report so far and the values."""

    formulation: _Formulation
    result: MathematicalProgramResult | ConicResult
    report: SolveReport
    W: list
    Y: list
    Wp: list
    gamma: float | None
    beta: dict
    margin: float | None


class _Passes:
    """Builds and solves the passes of one synthesis and keeps a :class:`PassRecord` of each."""

    def __init__(self, problem, solver_name, solver, options, printer):
        self.problem, self.solver_name, self.solver = problem, solver_name, solver
        self.options, self.printer = options, printer
        self.records = []

    def solve(self, kind, T, scale=1.0, constraints=None) -> _Solved:
        start = time.perf_counter()
        formulation = self.problem.formulation(T, constraints)
        build = time.perf_counter() - start
        if self.printer is not None:
            self.printer.label = f"{self.problem.method.name} {kind} pass"
        start = time.perf_counter()
        result = self.solver.Solve(formulation.prog, None, self.options)
        seconds = time.perf_counter() - start
        if self.printer is not None:
            self.printer.done()
        details = result.get_solver_details()
        self.records.append(PassRecord(
            kind=kind, scale=scale, solution_result=result.get_solution_result().name,
            status=solver_status(result), iterations=getattr(details, "iterations", None),
            build_time=build, solve_time=seconds))
        report = SolveReport(solver=self.solver_name,
                             solution_result=self.records[-1].solution_result,
                             status=self.records[-1].status,
                             build_time=sum(p.build_time for p in self.records),
                             solve_time=sum(p.solve_time for p in self.records),
                             passes=tuple(self.records))
        if not report.solved:
            return _Solved(formulation, result, report, [], [], [], None, {}, None)
        W, Y, Wp, gamma, beta = formulation.values(result)
        margin = (float(formulation.margin.value(result)[0, 0])
                  if formulation.margin is not None else None)
        return _Solved(formulation, result, report, W, Y, Wp, gamma, beta, margin)
