"""The cart-pole of Section V-A, linearized from Drake's bundled MultibodyPlant.

``drake/examples/multibody/cart_pole/cart_pole.sdf`` has exactly the parameters of Table I
(cart mass 10, pole point mass 1 at length 0.5, g = 9.81). The state is
``[x, theta, xdot, thetadot]`` with ``theta = pi`` upright; the input is the horizontal force
on the cart. Linearizing at the upright with Drake's ``Linearize`` and discretizing by forward
Euler at ``dt = 0.05`` gives the paper's printed ``A``, ``B`` (to their 4 digits).
"""

import numpy as np
from pydrake.common import FindResourceOrThrow
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.primitives import Linearize

from pwaqr_drake import PiecewiseAffineSystem

#: Table I of the paper.
CART_MASS = 10.0
POLE_MASS = 1.0
POLE_LENGTH = 0.5
GRAVITY = 9.81
TIME_STEP = 0.05

SDF_URL = "drake/examples/multibody/cart_pole/cart_pole.sdf"

#: The upright equilibrium (state, input).
UPRIGHT_STATE = np.array([0.0, np.pi, 0.0, 0.0])
UPRIGHT_INPUT = np.zeros(1)

#: The matrices printed in Section V-A (4 digits).
PAPER_A = np.array([[1, 0, 0.05, 0], [0, 1, 0, 0.05], [0, 0.0491, 1, 0], [0, 1.0791, 0, 1]])
PAPER_B = np.array([[0.0], [0.0], [0.005], [0.01]])
#: The SDP2 (= LQR) gain printed in Section V-A, for Q = I4, R = 1.
PAPER_K = np.array([[0.8027, -214.6740, 4.2763, -46.4030]])
Q = np.eye(4)
R = np.eye(1)


def make_plant():
    """Drake's continuous-time cart-pole ``MultibodyPlant`` (finalized), from the bundled SDF."""
    plant = MultibodyPlant(time_step=0.0)
    Parser(plant).AddModels(FindResourceOrThrow(SDF_URL))
    plant.Finalize()
    return plant


def linearize_upright(plant=None, time_step=TIME_STEP):
    """``(A, B)`` of ``x+ = A x + B u`` about the upright: ``Linearize`` then forward Euler.

    The coordinates are relative to :data:`UPRIGHT_STATE` and :data:`UPRIGHT_INPUT`.
    """
    plant = make_plant() if plant is None else plant
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, UPRIGHT_STATE)
    plant.get_actuation_input_port().FixValue(context, UPRIGHT_INPUT)
    linear = Linearize(plant, context,
                       input_port_index=plant.get_actuation_input_port().get_index(),
                       output_port_index=plant.get_state_output_port().get_index())
    n = linear.A().shape[0]
    return np.eye(n) + time_step * linear.A(), time_step * linear.B()


def make_system(time_step=TIME_STEP):
    """The linearized cart-pole as a one-mode :class:`~pwaqr_drake.PiecewiseAffineSystem`."""
    return PiecewiseAffineSystem.from_linear(*linearize_upright(time_step=time_step))
