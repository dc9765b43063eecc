"""Box Valkyrie push envelopes, the plant runs: certified pushes and a measurement grid.

One controller along one push direction (:data:`~.push_search.PUSH_ANGLES`) on the 20-state
contact plant, through the Diagram a user builds
(:func:`~pwaqr_drake.systems.box_valkyrie.plant.build_push_recovery`, by
:func:`~.box_valkyrie.simulate_push`): every certified push (:data:`CERTIFIED_FRACTIONS` of
its certified envelope) and the pushes of a grid, recovery judged by
:func:`~.box_valkyrie.summarize_push` (settled, no uncovered event, never out of the
domain). A controller is made afresh for every run (:func:`measure`'s ``make``), so that an
MPC starts each push without a stored plan; an MPC's seconds per control step are kept
(:class:`StepTimes`). :func:`perturbed_run` is one push on a perturbed plant (a body drawn
from an uncertainty set, a disturbance source), judged by the plant's own event counts.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import System

from ...drake.systems import MPCController
from ...errors import OutsideDomainError
from ...model.control import PiecewiseAffineControlLaw
from ...mpc.dual_mode import DualModeMPC
from ...mpc.solution import MPCSolveError
from ...records import CompactRepr
from ...systems.box_valkyrie.layout import (EVENT_NAMES, UNCOVERED_EVENTS, BoxValkyrieParameters,
                                            PwaState, from_pwa_state, push_direction,
                                            push_state, state_map)
from ...systems.box_valkyrie.model import feet_only_bound, speed_limit
from ...systems.box_valkyrie.plant import build_push_recovery
from .recovery import RECOVERY_STEPS, SETTLE_SPEED, PushRun, largest_recovered, simulate_push

#: Fractions of a controller's certified envelope simulated on the plant per direction.
CERTIFIED_FRACTIONS = (0.25, 0.5, 0.75, 1.0)


def run_push(controller: System | PiecewiseAffineControlLaw, params: BoxValkyrieParameters,
             angle: float, speed: float, steps: int = RECOVERY_STEPS) -> PushRun:
    """:func:`simulate_push` of a push along ``angle`` at ``speed``, without the state log.

    Parameters
    ----------
    controller : System or PiecewiseAffineControlLaw
    params : BoxValkyrieParameters
    angle, speed : float
    steps : int, default RECOVERY_STEPS
    """
    vx, vz = speed * push_direction(angle)
    return replace(simulate_push(controller, float(vx), params, steps, vertical=float(vz)),
                   plant_states=None)


def measurement_grid(params: BoxValkyrieParameters, angle: float, step: float) -> np.ndarray:
    """The pushes of the plant measurement along ``angle``: ``step`` to the domain's
    :func:`~pwaqr_drake.systems.box_valkyrie.model.speed_limit` by ``step`` (m/s).

    Parameters
    ----------
    params : BoxValkyrieParameters
    angle, step : float
    """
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
        """The statistics of per-run lists of step seconds (None without a step).

        Parameters
        ----------
        runs : Sequence[Sequence[float]]
        """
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
    after each direction. Returns the directions and, for an ``MPCController``, the seconds
    of every run's steps (its ``step_times``).

    Parameters
    ----------
    params : BoxValkyrieParameters
    make : Callable[[], object]
    angles, certified : Sequence[float]
    grid_step : float
    progress : Callable[[], None], default lambda: None
    """
    directions, times = [], []

    def one(angle, speed):
        controller = make()
        run = run_push(controller, params, angle, speed)
        if isinstance(controller, MPCController):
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


