"""A point mass on a line that can hit a spring wall: the smallest contact system.

State ``x = [p, v]`` (position, velocity), input ``u`` (force). Free flight ``p'' = u / m``;
when ``p >= wall`` the wall pushes back, ``p'' = (u - k (p - wall)) / m``. The continuous
dynamics (a Drake ``SymbolicVectorSystem`` with ``max``) are expanded by Taylor in each cell
and discretized by a zero-order hold, which is exact here: both modes are affine. The wall
mode has the affine term ``k wall / m`` (times the hold), so it needs the cell-bounded
methods (SDP1*-SDP4*); its cell ``wall <= p <= position limit`` gives the slab
``1 <= p <= 3`` with the default parameters (``docs/math.md``, the note on (20)).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.symbolic import Variable, max as symbolic_max
from pydrake.systems.primitives import SymbolicVectorSystem

from pwaqr_drake.model.pwa import PiecewiseAffineSystem

from ._wall import two_cell_wall_pwa


@dataclass(frozen=True)
class SpringWallParameters:
    """Physical parameters (SI units)."""

    mass: float = 1.0
    stiffness: float = 10.0
    wall: float = 1.0
    time_step: float = 0.1
    position_limit: float = 3.0
    velocity_limit: float = 6.0


Q = np.eye(2)
R = np.eye(1)


def make_continuous_system(params: SpringWallParameters = SpringWallParameters()
                           ) -> SymbolicVectorSystem:
    """The continuous hybrid dynamics as a Drake ``SymbolicVectorSystem``.

    Parameters
    ----------
    params : SpringWallParameters, default SpringWallParameters()
    """
    p, v, u = Variable("p"), Variable("v"), Variable("u")
    force = u - params.stiffness * symbolic_max(0.0, p - params.wall)
    return SymbolicVectorSystem(state=[p, v], input=[u], dynamics=[v, force / params.mass])


def make_system(params: SpringWallParameters = SpringWallParameters()
                ) -> PiecewiseAffineSystem:
    """The 2-mode PWA model: mode 0 free (contains the origin), mode 1 against the wall.

    Parameters
    ----------
    params : SpringWallParameters, default SpringWallParameters()
    """
    return two_cell_wall_pwa(make_continuous_system(params), params.wall, params.position_limit,
                             params.velocity_limit, params.time_step)
