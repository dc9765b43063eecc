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


#: The time axis ends once the motion has settled: every later state (and input) below this
#: fraction of its largest magnitude in the run.
SETTLED_FRACTION = 1e-3
#: States below this fraction of the run's largest are at the origin up to rounding; their
#: cell (which the tie rule picks among the cells meeting there) is not drawn as a mode.
ROUNDING_FRACTION = 1e-9


def settled_step(trajectory: Trajectory, fraction: float = SETTLED_FRACTION) -> int:
    """The first step ``k`` from which every state and input is below ``fraction`` of its
    largest magnitude in the run (past the last step when the motion never settles).

    Parameters
    ----------
    trajectory : Trajectory
    fraction : float, default SETTLED_FRACTION
    """
    def relative(values):
        size = np.abs(values).max(axis=1) if values.size else np.zeros(len(values))
        return size / size.max() if size.size and size.max() > 0 else size

    size, steps = relative(trajectory.states), len(trajectory.inputs)
    size[:steps] = np.maximum(size[:steps], relative(trajectory.inputs))
    moving = np.flatnonzero(size >= fraction)
    return int(moving[-1]) + 1 if len(moving) else 0


def trajectory_figure(trajectory: Trajectory, num_modes: int, title: str,
                      state_unit: str = "units of the system",
                      state_names: tuple[str, ...] | None = None,
                      input_names: tuple[str, ...] | None = None) -> Figure:
    """The states (top), the inputs (middle) and the mode (bottom) of ``trajectory`` against
    the step ``k``, up to where the motion settles.

    The time axis ends a little after :func:`settled_step` (the label says how many steps
    are left out and why); a state at the origin up to rounding
    (:data:`ROUNDING_FRACTION`) gets no mode, as its cell there is the tie rule's pick, not
    a switch of the dynamics.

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
    state_names, input_names : tuple of str, optional
        The legend's names (a system file's ``states`` and ``inputs``); ``x1..``, ``u1..``
        when omitted.

    Returns
    -------
    matplotlib.figure.Figure
        Not attached to pyplot (nothing is shown; call ``savefig``).
    """
    n, m = trajectory.states.shape[1], trajectory.inputs.shape[1]
    state_names = state_names or tuple(f"x{i + 1}" for i in range(n))
    input_names = input_names or tuple(f"u{i + 1}" for i in range(m))
    figure = Figure(figsize=(8, 7), layout="constrained")
    states, inputs, modes = figure.subplots(3, 1, sharex=True, height_ratios=(2, 1.3, 1))
    total = len(trajectory.states) - 1
    shown = min(total, max(10, int(np.ceil(1.2 * settled_step(trajectory)))))
    steps = np.arange(len(trajectory.states))
    for name, series in zip(state_names, trajectory.states.T):
        states.plot(steps, series, marker=".", ms=3, label=name)
    states.axhline(0.0, color="0.6", lw=0.6)
    states.set(ylabel=f"state ({state_unit})", title=title)
    legend_outside(states, title="state", fontsize="small")
    for name, series in zip(input_names, trajectory.inputs.T):
        inputs.step(steps[:-1], series, where="post", label=name)
    inputs.axhline(0.0, color="0.6", lw=0.6)
    inputs.set(ylabel="input u(k)")
    legend_outside(inputs, title="input", fontsize="small")
    size = np.abs(trajectory.states).max(axis=1)
    drawn = np.where(size >= ROUNDING_FRACTION * max(size.max(), 1e-300),
                     trajectory.modes.astype(float), np.nan)
    modes.step(steps, drawn, where="post", color="k")
    labelled = sorted(set(range(num_modes)) | set(int(m) for m in trajectory.modes))
    if len(labelled) <= MAX_LABELLED_MODES:
        modes.set_yticks(labelled, ["outside" if m == OUTSIDE else str(m) for m in labelled])
    else:
        modes.yaxis.set_major_locator(MaxNLocator(integer=True))
    left_out = (f" (steps {shown + 1}-{total} not shown: the motion has settled, below "
                f"{SETTLED_FRACTION:g} of its largest)" if shown < total else "")
    modes.set(xlabel=f"step k{left_out}", ylabel="mode i(k)", xlim=(-0.5, shown + 0.5),
              ylim=(min(labelled) - 0.5, max(labelled) + 0.5))
    return figure
