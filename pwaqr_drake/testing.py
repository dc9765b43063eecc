"""Reference problems for tests and benchmarks: random linear systems and their DARE solutions.

Conjecture 1 of the paper says that SDP2 (23) applied to a linear system returns the
stabilizing solution of the discrete algebraic Riccati equation. The test suite checks it on
a fixed seeded sample and ``benchmarks/conjecture1.py`` measures it over ``n``; both draw
their systems from :func:`random_stabilizable_system` so that they test the same
distribution.
"""

import numpy as np

from .control import lqr
from .errors import ModelError

#: Draws allowed before :func:`random_stabilizable_system` gives up (a rejection is rare:
#: none among the 50 systems of the test suite).
MAX_ATTEMPTS = 100


def dare_gain(A, B, Q, R):
    """The DARE gain and solution in the paper's sign convention ``u = K x``: the pair
    ``(K, P)`` of :func:`pwaqr_drake.control.lqr` (Drake's
    ``DiscreteTimeLinearQuadraticRegulator``).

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
