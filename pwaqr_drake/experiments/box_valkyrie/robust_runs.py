"""Box Valkyrie: robustly certified pushes on perturbed plants, a Monte Carlo experiment.

Issue 27's measurement: the pushes a robustly certified controller certifies (fractions
:data:`~.push_runs.CERTIFIED_FRACTIONS` of its envelope in each direction of
:data:`~.push_search.PUSH_ANGLES`) run on the 20-state contact plant with bodies of the set it
is certified on (at its 16 corners and drawn from it) and disturbances of its box, random
(seeded per run) or adversarial (:class:`~pwaqr_drake.drake.disturbance.AdversarialDisturbance`:
at every step the vertex of the box that drives the tightest row of the planning model at the
predicted next state). The nominal certified MPC (certified on the nominal model only) runs
the same pushes on the same plants beside it: its failures are counted, not assumed.

The controllers are :class:`~.robust_contenders.Contender` s; by default
(:func:`default_blocks`) the robust certified MPC on the stated set
:data:`~pwaqr_drake.systems.box_valkyrie.uncertainty.SLIPPERY_UNCERTAINTY` (there the tube
MPC of :mod:`.robust_mpc` has no terminal set, so it is the one with the plant-side terminal
set, :mod:`.robust_dual`) and the robust no-contact PL law on the same set. A run
(:func:`~.push_runs.perturbed_run`) recovers when no uncovered plant event happens (a foot
slides or lifts, a hand slips, a reach, force, speed or limb-speed limit exceeded), the
controller has an input at every step and the CoM comes to rest; the runs go in batches (one
per direction and fraction) to an executor (:func:`~pwaqr_drake.experiments.sweep.run_tasks`:
Dask at the full size).
"""

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...drake.disturbance import AdversarialDisturbance, DisturbanceSource
from ...errors import MethodError, OptionError
from ...records import CompactRepr
from ...systems.box_valkyrie.layout import LAYOUTS, UNCOVERED_EVENTS, BoxValkyrieParameters
from ...systems.box_valkyrie.model import disturbance_set, make_system, planning_parameters
from ...systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY, UncertaintyIntervals
from ..contract import DEFAULT_SIZE, Size, experiment_size
from ..report import Row
from ..serialize import write_json
from ..sweep import run_tasks
from .push_runs import CERTIFIED_FRACTIONS, PlantRun, StepTimes, perturbed_run
from .push_search import PUSH_ANGLES
from .recovery import SETTLE_SPEED
from .robust_baseline import INSIDE, RATES, SPEED_STEPS
from .robust_contenders import (Contender, certified_part, describe_set, nominal_mpc,
                                robust_certified_mpc, robust_law)

__all__ = ["DISTURBANCES", "SIZES", "ContenderRuns", "MonteCarloResult", "MonteCarloSize",
           "RunsBlock", "default_blocks", "plant_runs", "rows", "run", "run_bodies"]

#: The disturbance policies of the runs.
DISTURBANCES = ("random", "adversarial")


@dataclass(frozen=True)
class MonteCarloSize:
    """How much :func:`run` does at one size.

    Attributes
    ----------
    name : str
    fractions : tuple of float
        Of each direction's certified envelope.
    angles : tuple of float
    corners : tuple of int or None
        Indices into :meth:`~pwaqr_drake.systems.box_valkyrie.uncertainty.
        UncertaintyIntervals.corners` (None: all 16).
    bodies : int
        Bodies per push in all: the distinct chosen corners, then bodies drawn from the set
        up to this count (a set with fixed parameters has fewer distinct corners).
    steps : int
        Plant steps per run.
    envelope_steps : int
        Bisection steps of the robust envelope.
    rates : tuple
        Robust invariance rates tried.
    terminal_search : tuple
        ``(steps, rung)`` of the nominal MPC's terminal no-contact SDP4
        (:func:`~.push_search.certified_envelope`).
    """

    name: str
    fractions: tuple
    angles: tuple
    corners: tuple | None
    bodies: int
    steps: int
    envelope_steps: int
    rates: tuple
    terminal_search: tuple


