"""Reference problems for tests and benchmarks: random linear systems and their DARE solutions.

Conjecture 1 of the paper says that SDP2 (23) applied to a linear system returns the
stabilizing solution of the discrete algebraic Riccati equation. The test suite checks it on
a fixed seeded sample and ``benchmarks/conjecture1.py`` measures it over ``n``; both draw
their systems from :func:`random_stabilizable_system` so that they test the same
distribution.
"""

import numpy as np

from .errors import ModelError
from .model.control import lqr

#: Draws allowed before :func:`random_stabilizable_system` gives up (a rejection is rare:
#: none among the 50 systems of the test suite).
MAX_ATTEMPTS = 100


def dare_gain(A, B, Q, R):
    """The DARE gain and solution in the paper's sign convention ``u = K x``: the pair
    ``(K, P)`` of :func:`pwaqr_drake.model.control.lqr` (Drake's
    ``DiscreteTimeLinearQuadraticRegulator``).

    Parameters
    ----------
    A, B : array_like
    Q, R : array_like or sequence of array_like

    Raises
    ------
    ModelError
        ``(A, B)`` is not stabilizable or the DARE has no stabilizing solution.
    """
    result = lqr(A, B, Q, R)
    return result.K, result.P


def random_stabilizable_system(rng, n, m, diagonal_q=False):
    """A random ``(A, B, Q, R)`` whose DARE has a stabilizing solution.

    ``A`` has i.i.d. normal entries scaled by ``U(0.5, 1.5) / sqrt(n)``, so its spectral
    radius lies around 0.5-1.5 and about half the systems are open-loop unstable; ``B`` is
    standard normal; ``R = G G' + 0.1 I`` with ``G`` standard normal. Draws whose DARE has no
    stabilizing solution (not stabilizable, or an unobservable mode of ``(Q, A)`` on the unit
    circle) are rejected and redrawn with the same ``n`` and ``m``.

    Parameters
    ----------
    rng : numpy.random.Generator
    n, m : int
        State and input dimensions.
    diagonal_q : bool
        If True, ``Q`` is diagonal with entries ``U(0.1, 3)`` of which about 30% are exactly
        zero (rank deficient yet exactly PSD, as Drake's DARE requires); otherwise
        ``Q = C' C + 1e-3 I`` with ``C`` standard normal (full rank).

    Returns
    -------
    A, B, Q, R : ndarray

    Raises
    ------
    RuntimeError
        :data:`MAX_ATTEMPTS` draws in a row had no stabilizing DARE solution.
    """
    for _ in range(MAX_ATTEMPTS):
        A = rng.normal(size=(n, n)) * rng.uniform(0.5, 1.5) / np.sqrt(n)
        B = rng.normal(size=(n, m))
        if diagonal_q:
            Q = np.diag(rng.uniform(0.1, 3.0, n) * (rng.uniform(size=n) < 0.7))
        else:
            C = rng.normal(size=(n, n))
            Q = C.T @ C + 1e-3 * np.eye(n)
        G = rng.normal(size=(m, m))
        R = G @ G.T + 0.1 * np.eye(m)
        try:
            lqr(A, B, Q, R)
        except ModelError:
            continue
        return A, B, Q, R
    raise RuntimeError(f"no stabilizable system with n={n}, m={m} in {MAX_ATTEMPTS} draws")


