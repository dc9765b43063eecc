"""The Farkas and multiplier cuts of the certified MPC (mpc/farkas_cuts.py): valid lower bounds
(below every sequence's own QP optimum, by DAQP and by Clarabel), and the same plans as
without them."""

from ctypes import c_int

import daqp
import numpy as np
import pytest
from scipy.optimize import linprog

from pwaqr_drake import OptionError, ShapeError
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.farkas_cuts import farkas_vector
from pwaqr_drake.systems import four_cell, pendulum_wall


def sequence_optimum(data, x0):
    """The sequence's QP optimum without its level (DAQP); inf when HiGHS also finds its rows
    empty; None when the two disagree."""
    g, rhs = data.F @ x0 + data.f, data.b + data.E @ x0
    U, _, flag, _ = daqp.solve(2.0 * data.H, 2.0 * g, data.A, rhs, np.full(len(rhs), -1e30),
                               np.zeros(len(rhs), dtype=c_int))
    empty = linprog(np.zeros(data.A.shape[1]), A_ub=data.A, b_ub=rhs, bounds=(None, None),
                    method="highs").status == 2
    if flag in (1, 2) and not empty:
        return data.cost(np.asarray(U), x0)
    return np.inf if empty and flag == -1 else None


@pytest.fixture(scope="module")
def pendulum_mpcs(pendulum):
    pwa, *results = pendulum
    args = (pwa, results, 3, pendulum_wall.Q, pendulum_wall.R)
    kwargs = dict(input_bounds=([-30.0], [30.0]))
    plain, prepared = CertifiedMPC(*args, **kwargs), CertifiedMPC(*args, **kwargs)
    rng = np.random.default_rng(3)
    box = rng.uniform([-0.6, -3.0], [0.6, 3.0], size=(400, 2))
    inside = box[pwa.modes_of(box) >= 0]
    added = prepared.prepare(inside[:40])
    return pwa, plain, prepared, inside[40:80], added


def test_cuts_are_lower_bounds_below_every_sequences_optimum(pendulum_mpcs):
    pwa, _, prepared, states, added = pendulum_mpcs
    assert added > 10
    raised = checked = 0
    for x0 in states:
        first = pwa.mode_of(x0)
        group, cuts = prepared.groups[first], prepared.cuts[first]
        minima = group.minima(x0)
        bounds = cuts.bounds(x0, minima)
        assert np.all(bounds >= minima)
        for k, data in enumerate(group.raw):
            optimum = sequence_optimum(data, x0)
            if optimum is None:
                continue
            checked += 1
            if np.isfinite(optimum):
                assert bounds[k] <= optimum + 1e-7 * (1.0 + abs(optimum))
            raised += bounds[k] > minima[k] + 1e-6 * (1.0 + abs(minima[k]))
    assert raised > len(states)          # the cuts are stronger than the free minima
    assert checked >= 0.9 * len(states) * len(group.raw)


def test_prepared_mpc_returns_the_same_plans_and_solves_fewer_qps(pendulum_mpcs):
    _, plain, prepared, states, _ = pendulum_mpcs
    fewer = solved = 0
    for x0 in states:
        a, b = plain.solve(x0), prepared.solve(x0)
        assert a.status is b.status
        if a.success:
            solved += 1
            assert b.cost == pytest.approx(a.cost, rel=1e-7, abs=1e-9)
            assert b.qps <= a.qps
            fewer += b.qps < a.qps
    assert solved >= 10 and fewer >= 3


def test_four_cell_prepared_with_rollouts_matches_in_closed_loop(four_cell_sdp2):
    pwa, sdp2 = four_cell_sdp2
    args = (pwa, sdp2, 3, four_cell.Q, four_cell.R)
    kwargs = dict(input_bounds=([-1.0], [1.0]))
    plain, prepared = CertifiedMPC(*args, **kwargs), CertifiedMPC(*args, **kwargs)
    starts = np.random.default_rng(4).uniform(-12, 12, size=(4, 2))
    held = prepared.prepare(starts)
    assert prepared.prepare(starts, rollout=8) >= held
    for x in np.random.default_rng(5).uniform(-12, 12, size=(3, 2)):
        plain.reset(), prepared.reset()
        for _ in range(6):
            a, b = plain.solve_receding(x), prepared.solve_receding(x)
            assert a.status is b.status
            if not a.success:
                break
            assert b.cost == pytest.approx(a.cost, rel=1e-7, abs=1e-9)
            i = pwa.mode_of(x)
            x = pwa.A[i] @ x + pwa.B[i] @ a.inputs[0] + pwa.c[i]


