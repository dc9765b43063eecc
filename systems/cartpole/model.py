"""PWA models of the cart-pole of Section V-A, linearized from Drake's ``MultibodyPlant``.

``cart_pole.sdf`` has exactly the parameters of Table I (cart mass 10, pole point mass 1 at
length 0.5, g = 9.81). Linearizing at the upright with Drake's ``Linearize`` and
discretizing by forward Euler at ``dt = 0.05`` gives the paper's printed ``A``, ``B`` (to
their 4 digits); :func:`make_taylor_system` expands the plant at several pole angles.
"""

import numpy as np
from pydrake.geometry.optimization import HPolyhedron
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.primitives import Linearize

from pwaqr_drake.drake.systems import OperatingPoint
from pwaqr_drake.drake.taylor import Discretization, taylor_pwa
from pwaqr_drake.errors import ModelError
from pwaqr_drake.model.pwa import PiecewiseAffineSystem
from pwaqr_drake.validation import integer, real

from .plant import (TIME_STEP, UPRIGHT_INPUT, UPRIGHT_STATE, make_plant,
                    upright_operating_point)

#: Table I of the paper.
CART_MASS = 10.0
POLE_MASS = 1.0
POLE_LENGTH = 0.5
GRAVITY = 9.81

#: The matrices printed in Section V-A (4 digits).
PAPER_A = np.array([[1, 0, 0.05, 0], [0, 1, 0, 0.05], [0, 0.0491, 1, 0], [0, 1.0791, 0, 1]])
PAPER_B = np.array([[0.0], [0.0], [0.005], [0.01]])
#: The SDP2 (= LQR) gain printed in Section V-A, for Q = I4, R = 1.
PAPER_K = np.array([[0.8027, -214.6740, 4.2763, -46.4030]])
#: The cost (12) of Section V-A.
Q = np.eye(4)
R = np.eye(1)

#: Multi-mode PWA (:func:`make_taylor_system`): Taylor expansion at pole angles
#: ``k * TAYLOR_SPACING`` from the upright, ``|k| <= TAYLOR_MODES_PER_SIDE``.
TAYLOR_SPACING = 0.3
TAYLOR_MODES_PER_SIDE = 3


def linearize_upright(plant: MultibodyPlant | None = None, time_step: float = TIME_STEP
                      ) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of ``x+ = A x + B u`` about the upright: ``Linearize`` then forward Euler.

    The coordinates are relative to :data:`~.plant.UPRIGHT_STATE` and
    :data:`~.plant.UPRIGHT_INPUT`.

    Parameters
    ----------
    plant : MultibodyPlant, optional
    time_step : float, default TIME_STEP

    Raises
    ------
    OptionError
        ``time_step`` is not a positive finite number.
    """
    time_step = real(time_step, "time_step", lower=0.0, strict=True)
    plant = make_plant() if plant is None else plant
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, UPRIGHT_STATE)
    plant.get_actuation_input_port().FixValue(context, UPRIGHT_INPUT)
    linear = Linearize(plant, context,
                       input_port_index=plant.get_actuation_input_port().get_index(),
                       output_port_index=plant.get_state_output_port().get_index())
    n = linear.A().shape[0]
    return np.eye(n) + time_step * linear.A(), time_step * linear.B()


def make_system(time_step: float = TIME_STEP) -> PiecewiseAffineSystem:
    """The linearized cart-pole as a one-mode :class:`~pwaqr_drake.PiecewiseAffineSystem`.

    Parameters
    ----------
    time_step : float, default TIME_STEP
    """
    return PiecewiseAffineSystem.from_linear(*linearize_upright(time_step=time_step))


def angle_cell(lower: float, upper: float) -> HPolyhedron:
    """The cell ``{lower <= theta - pi <= upper}`` (other coordinates free) as an HPolyhedron.

    Parameters
    ----------
    lower, upper : float

    Raises
    ------
    OptionError
        A bound is not a finite number.
    ModelError
        ``lower > upper``.
    """
    lower, upper = real(lower, "lower"), real(upper, "upper")
    if lower > upper:
        raise ModelError(f"angle_cell: lower {lower} > upper {upper}: the cell is empty")
    row = np.array([[0.0, 1.0, 0.0, 0.0]])
    return HPolyhedron(np.vstack([row, -row]), np.array([upper, -lower]))


def make_taylor_system(spacing: float = TAYLOR_SPACING,
                       modes_per_side: int = TAYLOR_MODES_PER_SIDE,
                       time_step: float = TIME_STEP,
                       discretization: Discretization | str = Discretization.EULER
                       ) -> PiecewiseAffineSystem:
    """A multi-mode PWA of the cart-pole: Taylor expansions of Drake's plant at several angles.

    Mode ``k`` (``-modes_per_side <= k <= modes_per_side``, listed in increasing ``k``) is the
    expansion at rest with the pole at ``k * spacing`` from the upright and zero force, on the
    cell ``|theta - pi - k * spacing| <= spacing / 2``; the domain is the union of the cells.
    Off the upright the modes have affine terms ``c_k != 0``. Coordinates are deviations from
    :func:`~.plant.upright_operating_point`.

    Parameters
    ----------
    spacing : float, default TAYLOR_SPACING
    modes_per_side : int, default TAYLOR_MODES_PER_SIDE
    time_step : float, default TIME_STEP
    discretization : Discretization or str, default Discretization.EULER

    Raises
    ------
    OptionError
        ``spacing`` or ``time_step`` not a positive finite number, ``modes_per_side`` not an
        integer >= 0.
    """
    spacing = real(spacing, "spacing", lower=0.0, strict=True)
    modes_per_side = integer(modes_per_side, "modes_per_side", minimum=0)
    time_step = real(time_step, "time_step", lower=0.0, strict=True)
    plant = make_plant()
    centers = spacing * np.arange(-modes_per_side, modes_per_side + 1)
    points = [OperatingPoint(UPRIGHT_STATE + np.array([0.0, angle, 0.0, 0.0]), UPRIGHT_INPUT)
              for angle in centers]
    cells = [angle_cell(angle - spacing / 2, angle + spacing / 2) for angle in centers]
    half_width = (modes_per_side + 0.5) * spacing
    return taylor_pwa(plant, points, cells, upright_operating_point(), time_step,
                      discretization=discretization, domain=angle_cell(-half_width, half_width),
                      input_port=plant.get_actuation_input_port())
