"""Control laws: piecewise-affine state feedback ``u = K_i x + b_i`` (eqs. (2), (26)) and the
discrete-time LQR of one linear mode.

Vocabulary: a *law* is the mathematical map ``x -> u`` (:class:`PiecewiseAffineControlLaw`,
what a synthesis returns); a *controller* is the Drake System that evaluates a law in a
Diagram (:class:`pwaqr_drake.PiecewiseLinearController`, ``ClosedLoop.controller``).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator

from ..errors import ModelError, ShapeError
from ..records import CompactRepr
from ..validation import as_array
from .pwa import PiecewiseAffineSystem


class PiecewiseAffineControlLaw:
    """The control law ``u = K_i x + b_i`` for ``x`` in cell ``i`` of ``pwa``.

    With every ``b_i = 0`` this is the PL controller (2) of the paper; otherwise the PWA
    controller (26). Calling the object evaluates it; the cell is found with
    :meth:`PiecewiseAffineSystem.mode_of` (lowest index on shared boundaries).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    K : sequence of (m, n) arrays, one per mode
    b : sequence of (m,) arrays, optional
    """

    def __init__(self, pwa: PiecewiseAffineSystem, K, b=None) -> None:
        n, m, s = pwa.num_states, pwa.num_inputs, pwa.num_modes
        K = [np.asarray(k, dtype=float) for k in K]
        if len(K) != s:
            raise ShapeError(f"K lists {len(K)} gains but the system has {s} modes")
        for i, k in enumerate(K):
            if k.shape != (m, n):
                raise ShapeError(f"mode {i}: K must have shape {(m, n)}; got {k.shape}")
        b = [np.zeros(m)] * s if b is None else [np.asarray(v, dtype=float) for v in b]
        if len(b) != s:
            raise ShapeError(f"b lists {len(b)} offsets but the system has {s} modes")
        for i, v in enumerate(b):
            if v.shape != (m,):
                raise ShapeError(f"mode {i}: b must have shape {(m,)}; got {v.shape}")
        self.pwa = pwa
        self.K = tuple(K)
        self.b = tuple(b)
        self._affine = any(np.any(v) for v in self.b)

    def mode_of(self, x) -> int:
        """The cell whose gain applies at ``x``.

        Parameters
        ----------
        x : array_like, shape (n,)
        """
        return self.pwa.mode_of(x)

    def __call__(self, x) -> np.ndarray:
        """``u = K_i x + b_i`` with ``i = mode_of(x)``.

        Parameters
        ----------
        x : array_like, shape (n,)
        """
        x = np.asarray(x, dtype=float)
        i = self.pwa.mode_of(x)
        return self.K[i] @ x + self.b[i] if self._affine else self.K[i] @ x

    def __repr__(self) -> str:
        return (f"PiecewiseAffineControlLaw(num_modes={len(self.K)}, "
                f"num_states={self.pwa.num_states}, num_inputs={self.pwa.num_inputs}, "
                f"affine={self._affine})")


@dataclass(frozen=True, eq=False, repr=False)
class LinearQuadraticRegulator(CompactRepr):
    """The infinite-horizon discrete-time LQR of ``x+ = A x + B u`` with cost (12).

    Attributes
    ----------
    K : ndarray, shape (m, n)
        The gain in the paper's sign, ``u = K x``: ``K = -(R + B'P B)^{-1} B'P A``.
    P : ndarray, shape (n, n)
        The stabilizing solution of the discrete algebraic Riccati equation; ``x0' P x0`` is
        the optimal cost from ``x0``.
    """

    K: np.ndarray
    P: np.ndarray


def lqr(A, B, Q, R) -> LinearQuadraticRegulator:
    """The discrete-time LQR gain and Riccati solution, by Drake's
    ``DiscreteTimeLinearQuadraticRegulator``, in the paper's sign ``u = K x``.

    This is the reference the paper's Conjecture 1 compares SDP2 (23) against on a linear
    system.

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
    LinearQuadraticRegulator

    Raises
    ------
    ShapeError
        The matrices do not fit together.
    ModelError
        Non-finite data, or the Riccati equation has no stabilizing solution (``(A, B)`` not
        stabilizable, or ``(Q, A)`` with an unobservable mode on the unit circle).
    """
    A, B, Q, R = (as_array(M, None, f"lqr: {name}") for name, M in zip("ABQR", (A, B, Q, R)))
    if A.ndim != 2 or A.shape[0] != A.shape[1] or B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise ShapeError(f"lqr: A must be (n, n) and B (n, m); got A {A.shape} and B {B.shape}")
    n, m = B.shape
    if Q.shape != (n, n) or R.shape != (m, m):
        raise ShapeError(f"lqr: Q must be {(n, n)} and R {(m, m)}; got Q {Q.shape} and R {R.shape}")
    try:
        K, P = DiscreteTimeLinearQuadraticRegulator(A, B, Q, R)
    # pydrake 1.51 reports a failed stabilizability or detectability precondition of the
    # Riccati solver as SystemExit (its documentation says RuntimeError).
    except (RuntimeError, SystemExit) as error:
        raise ModelError(f"lqr: the discrete Riccati equation has no stabilizing solution "
                         f"({error})") from None
    return LinearQuadraticRegulator(K=-np.asarray(K), P=np.asarray(P))
