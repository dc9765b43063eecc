"""The baseline the paper's controllers are compared with: the LQR that ignores contact."""

import numpy as np
from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator

from pwaqr_drake.control import PiecewiseAffineControlLaw
from pwaqr_drake.pwa import PiecewiseAffineSystem


def free_mode_lqr(pwa: PiecewiseAffineSystem, Q: np.ndarray, R: np.ndarray,
                  mode: int = 0) -> PiecewiseAffineControlLaw:
    """The LQR gain of one mode (by default the free mode 0) applied in every cell.

    The gain is Drake's ``DiscreteTimeLinearQuadraticRegulator`` of ``(A_mode, B_mode, Q,
    R)``, in the paper's sign convention ``u = K x`` (Drake's is ``u = -K x``). It is the
    controller that knows only the free dynamics: the no-contact baseline of Sections V-A
    and V-C.
    """
    K, _ = DiscreteTimeLinearQuadraticRegulator(pwa.A[mode], pwa.B[mode], Q, R)
    return PiecewiseAffineControlLaw(pwa, [-K] * pwa.num_modes)
