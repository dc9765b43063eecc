"""The experiments package: frozen results, JSON, the LQR baseline, the 4-cell numbers."""

import dataclasses
import json

import numpy as np
import pytest
import scipy.linalg

from pwaqr_drake.experiments import four_cell, free_mode_lqr, to_json, write_json
from pwaqr_drake.experiments.box_valkyrie.recovery import PushRun
from pwaqr_drake.systems import four_cell as system
from pwaqr_drake.systems import spring_wall


@pytest.fixture(scope="module")
def four_cell_result(tmp_path_factory):
    return four_cell.run(tmp_path_factory.mktemp("four_cell"))


def test_four_cell_reproduces_the_papers_costs_and_gamma(four_cell_result):
    runs = {run.method: run for run in four_cell_result.runs}
    assert all(run.success for run in runs.values())
    for method in ("SDP1", "SDP2", "SDP4"):
        assert runs[method].cost == pytest.approx(system.PAPER_COSTS[method], abs=2e-3)
    for method in ("SDP1", "SDP4"):
        assert runs[method].bound == pytest.approx(system.PAPER_GAMMA, abs=2e-3)
    # Every cost is within its certificate's bound (14).
    assert all(run.cost <= run.bound * (1 + 1e-9) for run in runs.values())
    assert four_cell_result.figure.stat().st_size > 10_000


def test_results_are_frozen_and_their_arrays_stay_out_of_repr(four_cell_result):
    run = four_cell_result.runs[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        run.cost = 0.0
    assert run.states.shape == (four_cell.STEPS + 1, 2)
    assert "states" not in repr(run)
    # Results compare by identity (eq=False): no array is ever compared.
    assert run == run and run != dataclasses.replace(run, states=None)


def test_to_json_drops_logs_and_non_finite_numbers(tmp_path):
    run = PushRun(push=0.5, recovered=False, settle_steps=None, events={"speed": 1.0},
                  first_uncovered=(3, ("speed",)), right_hand_contact_steps=0,
                  left_hand_contact_steps=0, max_com_x=float("inf"), cost=np.float64(2.5), left_domain=4,
                  plant_states=np.zeros((5, 20)))
    document = to_json({"runs": (run,), "gain": np.eye(2), "path": tmp_path})
    assert document == {"runs": [{"push": 0.5, "recovered": False, "settle_steps": None,
                                  "events": {"speed": 1.0}, "first_uncovered": [3, ["speed"]],
                                  "right_hand_contact_steps": 0, "left_hand_contact_steps": 0,
                                  "max_com_x": None, "cost": 2.5, "left_domain": 4,
                                  "vertical_push": 0.0}],
                        "gain": [[1.0, 0.0], [0.0, 1.0]], "path": str(tmp_path)}
    path = write_json(tmp_path / "sub" / "run.json", run)
    assert json.loads(path.read_text())["left_domain"] == 4


def test_free_mode_lqr_is_the_dare_gain_in_every_cell():
    pwa = spring_wall.make_system()
    law = free_mode_lqr(pwa, spring_wall.Q, spring_wall.R)
    A, B, Q, R = pwa.A[0], pwa.B[0], spring_wall.Q, spring_wall.R
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)        # the independent reference
    assert len(law.K) == pwa.num_modes
    for gain in law.K:
        np.testing.assert_allclose(gain, K, rtol=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(A + B @ K))) < 1
