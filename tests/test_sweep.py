"""The Fig. 4 sweep: per-state SDP1/SDP4, executors, and the closed-loop cost."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from pwaqr_drake import MethodError, ShapeError, simulate_closed_loop, synthesize_pl
from pwaqr_drake.experiments.sweep import closed_loop_cost, run_tasks, sweep
from pwaqr_drake.systems import four_cell

STATES = np.array([[-4.0, -5.0], [3.0, 2.0]])


@pytest.fixture(scope="module")
def serial():
    return sweep(four_cell.make_system(), four_cell.Q, four_cell.R, STATES, progress=False)


def test_sweep_reproduces_the_paper_costs_at_minus4_minus5(serial):
    # Section V-B: SDP1 145.3563, SDP2 143.5464, SDP4 145.3563, gamma = 151.7155 (SDP3 is
    # solver dependent: a feasibility problem, docs/math.md).
    costs = dict(zip(serial.methods, serial.costs[0]))
    for method in ("SDP1", "SDP2", "SDP4"):
        assert costs[method] == pytest.approx(four_cell.PAPER_COSTS[method], abs=2e-3)
    assert dict(zip(serial.methods, serial.bounds[0]))["SDP1"] == pytest.approx(
        four_cell.PAPER_GAMMA, abs=2e-3)
    assert serial.best_methods()[0] == "SDP2"


def test_sweep_costs_equal_an_independent_simulation(serial):
    pwa = four_cell.make_system()
    law = synthesize_pl(pwa, four_cell.Q, four_cell.R, method="SDP4", x0=STATES[1]).law
    reference = simulate_closed_loop(pwa, law, STATES[1], 200, four_cell.Q, four_cell.R).cost
    assert serial.costs[1, serial.methods.index("SDP4")] == pytest.approx(reference, rel=1e-9)
    assert np.all(serial.costs <= serial.bounds * (1 + 1e-6))  # Lemma 2: cost <= bound


def test_thread_executor_gives_the_serial_result(serial):
    with ThreadPoolExecutor(2) as executor:
        threaded = sweep(four_cell.make_system(), four_cell.Q, four_cell.R, STATES,
                         executor=executor, progress=False)
    assert np.allclose(threaded.costs, serial.costs, rtol=1e-9)


def test_dask_client_gives_the_serial_result(serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        result = sweep(four_cell.make_system(), four_cell.Q, four_cell.R, STATES,
                       methods=("SDP1", "SDP4"), executor=client, progress=False)
    assert np.allclose(result.costs, serial.costs[:, [0, 3]], rtol=1e-9)


def test_run_tasks_keeps_submission_order():
    with ThreadPoolExecutor(3) as executor:
        assert run_tasks(pow, [(2, k) for k in range(6)], executor, progress=False) == [
            1, 2, 4, 8, 16, 32]


def test_closed_loop_cost_stops_when_leaving_the_domain():
    from pwaqr_drake import PiecewiseAffineSystem, box
    pwa = PiecewiseAffineSystem([np.array([[2.0]])], [np.array([[1.0]])], cells=[box([-1], [1])],
                                domain=box([-1], [1]))
    run = closed_loop_cost(pwa, lambda x: np.zeros(1), [0.5], np.eye(1), np.eye(1))
    # 0.5 -> 1.0 (on the boundary, inside) -> 2.0 (outside): two stage costs, 0.25 + 1.
    assert not run.converged and run.steps == 2 and run.cost == pytest.approx(1.25)


def test_bad_sweep_arguments_raise_named_errors():
    pwa = four_cell.make_system()
    with pytest.raises(MethodError, match="SDP9"):
        sweep(pwa, four_cell.Q, four_cell.R, STATES, methods=("SDP9",), progress=False)
    with pytest.raises(ShapeError, match="initial_states"):
        sweep(pwa, four_cell.Q, four_cell.R, [1.0, 2.0], progress=False)
