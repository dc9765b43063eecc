"""PWA models by Taylor expansion of Drake systems, and the partition LPs
(pwaqr_drake.drake.taylor)."""

import numpy as np
import pytest
import scipy.linalg
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.primitives import Integrator

from pwaqr_drake import ModelError, ShapeError, box, cell_from_geq, whole_space
from pwaqr_drake.drake.systems import OperatingPoint
from pwaqr_drake.drake.taylor import check_partition, taylor_pwa
from pwaqr_drake.systems import cartpole, four_cell

MC, MP, L, G, DT = (cartpole.CART_MASS, cartpole.POLE_MASS, cartpole.POLE_LENGTH,
                    cartpole.GRAVITY, cartpole.TIME_STEP)


def paper_dynamics(x, u):
    """``xdot`` from the manipulator equation of Section V-A (Table I), independent of Drake."""
    theta, xdot, thetadot = x[1], x[2], x[3]
    H = np.array([[MC + MP, MP * L * np.cos(theta)], [MP * L * np.cos(theta), MP * L ** 2]])
    C = np.array([[0.0, -MP * L * thetadot * np.sin(theta)], [0.0, 0.0]])
    Gq = np.array([0.0, MP * G * L * np.sin(theta)])
    qddot = np.linalg.solve(H, np.array([u[0], 0.0]) - C @ np.array([xdot, thetadot]) - Gq)
    return np.concatenate([[xdot, thetadot], qddot])


def jacobians(x, u, h=1e-6):
    """Central differences of :func:`paper_dynamics`."""
    J_x = np.column_stack([(paper_dynamics(x + h * e, u) - paper_dynamics(x - h * e, u)) / (2 * h)
                           for e in np.eye(4)])
    J_u = ((paper_dynamics(x, u + h) - paper_dynamics(x, u - h)) / (2 * h))[:, None]
    return J_x, J_u


@pytest.fixture(scope="module")
def plant():
    return cartpole.make_plant()


def upright_pwa(plant, discretization="euler"):
    origin = cartpole.upright_operating_point()
    return taylor_pwa(plant, [origin], [whole_space(4)], origin, DT,
                      discretization=discretization, input_port=plant.get_actuation_input_port())


def test_upright_equals_paper_matrices(plant):
    pwa = upright_pwa(plant)
    assert pwa.num_modes == 1 and not np.any(pwa.c[0])
    # The paper prints 4 decimals: agreement to half a unit of the last digit
    # (0.04905 is printed 0.0491).
    assert np.max(np.abs(pwa.A[0] - cartpole.PAPER_A)) <= 0.5e-4 + 1e-12
    assert np.max(np.abs(pwa.B[0] - cartpole.PAPER_B)) <= 0.5e-4 + 1e-12
    # And exactly the forward-Euler discretization of the paper's manipulator equation.
    J_x, J_u = jacobians(cartpole.UPRIGHT_STATE, np.zeros(1))
    np.testing.assert_allclose(pwa.A[0], np.eye(4) + DT * J_x, atol=1e-9)
    np.testing.assert_allclose(pwa.B[0], DT * J_u, atol=1e-9)
    np.testing.assert_allclose(pwa.A[0][3, 1], DT * (MC + MP) * G / (MC * L), rtol=1e-12)
    # And Drake's own Linearize of the same plant.
    A, B = cartpole.linearize_upright(plant)
    np.testing.assert_allclose(pwa.A[0], A, atol=1e-14)
    np.testing.assert_allclose(pwa.B[0], B, atol=1e-14)


def test_off_upright_mode_has_the_affine_term_about_the_origin(plant):
    angle = 0.4
    point = OperatingPoint(cartpole.UPRIGHT_STATE + [0.0, angle, 0.0, 0.0], np.zeros(1))
    cell = cartpole.angle_cell(0.2, 0.6)
    pwa = taylor_pwa(plant, [cartpole.upright_operating_point(), point],
                     [cartpole.angle_cell(-0.2, 0.2), cell], cartpole.upright_operating_point(),
                     DT, domain=cartpole.angle_cell(-0.2, 0.6),
                     input_port=plant.get_actuation_input_port())
    J_x, J_u = jacobians(point.state, point.input)
    np.testing.assert_allclose(pwa.A[1], np.eye(4) + DT * J_x, atol=1e-8)
    np.testing.assert_allclose(pwa.B[1], DT * J_u, atol=1e-9)
    # Deviation form: x+ - x* = A dx + B du + c with c = dt (f_i - J_x (x_i - x*)).
    f_i = paper_dynamics(point.state, point.input)
    expected_c = DT * (f_i - J_x @ (point.state - cartpole.UPRIGHT_STATE))
    np.testing.assert_allclose(pwa.c[1], expected_c, atol=1e-9)
    assert abs(pwa.c[1][3]) > 0.01
    # At the expansion point the model reproduces one Euler step of the true dynamics.
    deviation = point.state - cartpole.UPRIGHT_STATE
    np.testing.assert_allclose(pwa.step(deviation, np.zeros(1)),
                               deviation + DT * f_i, atol=1e-9)


