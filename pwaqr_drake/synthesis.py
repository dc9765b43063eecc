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
one-row ``F`` (a slab, :mod:`pwaqr_drake.cells`) (20) is exactly equivalent to the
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
"""

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import MathematicalProgram

from .cells import automatic_slabs, reachable_transitions, validate_slabs
from .certificate import DEFAULT_TOLERANCE, certify
from .control import PiecewiseAffineControlLaw
from .errors import MethodError, ShapeError
from .lmi import AffineBlockMatrix, MatrixVariable, dual_matrix
from .region import add_constraint_lmis, cell_multipliers, check_region, synthesis_constraints
from .solvers import SolveReport, make_options, make_solver, solver_status

#: The methods of this module, with the paper's equation numbers.
METHODS = {
    "SDP1": "(18)", "SDP2": "(23)", "SDP3": "(24)", "SDP4": "(25)",
    "SDP1*": "(21)", "SDP2*": "(23) on (19)/(20)", "SDP3*": "(24) on (19)/(20)",
    "SDP4*": "(25) on (19)/(20)", "stabilize": "(10)/(11)",
}
_NEEDS_X0 = ("SDP1", "SDP4")
_CELL_BOUNDED = ("SDP1*", "SDP2*", "SDP3*", "SDP4*", "stabilize")

#: Scales ``s`` tried in turn for the first pass, in the variables ``W' = s W``, until the
#: solver reports a solution.
INITIAL_SCALES = (1.0, 10.0, 0.1, 100.0, 0.01)


@dataclass(frozen=True)
class PLSynthesisResult:
    """A synthesized PL controller with its Lyapunov function and certificate.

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
        Solver name, Drake's and the solver's status, build and solve times (summed
        over the passes).
    certificate : Certificate or None
        None only when the solver returned no usable solution.
    refined : bool
        Whether the recentred second solve was applied (module docstring).
    gains_refined : bool
        Whether the dual-based gain refinement was applied to some mode and kept (it is
        kept only when its certificate is at least as good; it needs a solver that returns
        duals, and applies to modes whose pairs are all (17)/(19) blocks).
    success : bool
        True only when the solver succeeded and the certificate passed.
    message : str
        Why ``success`` is False, or a summary of the certificate.
    controller : PiecewiseAffineControlLaw or None
        The certified control law; None unless ``success`` (``K`` and ``P`` stay available
        for inspection).
    region : CertifiedRegion or None
        With ``input_bounds``, ``state_constraints`` or ``must_contain``: the certified region
        of :mod:`pwaqr_drake.region` under those constraints, checked after the solve.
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
    certificate: object
    refined: bool
    gains_refined: bool
    success: bool
    message: str
    controller: PiecewiseAffineControlLaw | None
    region: object = None

    def cost_bound(self, x0):
        """``x0' P_{i(0)} x0``: the bound (14) of Lemma 1/2 on the cost (12) from ``x0``."""
        if self.controller is None:
            raise MethodError(f"{self.method} returned no certified controller: {self.message}")
        if self.method == "stabilize":
            raise MethodError("'stabilize' certifies stability only; it bounds no cost")
        x0 = np.asarray(x0, dtype=float)
        i = self.controller.mode_of(x0)
        return float(x0 @ self.P[i] @ x0)


