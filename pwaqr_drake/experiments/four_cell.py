"""Section V-B: SDP1-SDP4 on the 4-cell system, costs and bounds from x0 = [-4, -5], fig. 5."""

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..model.simulation import simulate_closed_loop
from ..plotting import legend_outside
from ..records import CompactRepr
from ..synthesis.methods import get_method
from ..synthesis.pl import synthesize_pl
from ..systems import four_cell as system
from . import progress
from .contract import DEFAULT_SIZE, Size, experiment_size
from .report import Row

#: The methods of Section V-B.
METHODS = ("SDP1", "SDP2", "SDP3", "SDP4")
#: Steps simulated: every certified closed loop is at machine zero well before.
STEPS = 300


@dataclass(frozen=True, eq=False, repr=False)
class MethodRun(CompactRepr):
    """One method synthesized on the 4-cell system and simulated from ``PAPER_X0``.

    Attributes
    ----------
    method : str
    success : bool
    message : str
    cost : float or None
        The cost (12) over :data:`STEPS` steps (None if not certified).
    bound : float or None
        The certified bound (14) from x0.
    gamma : float or None
        SDP1/SDP4's optimal gamma.
    states : ndarray, shape (STEPS + 1, 2), or None
    """

    method: str
    success: bool
    message: str
    cost: float | None
    bound: float | None
    gamma: float | None
    states: np.ndarray | None = field(default=None, repr=False, compare=False,
                                      metadata={"json": False})


@dataclass(frozen=True, eq=False, repr=False)
class FourCellResult(CompactRepr):
    """The runs of :data:`METHODS` from ``x0`` and the figure written."""

    x0: tuple[float, ...]
    runs: tuple[MethodRun, ...]
    figure: Path


def run_method(method: str, x0: np.ndarray = system.PAPER_X0) -> MethodRun:
    """Synthesize ``method`` (for ``x0`` where it needs one) and simulate it from ``x0``.

    Parameters
    ----------
    method : str
    x0 : ndarray, default system.PAPER_X0
    """
    pwa = system.make_system()
    result = synthesize_pl(pwa, system.Q, system.R, method=method,
                           x0=x0 if get_method(method).needs_x0 else None)
    if not result.success:
        return MethodRun(method, False, result.message, None, None, result.gamma)
    trajectory = simulate_closed_loop(pwa, result.law, x0, STEPS, system.Q, system.R)
    return MethodRun(method, True, result.message, float(trajectory.cost),
                     float(result.cost_bound(x0)), result.gamma, trajectory.states)


#: Line style per method in :func:`trajectories_figure`, in drawing order. SDP1 and SDP4
#: nearly coincide (as the paper notes), so each line is narrower than the ones drawn before
#: it and has its own dash and marker: every curve shows beside the ones on top of it.
METHOD_STYLES = {
    "SDP1": dict(color="tab:blue", linestyle="-", linewidth=5.0, alpha=0.45, marker=None),
    "SDP2": dict(color="tab:orange", linestyle="-", linewidth=2.2, marker="o", ms=4),
    "SDP3": dict(color="tab:green", linestyle="-.", linewidth=1.6, marker="s", ms=3),
    "SDP4": dict(color="tab:red", linestyle="--", linewidth=1.1, marker="x", ms=5),
}


def trajectories_figure(runs: Sequence[MethodRun], x0: np.ndarray = system.PAPER_X0
                        ) -> Figure:
    """Fig. 5: the closed-loop trajectories of ``runs`` from ``x0`` in the state plane
    (left) and their distance to the origin per step down to 1e-6 of the first (right, log
    scale), styled by
    :data:`METHOD_STYLES`; the legend is outside the axes.

    Parameters
    ----------
    runs : Sequence[MethodRun]
    x0 : ndarray, default system.PAPER_X0
    """
    figure = Figure(figsize=(11, 4.8), layout="constrained")
    plane, norms = figure.subplots(1, 2, width_ratios=(1.1, 1))
    order = list(METHOD_STYLES)
    for method_run in sorted((r for r in runs if r.success), key=lambda r: order.index(r.method)):
        style = METHOD_STYLES[method_run.method]
        plane.plot(*method_run.states.T, label=f"{method_run.method}: cost {method_run.cost:.2f}",
                   **style)
        distance = np.linalg.norm(method_run.states, axis=1)
        # Down to 1e-6 of |x0|: below it the runs only decay on, the way they already do.
        shown = distance >= 1e-6 * distance[0]
        norms.semilogy(np.flatnonzero(shown), distance[shown], **style)
    plane.plot(*x0, "ks", ms=7, label=f"$x_0$ = {np.asarray(x0).tolist()}")
    plane.axhline(0, color="gray", lw=0.5)
    plane.axvline(0, color="gray", lw=0.5)
    plane.set(xlabel="$x_1$ (dimensionless)", ylabel="$x_2$ (dimensionless)",
              title="state plane")
    norms.set(xlabel="step k", ylabel="$|x_k|$ (dimensionless, log scale)",
              title="distance to the origin")
    legend_outside(norms, title="controller (cost (12))", fontsize="small",
                   handles=plane.get_legend_handles_labels()[0])
    figure.suptitle(f"4-cell PWA system (fig. 5): SDP1-SDP4 closed loops from x0 = "
                    f"{np.asarray(x0).tolist()}")
    return figure


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE) -> FourCellResult:
    """Every method of :data:`METHODS` from ``PAPER_X0``, and fig. 5
    (:func:`trajectories_figure`) written to ``out_dir/four_cell_trajectories.png``
    (both sizes run the same).

    Parameters
    ----------
    out_dir : path-like
    size : Size or str
    """
    experiment_size(size)
    runs = tuple(run_method(method) for method in progress.bar(METHODS, "SDP1-SDP4"))
    path = Path(out_dir) / "four_cell_trajectories.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    trajectories_figure(runs).savefig(path, dpi=120)
    return FourCellResult(tuple(float(v) for v in system.PAPER_X0), runs, path)


def rows(result: FourCellResult) -> list[Row]:
    """The report rows of :mod:`pwaqr_drake.reproduce`: costs from x0 = [-4, -5] of
    SDP1-SDP4 and gamma, beside the paper's.

    Parameters
    ----------
    result : FourCellResult
    """

    rows = []
    for run in result.runs:
        if not run.success:
            rows.append(Row("four_cell", f"{run.method} cost from [-4, -5]", "FAILED",
                            system.PAPER_COSTS[run.method], run.message))
            continue
        note = ("feasibility SDP: solver dependent" if get_method(run.method).feasibility_only
                else "")
        rows.append(Row("four_cell", f"{run.method} cost from [-4, -5]", round(run.cost, 4),
                        system.PAPER_COSTS[run.method], note))
        rows.append(Row("four_cell", f"{run.method} certified bound from [-4, -5]",
                        round(run.bound, 4),
                        system.PAPER_GAMMA if get_method(run.method).needs_x0 else None))
    return rows
