"""Figures of closed-loop runs that a reader can decode without the code: every axis says
what it shows (and its unit, where the system has one), every legend sits beside the data,
and integer quantities (modes) get integer ticks.

:func:`trajectory_figure` draws a :class:`~pwaqr_drake.model.simulation.Trajectory` (the
figure of ``pwaqr-drake simulate --plot``). :func:`legend_outside` is the placement the
package's figures share: to the right of the axes, so that it never covers a curve.
"""

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.ticker import MaxNLocator

from .model.pwa import OUTSIDE
from .model.simulation import Trajectory

#: Up to this many modes, the mode axis labels each mode; above, integer ticks only.
MAX_LABELLED_MODES = 12


def legend_outside(ax: Axes, **options) -> Legend:
    """The legend of ``ax`` to the right of it, outside the data area (its top aligned with
    the axes' top). ``options`` go to :meth:`~matplotlib.axes.Axes.legend`.

    Parameters
    ----------
    ax : Axes
    **options
    """
    return ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                     **options)


def trajectory_figure(trajectory: Trajectory, num_modes: int, title: str,
                      state_unit: str = "units of the system") -> Figure:
    """The states (top) and the mode (bottom) of ``trajectory`` against the step ``k``.

    Parameters
    ----------
    trajectory : Trajectory
    num_modes : int
        The system's number of modes; the mode axis shows ``0 .. num_modes - 1`` (and
        ``outside`` when the run left the domain).
    title : str
        What was run, e.g. ``"four_cell: SDP2 closed loop from x0 = [-4, -5]"``.
    state_unit : str
        The unit in the state axis label.

    Returns
    -------
    matplotlib.figure.Figure
        Not attached to pyplot (nothing is shown; call ``savefig``).
    """
    figure = Figure(figsize=(8, 5.5), layout="constrained")
    states, modes = figure.subplots(2, 1, sharex=True, height_ratios=(2, 1))
    steps = np.arange(len(trajectory.states))
    for i, series in enumerate(trajectory.states.T):
        states.plot(steps, series, marker=".", ms=3, label=f"$x_{{{i + 1}}}$")
    states.axhline(0.0, color="0.6", lw=0.6)
    states.set(ylabel=f"state ({state_unit})", title=title)
    legend_outside(states, title="state", fontsize="small")
    modes.step(steps, trajectory.modes, where="post", color="k")
    shown = sorted(set(range(num_modes)) | set(int(m) for m in trajectory.modes))
    if len(shown) <= MAX_LABELLED_MODES:
        modes.set_yticks(shown, ["outside" if m == OUTSIDE else str(m) for m in shown])
    else:
        modes.yaxis.set_major_locator(MaxNLocator(integer=True))
    modes.set(xlabel="step k", ylabel="mode i(k)", ylim=(min(shown) - 0.5, max(shown) + 0.5))
    return figure