def _cost_factor(Q):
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
    condition on their sum, :meth:`~pwaqr_drake.region.RegionConstraints.coupled_states`). The
    groups are the
    connected components. If every datum is block diagonal in them, the LMIs of every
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
    :func:`decoupled_groups` (so is every ``T_i``, being a Cholesky factor of such a ``W_i``),
    and every block of the paper is imposed as one LMI per group.
    """

    def __init__(self, pwa, Q, R, method, x0, transitions, slabs, T, groups, constraints,
                 level):
        self.pwa, self.method, self.T, self.groups = pwa, method, T, groups
        self.slab_modes = set(slabs)
        base = method.rstrip("*")
        prog = MathematicalProgram()
        self.prog = prog
        s = pwa.num_modes
        self.W = [[MatrixVariable(prog, len(x), len(x), symmetric=True, name=f"W{i}_{g}")
                   for g, (x, _) in enumerate(groups)] for i in range(s)]
        self.Y = [[MatrixVariable(prog, len(u), len(x), name=f"Y{i}_{g}")
                   for g, (x, u) in enumerate(groups)] for i in range(s)]
        self.gamma = MatrixVariable(prog, 1, 1, name="gamma") if base in _NEEDS_X0 else None
        self.margin = MatrixVariable(prog, 1, 1, name="t") if method == "stabilize" else None
        self.beta = {}
        T_inv = [np.linalg.inv(t) for t in T]
        self.blocks = {}
        for i, j in transitions:
            A = T_inv[j] @ pwa.A[i] @ T[i]
            B = T_inv[j] @ pwa.B[i]
            c = T_inv[j] @ pwa.c[i]
            for g, (x, u) in enumerate(groups):
                sub = np.ix_(x, x)
                costs = None if method == "stabilize" else (
                    _cost_factor(Q[i][sub]) @ T[i][sub], np.linalg.cholesky(R[i][np.ix_(u, u)]).T)
                args = (i, j, g, A[sub], B[np.ix_(x, u)], costs)
                if i in slabs and np.any(slabs[i][0].F[x]):
                    for p, slab in enumerate(slabs[i]):
                        beta = MatrixVariable(prog, 1, 1, name=f"beta{i}_{j}_{p}")
                        self.beta[(i, j, p)] = beta
                        self._add_block((i, j, p, g), *args,
                                        slab=((slab.F @ T[i])[x], slab.f, c[x], beta))
                else:
                    self._add_block((i, j, g), *args)
        if base in _NEEDS_X0:
            i0 = pwa.mode_of(x0)
            g0 = next(g for g, (x, _) in enumerate(groups) if np.any(x0[x]) or len(groups) == 1)
            x = groups[g0][0]
            start = AffineBlockMatrix([1, len(x)])
            if base == "SDP1":
                start.add_scaled(0, 0, self.gamma, np.ones((1, 1)))
            else:
                start.add_constant(0, 0, np.ones((1, 1)))
            start.add_constant(1, 0, (T_inv[i0] @ x0)[x][:, None])
            start.add(1, 1, self.W[i0][g0])
            start.bind(prog)
            prog.AddLinearCost(self.gamma.coefficients(np.ones((1, 1))), 0.0, self.gamma.variables)
        elif base == "SDP2":
            for i in range(s):
                weight = T[i].T @ T[i]
                for (x, _), W in zip(groups, self.W[i]):
                    prog.AddLinearCost(-W.coefficients(weight[np.ix_(x, x)]), 0.0, W.variables)
        elif method == "stabilize":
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

    def _add_block(self, key, i, j, g, A, B, costs, slab=None):
        """(17)/(19) (``slab`` None) or (20), or (11)/(10) when ``costs`` is None, for the
        states and inputs of group ``g``."""
        n, m = B.shape
        W_i, W_j, Y_i = self.W[i][g], self.W[j][g], self.Y[i][g]
        sizes = [n, n] + ([1] if slab is not None else [])
        if costs is not None:
            sizes += [costs[0].shape[0], m]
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
        if costs is not None:
            C, R_half = costs
            first = len(sizes) - 2
            block.add(first, 0, W_i, left=C)
            block.add(first + 1, 0, Y_i, left=R_half)
            for k, size in ((first, C.shape[0]), (first + 1, m)):
                if self.method.rstrip("*") == "SDP4":
                    block.add_scaled(k, k, self.gamma, np.eye(size))
                else:
                    block.add_constant(k, k, np.eye(size))
        else:
            for k, size in enumerate(sizes):
                block.add_scaled(k, k, self.margin, -np.eye(size))
        self.blocks[key] = (block, block.bind(self.prog))

    def solve(self, solver, options):
        start = time.perf_counter()
        result = solver.Solve(self.prog, None, options)
        return result, time.perf_counter() - start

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


def _check_arguments(pwa, method, x0, slabs):
    if method not in METHODS:
        raise MethodError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method not in _CELL_BOUNDED:
        for i, c in enumerate(pwa.c):
            if np.any(c):
                raise MethodError(
                    f"mode {i} has an affine term c = {c}; (17) has a zero diagonal entry in the "
                    f"row of a_i and is infeasible for such a mode, so {method} cannot certify "
                    f"it. Use the cell-bounded method '{method}*' (eqs. (19)/(20)) or the PWA "
                    "controller (29).")
        if slabs is not None:
            raise MethodError(f"{method} does not use cell bounds; slabs go with the starred "
                              "methods and 'stabilize'")
    if method.rstrip("*") in _NEEDS_X0:
        if x0 is None:
            raise MethodError(f"{method} depends on the initial state: give x0")
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (pwa.num_states,):
            raise ShapeError(f"x0 must have shape ({pwa.num_states},); got {x0.shape}")
        return x0
    if x0 is not None:
        raise MethodError(f"{method} does not depend on the initial state; do not give x0")
    return None


def synthesize_pl(pwa, Q, R, method="SDP2", x0=None, transitions=None, slabs=None,
                  solver=None, solver_options=None, refine=True, tolerance=DEFAULT_TOLERANCE,
                  samples_per_cell=200, seed=0, input_bounds=None, state_constraints=None,
                  must_contain=None, region_level=None):
    """Synthesize a PL controller ``u = K_i x`` and PWQ Lyapunov function by SDP.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
        For the unstarred methods every mode must have ``c_i = 0`` (module docstring).
    Q, R : array_like or sequence of array_like
        Cost matrices of (12), shared or one per mode (ignored by ``"stabilize"`` beyond
        their validation).
    method : str
        One of :data:`METHODS`: ``"SDP1"``-``"SDP4"``, ``"SDP1*"``-``"SDP4*"``, ``"stabilize"``.
    x0 : array_like, optional
        Initial state; required by SDP1/SDP4 (and starred), refused by the others.
    transitions : sequence of (int, int) or "reachable", optional
        The transition set ``S``: all pairs when omitted, or computed by one-step
        reachability (:func:`pwaqr_drake.cells.reachable_transitions`).
    slabs : dict, optional
        ``{mode: [(F, f), ...]}`` for every ``I1`` mode (cell-bounded methods only); computed
        by :func:`pwaqr_drake.cells.automatic_slabs` when omitted.
    solver : {"clarabel", "scs", "csdp", "mosek"}, optional
        Clarabel when omitted.
    solver_options : dict, optional
        Drake option names and values for the chosen solver, applied over
        :data:`pwaqr_drake.solvers.DEFAULT_OPTIONS`.
    refine : bool
        Apply the recentred second solve and the gain refinement (module docstring).
        SDP3, SDP3* and ``"stabilize"`` are solved once.
    tolerance : float
        Relative tolerance of the certificate (:mod:`pwaqr_drake.certificate`).
    samples_per_cell : int
        States sampled per cell by the certificate.
    seed : int
        Seed of the certificate's sampling.
    input_bounds : (array_like, array_like), optional
        ``(u_min, u_max)`` (shape ``(m,)`` each, entries may be infinite) to hold on the
        certified region.
    state_constraints : (array_like, array_like), optional
        ``(G, g)``: ``G x <= g`` to hold on the certified region.
    must_contain : array_like, optional
        States, shape ``(p, n)``, that must lie in the certified region. With any of these
        three the constraint LMIs of :func:`pwaqr_drake.region.add_constraint_lmis` are added
        (sufficient, not necessary: ``docs/math.md``), the gain refinement is skipped (its
        complementarity condition ignores them), and ``success`` also requires the exact
        region (:func:`pwaqr_drake.region.certified_region`, in ``region``) to reach the
        level (``region_level``, or ``gamma`` for SDP4) and to contain ``must_contain``.
    region_level : float, optional
        The level ``rho`` of ``V`` whose sublevel set the constraint LMIs certify, for the
        methods with ``P_i = W_i^{-1}`` (1 when omitted). Refused for SDP4/SDP4*, whose
        level is their ``gamma`` (``P_i = gamma W_i^{-1}``): minimizing ``gamma`` with
        ``x0`` and ``must_contain`` in ``{V <= gamma}`` is the natural constrained problem.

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
    """
    x0 = _check_arguments(pwa, method, x0, slabs)
    constraints, level = synthesis_constraints(pwa, method, x0, input_bounds, state_constraints,
                                               must_contain, region_level)
    Q, R = pwa.per_mode_costs(Q, R)
    if isinstance(transitions, str):
        if transitions != "reachable":
            raise MethodError(f"transitions must be pairs or 'reachable'; got {transitions!r}")
        transitions = reachable_transitions(pwa)
    transitions = (pwa.all_transitions() if transitions is None
                   else pwa.check_transitions(transitions))
    if method in _CELL_BOUNDED:
        slabs = automatic_slabs(pwa) if slabs is None else validate_slabs(pwa, slabs)
    else:
        slabs = {}
    solver_name, solver_instance = make_solver(solver)
    options = make_options(solver_name, solver_instance, solver_options)
    times = {"build": 0.0, "solve": 0.0}

    groups = decoupled_groups(pwa, Q, R, x0, slabs, constraints.coupled_states(pwa))

    def solve_pass(T):
        start = time.perf_counter()
        formulation = _Formulation(pwa, Q, R, method, x0, transitions, slabs, T, groups,
                                   constraints, level)
        times["build"] += time.perf_counter() - start
        result, seconds = formulation.solve(solver_instance, options)
        times["solve"] += seconds
        report = SolveReport(solver=solver_name, solution_result=result.get_solution_result().name,
                             status=solver_status(result), build_time=times["build"],
                             solve_time=times["solve"])
        return formulation, result, report

    def failure(report, message, W=(), Y=(), gamma=None):
        return PLSynthesisResult(
            method=method, K=(), P=(), W=tuple(W), Y=tuple(Y), gamma=gamma,
            transitions=transitions, slabs=slabs, multipliers={}, margin=None, report=report,
            certificate=None, refined=False, gains_refined=False, success=False,
            message=message, controller=None)

    # Interior-point solvers are sensitive to the scale of W (the SDP1* pendulum fails at
    # W' = W and solves at W' = 100 W); on a failed pass, rescale and retry. A pass that is
    # solved but flagged inaccurate is kept: the recentred pass sharpens it and the
    # certificate judges it (retrying it cost the box Valkyrie 5x for nothing).
    for scale in INITIAL_SCALES:
        formulation, result, report = solve_pass(
            [np.eye(pwa.num_states) / np.sqrt(scale)] * pwa.num_modes)
        if report.solved:
            break
    report = dataclasses.replace(report, build_time=times["build"], solve_time=times["solve"])
    if not report.solved:
        return failure(report, f"solver {solver_name} failed: {report.solution_result} "
                               f"({report.status})" + (
                                   "; the constraint LMIs (input_bounds, state_constraints, "
                                   "must_contain) are sufficient conditions and may make the "
                                   "problem infeasible" if constraints.active
                                   and "Infeasible" in report.solution_result else ""))
    W, Y, Wp, gamma, beta = formulation.values(result)
    refined = False
    feasibility = method in ("SDP3", "SDP3*", "stabilize")
    if refine and not feasibility and all(_is_positive_definite(w) for w in W):
        if constraints.active:
            constraints = cell_multipliers(pwa, constraints, W, Y, level)
        second = solve_pass([np.linalg.cholesky(0.5 * (w + w.T)) for w in W])
        # A failed recentred pass leaves the first, still valid, solution in place.
        if second[2].solved:
            formulation, result, report = second
            W, Y, Wp, gamma, beta = formulation.values(result)
            refined = True
        else:
            report = dataclasses.replace(report, build_time=times["build"],
                                         solve_time=times["solve"])

    said = f"solver {solver_name} reported {report.solution_result} ({report.status})"
    singular = [i for i, w in enumerate(W) if not _is_positive_definite(w)]
    if singular:
        return failure(report, f"{said} but W_i is not (numerically) positive definite for "
                               f"modes {singular}, so there is no P = W^-1: the solve is "
                               "inaccurate, or the optimum sits at a singular W (is every mode "
                               "stabilizable within S?)", W, Y, gamma)
    small = [key for key, value in beta.items() if not value > 0]
    if small:
        return failure(report, f"{said} but the S-procedure multipliers beta of {small} are not "
                               "positive", W, Y, gamma)
    margin = (float(formulation.margin.value(result)[0, 0]) if method == "stabilize" else None)
    if margin is not None and not margin > 0:
        return failure(report, f"{said} but the largest margin of the strict LMIs (10)/(11) is "
                               f"t = {margin:.3g} <= 0: no strictly feasible point exists",
                       W, Y)
    scale = gamma if method.rstrip("*") == "SDP4" else 1.0
    P, K = _lyapunov_and_gains(scale, W, Y, Wp, formulation.T)
    multipliers = {key: scale / value for key, value in beta.items()}
    sprocedure = {}
    for (i, j, p), value in multipliers.items():
        sprocedure.setdefault((i, j), []).append(value * slabs[i][p].matrix())
    if method == "stabilize":
        zero_q = tuple(np.zeros_like(q) for q in Q)
        zero_r = tuple(np.zeros_like(r) for r in R)

    def check(gains):
        law = PiecewiseAffineControlLaw(pwa, gains)
        if method == "stabilize":
            return law, certify(pwa, zero_q, zero_r, law, P, transitions, sprocedure,
                                tolerance=tolerance, strict=True,
                                samples_per_cell=samples_per_cell, seed=seed)
        return law, certify(pwa, Q, R, law, P, transitions, sprocedure, tolerance=tolerance,
                            samples_per_cell=samples_per_cell, seed=seed)

    law, certificate = check(K)
    gains_refined = False
    weights = (formulation.gain_weights(result, Wp)
               if refine and not feasibility and not constraints.active else None)
    if weights:
        refined_law, refined_certificate = check(_refine_gains(pwa, R, K, P, transitions, weights))
        if refined_certificate.worst_pair_margin <= max(certificate.worst_pair_margin, tolerance):
            law, certificate, gains_refined = refined_law, refined_certificate, True
            K = list(law.K)
            Y = [k @ w for k, w in zip(K, W)]
    success = certificate.passed
    message = certificate.summary() if success else f"{said} but the {certificate.summary()}"
    region = None
    if constraints.active and success:
        region, problem = check_region(pwa, law, P, transitions, constraints,
                                       level * (gamma if method.rstrip("*") == "SDP4" else 1.0))
        success = not problem
        message = (f"{message}; {region.summary()}" if success else
                   f"{said} and the {certificate.summary()}, but {problem}")
    return PLSynthesisResult(
        method=method, K=tuple(K), P=tuple(P), W=tuple(W), Y=tuple(Y), gamma=gamma,
        transitions=transitions, slabs=slabs, multipliers=multipliers, margin=margin,
        report=report, certificate=certificate, refined=refined, gains_refined=gains_refined,
        success=success, message=message, controller=law if success else None, region=region)