def certifiable_family(num_modes, num_states, num_inputs, seed=0, spread=0.3, bounded=False):
    """A well-conditioned PWA family with a common quadratic certificate by construction.

    ``A_0 = I + 0.1 G_0 / sqrt(n)``, ``B`` standard normal (``n x m``), ``K_0, P_0`` the DARE
    gain and solution of ``(A_0, B, I, I)``, so that ``rho = ||A_0 + B K_0||`` in the
    ``P_0``-norm is below 1. Each mode is ``A_i = A_0 + D_i`` with ``D_i`` a normal matrix
    scaled to ``P_0``-norm ``spread (1 - rho)``: ``x' P_0 x`` then decreases under
    ``u = K_0 x`` in every mode, so SDP2 on any transition set is feasible, and ``P_0``
    (hence the certificate) has a moderate condition number. The cells are ``s`` slabs along
    ``x_1`` (breakpoints evenly spaced in ``[-1, 1]``), every mode linear (``c_i = 0``).
    The cells tile the box ``|x_k| <= 1000``; with ``bounded`` that box is the domain, else
    the domain is the whole space and the cells leave its outside uncovered (the cover check
    of 64 cells of 12 states then needs more LPs than
    :data:`pwaqr_drake.model.cover.MAX_COVER_LPS`).

    Parameters
    ----------
    num_modes
    num_states : int
    num_inputs
    seed : int, default 0
    spread : float, default 0.3
    bounded : bool, default False
        Whether the domain is the box ``|x_k| <= 1000`` (else the whole space).

    Returns
    -------
    PiecewiseAffineSystem
    """
    from .model.polyhedra import box
    from .model.pwa import PiecewiseAffineSystem

    n, m = num_states, num_inputs
    rng = np.random.default_rng([seed, num_modes, n, m])
    A0 = np.eye(n) + 0.1 * rng.standard_normal((n, n)) / np.sqrt(n)
    B = rng.standard_normal((n, m))
    K0, P0 = dare_gain(A0, B, np.eye(n), np.eye(m))
    root = np.linalg.cholesky(P0).T                 # P0 = root' root
    root_inv = np.linalg.inv(root)

    def p_norm(M):
        return np.linalg.norm(root @ M @ root_inv, 2)

    rho = p_norm(A0 + B @ K0)
    A = []
    for _ in range(num_modes):
        D = rng.standard_normal((n, n))
        A.append(A0 + D * (spread * (1.0 - rho) / p_norm(D)))
    edges = np.linspace(-1.0, 1.0, num_modes + 1)
    big = 1e3  # the other coordinates are unbounded in every cell
    cells = []
    for i in range(num_modes):
        lower, upper = np.full(n, -big), np.full(n, big)
        lower[0] = -big if i == 0 else edges[i]
        upper[0] = big if i == num_modes - 1 else edges[i + 1]
        cells.append(box(lower, upper))
    domain = box(np.full(n, -big), np.full(n, big)) if bounded else None
    return PiecewiseAffineSystem(A, [B] * num_modes, cells=cells, domain=domain)


def change_coordinates(pwa, S, Q, R, slabs=None):
    """The system, costs (and slabs) in the coordinates ``z`` with ``x = S z``.

    ``z+ = S^{-1} A_i S z + S^{-1} B_i u + S^{-1} c_i`` on the cells ``H_i S z <= h_i``, with
    ``Q_i -> S' Q_i S`` and each slab ``|F x + f| <= 1`` as ``|F S z + f| <= 1``. A dense ``S``
    hides any sparsity structure of the model (e.g. the decoupled groups of
    :func:`pwaqr_drake.synthesis.pl.decoupled_groups`) while every LMI of the paper keeps an
    equivalent one (``W -> S^{-1} W S^{-T}``, ``Y -> Y S^{-T}``, ``K -> K S``); the SDP1/SDP4
    bounds from corresponding states are the same, SDP2's trace objective is not invariant.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    S
    Q, R : array_like or sequence of array_like
    slabs : dict, optional

    Returns
    -------
    pwa, Q, R
        And the slabs ``{mode: [(F S, f), ...]}`` as a fourth item when ``slabs`` is given.
    """
    from pydrake.geometry.optimization import HPolyhedron

    from .model.pwa import PiecewiseAffineSystem

    S = np.asarray(S, dtype=float)
    S_inv = np.linalg.inv(S)
    Qs, Rs = pwa.per_mode_costs(Q, R)
    system = PiecewiseAffineSystem(
        [S_inv @ A @ S for A in pwa.A], [S_inv @ B for B in pwa.B],
        c=[S_inv @ c for c in pwa.c],
        cells=[HPolyhedron(cell.A() @ S, cell.b()) for cell in pwa.cells],
        domain=HPolyhedron(pwa.domain.A() @ S, pwa.domain.b()))
    costs = tuple(S.T @ q @ S for q in Qs)
    if slabs is None:
        return system, costs, Rs
    moved = {mode: [(slab.F @ S, slab.f) for slab in found] for mode, found in slabs.items()}
    return system, costs, Rs, moved


def hiding_transform(num_states, seed=0):
    """A seeded dense, well-conditioned ``S`` (a random rotation times a diagonal scaling in
    ``[0.5, 2]``) for :func:`change_coordinates`.

    Parameters
    ----------
    num_states : int
    seed : int, default 0
    """
    rng = np.random.default_rng([seed, num_states])
    rotation = np.linalg.qr(rng.standard_normal((num_states, num_states)))[0]
    return rotation @ np.diag(rng.uniform(0.5, 2.0, num_states))
