"""The numeric LMI builder and the P-space certificate, against direct computation."""

import numpy as np
import pytest
from conftest import dare_gain
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from pwaqr_drake import (CertificateOptions, OptionError, PiecewiseAffineControlLaw,
                         PiecewiseAffineSystem, ShapeError, certify)
from pwaqr_drake.analysis.certificate import decrease_matrix
from pwaqr_drake.sdp.lmi import AffineBlockMatrix, MatrixVariable, dual_matrix
from pwaqr_drake.systems import cartpole, four_cell


def test_block_matrix_evaluates_to_the_matrix_it_describes():
    rng = np.random.default_rng(1)
    prog = MathematicalProgram()
    W = MatrixVariable(prog, 3, 3, symmetric=True)
    Y = MatrixVariable(prog, 2, 3)
    g = MatrixVariable(prog, 1, 1)
    L, M = rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    block = AffineBlockMatrix([3, 3, 2])
    block.add(0, 0, W)
    block.add(1, 0, W, left=L)
    block.add(1, 0, Y, left=M)
    block.add_scaled(2, 2, g, np.eye(2))
    block.add_constant(1, 1, np.eye(3))
    w = rng.normal(size=(3, 3)); w = w + w.T
    y, gamma = rng.normal(size=(2, 3)), 0.7

    class Values:
        def GetSolution(self, variables):
            lookup = {v.get_id(): value for v, value in zip(
                np.concatenate([W.variables, Y.variables, g.variables]),
                np.concatenate([w[np.triu_indices(3)], y.ravel(), [gamma]]))}
            return np.array([lookup[v.get_id()] for v in variables])

    values = Values()
    np.testing.assert_allclose(W.value(values), w, atol=1e-15)
    np.testing.assert_allclose(Y.value(values), y, atol=1e-15)
    expected = np.zeros((8, 8))
    expected[:3, :3] = w
    expected[3:6, :3] = L @ w + M @ y
    expected[:3, 3:6] = expected[3:6, :3].T
    expected[3:6, 3:6] = np.eye(3)
    expected[6:, 6:] = gamma * np.eye(2)
    np.testing.assert_allclose(block.evaluate(values), expected, atol=1e-14)


def test_dual_matrix_annihilates_the_lmi_at_the_optimum():
    # max t s.t. [[1, t], [t, 1]] >= 0 has optimum t = 1 and dual proportional to [1 -1; -1 1].
    prog = MathematicalProgram()
    t = MatrixVariable(prog, 1, 1)
    block = AffineBlockMatrix([1, 1])
    block.add_constant(0, 0, np.ones((1, 1)))
    block.add_constant(1, 1, np.ones((1, 1)))
    block.add(1, 0, t)
    binding = block.bind(prog)
    prog.AddLinearCost(-t.coefficients(np.ones((1, 1))), 0.0, t.variables)
    result = ClarabelSolver().Solve(prog)
    assert t.value(result)[0, 0] == pytest.approx(1.0, abs=1e-7)
    Z = dual_matrix(result, binding, 2)
    assert np.linalg.norm(block.evaluate(result) @ Z) < 1e-6 * np.linalg.norm(Z)
    assert Z[0, 1] == pytest.approx(-Z[0, 0], rel=1e-5) and Z[0, 0] > 0


def test_decrease_matrix_is_the_quadratic_form_of_dv_plus_cost():
    rng = np.random.default_rng(3)
    n, m = 3, 2
    A, B, c = rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=n)
    K, b = rng.normal(size=(m, n)), rng.normal(size=m)
    P_i, P_j, Q, R = (G @ G.T for G in rng.normal(size=(4, n, n)))
    R = R[:m, :m]
    M, scale = decrease_matrix(A, B, c, K, b, P_i, P_j, Q, R)
    x = rng.normal(size=n)
    u = K @ x + b
    successor = A @ x + B @ u + c
    direct = successor @ P_j @ successor - x @ P_i @ x + x @ Q @ x + u @ R @ u
    z = np.append(x, 1.0)
    assert z @ M @ z == pytest.approx(direct, rel=1e-12)
    assert scale > 0


