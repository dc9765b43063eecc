"""The push-envelope experiment rebuilt on the certified MPC: step times, grids, the terminal
pushes, the solver-note filter, the heartbeat, the figure and the report rows
(pwaqr_drake.experiments.push_runs / push_mpc / push_report / progress), and end to end the
certified pushes of the contact-aware certified MPC on the contact plant (slow)."""

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from pwaqr_drake.experiments import progress
from pwaqr_drake.experiments import push_mpc as pm
from pwaqr_drake.experiments import push_report as rep
from pwaqr_drake.experiments import push_runs as pr
from pwaqr_drake.experiments import push_search as ps
from pwaqr_drake.model.quadratic import PiecewiseQuadratic
from pwaqr_drake.mpc.problem import TerminalPiece
from pwaqr_drake.synthesis.pl import synthesize_pl
from pwaqr_drake.systems import box_valkyrie as bv

SLIPPERY = bv.LAYOUTS["slippery"]


def test_step_times_leave_each_runs_first_step_apart():
    runs = [[0.010, 0.001, 0.002, 0.003], [0.020, 0.004], []]
    t = pr.StepTimes.of(runs)
    later = np.array([1.0, 2.0, 3.0, 4.0])
    assert t.median == pytest.approx(np.median(later))
    assert t.p95 == pytest.approx(np.percentile(later, 95))
    assert (t.worst, t.first_median, t.first_max) == pytest.approx((4.0, 15.0, 20.0))
    assert (t.steps, t.runs) == (4, 2)
    assert pr.StepTimes.of([[], []]) is None
    assert np.isnan(pr.StepTimes.of([[0.5]]).median)


def test_speed_limit_and_grid_follow_the_domain():
    # |vx| <= max_speed binds along +-30 degrees: max_speed / cos 30.
    for params, top in ((SLIPPERY, 2.0), (bv.LAYOUTS["slippery_fast"], 4.0)):
        assert ps.speed_limit(params, 0.0) == pytest.approx(top)
        assert ps.speed_limit(params, 30.0) == pytest.approx(top / np.cos(np.pi / 6))
        pwa = bv.make_system(params)
        limit = ps.speed_limit(params, 210.0)
        assert pwa.domain.PointInSet(ps.push_state(210.0, limit), 1e-9)
        assert not pwa.domain.PointInSet(ps.push_state(210.0, limit * (1 + 1e-6)), 1e-9)
    grid = pr.measurement_grid(SLIPPERY, 30.0, 0.25)
    assert grid[0] == 0.25 and grid[-1] == 2.25 and np.allclose(np.diff(grid), 0.25)


def test_terminal_pushes_against_a_sampled_ray():
    n = 12
    rng = np.random.default_rng(3)
    M = rng.normal(size=(n, n))
    P = M @ M.T + np.eye(n)
    H = np.vstack([np.eye(n), -np.eye(n)])
    h = np.full(2 * n, 0.3)
    piece = TerminalPiece(PiecewiseQuadratic.of(P), H, h, 2.0, np.zeros((8, n)), np.zeros(8), 0,
                          "test")
    mpc = SimpleNamespace(problem=SimpleNamespace(pieces=[piece]))
    angles = (0.0, 30.0, 150.0)
    limits = pm.terminal_pushes(mpc, angles)
    for angle, limit in zip(angles, limits):
        d = ps.push_state(angle, 1.0)
        t = np.linspace(0.0, 3.0, 30001)
        inside = [(s * d) @ P @ (s * d) <= 2.0 and np.all(H @ (s * d) <= h) for s in t]
        # The set is convex and holds 0: the largest sampled t inside.
        assert limit == pytest.approx(t[np.flatnonzero(inside)[-1]], abs=2e-4)


def test_heartbeat_redraws_the_bar_while_a_call_runs():
    bar = SimpleNamespace(refreshes=0)
    bar.refresh = lambda: setattr(bar, "refreshes", bar.refreshes + 1)
    with progress.heartbeat(bar, period=0.02):
        time.sleep(0.3)
    done = bar.refreshes
    assert done >= 5
    time.sleep(0.1)
    assert bar.refreshes == done          # stopped with the block
    assert threading.active_count() < 50


def _direction(angle, certified, measured):
    return pr.DirectionRuns(angle, 1.0, certified, (), True, (), measured)


class _Controller(pr.EnvelopeSummary):
    def __init__(self, directions):
        self.directions = directions


def _fake_result(tmp_path):
    angles = ps.PUSH_ANGLES
    limit = SimpleNamespace(value=2.0, best=None, num_lps=56, exact=True)
    layout = SimpleNamespace(
        layout="slippery", size="quick", params=SLIPPERY, angles=angles,
        feet_only_bound=(1.137,) * 6, speed_limit=(2.0, 2.309, 2.309, 2.0, 2.309, 2.309),
        controllers={"no contact": _Controller([_direction(a, 0.8125, 0.9) for a in angles]),
                     "certified MPC N=3": _Controller([_direction(a, 1.9999, 2.0)
                                                       for a in angles])},
        model_limit=SimpleNamespace(margin=1e-4, no_contact=(SimpleNamespace(
            value=0.9847, best=None, num_lps=1, exact=True),) * 6, contact=(limit,) * 6),
        mpc=(), regression=pm.MarginRegression(3, 24, 3, ((0.0, 1.5, "sliding at step 0"),)),
        miqp=(), failures=("certified MPC N=2: the QP failed",), seconds=90.0,
        solver_notes=2)
    return SimpleNamespace(layouts=(layout,), figure=tmp_path / "push_envelope.png")


