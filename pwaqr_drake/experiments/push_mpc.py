"""Box Valkyrie push envelopes, the contact-aware certified MPC and the MIQP baseline.

The certified MPC (:class:`~pwaqr_drake.mpc.certified.CertifiedMPC`) plans on the 4-mode
model with every constraint row tightened by :data:`MARGIN` (``docs/math.md``), over all mode
sequences of its horizon, into a terminal set made from the best certified no-contact SDP4
(:func:`~pwaqr_drake.mpc.terminal.subsystem_terminal`: that controller is certified on
:func:`~.push_search.no_contact_system`, its sublevel set is cut by the tightened no-contact
cell). Its certified region is its feasible set
(:class:`~pwaqr_drake.mpc.feasible_set.MPCFeasibleSet`); the certified envelope along a push
direction is ``largest_scaling`` of the push. On the plant it runs as an
:class:`~pwaqr_drake.drake.systems.MPCController` in the Diagram of
:func:`~pwaqr_drake.systems.box_valkyrie.plant.build_push_recovery`, a fresh (reset) MPC per
push (:func:`.push_runs.measure`).

:func:`margin_regression` plans the same pushes without the margin (``margin=0``), to show
what it is for; :func:`miqp_baseline` runs the hybrid MPC (a mixed-integer QP per step,
Drake's branch and bound) on a few pushes with a time cap per step.
"""

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..drake.systems import MPCController
from ..mpc.certified import CertifiedMPC
from ..mpc.hybrid import HybridMPC
from ..mpc.terminal import subsystem_terminal
from ..records import CompactRepr
from ..systems.box_valkyrie.layout import BoxValkyrieParameters
from ..systems.box_valkyrie.model import input_bounds, make_system
from .box_valkyrie import PushRun
from .push_runs import (CERTIFIED_FRACTIONS, DirectionRuns, EnvelopeSummary, StepTimes, measure,
                        run_push)
from .push_search import CertifiedEnvelope, costs, no_contact_system, push_state

#: The planning margin of the certified MPC (every constraint row tightened by it).
MARGIN = 1e-4
#: The MIQP baseline: seconds allowed per control step (Drake's branch and bound returns its
#: incumbent at the cap), relative gap, input bound (m/s per limb axis; the MIQP splits the
#: inputs per mode and needs one where the layout sets no limb limit).
MIQP_TIME_CAP = 2.0
MIQP_GAP = 1e-2
MIQP_INPUT_LIMIT = 5.0
#: Plant steps of an MIQP run (3 s, against :data:`~.box_valkyrie.RECOVERY_STEPS` for the
#: others: each step may take the whole cap); recovered means settled within them.
MIQP_STEPS = 60


def certified_mpc(params: BoxValkyrieParameters, terminal: CertifiedEnvelope, horizon: int,
                  margin: float = MARGIN) -> CertifiedMPC:
    """The contact-aware certified MPC of a layout: the 4-mode model, horizon ``horizon``,
    the cost that ``terminal`` (a certified no-contact SDP4 of :func:`.push_search.
    certified_envelope`) certifies, its sublevel set as the terminal set, the layout's limb
    limit (:func:`~pwaqr_drake.systems.box_valkyrie.model.input_bounds`) as input bounds, and
    every row tightened by ``margin``."""
    pwa = make_system(params)
    Q, R = costs(params)[terminal.cost]
    bounds = input_bounds(params)
    piece = subsystem_terminal(pwa, terminal.result, no_contact_system(params), mode=0,
                               margin=margin, input_bounds=bounds)
    return CertifiedMPC(pwa, [piece], horizon, Q, R, input_bounds=bounds, margin=margin)


def controller_of(mpc: CertifiedMPC | HybridMPC) -> Callable[[], MPCController]:
    """``make()`` for :func:`.push_runs.measure`: a new controller System for ``mpc`` (it
    resets a certified MPC's stored plan when the simulation initializes, so every push
    starts without one)."""
    return lambda: MPCController(mpc)