#: The sizes: ``full`` is 4 fractions x 6 directions x 42 bodies (the distinct corners, 16 on
#: the whole set, and bodies drawn up to 42) x 2 disturbance policies = 2016 runs per
#: controller; ``quick`` a subset in a minute (the corners of the least and largest ``k / m``
#: at the least friction, a drawn body: 3 bodies).
SIZES = {
    Size.QUICK: MonteCarloSize("quick", (0.5, 1.0), (0.0, 30.0, 180.0), (1, 2), 3, 100, 4,
                               (0.9,), (2, 0.25)),
    Size.FULL: MonteCarloSize("full", CERTIFIED_FRACTIONS, PUSH_ANGLES, None, 42, 100,
                              SPEED_STEPS, RATES, (2, 0.25)),
}


def run_bodies(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
               corners: Sequence[int] | None, count: int, seed: int = 0
               ) -> list[tuple[str, BoxValkyrieParameters]]:
    """The labelled bodies of the runs: the distinct chosen corners of the set (the first of
    equal ones), then bodies drawn from it (seeded) up to ``count`` in all.

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    corners : Sequence[int] or None
        Indices of :meth:`~UncertaintyIntervals.corners` (None: all).
    count : int
    seed : int, default 0
    """
    all_corners = intervals.corners(params)
    chosen = {}
    for i in range(len(all_corners)) if corners is None else corners:
        chosen.setdefault(all_corners[i], i)
    generator = np.random.default_rng(seed)
    return ([(f"corner {i}", body) for body, i in chosen.items()]
            + [(f"random {i}", intervals.sample(params, generator))
               for i in range(max(0, count - len(chosen)))])


def run_batch(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
              contenders: Sequence[Contender], pushes: Sequence[tuple],
              bodies: Sequence[tuple], steps: int, seed: int) -> list[list[PlantRun]]:
    """Per contender, the runs of one batch: every push (per contender ``(angle, speed)``),
    body and policy of :data:`DISTURBANCES`; the random source of run ``r`` is seeded
    ``(seed, r)``.

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    contenders : Sequence[Contender]
    pushes : Sequence[tuple]
        One ``(angle, speed)`` per contender.
    bodies : Sequence[tuple]
        ``(label, body)`` of :func:`run_bodies`.
    steps : int
    seed : int
    """
    W = disturbance_set(intervals)
    planning = make_system(planning_parameters(params, intervals))
    # The last step's disturbance is in the end state.
    settle = SETTLE_SPEED + np.sqrt(2.0) * intervals.disturbance
    out = []
    for contender, (angle, speed) in zip(contenders, pushes):
        runs = []
        for index, (_, body) in enumerate(bodies):
            for kind in DISTURBANCES if W is not None else ("none",):
                source = (None if W is None else
                          DisturbanceSource.random(W, params.time_step, seed * 10_000 + index)
                          if kind == "random" else AdversarialDisturbance(W, planning))
                runs.append(perturbed_run(contender.fresh(), params, angle, speed, body,
                                          source, steps, settle))
        out.append(runs)
    return out


@dataclass(frozen=True, eq=False, repr=False)
class ContenderRuns(CompactRepr):
    """What one contender did on the runs (:func:`plant_runs`).

    Attributes
    ----------
    name, certifies : str
    envelope : tuple of float
        Per direction (m/s).
    runs, recovered : int
    uncovered : dict
        Per event of ``UNCOVERED_EVENTS``, the runs in which it happened.
    uncovered_runs : int
        Runs with any uncovered event.
    no_plan_runs : int
        Runs stopped without an input.
    steps_without_plan : int
        The steps those runs lost (from the stop to the end).
    not_settled : int
        Runs without an event or a stop that did not come to rest.
    largest_offset : float
        The largest CoM position component at the end of a recovered run (m).
    failures : tuple of str
        The first few failed runs, in words.
    step_times : StepTimes or None
        Of an MPC, over every run: wall-clock ms per control step.
    cpu_times : StepTimes or None
        The same steps' CPU ms (this process's).
    planning_times, planning_cpu_times : StepTimes or None
        Wall and CPU ms of the steps that planned (for an MPC with a terminal phase, not the
        terminal law's steps; else every step).
    most_planned : int or None
        For an MPC with a terminal phase, the most steps a run planned (at most the horizon
        when the plant never leaves the terminal set); None otherwise.
    replanned_runs : int or None
        For an MPC with a terminal phase, the runs with a plan after a terminal step (the
        plant left the terminal set); None otherwise.
    seconds : float
    """

    name: str
    certifies: str
    envelope: tuple
    runs: int
    recovered: int
    uncovered: dict
    uncovered_runs: int
    no_plan_runs: int
    steps_without_plan: int
    not_settled: int
    largest_offset: float
    failures: tuple
    step_times: StepTimes | None
    cpu_times: StepTimes | None
    planning_times: StepTimes | None
    planning_cpu_times: StepTimes | None
    most_planned: int | None
    replanned_runs: int | None
    seconds: float