def test_the_dare_passes_and_a_perturbed_gain_fails():
    pwa = cartpole.make_system()
    K, P = dare_gain(pwa.A[0], pwa.B[0], cartpole.Q, cartpole.R)
    Q, R = pwa.per_mode_costs(cartpole.Q, cartpole.R)
    good = certify(pwa, Q, R, PiecewiseAffineControlLaw(pwa, [K]), [P], ((0, 0),))
    assert good.passed and abs(good.worst_pair_margin) < 1e-9
    assert good.cells[0].count == 200
    bad = certify(pwa, Q, R, PiecewiseAffineControlLaw(pwa, [K * 1.01]), [P], ((0, 0),))
    assert not bad.passed
    assert bad.worst_pair_margin > 1e-6 and bad.worst_sample > 0
    assert "pair (0, 0)" in bad.summary()


def test_an_indefinite_p_fails():
    pwa = PiecewiseAffineSystem.from_linear(0.5 * np.eye(2), np.ones((2, 1)))
    Q, R = pwa.per_mode_costs(np.zeros((2, 2)), np.eye(1))
    law = PiecewiseAffineControlLaw(pwa, [np.zeros((1, 2))])
    certificate = certify(pwa, Q, R, law, [np.diag([1.0, -1.0])], ((0, 0),))
    assert not certificate.passed
    assert "P_0 is not positive definite" in certificate.failures[0]


def test_control_law_validates_its_gains():
    pwa = four_cell.make_system()
    with pytest.raises(ShapeError, match="K lists 3 gains"):
        PiecewiseAffineControlLaw(pwa, [np.zeros((1, 2))] * 3)
    with pytest.raises(ShapeError, match=r"mode 2: K must have shape \(1, 2\)"):
        PiecewiseAffineControlLaw(pwa, [np.zeros((1, 2))] * 2 + [np.zeros((2, 2))] + [np.zeros((1, 2))])
    with pytest.raises(ShapeError, match=r"mode 0: b must have shape \(1,\)"):
        PiecewiseAffineControlLaw(pwa, [np.zeros((1, 2))] * 4, b=[np.zeros(2)] * 4)
    law = PiecewiseAffineControlLaw(pwa, [np.full((1, 2), float(i)) for i in range(4)],
                                    b=[np.array([10.0 * i]) for i in range(4)])
    np.testing.assert_allclose(law([-1.0, -1.0]), [-4.0 + 20.0])


def test_certificate_options_equal_the_keywords_and_are_validated():
    pwa = cartpole.make_system()
    Q, R = pwa.per_mode_costs(cartpole.Q, cartpole.R)
    K, P = dare_gain(pwa.A[0], pwa.B[0], cartpole.Q, cartpole.R)
    law = PiecewiseAffineControlLaw(pwa, [K])
    by_options = certify(pwa, Q, R, law, [P], ((0, 0),),
                         options=CertificateOptions(samples_per_cell=20, seed=3))
    by_keywords = certify(pwa, Q, R, law, [P], ((0, 0),), samples_per_cell=20, seed=3)
    assert by_options.passed and by_options.cells[0].count == 20
    assert by_options.worst_sample == by_keywords.worst_sample
    assert by_options.worst_sample != certify(pwa, Q, R, law, [P], ((0, 0),),
                                              samples_per_cell=20, seed=4).worst_sample
    assert repr(by_options).startswith("Certificate(certificate passed")
    for bad in (dict(tolerance=-1.0), dict(samples_per_cell=2.5), dict(sample_radius=0.0)):
        with pytest.raises(OptionError):
            CertificateOptions(**bad)
    with pytest.raises(TypeError):
        certify(pwa, Q, R, law, [P], ((0, 0),), tolerence=1e-3)
