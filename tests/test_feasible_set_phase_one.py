"""The phase-1 programs of the MPC feasible set decided by their multipliers: the lower bound
of weak duality (SequenceProgram.phase_one_bound) against plans and an LP of HiGHS, and the
LCS partial-feedback example, where Clarabel ends "AlmostSolved" on the axis -e_7."""

import numpy as np
import pytest
import scipy.optimize
import scipy.sparse as sp

from pwaqr_drake import synthesize_local
from pwaqr_drake.experiments import lcs_benchmarks
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.systems import cdesign


@pytest.fixture(scope="module")
def partial():
    # The certified MPC of lcs_benchmarks on the partial-feedback example (N = 2, the
    # terminal of the converged cone alternation from our seed; 8 s of the module's time).
    system = cdesign.load("partial_feedback")
    pwa = system.pwa
    gains, _, _ = lcs_benchmarks.contact_lqr_seed(pwa, system.Q, system.R)
    result = synthesize_local(pwa, system.Q, system.R, initial_gains=gains, cones=True)
    assert result.success, result.message
    mpc = CertifiedMPC(pwa, result, lcs_benchmarks.MPC_HORIZON, system.Q, system.R)
    return mpc, mpc.feasible_set()


def relaxation(data, x0):
    """HiGHS on the phase-1 LP of ``data`` at ``x0``: the same rows, the level replaced by its
    tangent at the x_N of Clarabel's phase-1 plan (a relaxation: V is convex, so the LP's
    optimum is at most the program's, whatever the tangent point)."""
    n, size = data.n, data.size
    _, v, _, _ = data.phase_one(x0)
    C, q, r, level = data.cone
    P = C.T @ C
    point = v[data.x(data.N)]
    gradient = 2.0 * (P @ point + q)
    tangent = np.zeros(size)
    tangent[data.x(data.N)] = gradient
    # f(point) + gradient'(x_N - point) <= level + e
    A_ub = np.vstack([np.hstack([data.G, -np.ones((len(data.g), 1))]),
                      np.append(tangent, -1.0)])
    b_ub = np.append(data.g, level - (point @ P @ point + 2 * q @ point + r) + gradient @ point)
    start = np.zeros((n, size))
    start[:, data.x(0)] = np.eye(n)
    A_eq = np.hstack([np.vstack([start, data.Aeq]), np.zeros((n + len(data.beq), 1))])
    cost = np.zeros(size + 1)
    cost[-1] = 1.0
    found = scipy.optimize.linprog(cost, sp.csr_matrix(A_ub), b_ub, sp.csr_matrix(A_eq),
                                   np.concatenate([x0, data.beq]),
                                   bounds=[(None, None)] * size + [(-1.0, None)],
                                   method="highs")
    assert found.status == 0, found.message
    return found.fun


def test_the_axis_where_clarabel_stalled_is_certified_and_checked(partial):
    mpc, feasible = partial
    d = -np.eye(8)[7]
    # Before: SolverFailure (phase 1 of (0, 1, 1) just beyond the reach ended AlmostSolved,
    # its plain program InsufficientProgress). Measured 0.4902781648, the end of (0, 3, 1).
    t = feasible.largest_scaling(d)
    assert t == pytest.approx(0.49027816, abs=1e-7)
    assert feasible.left_out == []
    # Up to t: plans of the online solver (its own QPs, re-simulated and re-checked).
    for s in (0.25 * t, 0.5 * t, t * (1 - 1e-7)):
        mpc.reset()
        assert mpc.solve(s * d).success, s
    # Just beyond: every sequence of the plant's mode is infeasible by HiGHS (a relaxation),
    # beyond the tolerance, and the online solver finds no plan either.
    beyond = t * (1 + 1e-5) * d
    assert mpc.pwa.mode_of(beyond) == 0
    mpc.reset()
    assert not mpc.solve(beyond).success and not feasible.contains(beyond)
    for data in feasible.data[0]:
        status, _, e, bound = data.phase_one(beyond)
        least = relaxation(data, beyond)
        # HiGHS's relaxed optimum <= e* <= Clarabel's e (an LP of the same rows: the proof
        # here); the multipliers' bound <= e* too, and tight.
        assert least > 1e-7 and bound > 1e-7, data.sequence
        assert least <= e + 1e-9 and bound <= e + 1e-9
        assert bound == pytest.approx(e, rel=1e-6, abs=1e-9)


def test_the_multipliers_bound_is_below_every_plan_and_tight(partial):
    # Weak duality with any weights: below the relaxation e of plans (any inputs, states by
    # the dynamics); with Clarabel's multipliers equal to its optimum where it solved.
    _, feasible = partial
    rng = np.random.default_rng(7)
    data = feasible.data[0][5]
    C, q, r, level = data.cone
    for x0 in 0.3 * rng.uniform(-1, 1, size=(4, 8)) * np.array([0, 0, 1, 1, 1, 1, 1, 1]):
        status, v, e, bound = data.phase_one(x0)
        assert bound <= e + 1e-9 and bound == pytest.approx(e, abs=1e-7)
        for _ in range(5):
            plan = data.simulate(x0, v + rng.normal(scale=0.1, size=v.shape))
            x_N = plan[data.x(data.N)]
            relaxed = max(np.max(data.G @ plan - data.g), np.sum((C @ x_N) ** 2)
                          + 2 * q @ x_N + r - level)
            weights = rng.uniform(size=len(data.g))
            assert data.phase_one_bound(x0, weights, rng.uniform()) <= relaxed + 1e-12
    # Without multipliers no bound follows.
    assert data.phase_one_bound(x0, np.zeros(len(data.g)), 0.0) == -np.inf