def summarize(contender: Contender, runs: Sequence[tuple[str, str, PlantRun]], steps: int,
              seconds: float) -> ContenderRuns:
    """The counts of one contender's runs (each with its body label and policy).

    Parameters
    ----------
    contender : Contender
    runs : Sequence[tuple[str, str, PlantRun]]
    steps : int
        Plant steps per run.
    seconds : float
        Its share of the run time.
    """
    plain = [run for _, _, run in runs]
    phased = [r for r in plain if r.planned_steps is not None]
    stopped = [r for r in plain if r.no_plan is not None]
    failures = tuple(
        f"{r.angle:g}° {r.speed:.3f} m/s, {label}, {kind}: "
        + (", ".join(r.uncovered) if r.uncovered else
           f"no plan at step {r.no_plan}" if r.no_plan is not None else "not at rest")
        for label, kind, r in runs if not r.recovered)
    return ContenderRuns(
        name=contender.name, certifies=contender.certifies, envelope=contender.envelope,
        runs=len(plain), recovered=sum(r.recovered for r in plain),
        uncovered={name: sum(name in r.uncovered for r in plain) for name in UNCOVERED_EVENTS},
        uncovered_runs=sum(bool(r.uncovered) for r in plain), no_plan_runs=len(stopped),
        steps_without_plan=sum(steps - r.no_plan for r in stopped),
        not_settled=sum(not r.settled and not r.uncovered and r.no_plan is None for r in plain),
        largest_offset=max((r.offset for r in plain if r.recovered), default=float("nan")),
        failures=failures[:10], step_times=StepTimes.of([r.step_times for r in plain]),
        cpu_times=StepTimes.of([r.cpu_times for r in plain]),
        planning_times=StepTimes.of([planning(r, r.step_times) for r in plain]),
        planning_cpu_times=StepTimes.of([planning(r, r.cpu_times) for r in plain]),
        most_planned=None if not phased else max(len(r.planned_steps) for r in phased),
        replanned_runs=None if not phased else sum(
            r.planned_steps != tuple(range(len(r.planned_steps))) for r in phased),
        seconds=seconds)


def planning(run: PlantRun, times: Sequence[float]) -> list[float]:
    """The entries of ``times`` (one per step of ``run``) at the steps that planned: all of
    them for an MPC without a terminal phase.

    Parameters
    ----------
    run : PlantRun
    times : Sequence[float]
    """
    return list(times) if run.planned_steps is None else [times[k] for k in run.planned_steps]


def plant_runs(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
               robust: Contender, others: Sequence[Contender], size: MonteCarloSize,
               executor=None, seed: int = 0) -> tuple[ContenderRuns, ...]:
    """Run the certified pushes of ``robust`` (:data:`~.robust_baseline.INSIDE` times each
    fraction of its envelope: an envelope is a supremum) with ``robust`` and each of
    ``others`` on the bodies of :func:`run_bodies` and the policies of :data:`DISTURBANCES`;
    one batch per direction and fraction on ``executor``.

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    robust : Contender
        Whose certified pushes are run; its angles are the size's.
    others : Sequence[Contender]
        Run on the same pushes.
    size : MonteCarloSize
    executor : Executor or dask Client, optional
    seed : int, default 0
    """
    contenders = (robust, *others)
    bodies = run_bodies(params, intervals, size.corners, size.bodies, seed)
    tasks = []
    for angle, envelope in zip(robust.angles, robust.envelope):
        for fraction in size.fractions:
            speed = INSIDE * fraction * envelope
            tasks.append((params, intervals, contenders, [(angle, speed)] * len(contenders),
                          bodies, size.steps, seed + len(tasks)))
    start = time.perf_counter()
    batches = run_tasks(run_batch, tasks, executor, description="robust_runs plant runs")
    seconds = time.perf_counter() - start
    kinds = DISTURBANCES if disturbance_set(intervals) is not None else ("none",)
    labels = [(label, kind) for label, _ in bodies for kind in kinds]
    return tuple(summarize(contender, [(*labels[i % len(labels)], run) for i, run in
                                       enumerate(r for batch in batches for r in batch[c])],
                           size.steps, seconds / len(contenders))
                 for c, contender in enumerate(contenders))


