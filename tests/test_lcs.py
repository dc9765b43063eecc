"""Linear complementarity systems in: modes against brute force, the discretizations against
integration, the contact forces against the LCP, every refusal, and the file form."""

import itertools
import textwrap

import numpy as np
import pytest
import scipy.integrate
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import OptionError, PiecewiseAffineSystem, box, load_system
from pwaqr_drake.errors import ModelError, ShapeError
from pwaqr_drake.fileio import SystemFileError
from pwaqr_drake.model.lcs import (InputInComplementarityError, NonUniqueContactError,
                                   is_p_matrix, lcs_modes)
from pwaqr_drake.model.polyhedra import inscribed_ball
from pwaqr_drake.systems import cdesign


def random_lcs(seed, n=3, k=2, m=5):
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(m, m))
    F = G @ G.T / m + np.eye(m) + 0.3 * (G - G.T) / m   # F + F' > 0: a P-matrix, not symmetric
    return dict(A=rng.normal(size=(n, n)) * 0.3, B=rng.normal(size=(n, k)),
                D=rng.normal(size=(n, m)), E=rng.normal(size=(m, n)), F=F,
                c=np.abs(rng.normal(size=m)) * 0.3)


def brute_force_sets(E, F, c, domain):
    """Every active set whose cell has an interior in the domain, by 2^m LPs."""
    m = len(c)
    found = set()
    for size in range(m + 1):
        for S in itertools.combinations(range(m), size):
            S, N = list(S), [j for j in range(m) if j not in S]
            Minv = np.linalg.inv(F[np.ix_(S, S)]) if S else np.zeros((0, 0))
            lam_x = np.zeros((m, E.shape[1]))
            lam_c = np.zeros(m)
            lam_x[S], lam_c[S] = -Minv @ E[S], -Minv @ c[S]
            H = np.vstack([-lam_x[S], -(E[N] + F[N] @ lam_x), domain.A()])
            h = np.concatenate([lam_c[S], c[N] + F[N] @ lam_c, domain.b()])
            if inscribed_ball(H, h)[0] > 1e-7:
                found.add(tuple(S))
    return found


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_modes_grown_by_adjacency_are_the_brute_force_cells(seed):
    data = random_lcs(seed)
    domain = box(-2 * np.ones(3), 2 * np.ones(3))
    modes = lcs_modes(**data, domain=domain, time_step=0.05)
    assert set(modes.active_sets) == brute_force_sets(data["E"], data["F"], data["c"], domain)
    assert modes.lps <= 2 ** 5
    # The forces solve the LCP at sampled states of each cell.
    pwa = PiecewiseAffineSystem.from_lcs(**data, domain=domain, time_step=0.05)
    rng = np.random.default_rng(seed)
    for x in rng.uniform(-2, 2, size=(200, 3)):
        i = pwa.mode_of(x)
        lam = pwa.lcs.forces(i, x)
        w = data["E"] @ x + data["F"] @ lam + data["c"]
        assert lam.min() >= -1e-9 and w.min() >= -1e-9 and abs(lam @ w) <= 1e-9


def test_zero_order_hold_matches_integration_and_euler_its_formula():
    data = random_lcs(3)
    domain = box(-2 * np.ones(3), 2 * np.ones(3))
    h = 0.1
    zoh = PiecewiseAffineSystem.from_lcs(**data, domain=domain, time_step=h)
    euler = PiecewiseAffineSystem.from_lcs(**data, domain=domain, time_step=h,
                                           discretization="euler")
    rng = np.random.default_rng(3)
    for x, u in zip(rng.uniform(-2, 2, size=(20, 3)), rng.normal(size=(20, 2))):
        i = zoh.mode_of(x)
        lam = zoh.lcs.forces(i, x)
        # The mode frozen over the step: lam is affine in the state with the cell's law.
        M, f = zoh.lcs.force_gain[i], zoh.lcs.force_offset[i]
        rhs = lambda t, z: data["A"] @ z + data["B"] @ u + data["D"] @ (M @ z + f)
        exact = scipy.integrate.solve_ivp(rhs, (0, h), x, rtol=1e-11, atol=1e-12).y[:, -1]
        np.testing.assert_allclose(zoh.step(x, u), exact, atol=1e-8)
        np.testing.assert_allclose(
            euler.step(x, u), x + h * (data["A"] @ x + data["B"] @ u + data["D"] @ lam),
            atol=1e-12)


def test_a_discrete_lcs_keeps_its_matrices():
    data = random_lcs(4)
    pwa = PiecewiseAffineSystem.from_lcs(**data, domain=box(-np.ones(3), np.ones(3)))
    i = pwa.num_modes - 1
    S = list(pwa.lcs.active_sets[i])
    M = np.zeros((5, 3))
    M[S] = -np.linalg.solve(data["F"][np.ix_(S, S)], data["E"][S])
    np.testing.assert_allclose(pwa.A[i], data["A"] + data["D"] @ M, atol=1e-12)
    np.testing.assert_array_equal(pwa.B[i], data["B"])


def test_the_peer_law_is_u_equal_k_x_plus_l_lambda_on_every_mode():
    system = cdesign.load("cartpole")
    K, L = system.contact_law
    gains, offsets = system.pwa.lcs.contact_aware_law(K, L)
    rng = np.random.default_rng(0)
    for x in rng.uniform(-0.5, 0.5, size=(100, 4)):
        i = system.pwa.mode_of(x)
        np.testing.assert_allclose(gains[i] @ x + offsets[i],
                                   K @ x + L @ system.pwa.lcs.forces(i, x), atol=1e-12)
    # One wall, the other, neither: both at once is outside the domain.
    assert system.pwa.lcs.active_sets == ((), (0,), (1,))