def test_zero_order_hold_is_the_exact_affine_discretization(plant):
    angle = -0.3
    point = OperatingPoint(cartpole.UPRIGHT_STATE + [0.0, angle, 0.0, 0.0], np.zeros(1))
    pwa = taylor_pwa(plant, [cartpole.upright_operating_point(), point],
                     [cartpole.angle_cell(-0.15, 0.15), cartpole.angle_cell(-0.45, -0.15)],
                     cartpole.upright_operating_point(), DT, discretization="zoh",
                     domain=cartpole.angle_cell(-0.45, 0.15),
                     input_port=plant.get_actuation_input_port())
    J_x, J_u = jacobians(point.state, point.input)
    g = paper_dynamics(point.state, point.input) - J_x @ (point.state - cartpole.UPRIGHT_STATE)
    augmented = np.zeros((6, 6))
    augmented[:4, :4], augmented[:4, 4:5], augmented[:4, 5] = J_x, J_u, g
    exact = scipy.linalg.expm(DT * augmented)
    np.testing.assert_allclose(pwa.A[1], exact[:4, :4], atol=1e-8)
    np.testing.assert_allclose(pwa.B[1], exact[:4, 4:5], atol=1e-9)
    np.testing.assert_allclose(pwa.c[1], exact[:4, 5], atol=1e-9)
    assert not np.any(pwa.c[0])


def test_check_partition_accepts_partitions():
    check_partition([cell_from_geq(e, np.zeros(2)) for e in four_cell.E])
    check_partition([box([-1, -1], [0, 1]), box([0, -1], [1, 1])], box([-1, -1], [1, 1]))
    # Cells may reach outside the domain; only the part inside matters.
    check_partition([cartpole.angle_cell(-5, 0.1), cartpole.angle_cell(0.1, 5)],
                    cartpole.angle_cell(-1, 1))


def test_check_partition_finds_overlap_and_gap():
    with pytest.raises(ModelError, match="cells 0 and 1 overlap") as info:
        check_partition([box([-1, -1], [0.2, 1]), box([0, -1], [1, 1])], box([-1, -1], [1, 1]))
    assert "x = [0.1" in str(info.value)  # a witness inside the overlap 0 < x < 0.2
    with pytest.raises(ModelError, match="do not cover the domain") as info:
        check_partition([box([-1, -1], [-0.2, 1]), box([0, -1], [1, 1])], box([-1, -1], [1, 1]))
    witness = float(str(info.value).split("x = [")[1].split()[0])
    assert -0.2 < witness < 0.0
    with pytest.raises(ModelError, match="do not cover"):  # three quadrants of R^2
        check_partition([cell_from_geq(e, np.zeros(2)) for e in four_cell.E[:3]])


def test_check_partition_bad_input():
    with pytest.raises(ShapeError, match="at least one"):
        check_partition([])
    with pytest.raises(ShapeError, match="cell 1 must be an HPolyhedron"):
        check_partition([box([0], [1]), "cell"])
    with pytest.raises(ShapeError, match="cell 1 has ambient dimension 2, expected 1"):
        check_partition([box([0], [1]), box([0, 0], [1, 1])])
    with pytest.raises(ShapeError, match="domain has ambient dimension 2"):
        check_partition([box([0], [1])], box([0, 0], [1, 1]))


def test_taylor_pwa_bad_input(plant):
    origin = cartpole.upright_operating_point()
    port = plant.get_actuation_input_port()
    whole = [whole_space(4)]
    with pytest.raises(ModelError, match="unknown discretization 'tustin'"):
        taylor_pwa(plant, [origin], whole, origin, DT, discretization="tustin", input_port=port)
    with pytest.raises(ModelError, match="time_step"):
        taylor_pwa(plant, [origin], whole, origin, -1.0, input_port=port)
    with pytest.raises(ShapeError, match="input ports; name the one"):
        taylor_pwa(plant, [origin], whole, origin, DT)
    with pytest.raises(ShapeError, match="2 operating points but 1 cells"):
        taylor_pwa(plant, [origin, origin], whole, origin, DT, input_port=port)
    with pytest.raises(ShapeError, match="operating point 0 has state size 2"):
        taylor_pwa(plant, [OperatingPoint(np.zeros(2), np.zeros(1))], whole, origin, DT,
                   input_port=port)
    with pytest.raises(ShapeError, match="origin must be an OperatingPoint"):
        taylor_pwa(plant, [origin], whole, (np.zeros(4), np.zeros(1)), DT, input_port=port)
    tilted = OperatingPoint(cartpole.UPRIGHT_STATE + [0, 0.5, 0, 0], np.zeros(1))
    with pytest.raises(ModelError, match="operating point 0 .* lies outside cell 0"):
        taylor_pwa(plant, [tilted], [cartpole.angle_cell(-0.1, 0.1)], origin, DT,
                   domain=cartpole.angle_cell(-0.1, 0.1), input_port=port)
    with pytest.raises(ModelError, match="mode 0: cell 0 contains the origin but c"):
        taylor_pwa(plant, [origin], whole, tilted, DT, input_port=port)
    with pytest.raises(ModelError, match="do not cover"):
        taylor_pwa(plant, [origin], [cartpole.angle_cell(-0.1, 0.1)], origin, DT,
                   domain=cartpole.angle_cell(-0.2, 0.2), input_port=port)
    discrete = MultibodyPlant(time_step=0.01)
    Parser(discrete).AddModelsFromUrl(cartpole.SDF_URL)
    discrete.Finalize()
    with pytest.raises(ModelError, match="must be continuous-time"):
        taylor_pwa(discrete, [origin], whole, origin, DT,
                   input_port=discrete.get_actuation_input_port())


def test_single_input_system_needs_no_port():
    # xdot = u: forward Euler gives x+ = x + dt u, whatever the operating point.
    point = OperatingPoint(np.array([2.0]), np.zeros(1))
    pwa = taylor_pwa(Integrator(1), [point], [whole_space(1)], point, 0.5)
    np.testing.assert_array_equal(pwa.A[0], [[1.0]])
    np.testing.assert_array_equal(pwa.B[0], [[0.5]])