@dataclass(frozen=True, eq=False, repr=False)
class MPCEnvelope(EnvelopeSummary, CompactRepr):
    """The certified MPC of one layout and horizon: certified and measured envelopes.

    Attributes
    ----------
    name : str
    horizon : int
    margin : float
    limbs : bool
        The layout's limb speed limit is imposed (input bounds).
    terminal_level : float
        The level of the terminal set (``V <= level`` on the tightened no-contact cell).
    terminal_pushes : tuple of float
        Per angle, the largest push in the terminal set itself (the MPC with N = 0).
    covering : tuple of tuple
        Per angle, the mode sequences (``s_0 .. s_{N-1}``, terminal piece) whose feasible
        sets cover the pushes up to the certified envelope
        (:meth:`~pwaqr_drake.mpc.feasible_set.MPCFeasibleSet.covering_sequences`).
    directions : tuple of DirectionRuns
    step_times : StepTimes or None
        Over every plant run of ``directions``.
    build_seconds, envelope_seconds : float
        Building the MPC (condensing every sequence's QP), and the certified envelopes.
    """

    name: str
    horizon: int
    margin: float
    limbs: bool
    terminal_level: float
    terminal_pushes: tuple[float, ...]
    covering: tuple[tuple, ...]
    directions: tuple[DirectionRuns, ...]
    step_times: StepTimes | None
    build_seconds: float
    envelope_seconds: float


def terminal_pushes(mpc: CertifiedMPC, angles: Sequence[float]) -> tuple[float, ...]:
    """Per angle, the largest ``t`` with the push ``t d`` in the terminal set of
    ``mpc.problem.pieces[0]`` (a convex set containing 0: the ellipsoid's and the rows' limits)."""
    piece = mpc.problem.pieces[0]
    limits = []
    for angle in angles:
        d = push_state(angle, 1.0)
        rate = piece.H @ d
        rows = piece.h[rate > 0] / rate[rate > 0]
        level = np.inf if piece.level is None else np.sqrt(piece.level / (d @ piece.P @ d))
        limits.append(float(min(level, np.min(rows, initial=np.inf))))
    return tuple(limits)


def mpc_envelope(params: BoxValkyrieParameters, terminal: CertifiedEnvelope, horizon: int,
                 angles: Sequence[float], grid_step: float | None,
                 progress: Callable[[], None] = lambda: None,
                 margin: float = MARGIN) -> MPCEnvelope:
    """Build the certified MPC, its certified envelope per angle (``largest_scaling`` of
    its feasible set) and its plant runs (:func:`.push_runs.measure`)."""
    start = time.perf_counter()
    mpc = certified_mpc(params, terminal, horizon, margin)
    built = time.perf_counter()
    region = mpc.feasible_set()
    certified, covering = [], []
    for angle in angles:
        certified.append(float(region.largest_scaling(push_state(angle, 1.0))))
        covering.append(tuple(interval.sequence for interval in
                              region.covering_sequences(push_state(angle, 1.0))))
    enveloped = time.perf_counter()
    directions, times = measure(params, controller_of(mpc), angles, certified, grid_step,
                                progress)
    return MPCEnvelope(
        name=f"certified MPC N={horizon}", horizon=int(horizon), margin=float(margin),
        limbs=input_bounds(params) is not None,
        terminal_level=float(mpc.problem.pieces[0].level),
        terminal_pushes=terminal_pushes(mpc, angles), covering=tuple(covering),
        directions=directions,
        step_times=StepTimes.of(times), build_seconds=built - start,
        envelope_seconds=enveloped - built)


@dataclass(frozen=True, eq=False, repr=False)
class MarginRegression(CompactRepr):
    """The certified pushes of an :class:`MPCEnvelope` planned without the margin.

    Attributes
    ----------
    horizon : int
    runs : int
    recovered : int
    failures : tuple of (float, float, str)
        Per failed push: angle, speed and what happened (the first uncovered event, or the
        step at which the MPC had no plan).
    """

    horizon: int
    runs: int
    recovered: int
    failures: tuple[tuple[float, float, str], ...]


