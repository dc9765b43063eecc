"""Section V-C: multi-contact push recovery of the box Valkyrie on its contact plant.

SDP2* (23) on (19)/(20) over all 16 mode pairs certifies a PL controller for the 4-mode PWA
model (:mod:`pwaqr_drake.systems.box_valkyrie.model`); the body, pushed to the right, is
then simulated on the contact plant (:class:`~pwaqr_drake.systems.box_valkyrie.plant.
BoxValkyriePlant`) against the no-contact LQR, and a run is recorded on Meshcat with
fig. 6-like stills.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import System

from ..drake.meshcat import record_to_html
from ..errors import MethodError, OutsideDomainError
from ..model.control import PiecewiseAffineControlLaw
from ..mpc.solution import MPCSolveError
from ..records import CompactRepr
from ..synthesis.pl import synthesize_pl
from ..synthesis.results import PLSynthesisResult
from ..systems.box_valkyrie.layout import (EVENT_NAMES, MODE_NAMES, NUM_INPUTS, NUM_PLANT_STATES,
                                           NUM_STATES, UNCOVERED_EVENTS, BoxValkyrieParameters,
                                           PlantState, PwaState, equilibrium, state_map)
from ..systems.box_valkyrie.meshcat import save_pose_sequence
from ..systems.box_valkyrie.model import cost_matrices, make_system, penetration_slabs
from ..systems.box_valkyrie.plant import build_push_recovery, implied_inputs, plant_step
from .baselines import free_mode_lqr
from .progress import stage
from .report import Row
from .serialize import write_json
from .sweep import run_tasks

#: A push is recovered when, within this many steps, the CoM is back within
#: SETTLE_POSITION of the origin with speed below SETTLE_SPEED and stays there, and no
#: event of UNCOVERED_EVENTS happened.
RECOVERY_STEPS = 200
SETTLE_POSITION = 0.01
SETTLE_SPEED = 0.01
#: Steps drawn in the fig. 6-like stills: the hand is on the wall at steps 1-2, which
#: fig. 6's sampling every 5 steps would miss.
POSE_STAMPS = (0, 1, 2, 5, 15, 30)


def synthesize(params: BoxValkyrieParameters = BoxValkyrieParameters(), method: str = "SDP2*",
               solver: str | None = None, refine: bool = True) -> PLSynthesisResult:
    """SDP2* (23) on (19)/(20) for the PWA model with all 16 pairs, the
    :func:`~pwaqr_drake.systems.box_valkyrie.model.penetration_slabs` and
    :func:`~pwaqr_drake.systems.box_valkyrie.model.cost_matrices`."""
    pwa = make_system(params)
    Q, R = cost_matrices(params)
    return synthesize_pl(pwa, Q, R, method=method, slabs=penetration_slabs(pwa),
                         solver=solver, refine=refine)


def no_contact_lqr(params: BoxValkyrieParameters = BoxValkyrieParameters()
                   ) -> PiecewiseAffineControlLaw:
    """The baseline: the LQR gain of mode 0 (no hand contact) applied in every cell."""
    return free_mode_lqr(make_system(params), *cost_matrices(params))


@dataclass(frozen=True, eq=False, repr=False)
class PushRun(CompactRepr):
    """One push-recovery run on the contact plant (:func:`simulate_push`).

    Attributes
    ----------
    push : float
        Initial CoM x-velocity (m/s).
    recovered : bool
        Settled (:data:`SETTLE_POSITION`, :data:`SETTLE_SPEED`), no event of
        :data:`UNCOVERED_EVENTS`, and the state never left the PWA domain.
    settle_steps : int or None
        First step after which the CoM stays settled; None if never.
    events : Mapping
        Per event of :data:`EVENT_NAMES`, the number of steps in which it happened
        (read-only).
    first_uncovered : (int, tuple of str) or None
        The first step with an uncovered event and their names.
    right_hand_contact_steps : int
        Logged steps with the right hand's p2 at or past its wall.
    left_hand_contact_steps : int
        The same for the left hand.
    max_com_x : float
    cost : float
        The cost (12) in PWA coordinates, with the inputs implied by the logged states.
    left_domain : int or None
        The step at which the controller had no input and the run stopped: the state left
        the PWA domain, where a PWA control law is undefined (OutsideDomainError), or an
        MPC found no plan (MPCSolveError); None if never.
    plant_states : ndarray, shape (T, 20), or None
        The logged plant states (None in :func:`push_sweep`'s runs).
    vertical_push : float
        Initial CoM z-velocity (m/s, up positive).
    """

    push: float
    recovered: bool
    settle_steps: int | None
    events: Mapping[str, float]
    first_uncovered: tuple[int, tuple[str, ...]] | None
    right_hand_contact_steps: int
    left_hand_contact_steps: int
    max_com_x: float
    cost: float
    left_domain: int | None
    plant_states: np.ndarray | None = field(default=None, repr=False, compare=False,
                                            metadata={"json": False})
    vertical_push: float = 0.0


def _initial_state(params, push, vertical=0.0):
    x0, _ = equilibrium(params)
    PlantState(x0).com_vx = push
    PlantState(x0).com_vz = vertical
    return x0


def simulate_push(controller: System | PiecewiseAffineControlLaw, push: float,
                  params: BoxValkyrieParameters = BoxValkyrieParameters(),
                  steps: int = RECOVERY_STEPS, meshcat: Meshcat | None = None,
                  vertical: float = 0.0) -> PushRun:
    """Push the body (initial CoM velocity ``(push, vertical)``, to the right for
    ``push > 0``) and simulate ``controller`` (a controller System or a law:
    :func:`~pwaqr_drake.systems.box_valkyrie.plant.build_push_recovery`) on the contact plant
    for ``steps`` steps; a run where the controller has no input stops there."""
    loop, plant, plant_logger, _ = build_push_recovery(controller, params, meshcat)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    plant.SetState(plant.GetMyMutableContextFromRoot(context),
                   _initial_state(params, push, vertical))
    left_domain = None
    try:
        simulator.AdvanceTo(steps * params.time_step)
    except (OutsideDomainError, MPCSolveError):
        # The law has no mode for the state (e.g. a bounce off the wall faster than
        # max_speed), or the MPC no plan: the push is not recovered; keep the states up to
        # there.
        left_domain = len(plant_logger.FindLog(context).data().T)
    states = plant_logger.FindLog(context).data().T
    plant_context = plant.GetMyContextFromRoot(context)
    if left_domain is not None:
        states = np.vstack([states, plant.get_output_port_x().Eval(plant_context)])
    events = plant.get_output_port_events().Eval(plant_context)
    return summarize_push(params, states, events, push, left_domain, vertical)


def summarize_push(params: BoxValkyrieParameters, states: np.ndarray, events: np.ndarray,
                   push: float, left_domain: int | None = None,
                   vertical: float = 0.0) -> PushRun:
    """The :class:`PushRun` of logged plant states (T, 20) and event counts."""
    Q, R = cost_matrices(params)
    T, t = state_map(params)
    pwa_states = states @ T.T + t
    inputs = implied_inputs(params, states)
    steps = np.array([plant_step(params, x, u)[1] for x, u in zip(states[:-1], inputs)])
    uncovered = [EVENT_NAMES.index(name) for name in UNCOVERED_EVENTS]
    flagged = np.flatnonzero(steps[:, uncovered].any(axis=1))
    first = None
    if flagged.size:
        step = int(flagged[0])
        first = (step, tuple(name for name in UNCOVERED_EVENTS
                             if steps[step, EVENT_NAMES.index(name)]))
    pwa_view = PwaState(pwa_states.T)
    away = ((np.maximum(np.abs(pwa_view.com_x), np.abs(pwa_view.com_z)) > SETTLE_POSITION)
            | (np.hypot(pwa_view.com_vx, pwa_view.com_vz) > SETTLE_SPEED))
    settle = None if away[-1] else (int(np.flatnonzero(away)[-1]) + 1 if away.any() else 0)
    cost = float(np.einsum("ka,ab,kb->", pwa_states[:-1], Q, pwa_states[:-1])
                 + np.einsum("ka,ab,kb->", inputs, R, inputs))
    plant_view = PlantState(states.T)
    return PushRun(
        push=float(push),
        recovered=bool(first is None and settle is not None and left_domain is None),
        settle_steps=settle,
        events=MappingProxyType(dict(zip(EVENT_NAMES, (float(v) for v in events)))),
        first_uncovered=first,
        right_hand_contact_steps=int(np.sum(plant_view.rhand_p2_x >= params.wall_x)),
        left_hand_contact_steps=int(np.sum(plant_view.lhand_p2_x <= -params.wall_x)),
        max_com_x=float(np.max(plant_view.com_x)),
        cost=cost,
        left_domain=left_domain,
        plant_states=states,
        vertical_push=float(vertical))


def push_sweep(law: PiecewiseAffineControlLaw, pushes: Sequence[float],
               params: BoxValkyrieParameters = BoxValkyrieParameters(),
               steps: int = RECOVERY_STEPS, executor=None,
               description: str = "push sweep") -> tuple[PushRun, ...]:
    """:func:`simulate_push` for every push, without the state logs; one task per push on
    ``executor`` (:func:`.sweep.run_tasks`: serial when omitted), with a bar."""
    return tuple(run_tasks(_sweep_run, [(law, float(push), params, steps) for push in pushes],
                           executor, description=description))


def _sweep_run(law, push, params, steps):
    """One task of :func:`push_sweep`."""
    return replace(simulate_push(law, push, params, steps), plant_states=None)


def largest_recovered(runs: Sequence[PushRun]) -> float:
    """The largest push of a sweep below which every push was recovered (0 if none)."""
    best = 0.0
    for run in sorted(runs, key=lambda r: r.push):
        if not run.recovered:
            break
        best = run.push
    return best


def shown_push(ours: Sequence[PushRun], baseline: Sequence[PushRun]) -> float:
    """The push of fig. 6: the smallest one of the sweep that ``ours`` recovers and the
    ``baseline`` does not (the largest recovered by ``ours`` if there is none; 0 if none)."""
    for a, b in sorted(zip(ours, baseline), key=lambda pair: pair[0].push):
        if a.recovered and not b.recovered:
            return a.push
    return largest_recovered(ours)


def record_push(controller: System | PiecewiseAffineControlLaw, push: float, path: str | Path,
                params: BoxValkyrieParameters = BoxValkyrieParameters(), steps: int = 60,
                meshcat: Meshcat | None = None) -> Path:
    """Record a push-recovery run of ``controller`` (a System or a law, as in
    :func:`simulate_push`) on Meshcat and write it as standalone HTML (the visualizer frames
    the camera on the walls)."""
    meshcat = Meshcat() if meshcat is None else meshcat
    loop, plant, _, _ = build_push_recovery(controller, params, meshcat)
    simulator = Simulator(loop.diagram)
    plant.SetState(plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()),
                   _initial_state(params, push))
    return record_to_html(meshcat, lambda: simulator.AdvanceTo(steps * params.time_step), path)


def push_grid(quick: bool) -> np.ndarray:
    """The pushes of the sweep (m/s): 0.2 to 2.0 by 0.2, or 0.1 to 2.0 by 0.05 (the same
    range, so that the quick sweep's largest recovered push is the full one's, rounded down
    to the coarser grid)."""
    return np.round(np.arange(0.2, 2.01, 0.2) if quick else np.arange(0.1, 2.01, 0.05), 3)


@dataclass(frozen=True, eq=False, repr=False)
class BoxValkyrieResult(CompactRepr):
    """What :func:`run` measured.

    Attributes
    ----------
    quick : bool
    num_plant_states, num_states, num_inputs, num_modes : int
        The plant's and the PWA model's layout (the paper: 20 states, 8 inputs, 4 modes).
    success, message, solver : bool, str, str
        SDP2*'s certificate and solver.
    build_time, solve_time : float
        SDP2*'s seconds (summed over its passes).
    pushes : tuple of float
    sdp2_star_runs, lqr_runs : tuple of PushRun
        The sweep (without state logs) for SDP2* and for the no-contact LQR.
    largest_recovered_sdp2_star, largest_recovered_lqr : float
    shown_push : float
        The push of the recording and the stills (:func:`shown_push`).
    shown_settle_steps : int or None
    meshcat_html, poses_png, json : Path
        The files written.
    """

    quick: bool
    num_plant_states: int
    num_states: int
    num_inputs: int
    num_modes: int
    success: bool
    message: str
    solver: str
    build_time: float
    solve_time: float
    pushes: tuple[float, ...]
    sdp2_star_runs: tuple[PushRun, ...]
    lqr_runs: tuple[PushRun, ...]
    largest_recovered_sdp2_star: float
    largest_recovered_lqr: float
    shown_push: float
    shown_settle_steps: int | None
    meshcat_html: Path
    poses_png: Path
    json: Path

    @property
    def most_right_hand_contact_steps(self) -> int:
        """The most steps with the right hand on the wall in SDP2*'s sweep."""
        return max(run.right_hand_contact_steps for run in self.sdp2_star_runs)


def run(out_dir: Path | str, quick: bool = True,
        params: BoxValkyrieParameters = BoxValkyrieParameters(),
        executor=None) -> BoxValkyrieResult:
    """Section V-C: SDP2*, push recovery of SDP2* vs. the no-contact LQR, the Meshcat
    recording and the fig. 6-like stills; ``executor`` runs the pushes of the sweeps
    (:func:`push_sweep`).

    Writes ``out_dir/box_valkyrie_meshcat.html``, ``out_dir/box_valkyrie_poses.png`` and
    ``out_dir/box_valkyrie.json``.

    Raises
    ------
    MethodError
        SDP2* did not return a certified controller.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stage("SDP2* on 16 mode pairs")
    result = synthesize(params)
    if not result.success:
        raise MethodError(f"SDP2* on the box Valkyrie failed: {result.message}")
    lqr = no_contact_lqr(params)
    pushes = push_grid(quick)
    sdp_runs = push_sweep(result.law, pushes, params, executor=executor,
                          description="SDP2* pushes")
    lqr_runs = push_sweep(lqr, pushes, params, executor=executor,
                          description="no-contact LQR pushes")
    show = shown_push(sdp_runs, lqr_runs) or float(pushes[0])
    stage("the shown push: stills and Meshcat recording")
    shown = simulate_push(result.law, show, params)
    poses = save_pose_sequence(params, shown.plant_states, out_dir / "box_valkyrie_poses.png",
                               stamps=POSE_STAMPS, controller="SDP2*")
    html = record_push(result.law, show, out_dir / "box_valkyrie_meshcat.html", params)
    outcome = BoxValkyrieResult(
        quick=bool(quick), num_plant_states=NUM_PLANT_STATES, num_states=NUM_STATES,
        num_inputs=NUM_INPUTS, num_modes=len(MODE_NAMES), success=result.success,
        message=result.message, solver=result.report.solver,
        build_time=result.report.build_time, solve_time=result.report.solve_time,
        pushes=tuple(float(p) for p in pushes), sdp2_star_runs=sdp_runs, lqr_runs=lqr_runs,
        largest_recovered_sdp2_star=largest_recovered(sdp_runs),
        largest_recovered_lqr=largest_recovered(lqr_runs), shown_push=float(show),
        shown_settle_steps=shown.settle_steps, meshcat_html=Path(html), poses_png=Path(poses),
        json=out_dir / "box_valkyrie.json")
    write_json(outcome.json, outcome)
    return outcome


def _grid_step(pushes):
    return float(np.round(np.min(np.diff(pushes)), 6)) if len(pushes) > 1 else 0.0


def rows(result: BoxValkyrieResult) -> list[Row]:
    """The report rows of :mod:`pwaqr_drake.reproduce`: SDP2* on the box Valkyrie, push
    recovery on the contact plant against the no-contact LQR, the Meshcat recording."""
    return [
        Row("box_valkyrie", "states / inputs / modes of the plant and the PWA model",
            f"plant {result.num_plant_states}/{result.num_inputs}, PWA {result.num_states}/"
            f"{result.num_inputs}/{result.num_modes}", "20/8/4", "see docs/box_valkyrie.md"),
        Row("box_valkyrie", "SDP2* (16 pairs) build / solve seconds",
            f"{result.build_time:.2f} / {result.solve_time:.1f}", None, result.solver),
        Row("box_valkyrie", "largest push recovered [m/s]: SDP2* / no-contact LQR",
            f"{result.largest_recovered_sdp2_star:g} / {result.largest_recovered_lqr:g}",
            note=f"on a grid of {_grid_step(result.pushes):g} m/s up to "
                 f"{max(result.pushes):g} m/s"),
        Row("box_valkyrie", "steps to settle (1 cm, 1 cm/s) at the shown push",
            result.shown_settle_steps, "about 30"),
        Row("box_valkyrie", "most steps with the right hand on the wall (SDP2* sweep)",
            result.most_right_hand_contact_steps, "hand contacts the wall",
            "a brief push (1-2 steps); see docs/box_valkyrie.md"),
        Row("box_valkyrie", "Meshcat recording", result.meshcat_html.name),
    ]