def test_p_matrix_check():
    assert is_p_matrix(np.array([[1.0, 2.0], [0.0, 1.0]]))[0]        # not symmetric, P
    ok, why = is_p_matrix(np.array([[1.0, 2.0], [2.0, 1.0]]))
    assert not ok and "[0, 1]" in why
    ok, why = is_p_matrix(np.eye(17) - np.diag(np.ones(16), 1) * 2.5)   # P, but m > 16
    assert not ok and "sufficient" in why
    assert is_p_matrix(np.eye(17))[0]


def test_refusals_name_what_is_wrong():
    data = random_lcs(0)
    domain = box(-np.ones(3), np.ones(3))
    with pytest.raises(InputInComplementarityError, match="H != 0"):
        lcs_modes(**data, H=np.ones((5, 2)), domain=domain)
    lcs_modes(**data, H=np.zeros((5, 2)), domain=domain)             # H = 0 is fine
    with pytest.raises(NonUniqueContactError, match="not a P-matrix"):
        lcs_modes(**{**data, "F": -np.eye(5)}, domain=domain)
    with pytest.raises(ModelError, match="bounded"):
        lcs_modes(**data, domain=HPolyhedron(-np.eye(3), np.ones(3)))
    with pytest.raises(OptionError, match="discretization"):
        lcs_modes(**data, domain=domain, time_step=0.1, discretization="rk4")
    with pytest.raises(ShapeError, match="E must have shape"):
        lcs_modes(**{**data, "E": np.ones((4, 3))}, domain=domain)
    with pytest.raises(OptionError, match="time_step"):
        lcs_modes(**data, domain=domain, time_step=-1.0)
    # c < 0 at a contact: a force at the origin, which is then no equilibrium.
    with pytest.raises(ModelError, match="origin"):
        PiecewiseAffineSystem.from_lcs(**{**data, "c": -data["c"]}, domain=domain)


def write(tmp_path, text):
    path = tmp_path / "lcs.yaml"
    path.write_text(textwrap.dedent(text))
    return path


LCS_FILE = """\
    lcs:
      A: [[0.0, 1.0], [0.0, 0.0]]
      B: [[0.0], [1.0]]
      D: [[0.0], [1.0]]
      E: [[1.0, 0.0]]
      F: [[0.1]]
      c: [0.2]
      time_step: 0.1
    domain: {lower: [-1.0, -1.0], upper: [1.0, 1.0]}
    costs: {Q: [[1.0, 0.0], [0.0, 1.0]], R: [[1.0]]}
    law: {K: [[-1.0, -1.0]], L: [[0.5]]}
    """


def test_the_file_form_reads_an_lcs(tmp_path):
    assert load_system(write(tmp_path, LCS_FILE.replace("0.1\n    domain", "1e-1\n    domain"))
                       ).pwa.lcs.time_step == 0.1
    system = load_system(write(tmp_path, LCS_FILE))
    assert system.pwa.lcs.active_sets == ((), (0,))
    np.testing.assert_array_equal(system.contact_law[1], [[0.5]])
    reference = PiecewiseAffineSystem.from_lcs([[0, 1], [0, 0]], [[0], [1]], [[0], [1]],
                                               [[1, 0]], [[0.1]], [0.2],
                                               domain=box(-np.ones(2), np.ones(2)), time_step=0.1)
    for i in range(2):
        np.testing.assert_array_equal(system.pwa.A[i], reference.A[i])


@pytest.mark.parametrize("change, message", [
    (("      F: [[0.1]]\n", "      F: [[-0.1]]\n"), "not a P-matrix"),
    (("      time_step: 0.1\n", "      time_step: 0.1\n      H: [[1.0]]\n"), "H != 0"),
    (("      E: [[1.0, 0.0]]\n", "      E: [[1.0, 0.0, 3.0]]\n"),
     r":5: lcs.E: expected shape \(1, 2\), got \(1, 3\)"),
    (("      time_step: 0.1\n", "      time_step: fast\n"), r":8: lcs.time_step: expected a "),
    (("      c: [0.2]\n", "      cc: [0.2]\n"), r"lcs.cc: unknown key; did you mean 'c'"),
    (("    law: {K: [[-1.0, -1.0]], L: [[0.5]]}\n", "    law: {K: [[-1.0]], L: [[0.5]]}\n"),
     r"law.K: expected shape \(1, 2\)"),
    (("    domain: {lower: [-1.0, -1.0], upper: [1.0, 1.0]}\n", ""), "missing key 'domain'"),
])
def test_file_errors_name_file_line_and_key(tmp_path, change, message):
    text = LCS_FILE
    old, new = change
    assert old in text
    path = write(tmp_path, text.replace(old, new))
    with pytest.raises(SystemFileError, match=message) as error:
        load_system(path)
    assert str(path) in str(error.value)


def test_the_published_benchmarks_load():
    """The modes of the transcribed cdesign files (the 576-mode case is in the benchmark)."""
    assert cdesign.load("partial_feedback").pwa.lcs.active_sets == ((), (0,), (1,), (0, 1))
    with pytest.raises(OptionError, match="unknown cdesign"):
        cdesign.path("acrobot")