@dataclass(frozen=True, eq=False, repr=False)
class PlantRun(CompactRepr):
    """One push on a perturbed plant (:func:`perturbed_run`).

    Attributes
    ----------
    angle, speed : float
        The push (degrees, m/s).
    uncovered : tuple of str
        The events of :data:`~pwaqr_drake.systems.box_valkyrie.layout.UNCOVERED_EVENTS` that
        happened (a foot slides or lifts, a hand slips, a reach, force, speed or limb-speed
        limit exceeded), counted by the plant itself with its body and disturbance.
    no_plan : int or None
        The step at which the controller had no input and the run stopped (an MPC without a
        plan, a law outside its domain); None if never.
    settled : bool
        At the end the CoM speed is within ``settle_speed`` (a perturbed body rests at its own
        equilibrium, off the model's: the position is not judged, it is ``offset``).
    offset : float
        The largest CoM position component at the end (m, the model's coordinates).
    recovered : bool
        Settled, no uncovered event, a plan at every step.
    step_times : tuple of float
        The wall-clock seconds of each control step of an MPC (empty for a law).
    cpu_times : tuple of float
        The CPU seconds of the same steps.
    planned_steps : tuple of int or None
        For an MPC with a terminal phase (:class:`~pwaqr_drake.mpc.dual_mode.DualModeMPC`),
        the steps at which it planned (:func:`planned_steps`; the others applied the terminal
        law); None when every step plans.
    """

    angle: float
    speed: float
    uncovered: tuple[str, ...]
    no_plan: int | None
    settled: bool
    offset: float
    recovered: bool
    step_times: tuple[float, ...] = ()
    cpu_times: tuple[float, ...] = ()
    planned_steps: tuple[int, ...] | None = None


def planned_steps(controller: MPCController) -> tuple[int, ...] | None:
    """The steps at which ``controller`` planned, for a
    :class:`~pwaqr_drake.mpc.dual_mode.DualModeMPC` (None for an MPC without a terminal
    phase): its solves that searched mode sequences (a plan), not the terminal law's steps
    (which search none). After a push they are the first steps, at most the horizon; a plan
    after a terminal step means the plant left the terminal set.

    Parameters
    ----------
    controller : MPCController
    """
    if not isinstance(controller.mpc, DualModeMPC):
        return None
    return tuple(k for k, solution in enumerate(controller.solutions) if solution.sequences > 0)


def perturbed_run(controller: System | PiecewiseAffineControlLaw, params: BoxValkyrieParameters,
                  angle: float, speed: float, body: BoxValkyrieParameters,
                  disturbance: System | None, steps: int, settle_speed: float = SETTLE_SPEED
                  ) -> PlantRun:
    """Push along ``angle`` at ``speed`` and simulate ``controller`` for ``steps`` steps on the
    plant with ``body`` and ``disturbance`` (the Diagram of
    :func:`~pwaqr_drake.systems.box_valkyrie.plant.build_push_recovery`); a run where the
    controller has no input stops there.

    Parameters
    ----------
    controller : System or PiecewiseAffineControlLaw
        Fresh for the run (an MPC's stored plan and step times are its own).
    params : BoxValkyrieParameters
        The model's parameters (state map, initial equilibrium, limits).
    angle, speed : float
    body : BoxValkyrieParameters
        The body that moves.
    disturbance : System or None
        Feeds the plant's disturbance port (``build_push_recovery``'s ``disturbance``).
    steps : int
    settle_speed : float, default SETTLE_SPEED
        The largest CoM speed (m/s) at the end of a settled run; under a disturbance add its
        bound (the last step's ``w`` is in the end state).
    """
    loop, plant, logger, _ = build_push_recovery(controller, params, body=body,
                                                 disturbance=disturbance)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    plant.SetState(plant.GetMyMutableContextFromRoot(context),
                   from_pwa_state(params, push_state(angle, speed)))
    no_plan = None
    try:
        simulator.AdvanceTo(steps * params.time_step)
    except (OutsideDomainError, MPCSolveError):
        no_plan = len(logger.FindLog(context).data().T)
    counts = plant.get_output_port_events().Eval(plant.GetMyContextFromRoot(context))
    uncovered = tuple(name for name, count in zip(EVENT_NAMES, counts)
                      if count > 0 and name in UNCOVERED_EVENTS)
    T, t = state_map(params)
    end = PwaState(T @ plant.get_output_port_x().Eval(plant.GetMyContextFromRoot(context)) + t)
    settled = bool(np.hypot(end.com_vx, end.com_vz) <= settle_speed)
    mpc = loop.controller if isinstance(loop.controller, MPCController) else None
    return PlantRun(float(angle), float(speed), uncovered, no_plan, settled,
                    float(max(abs(end.com_x), abs(end.com_z))),
                    bool(settled and not uncovered and no_plan is None),
                    () if mpc is None else tuple(mpc.step_times),
                    () if mpc is None else tuple(mpc.cpu_times),
                    None if mpc is None else planned_steps(mpc))