@dataclass(frozen=True, eq=False, repr=False)
class RunsBlock(CompactRepr):
    """One robust controller's certified pushes on the plants of the set it is certified on,
    with the nominal certified MPC on the same runs.

    Attributes
    ----------
    set : str
        The set in words (:func:`~.robust_contenders.describe_set`).
    intervals : UncertaintyIntervals
        What the bodies and disturbances are drawn from.
    note : str
        Why the set is not the whole stated one, if it is not.
    contenders : tuple of ContenderRuns
        The robust one first.
    """

    set: str
    intervals: UncertaintyIntervals
    note: str
    contenders: tuple


@dataclass(frozen=True, eq=False, repr=False)
class MonteCarloResult(CompactRepr):
    """What :func:`run` measured.

    Attributes
    ----------
    size : str
    layout : str
    stated : UncertaintyIntervals
        The stated set (:data:`~pwaqr_drake.systems.box_valkyrie.uncertainty.
        SLIPPERY_UNCERTAINTY`).
    bodies : int
        Bodies per push (corners and drawn).
    steps : int
    blocks : tuple of RunsBlock
    seconds, cpu_seconds : float
        The whole run (CPU time of this process: batches on Dask workers are not in it).
    load : str
        ``/proc/loadavg``'s 1, 5 and 15 minute averages at the end.
    json : Path
    """

    size: str
    layout: str
    stated: UncertaintyIntervals
    bodies: int
    steps: int
    blocks: tuple
    seconds: float
    cpu_seconds: float
    load: str
    json: Path


def load_average() -> str:
    """The 1, 5 and 15 minute load averages (``os.getloadavg``)."""
    return " ".join(f"{value:.2f}" for value in os.getloadavg())


def default_blocks(params: BoxValkyrieParameters, stated: UncertaintyIntervals,
                   size: MonteCarloSize) -> list[tuple[Contender, UncertaintyIntervals, str]]:
    """The robust controllers and the sets they run on: the robust certified MPC on
    ``stated`` (:func:`~.robust_contenders.robust_certified_mpc`: the nominal state's terminal
    set, or the plant-side one where that does not exist), or, where it refuses it
    (``MethodError``), on its friction and disturbance part
    (:func:`~.robust_contenders.certified_part`), the reason kept; the robust no-contact PL
    law on ``stated``.

    Parameters
    ----------
    params : BoxValkyrieParameters
    stated : UncertaintyIntervals
    size : MonteCarloSize
    """
    try:
        mpc = (robust_certified_mpc(params, stated, size.angles), stated, "")
    except MethodError as error:
        part = certified_part(params, stated)
        mpc = (robust_certified_mpc(params, part, size.angles), part,
               f"the robust MPC refuses the whole set ({error}); run on its friction and "
               "disturbance part")
    law = robust_law(params, stated, size.angles, size.envelope_steps, size.rates)
    return [mpc, (law, stated, "")]


