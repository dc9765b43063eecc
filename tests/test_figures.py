"""The figures a user gets say what they show: the 4-cell trajectories of ``reproduce``
(fig. 5) and the ``simulate --plot`` figure, opened through their Axes.

Each figure is caught where the package saves it (``Figure.savefig`` is wrapped), so the
test sees exactly what the user's PNG shows.
"""

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pwaqr_drake.cli import main
from pwaqr_drake.experiments import four_cell, mpc_vs_sdp, synthesis_scaling

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "four_cell.yaml"


@pytest.fixture
def saved_figures(monkeypatch):
    """Every Figure saved while the test runs, in order (the PNG is still written)."""
    figures, save = [], Figure.savefig

    def record(figure, *args, **kwargs):
        figures.append(figure)
        return save(figure, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    return figures


def overlaps(a, b) -> bool:
    """Whether two display-space boxes share an area."""
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def assert_legends_beside_the_data(figure):
    """No legend overlaps the data area of any axes of ``figure`` (so none covers a curve)."""
    canvas = FigureCanvasAgg(figure)   # a Figure made without pyplot has no renderer
    canvas.draw()
    renderer = canvas.get_renderer()
    legends = [ax.get_legend() for ax in figure.axes if ax.get_legend()] + figure.legends
    assert legends, "the figure has no legend"
    for legend in legends:
        box = legend.get_window_extent(renderer)
        for ax in figure.axes:
            assert not overlaps(box, ax.get_window_extent(renderer)), (
                f"a legend covers the axes titled {ax.get_title()!r}")


def test_four_cell_trajectories_show_every_controller(tmp_path, saved_figures):
    result = four_cell.run(tmp_path)
    (figure,) = saved_figures
    assert result.figure.exists()
    plane = figure.axes[0]
    lines = {line.get_label().split(":")[0]: line for line in plane.get_lines()
             if line.get_label().startswith("SDP")}
    assert sorted(lines) == list(four_cell.METHODS)
    # The premise: SDP1 and SDP4 nearly coincide (so one would hide the other).
    runs = {run.method: run for run in result.runs}
    assert np.max(np.abs(runs["SDP1"].states - runs["SDP4"].states)) < 0.05
    # Every line drawn on top is narrower than each drawn before it, with its own dash or
    # marker: the lines below show at its sides.
    drawn = [line for line in plane.get_lines() if line in lines.values()]
    widths = [line.get_linewidth() for line in drawn]
    assert widths == sorted(widths, reverse=True) and len(set(widths)) == len(widths)
    styles = {(line.get_linestyle(), line.get_marker()) for line in drawn}
    assert len(styles) == len(drawn)
    assert lines["SDP1"].get_linewidth() >= lines["SDP4"].get_linewidth() + 2
    for ax in figure.axes:
        assert "(dimensionless" in ax.get_ylabel() or "step" in ax.get_xlabel()
        assert ax.get_xlabel() and ax.get_ylabel()
    assert "(dimensionless)" in plane.get_xlabel()
    title = figure.get_suptitle()
    assert "4-cell" in title and "SDP1-SDP4" in title and "[-4.0, -5.0]" in title
    assert_legends_beside_the_data(figure)


@pytest.fixture
def four_cell_result(tmp_path):
    system, result = EXAMPLE, tmp_path / "result.npz"
    assert main(["synthesize", str(system), "--method", "SDP2", "--out", str(result)]) == 0
    return system, result


@pytest.mark.parametrize("x0, modes", [("-4,-5", {2}), ("3,4", None)])
def test_simulate_plot_names_states_and_ticks_modes(four_cell_result, tmp_path, saved_figures,
                                                    capsys, x0, modes):
    system, result = four_cell_result
    saved_figures.clear()
    plot = tmp_path / "run.png"
    assert main(["simulate", str(system), str(result), "--x0", x0, "--steps", "40",
                 "--plot", str(plot)]) == 0
    assert plot.exists()
    (figure,) = saved_figures
    states, inputs, mode_axes = figure.axes
    legend = states.get_legend()
    assert legend is not None
    assert [t.get_text() for t in legend.get_texts()] == ["x1", "x2"]   # the file has none
    assert [t.get_text() for t in inputs.get_legend().get_texts()] == ["u1"]
    assert "state" in states.get_ylabel() and "step" in mode_axes.get_xlabel()
    assert "SDP2" in states.get_title() and "four_cell" in states.get_title()
    # Integer mode ticks: one per mode of the system (four), labelled by its index.
    ticks = mode_axes.get_yticks()
    assert np.array_equal(ticks, np.arange(4))
    assert [t.get_text() for t in mode_axes.get_yticklabels()] == ["0", "1", "2", "3"]
    ydata = mode_axes.get_lines()[0].get_ydata()
    visited = set(np.unique(ydata[np.isfinite(ydata)]).astype(int).tolist())
    assert visited <= {0, 1, 2, 3} and (modes is None or visited == modes)
    assert_legends_beside_the_data(figure)


def test_simulate_plot_shows_the_motion_with_the_files_names(tmp_path, saved_figures):
    """300 steps of the wall system settle in about 60: the time axis ends there, the input
    has its panel, the names are the file's, and the steps at the origin up to rounding
    (|x| ~ 1e-15, where the tie rule picks a cell) draw no mode switch."""
    from pwaqr_drake.fileio import load_system
    from pwaqr_drake.model.simulation import simulate_closed_loop
    from pwaqr_drake.result_file import load_result

    system_file = EXAMPLE.with_name("wall_contact.yaml")
    result, plot = tmp_path / "wall.npz", tmp_path / "wall.png"
    assert main(["synthesize", str(system_file), "--method", "SDP2*", "--out", str(result)]) == 0
    saved_figures.clear()
    assert main(["simulate", str(system_file), str(result), "--x0", "2.5,0", "--steps", "300",
                 "--plot", str(plot)]) == 0
    (figure,) = saved_figures
    states, inputs, mode_axes = figure.axes
    assert [t.get_text() for t in states.get_legend().get_texts()] == ["p", "v"]
    assert [t.get_text() for t in inputs.get_legend().get_texts()] == ["u"]
    (u_line,) = [line for line in inputs.get_lines() if line.get_label() == "u"]
    system = load_system(system_file)
    run = simulate_closed_loop(system.pwa, load_result(result).control_law(system.pwa),
                               [2.5, 0.0], 300, system.Q, system.R)
    np.testing.assert_allclose(u_line.get_ydata(), run.inputs[:, 0])
    # The axis ends where every later state and input is below 1e-3 of its largest.
    size = np.abs(run.states).max(axis=1) / np.abs(run.states).max()
    settled = np.flatnonzero(size >= 1e-3)[-1] + 1
    left, right = mode_axes.get_xlim()
    assert settled <= right < 0.5 * 300 and "not shown" in mode_axes.get_xlabel()
    ydata = mode_axes.get_lines()[0].get_ydata()
    tiny = size < 1e-9
    assert tiny.any() and np.isnan(ydata[tiny]).all() and np.isfinite(ydata[~tiny]).all()
    assert_legends_beside_the_data(figure)


def test_mpc_vs_sdp_plots_title_their_axes_and_keep_legends_beside(tmp_path, saved_figures):
    # Records of the shape the benchmark writes (numbers made up: only the drawing is tested).
    online = [mpc_vs_sdp.OnlineRecord("four_cell", "SDP2", None, None, None, 1e-5, 2e-5, (), 1.0)]
    online += [mpc_vs_sdp.OnlineRecord("four_cell", "MPC", n, "convex-hull", 4 * n, 1e-3 * n,
                                       2e-3 * n, (), 100.0 * n) for n in (5, 10, 20)]
    costs = [mpc_vs_sdp.CostRecord("four_cell", [[1, 2], [3, 4]], ("SDP1", "SDP2", "MPC"),
                                   [[10.0, 11.0, 9.5], [20.0, 21.0, 19.0]], [[30] * 3] * 2, 5,
                                   "SDP2")]
    paths = mpc_vs_sdp.plot(online, costs, None, tmp_path, "_test")
    assert [p.name for p in paths] == ["mpc_online_time_test.png", "mpc_cost_ratio_test.png"]
    for figure in saved_figures:
        (ax,) = figure.axes
        assert ax.get_title() and ax.get_xlabel() + ax.get_ylabel()
        assert_legends_beside_the_data(figure)
    online_axes = saved_figures[0].axes[0]
    assert online_axes.get_ylabel() == "online time per control step, median (s)"
    # Without cost records there is no cost figure (and no empty legend).
    saved_figures.clear()
    assert len(mpc_vs_sdp.plot(online, [], None, tmp_path, "_online")) == 1


def test_synthesis_scaling_plot_says_what_it_times(tmp_path, saved_figures):
    records = tuple(synthesis_scaling.ScalingRecord(
        solver="clarabel", pipeline=pipeline, num_modes=m, num_states=2 * m, num_inputs=1,
        num_transitions=m * m, build_time=0.01 * m, solve_time=0.1 * m, total_time=0.11 * m,
        passes=1, iterations=10, success=True, status="optimal", skipped=False)
        for pipeline in synthesis_scaling.PIPELINES for m in (2, 4, 8))
    assert synthesis_scaling.plot(records, tmp_path / "scaling.png").exists()
    (figure,) = saved_figures
    assert "SDP2 synthesis time" in figure.get_suptitle()
    assert figure.axes[0].get_ylabel().endswith("(s)")
    assert [ax.get_xlabel() for ax in figure.axes] == ["|S| (mode pairs)", "n (states)"]
    assert_legends_beside_the_data(figure)
