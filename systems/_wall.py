"""The two-cell PWA model shared by the one-degree-of-freedom wall systems."""

import numpy as np
from pydrake.systems.framework import System

from pwaqr_drake.drake.systems import OperatingPoint
from pwaqr_drake.drake.taylor import Discretization, taylor_pwa
from pwaqr_drake.model.polyhedra import box
from pwaqr_drake.model.pwa import PiecewiseAffineSystem


def two_cell_wall_pwa(continuous: System, wall: float, position_limit: float, rate_limit: float,
                      time_step: float) -> PiecewiseAffineSystem:
    """PWA model of ``[position, rate]`` dynamics with a wall at ``position = wall``.

    Mode 0 is the free cell ``position <= wall`` (it contains the origin, an equilibrium),
    mode 1 the contact cell ``position >= wall``; the domain is the box
    ``|position| <= position_limit``, ``|rate| <= rate_limit``. Each mode is the Taylor
    expansion of ``continuous`` (at the origin, and at the middle of the contact cell),
    discretized exactly by a zero-order hold: both modes are affine in their cells.
    """
    origin = OperatingPoint(np.zeros(2), np.zeros(1))
    free = box([-position_limit, -rate_limit], [wall, rate_limit])
    contact = box([wall, -rate_limit], [position_limit, rate_limit])
    points = [origin, OperatingPoint(np.array([0.5 * (wall + position_limit), 0.0]), np.zeros(1))]
    return taylor_pwa(continuous, points, [free, contact], origin, time_step,
                      discretization=Discretization.ZOH,
                      domain=box([-position_limit, -rate_limit], [position_limit, rate_limit]))
