"""An inverted pendulum that can lean on an elastic wall.

A point mass ``m`` on a massless rod of length ``l``, angle ``theta`` from the upright
(positive to the right), torque input ``u`` at the pivot. A wall stands at horizontal
distance ``d = l sin(theta_wall)`` to the right of the pivot; when the tip passes it, the
wall pushes back horizontally with ``k (l sin(theta) - d)``. The continuous dynamics are

    ``m l^2 theta'' = m g l sin(theta) + u - k l cos(theta) max(0, l sin(theta) - d)``.

The PWA model expands them by Taylor at the upright (mode 0, the free cell
``theta <= theta_wall``) and at the middle of the contact cell (mode 1,
``theta >= theta_wall``), both in deviations from the upright, and discretizes each affine
model exactly by a zero-order hold. Mode 1 has an affine term (the wall force does not
vanish at ``theta = 0`` of its Taylor model), so it needs SDP1*-SDP4*.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.symbolic import Variable, cos, max as symbolic_max, sin
from pydrake.systems.primitives import SymbolicVectorSystem

from pwaqr_drake.model.pwa import PiecewiseAffineSystem

from ._wall import two_cell_wall_pwa


@dataclass(frozen=True)
class PendulumWallParameters:
    """Physical parameters (SI units, angles in radians)."""

    mass: float = 1.0
    length: float = 1.0
    gravity: float = 9.81
    stiffness: float = 50.0
    wall_angle: float = 0.1
    time_step: float = 0.05
    angle_limit: float = 0.4
    rate_limit: float = 3.0


Q = np.eye(2)
R = np.eye(1)


def make_continuous_system(params: PendulumWallParameters = PendulumWallParameters()
                           ) -> SymbolicVectorSystem:
    """The continuous dynamics above as a Drake ``SymbolicVectorSystem``.

    Parameters
    ----------
    params : PendulumWallParameters, default PendulumWallParameters()
    """
    theta, omega, u = Variable("theta"), Variable("omega"), Variable("u")
    m, l, k = params.mass, params.length, params.stiffness
    penetration = symbolic_max(0.0, l * sin(theta) - l * np.sin(params.wall_angle))
    torque = m * params.gravity * l * sin(theta) + u - k * l * cos(theta) * penetration
    return SymbolicVectorSystem(state=[theta, omega], input=[u],
                                dynamics=[omega, torque / (m * l * l)])


def make_system(params: PendulumWallParameters = PendulumWallParameters()
                ) -> PiecewiseAffineSystem:
    """The 2-mode PWA model: mode 0 free (contains the origin), mode 1 on the wall.

    Parameters
    ----------
    params : PendulumWallParameters, default PendulumWallParameters()
    """
    return two_cell_wall_pwa(make_continuous_system(params), params.wall_angle,
                             params.angle_limit, params.rate_limit, params.time_step)