def run(out_dir: Path | str, size: Size | str | MonteCarloSize = DEFAULT_SIZE, executor=None,
        robust: Sequence[tuple] | None = None) -> MonteCarloResult:
    """The Monte Carlo experiment on the slippery floor with
    :data:`~pwaqr_drake.systems.box_valkyrie.uncertainty.SLIPPERY_UNCERTAINTY`; writes
    ``out_dir/robust_runs.json``.

    Parameters
    ----------
    out_dir : path-like
    size : Size or str or MonteCarloSize
        A size of :data:`SIZES`, or one of the caller's.
    executor : Executor or dask Client, optional
        Runs the batches (one per direction and fraction).
    robust : sequence of (Contender, UncertaintyIntervals, str), optional
        The robust controllers, each with the set its runs are drawn from and a note;
        :func:`default_blocks` when omitted.
    """
    spec = size if isinstance(size, MonteCarloSize) else SIZES[experiment_size(size)]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start, cpu = time.perf_counter(), time.process_time()
    params, stated = LAYOUTS["slippery"], SLIPPERY_UNCERTAINTY
    robust = default_blocks(params, stated, spec) if robust is None else list(robust)
    for contender, _, _ in robust:
        if tuple(contender.angles) != tuple(spec.angles):
            raise OptionError(f"robust controllers must be certified on the size's directions "
                              f"{spec.angles}; got {contender.angles}")
    nominal = nominal_mpc(params, spec.angles, terminal_search=spec.terminal_search)
    blocks = tuple(RunsBlock(describe_set(intervals), intervals, note,
                             plant_runs(params, intervals, contender, [nominal], spec, executor))
                   for contender, intervals, note in robust)
    result = MonteCarloResult(
        size=spec.name, layout="slippery", stated=stated,
        bodies=spec.bodies,
        steps=spec.steps, blocks=blocks, seconds=time.perf_counter() - start,
        cpu_seconds=time.process_time() - cpu, load=load_average(),
        json=out_dir / "robust_runs.json")
    write_json(result.json, result)
    return result


def rows(result: MonteCarloResult) -> list[Row]:
    """The report rows: per block and contender its envelope, recoveries, uncovered events,
    runs without a plan and time per step; the run's time and load.

    Parameters
    ----------
    result : MonteCarloResult
    """
    name = f"robust_runs ({result.layout}, {result.size})"
    out = []
    for block in result.blocks:
        where = f"plants of {block.set}" + (f"; {block.note}" if block.note else "")
        for c in block.contenders:
            events = ", ".join(f"{k} {v}" for k, v in c.uncovered.items() if v) or "none"
            out.append(Row(name, f"{c.name}: certified envelope per direction (m/s)",
                           " / ".join(f"{v:.3f}" for v in c.envelope), None,
                           f"certified on {c.certifies}"))
            out.append(Row(name, f"{c.name}: runs recovered on perturbed plants",
                           f"{c.recovered}/{c.runs}", None,
                           f"{where}; uncovered events in {c.uncovered_runs} runs ({events}); "
                           f"{c.no_plan_runs} runs without a plan ({c.steps_without_plan} "
                           f"steps); {c.not_settled} not at rest; largest end offset "
                           f"{c.largest_offset * 1e3:.1f} mm"
                           + ("; first: " + c.failures[0] if c.failures else "")))
            if c.step_times is not None:
                t, cpu = c.step_times, c.cpu_times
                plan, plan_cpu = c.planning_times, c.planning_cpu_times
                out.append(Row(name, f"{c.name}: ms per control step, median / worst",
                               f"{t.median:.2f} / {max(t.worst, t.first_max):.2f}", None,
                               f"{t.steps + t.runs} steps of {t.runs} runs, wall clock; later "
                               f"steps p95 {t.p95:.2f}, worst {t.worst:.2f}; first step of a "
                               f"push (no plan to shift) median {t.first_median:.2f}, worst "
                               f"{t.first_max:.2f}; CPU median {cpu.median:.2f}, worst "
                               f"{max(cpu.worst, cpu.first_max):.2f}"))
                if c.most_planned is not None:
                    out.append(Row(name, f"{c.name}: ms per planning step, median / worst",
                                   f"{plan.median:.2f} / {max(plan.worst, plan.first_max):.2f}",
                                   None, f"the steps that planned (at most {c.most_planned} "
                                   f"per run, the others u = K x; {c.replanned_runs} runs "
                                   "planned again after the terminal law), wall clock; first "
                                   f"step median {plan.first_median:.2f}; CPU "
                                   f"median {plan_cpu.median:.2f} (first "
                                   f"{plan_cpu.first_median:.2f}), worst "
                                   f"{max(plan_cpu.worst, plan_cpu.first_max):.2f}"))
    out.append(Row(name, "runs per controller and block; bodies; steps; seconds (CPU); load",
                   f"{result.blocks[0].contenders[0].runs}; {result.bodies}; {result.steps}; "
                   f"{result.seconds:.0f} ({result.cpu_seconds:.0f}); {result.load}"))
    return out