def margin_regression(params: BoxValkyrieParameters, terminal: CertifiedEnvelope,
                      envelope: MPCEnvelope) -> MarginRegression:
    """The certified pushes of ``envelope`` (planned with its margin) run by the same MPC
    planned on the untightened model (``margin=0``, the terminal level at 0 too)."""
    mpc = certified_mpc(params, terminal, envelope.horizon, margin=0.0)
    angles = [d.angle for d in envelope.directions]
    directions, _ = measure(params, controller_of(mpc), angles,
                            [d.certified for d in envelope.directions], None)
    failures = []
    for direction in directions:
        for fraction, run in zip(CERTIFIED_FRACTIONS, direction.certified_runs):
            if not run.recovered:
                failures.append((direction.angle, fraction * direction.certified, failure(run)))
    runs = sum(len(d.certified_runs) for d in directions)
    return MarginRegression(envelope.horizon, runs, runs - len(failures), tuple(failures))


def failure(run: PushRun) -> str:
    """Why a run did not recover, in words."""
    if run.first_uncovered is not None:
        step, names = run.first_uncovered
        return f"{', '.join(names)} at step {step}"
    if run.left_domain is not None:
        return f"no plan at step {run.left_domain}"
    return "not settled"


@dataclass(frozen=True, eq=False, repr=False)
class MIQPBaseline(CompactRepr):
    """The hybrid MPC (MIQP, Drake's branch and bound) on a few pushes.

    Attributes
    ----------
    horizon : int
    time_cap, gap, input_limit : float
        Seconds allowed per step, relative gap, ``|u| <=`` bound.
    pushes : tuple of (float, float)
        Angle and speed of each push.
    runs : tuple of PushRun
    step_times : StepTimes or None
    proven : float
        The fraction of steps whose plan the branch and bound proved optimal (to ``gap``).
    steps : int
        Plant steps per run (:data:`MIQP_STEPS`).
    """

    horizon: int
    time_cap: float
    gap: float
    input_limit: float
    pushes: tuple[tuple[float, float], ...]
    runs: tuple[PushRun, ...]
    step_times: StepTimes | None
    proven: float
    steps: int = MIQP_STEPS


def miqp_baseline(params: BoxValkyrieParameters, terminal: CertifiedEnvelope, horizon: int,
                  pushes: Sequence[tuple[float, float]],
                  progress: Callable[[], None] = lambda: None) -> MIQPBaseline:
    """:class:`~pwaqr_drake.mpc.hybrid.HybridMPC` at ``horizon`` with the terminal cost
    ``V`` of ``terminal`` (the no-contact SDP4, without its terminal set: the MIQP takes a
    polyhedral one), the layout's limb limit or :data:`MIQP_INPUT_LIMIT`, at most
    :data:`MIQP_TIME_CAP` seconds per step, on ``pushes`` (angle, speed)."""
    pwa = make_system(params)
    Q, R = costs(params)[terminal.cost]
    bounds = input_bounds(params)
    limit = MIQP_INPUT_LIMIT if bounds is None else float(bounds[1][0])
    mpc = HybridMPC(pwa, horizon, Q, R, terminal_cost=terminal.result.P[0],
                    input_bounds=(-limit * np.ones(pwa.num_inputs),
                                  limit * np.ones(pwa.num_inputs)),
                    solver="bnb", time_limit=MIQP_TIME_CAP, gap=MIQP_GAP, warm_start=False)
    runs, times, proven = [], [], []
    for angle, speed in pushes:
        controller = controller_of(mpc)()
        runs.append(run_push(controller, params, angle, speed, MIQP_STEPS))
        times.append(list(controller.step_times))
        proven += [bool(s.optimal) for s in controller.solutions]
        progress()
    return MIQPBaseline(int(horizon), MIQP_TIME_CAP, MIQP_GAP, limit,
                        tuple((float(a), float(s)) for a, s in pushes), tuple(runs),
                        StepTimes.of(times), float(np.mean(proven)) if proven else float("nan"))
