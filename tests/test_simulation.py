"""The one closed-loop simulator: exit policies, stopping tolerance, step validation, and the
closed-loop runners built on it as its wrappers."""

import numpy as np
import pytest

from pwaqr_drake import OptionError, OutsideDomainError, PiecewiseAffineSystem, ShapeError, box
from pwaqr_drake.analysis.evaluation import run_closed_loop
from pwaqr_drake.experiments.sweep import closed_loop_cost
from pwaqr_drake.model.pwa import OUTSIDE
from pwaqr_drake.model.simulation import simulate_closed_loop
from pwaqr_drake.systems import four_cell


def doubling():
    """``x+ = 2 x + u`` on the domain ``[-10, 10]``: with ``u = 0`` the state doubles."""
    return PiecewiseAffineSystem([np.array([[2.0]])], [np.array([[1.0]])],
                                 cells=[box([-10.0], [10.0])], domain=box([-10.0], [10.0]))


def zero(x):
    return np.zeros(1)


def test_exit_policies_on_a_run_that_leaves_the_domain():
    pwa = doubling()
    # 3 -> 6 -> 12 (outside): two states inside, their two stages x'Qx = 9 and 36.
    with pytest.raises(OutsideDomainError, match="at step 2 lies outside the domain"):
        simulate_closed_loop(pwa, zero, [3.0], 5, np.eye(1), np.eye(1))
    for policy, cost in (("stop", 45.0), ("inf", np.inf)):
        run = simulate_closed_loop(pwa, zero, [3.0], 5, np.eye(1), np.eye(1), on_exit=policy)
        np.testing.assert_array_equal(run.states[:, 0], [3.0, 6.0, 12.0])
        np.testing.assert_array_equal(run.modes, [0, 0, OUTSIDE])
        assert run.left_domain and run.steps == 2 and run.cost == cost
    start_outside = simulate_closed_loop(pwa, zero, [11.0], 5, on_exit="stop")
    assert start_outside.left_domain and start_outside.steps == 0


def test_stop_tolerance_ends_the_run_at_convergence():
    pwa = doubling()
    halve = lambda x: -1.5 * x          # x+ = 0.5 x
    run = simulate_closed_loop(pwa, halve, [8.0], 100, np.eye(1), np.eye(1),
                               on_exit="stop", stop_tolerance=1e-3)
    # |x_k| = 8 / 2^k <= 1e-3 * 8 first at k = 10.
    assert run.converged and run.steps == 10 and not run.left_domain
    expected = sum((8.0 / 2 ** k) ** 2 * (1 + 1.5 ** 2) for k in range(10))
    assert run.cost == pytest.approx(expected, rel=1e-14)
    capped = simulate_closed_loop(pwa, halve, [8.0], 5, on_exit="stop", stop_tolerance=1e-3)
    assert capped.converged is False and capped.steps == 5
    assert simulate_closed_loop(pwa, halve, [8.0], 5).converged is None


@pytest.mark.parametrize("steps", [-3, 2.5, True, "4"])
def test_bad_step_counts_raise(steps):
    pwa = four_cell.make_system()
    with pytest.raises(OptionError, match="steps must be a non-negative integer"):
        simulate_closed_loop(pwa, lambda x: np.zeros(1), [1.0, 1.0], steps)


def test_bad_policy_tolerance_and_outputs_raise():
    pwa = four_cell.make_system()
    with pytest.raises(OptionError, match="on_exit must be one of raise, stop, inf"):
        simulate_closed_loop(pwa, lambda x: np.zeros(1), [1.0, 1.0], 3, on_exit="ignore")
    with pytest.raises(OptionError, match="stop_tolerance must be positive"):
        simulate_closed_loop(pwa, lambda x: np.zeros(1), [1.0, 1.0], 3, stop_tolerance=0.0)
    with pytest.raises(ShapeError, match=r"policy output u must have shape \(1,\)"):
        simulate_closed_loop(pwa, lambda x: np.zeros(2), [1.0, 1.0], 3)
    with pytest.raises(ShapeError, match="give both Q and R"):
        simulate_closed_loop(pwa, lambda x: np.zeros(1), [1.0, 1.0], 3, Q=np.eye(2))
    assert simulate_closed_loop(pwa, lambda x: np.zeros(1), [1.0, 1.0], 0).states.shape == (1, 2)


def test_the_closed_loop_runners_are_its_policies():
    pwa = doubling()
    halve = lambda x: -1.5 * x
    runs = run_closed_loop(pwa, zero, [[3.0], [0.0]], 4, np.eye(1), np.eye(1))
    np.testing.assert_array_equal(runs.costs, [np.inf, 0.0])
    np.testing.assert_array_equal(runs.final_norms, [np.inf, 0.0])
    assert runs.visited == (frozenset(), frozenset({0}))
    escaped = closed_loop_cost(pwa, zero, [3.0], np.eye(1), np.eye(1))
    assert (escaped.cost, escaped.steps, escaped.converged) == (45.0, 2, False)
    converged = closed_loop_cost(pwa, halve, [8.0], np.eye(1), np.eye(1), tol=1e-3)
    assert converged.converged and converged.steps == 10
