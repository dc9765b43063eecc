"""Reference problems for tests and benchmarks: random linear systems and their DARE solutions.

Conjecture 1 of the paper says that SDP2 (23) applied to a linear system returns the
stabilizing solution of the discrete algebraic Riccati equation. The test suite checks it on
a fixed seeded sample and ``benchmarks/conjecture1.py`` measures it over ``n``; both draw
their systems from :func:`random_stabilizable_system` so that they test the same
distribution.
"""

import numpy as np
from pydrake.math import DiscreteAlgebraicRiccatiEquation

#: Draws allowed before :func:`random_stabilizable_system` gives up (a rejection is rare:
#: none among the 50 systems of the test suite).
MAX_ATTEMPTS = 100


def dare_gain(A, B, Q, R):
    """The DARE gain and solution in the paper's sign convention ``u = K x``.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    Q : (n, n) array_like
        Symmetric positive semidefinite.
    R : (m, m) array_like
        Symmetric positive definite.

    Returns
    -------
    K : ndarray, shape (m, n)
        ``-(R + B' P B)^{-1} B' P A``.
    P : ndarray, shape (n, n)
        The stabilizing solution of the DARE.

    Raises
    ------
    SystemExit
        ``(A, B)`` is not stabilizable or ``(A, Q^{1/2})`` not detectable (pydrake 1.51
        raises SystemExit here, although its documentation says RuntimeError).
    """
    P = DiscreteAlgebraicRiccatiEquation(A, B, Q, R)
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), P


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
        # pydrake 1.51 raises SystemExit, not the documented RuntimeError, when the DARE's
        # stabilizability or detectability precondition fails.
        try:
            dare_gain(A, B, Q, R)
        except (RuntimeError, SystemExit):
            continue
        return A, B, Q, R
    raise RuntimeError(f"no stabilizable system with n={n}, m={m} in {MAX_ATTEMPTS} draws")
