"""The 4-cell PWA system of Section V-B (from Mignone, Ferrari-Trecate and Morari, CDC 2000).

``x+ = A_i x + [1, 0]' u`` with the cells the four closed quadrants of the plane, in the
order of the paper (``E_1 = I``: first quadrant; ``E_2 = diag(1, -1)``: fourth;
``E_3 = -I``: third; ``E_4 = diag(-1, 1)``: second). Costs ``Q = I_2``, ``R = 10``.
"""

import numpy as np

from pwaqr_drake.model.polyhedra import cell_from_geq
from pwaqr_drake.model.pwa import PiecewiseAffineSystem

A = (
    np.array([[-0.04, -0.461], [-0.139, 0.341]]),
    np.array([[0.936, 0.323], [0.788, -0.049]]),
    np.array([[-0.857, 0.815], [0.491, 0.62]]),
    np.array([[-0.022, 0.644], [0.758, 0.271]]),
)
B = np.array([[1.0], [0.0]])
E = (np.diag([1.0, 1.0]), np.diag([1.0, -1.0]), np.diag([-1.0, -1.0]), np.diag([-1.0, 1.0]))
Q = np.eye(2)
R = 10.0 * np.eye(1)

#: Trajectory costs from x0 = [-4, -5] and the bound gamma printed in Section V-B.
PAPER_COSTS = {"SDP1": 145.3563, "SDP2": 143.5464, "SDP3": 144.4355, "SDP4": 145.3563}
PAPER_GAMMA = 151.7155
PAPER_X0 = np.array([-4.0, -5.0])


def make_system() -> PiecewiseAffineSystem:
    """The 4-cell system as a :class:`~pwaqr_drake.PiecewiseAffineSystem`."""
    return PiecewiseAffineSystem(A, [B] * 4, cells=[cell_from_geq(e, np.zeros(2)) for e in E])
