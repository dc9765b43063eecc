"""Piecewise-affine state feedback ``u = K_i x + b_i`` on the cells of a PWA system (eq. (2), (26))."""

import numpy as np

from .errors import ShapeError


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

    def __init__(self, pwa, K, b=None):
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

    def mode_of(self, x):
        """The cell whose gain applies at ``x``."""
        return self.pwa.mode_of(x)

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        i = self.pwa.mode_of(x)
        return self.K[i] @ x + self.b[i]