def test_farkas_vector_certifies_empty_rows_only():
    # u <= -1 and -u <= -1 (u >= 1): empty; y = (1, 1)/2 up to the LP's choice.
    A = np.array([[1.0], [-1.0], [0.5]])
    rhs = np.array([-1.0, -1.0, 5.0])
    y = farkas_vector(A, rhs)
    assert y is not None and np.all(y >= 0) and len(y) == 2      # leans on the first rows
    assert abs(float((A[:2].T @ y)[0])) < 1e-9 and float(rhs[:2] @ y) == pytest.approx(-1.0)
    assert farkas_vector(A, np.array([1.0, 1.0, 5.0])) is None       # feasible: no vector


def test_bad_input(pendulum_mpcs):
    pwa, _, prepared, _, _ = pendulum_mpcs
    cuts = prepared.cuts[0]
    with pytest.raises(OptionError, match="nonnegative"):
        cuts.add(0, [-1.0])
    with pytest.raises(OptionError, match="sequence_index"):
        cuts.add(10 ** 6, [1.0])
    with pytest.raises(ShapeError, match="x0"):
        cuts.learn(np.zeros(3))
    with pytest.raises(ShapeError):
        prepared.prepare(np.zeros((2, 5)))
    with pytest.raises(OptionError, match="rollout"):
        prepared.prepare(np.zeros((1, 2)), rollout=-1)


@pytest.mark.parametrize("horizon", [2, 5])
def test_branch_and_bound_prepared_returns_the_enumerations_optimum(four_cell_sdp2, horizon):
    pwa, sdp2 = four_cell_sdp2
    args = (pwa, sdp2, horizon, four_cell.Q, four_cell.R)
    kwargs = dict(input_bounds=([-1.0], [1.0]))
    reference = CertifiedMPC(*args, **kwargs, search="branch-and-bound")
    prepared = CertifiedMPC(*args, **kwargs, search="branch-and-bound")
    assert prepared.prepare(np.random.default_rng(8).uniform(-12, 12, size=(6, 2))) > 0
    fewer = 0
    for x0 in np.random.default_rng(9).uniform(-12, 12, size=(6, 2)):
        a, b = reference.solve(x0), prepared.solve(x0)
        assert a.status is b.status
        if a.success:
            assert b.cost == pytest.approx(a.cost, rel=1e-7, abs=1e-9)
            fewer += b.qps < a.qps
    assert fewer >= 2 or horizon == 2          # at N = 2 the tree is too small to gain
    if horizon == 2:
        enumerated = CertifiedMPC(*args, **kwargs)
        for x0 in np.random.default_rng(10).uniform(-12, 12, size=(4, 2)):
            a, b = enumerated.solve(x0), prepared.solve(x0)
            assert a.status is b.status
            if a.success:
                assert b.cost == pytest.approx(a.cost, rel=1e-7, abs=1e-9)


@pytest.fixture(scope="module")
def random_family():
    from pwaqr_drake.synthesis.pl import synthesize_pl
    from pwaqr_drake.testing import certifiable_family

    pwa = certifiable_family(3, 3, 1, seed=4, bounded=True)
    Q, R = np.eye(3), np.eye(1)
    return pwa, synthesize_pl(pwa, Q, R), Q, R


@pytest.mark.parametrize("horizon", [2, 3])
def test_random_pwa_prepared_searches_return_the_plain_optimum(random_family, horizon):
    pwa, result, Q, R = random_family
    args = (pwa, result, horizon, Q, R)
    kwargs = dict(input_bounds=([-2.0], [2.0]))
    plain = CertifiedMPC(*args, **kwargs)
    prepared = CertifiedMPC(*args, **kwargs)
    searched = CertifiedMPC(*args, **kwargs, search="branch-and-bound")
    rng = np.random.default_rng(horizon)
    samples = rng.uniform(-1.5, 1.5, size=(8, 3))
    prepared.prepare(samples), searched.prepare(samples)
    solved = qps_plain = qps_prepared = 0
    for x0 in rng.uniform(-1.5, 1.5, size=(8, 3)):
        a, b, c = plain.solve(x0), prepared.solve(x0), searched.solve(x0)
        assert a.status is b.status is c.status
        qps_plain, qps_prepared = qps_plain + a.qps, qps_prepared + b.qps
        if a.success:
            solved += 1
            assert b.cost == pytest.approx(a.cost, rel=1e-7, abs=1e-9)
            assert c.cost == pytest.approx(a.cost, rel=1e-6, abs=1e-9)
    assert solved >= 3 and qps_prepared < qps_plain