def test_figure_labels_its_axes_and_keeps_the_legend_off_the_data(tmp_path):
    result = _fake_result(tmp_path)
    assert rep.plot(result.layouts, result.figure).stat().st_size > 0
    figure = rep.draw(result.layouts)
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    ax = figure.axes[0]
    assert ax.get_ylabel() == "push speed (m/s)"
    assert "degrees" in ax.get_xlabel()
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels[0] == "0°\nright" and labels[5] == "210°\nleft, down"
    assert "slippery" in ax.get_title() and "certified" in ax.get_title()
    renderer = canvas.get_renderer()
    legend = figure.legends[0].get_window_extent(renderer)
    assert not legend.overlaps(ax.get_window_extent(renderer))
    texts = [t.get_text() for t in figure.legends[0].get_texts()]
    assert "certified MPC N=3: measured on the plant" in texts
    # Overlapping measured markers are told apart by shape.
    markers = {line.get_marker() for line in ax.lines if line.get_linestyle() == "None"}
    assert len(markers) == 2


def test_rows_name_the_size_and_the_numbers(tmp_path):
    rows = rep.rows(_fake_result(tmp_path))
    assert all("quick" in r.experiment for r in rows[:-1])
    by = {r.quantity: r for r in rows}
    mpc = by["certified MPC N=3: certified / measured envelope [m/s], horizontal (least over "
             "directions)"]
    assert mpc.ours == "1.9999 / 2.000 (1.9999 / 2.000)"
    limit = by["model limit with contact (LP, margin 0.0001), horizontal / least over "
               "directions [m/s]"]
    assert limit.ours == "2.0000 / 2.0000"
    regression = by["certified MPC N=3 planned without the margin: certified pushes recovered"]
    assert regression.ours == "3/24" and "sliding at step 0" in regression.note
    assert by["not built (no confirmed solver answer)"].ours == "certified MPC N=2: the QP failed"


@pytest.mark.slow
def test_certified_pushes_of_the_certified_mpc_recover_at_n2():
    terminal = ps.certified_envelope(SLIPPERY, "no contact", "foot shear 1e+05", ps.PUSH_ANGLES,
                                     2, 0.25)
    assert terminal.result.success
    envelope = pm.mpc_envelope(SLIPPERY, terminal, 2, (0.0,), None)
    direction = envelope.directions[0]
    # Beyond the feet-only bound: a hand on the wall is needed (the no-contact model limit
    # is 0.985 m/s) ...
    assert direction.certified > ps.feet_only_bound(SLIPPERY, 0.0)
    assert envelope.terminal_pushes[0] < 0.81
    # ... and every certified push recovers on the plant without an uncovered event.
    assert len(direction.certified_runs) == 4 and direction.all_certified_recovered
    for run in direction.certified_runs:
        assert run.first_uncovered is None and run.left_domain is None
    assert direction.certified_runs[-1].right_hand_contact_steps > 0
    assert envelope.step_times.steps > 100


@pytest.fixture(scope="module")
def small_terminal():
    """A no-contact SDP4 certified for a horizontal push at 0.5 m/s (one solve)."""
    cost = "foot shear 1e+05"
    push = ps.push_state(0.0, 0.5)
    result = synthesize_pl(ps.no_contact_system(SLIPPERY), *ps.costs(SLIPPERY)[cost],
                           method="SDP4", x0=push, must_contain=[push])
    assert result.success, result.message
    return ps.CertifiedEnvelope("no contact", cost, 0.5, (0.0,), (0.5,), None, "", 1,
                                result.message, result)


@pytest.fixture(scope="module")
def n1_envelope(small_terminal):
    return pm.mpc_envelope(SLIPPERY, small_terminal, 1, (0.0,), None)


def test_mpc_envelope_at_n1_against_its_online_solve(small_terminal, n1_envelope):
    certified = n1_envelope.directions[0].certified
    # The terminal set lies in the feasible set; one step of planning reaches further.
    assert n1_envelope.terminal_pushes[0] <= certified
    assert n1_envelope.covering[0][0][:1] == (0,)
    # The online solve (DAQP, then Clarabel on the ellipsoid: not the SOCPs of the feasible
    # set) finds a plan just inside the envelope and none a little beyond it.
    mpc = pm.certified_mpc(SLIPPERY, small_terminal, 1)
    d = ps.push_state(0.0, 1.0)
    mpc.reset()
    assert mpc.solve(0.999 * certified * d).success
    # At the envelope itself the cost-optimal plans sit on the boundary; the phase-1 plan of
    # the feasible set's own program still gives a plan.
    mpc.reset()
    assert mpc.solve(certified * d).success
    mpc.reset()
    assert not mpc.solve(1.01 * certified * d).success
    # Each certified push from a fresh controller, the envelope itself included, recovers.
    runs = n1_envelope.directions[0].certified_runs
    assert len(runs) == 4 and n1_envelope.step_times.runs == 4
    assert all(run.recovered for run in runs)
