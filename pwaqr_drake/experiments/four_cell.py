"""Section V-B: SDP1-SDP4 on the 4-cell system, costs and bounds from x0 = [-4, -5], fig. 5."""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..model.simulation import simulate_closed_loop
from ..records import CompactRepr
from ..synthesis.methods import get_method
from ..synthesis.pl import synthesize_pl
from ..systems import four_cell as system
from . import progress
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
    """Synthesize ``method`` (for ``x0`` where it needs one) and simulate it from ``x0``."""
    pwa = system.make_system()
    result = synthesize_pl(pwa, system.Q, system.R, method=method,
                           x0=x0 if get_method(method).needs_x0 else None)
    if not result.success:
        return MethodRun(method, False, result.message, None, None, result.gamma)
    trajectory = simulate_closed_loop(pwa, result.law, x0, STEPS, system.Q, system.R)
    return MethodRun(method, True, result.message, float(trajectory.cost),
                     float(result.cost_bound(x0)), result.gamma, trajectory.states)


def run(out_dir: Path | str, quick: bool = True) -> FourCellResult:
    """Every method of :data:`METHODS` from ``PAPER_X0``, and fig. 5 written to
    ``out_dir/four_cell_trajectories.png`` (``quick`` changes nothing here)."""
    runs = tuple(run_method(method) for method in progress.bar(METHODS, "SDP1-SDP4"))
    figure = Figure(figsize=(6, 5))
    axes = figure.add_subplot()
    for method_run in runs:
        if method_run.success:
            axes.plot(*method_run.states.T, marker=".", label=method_run.method)
    axes.axhline(0, color="gray", lw=0.5)
    axes.axvline(0, color="gray", lw=0.5)
    axes.set(xlabel="x1", ylabel="x2", title="4-cell system from x0 = [-4, -5] (fig. 5)")
    axes.legend()
    path = Path(out_dir) / "four_cell_trajectories.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    return FourCellResult(tuple(float(v) for v in system.PAPER_X0), runs, path)


def rows(result: FourCellResult) -> list[Row]:
    """The report rows of :mod:`pwaqr_drake.reproduce`: costs from x0 = [-4, -5] of
    SDP1-SDP4 and gamma, beside the paper's."""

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
