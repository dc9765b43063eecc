"""Box Valkyrie push envelopes, the plant runs: certified pushes and a measurement grid.

One controller along one push direction (:data:`~.push_search.PUSH_ANGLES`) on the 20-state
contact plant, through the Diagram a user builds
(:func:`~pwaqr_drake.systems.box_valkyrie.plant.build_push_recovery`, by
:func:`~.box_valkyrie.simulate_push`): every certified push (:data:`CERTIFIED_FRACTIONS` of
its certified envelope) and the pushes of a grid, recovery judged by
:func:`~.box_valkyrie.summarize_push` (settled, no uncovered event, never out of the
domain). A controller is made afresh for every run (:func:`measure`'s ``make``), so that an
MPC starts each push without a stored plan; an MPC's seconds per control step are kept
(:class:`StepTimes`).
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.framework import System

from ...model.control import PiecewiseAffineControlLaw
from ...records import CompactRepr
from ...systems.box_valkyrie.layout import BoxValkyrieParameters, push_direction
from ...systems.box_valkyrie.model import feet_only_bound, speed_limit
from .recovery import RECOVERY_STEPS, PushRun, largest_recovered, simulate_push

#: Fractions of a controller's certified envelope simulated on the plant per direction.
CERTIFIED_FRACTIONS = (0.25, 0.5, 0.75, 1.0)


def run_push(controller: System | PiecewiseAffineControlLaw, params: BoxValkyrieParameters,
             angle: float, speed: float, steps: int = RECOVERY_STEPS) -> PushRun:
    """:func:`simulate_push` of a push along ``angle`` at ``speed``, without the state log."""
    vx, vz = speed * push_direction(angle)
    return replace(simulate_push(controller, float(vx), params, steps, vertical=float(vz)),
                   plant_states=None)


def measurement_grid(params: BoxValkyrieParameters, angle: float, step: float) -> np.ndarray:
    """The pushes of the plant measurement along ``angle``: ``step`` to the domain's
    :func:`~pwaqr_drake.systems.box_valkyrie.model.speed_limit` by ``step`` (m/s)."""
    return np.round(np.arange(step, speed_limit(params, angle) + 1e-9, step), 3)


@dataclass(frozen=True, eq=False, repr=False)
class DirectionRuns(CompactRepr):
    """The plant runs of one controller along one push direction.

    Attributes
    ----------
    angle : float
    feet_only_bound : float
        :func:`~pwaqr_drake.systems.box_valkyrie.model.feet_only_bound` along the angle.
    certified : float
        The certified envelope along the angle.
    certified_runs : tuple of PushRun
        The pushes at :data:`CERTIFIED_FRACTIONS` of ``certified``.
    all_certified_recovered : bool
        Every one of them recovered without an uncovered event.
    grid_runs : tuple of PushRun
        The pushes of the measurement grid.
    measured : float
        The largest push of the certified pushes and the grid together below which every
        one of them recovered.
    """

    angle: float
    feet_only_bound: float
    certified: float
    certified_runs: tuple[PushRun, ...]
    all_certified_recovered: bool
    grid_runs: tuple[PushRun, ...]
    measured: float


class EnvelopeSummary:
    """The least envelopes over the :class:`DirectionRuns` of a controller (``directions``)."""

    directions: tuple[DirectionRuns, ...]

    @property
    def certified(self) -> float:
        """The least certified envelope over the directions."""
        return min(d.certified for d in self.directions)

    @property
    def measured(self) -> float:
        """The least measured envelope over the directions."""
        return min(d.measured for d in self.directions)

    @property
    def all_certified_recovered(self) -> bool:
        """Every certified push of every direction recovered on the plant."""
        return all(d.all_certified_recovered for d in self.directions)


@dataclass(frozen=True, eq=False, repr=False)
class StepTimes(CompactRepr):
    """Seconds per control step of an MPC over plant runs, in milliseconds.

    The first step of a run has no stored plan to shift (a full search over the mode
    sequences), so it is reported apart; ``median`` and ``p95`` are over the other steps.

    Attributes
    ----------
    median, p95, worst : float
    first_median, first_max : float
    steps, runs : int
    """

    median: float
    p95: float
    worst: float
    first_median: float
    first_max: float
    steps: int
    runs: int

    @classmethod
    def of(cls, runs: Sequence[Sequence[float]]) -> "StepTimes | None":
        """The statistics of per-run lists of step seconds (None without a step)."""
        runs = [np.asarray(r, dtype=float) * 1e3 for r in runs if len(r)]
        if not runs:
            return None
        later = np.concatenate([r[1:] for r in runs])
        first = np.array([r[0] for r in runs])
        if not later.size:
            later = np.full(1, np.nan)
        return cls(median=float(np.median(later)), p95=float(np.percentile(later, 95)),
                   worst=float(np.max(later)), first_median=float(np.median(first)),
                   first_max=float(np.max(first)), steps=int(later.size), runs=len(runs))


def measure(params: BoxValkyrieParameters, make: Callable[[], object],
            angles: Sequence[float], certified: Sequence[float], grid_step: float | None,
            progress: Callable[[], None] = lambda: None
            ) -> tuple[tuple[DirectionRuns, ...], list[list[float]]]:
    """Simulate a controller on the contact plant: every certified push
    (:data:`CERTIFIED_FRACTIONS` of ``certified`` per angle) and, unless ``grid_step`` is
    None, the pushes of :func:`measurement_grid`.

    ``make()`` returns a fresh controller (a law, or a System such as an
    :class:`~pwaqr_drake.drake.systems.MPCController`) for every run; ``progress()`` is called
    after each direction. Returns the directions and, for controllers with ``step_times``,
    the seconds of every run's steps.
    """
    directions, times = [], []

    def one(angle, speed):
        controller = make()
        run = run_push(controller, params, angle, speed)
        if hasattr(controller, "step_times"):
            times.append(list(controller.step_times))
        return run

    for angle, envelope in zip(angles, certified):
        speeds = [fraction * envelope for fraction in CERTIFIED_FRACTIONS if envelope > 0]
        certified_runs = tuple(one(angle, speed) for speed in speeds)
        grid = () if grid_step is None else measurement_grid(params, angle, grid_step)
        grid_runs = tuple(one(angle, speed) for speed in grid)
        # Over the certified pushes and the grid together (the runs record the push's x
        # component only, so the speeds are put back).
        measured = largest_recovered([replace(r, push=float(speed)) for r, speed in
                                      zip(certified_runs + grid_runs, [*speeds, *grid])])
        directions.append(DirectionRuns(
            angle=float(angle), feet_only_bound=feet_only_bound(params, angle),
            certified=float(envelope), certified_runs=certified_runs,
            all_certified_recovered=all(r.recovered for r in certified_runs),
            grid_runs=grid_runs, measured=float(measured)))
        progress()
    return tuple(directions), times
