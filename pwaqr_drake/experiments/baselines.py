"""The baseline the paper's controllers are compared with: the LQR that ignores contact."""

import numpy as np
from ..model.control import PiecewiseAffineControlLaw, lqr
from ..model.pwa import PiecewiseAffineSystem


def free_mode_lqr(pwa: PiecewiseAffineSystem, Q: np.ndarray, R: np.ndarray,
                  mode: int = 0) -> PiecewiseAffineControlLaw:
    """The LQR gain of one mode (by default the free mode 0) applied in every cell.

    The gain is :func:`pwaqr_drake.model.control.lqr` (Drake's LQR) of ``(A_mode, B_mode, Q, R)``,
    in the paper's sign convention ``u = K x``. It is the
    controller that knows only the free dynamics: the no-contact baseline of Sections V-A
    and V-C.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : ndarray
    mode : int, default 0
    """
    K = lqr(pwa.A[mode], pwa.B[mode], Q, R).K
    return PiecewiseAffineControlLaw(pwa, [K] * pwa.num_modes)
