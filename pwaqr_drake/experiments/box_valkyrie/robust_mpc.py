"""Box Valkyrie: the robust certified MPC (tube MPC) on an uncertainty set, its robust envelopes.

:func:`robust_mpc` builds a :class:`~pwaqr_drake.mpc.robust.RobustCertifiedMPC` for a layout
and an :class:`~pwaqr_drake.systems.box_valkyrie.uncertainty.UncertaintyIntervals`: the plan
is made on the model of :func:`~pwaqr_drake.systems.box_valkyrie.model.planning_parameters`
(cones at the least friction, force bounds at the largest stiffness), its rows moved in by the
error tube of the set (:mod:`pwaqr_drake.mpc.tube`; with ``error_bound`` the plans keep their
own model error in a box, ``docs/math.md``, "State-dependent error bounds"), and the terminal
set is the robust invariant polytope of the no-contact LQR of :func:`terminal_law`
(:mod:`pwaqr_drake.mpc.tube_terminal`). The robust envelope along a push direction is
``largest_scaling`` of its feasible set; :func:`plant_runs` re-checks on the 20-state plant.

:func:`run` reports, per part of the set (:func:`~.robust_baseline.parts`: friction,
stiffness, mass, disturbance, friction with the disturbance, all), the robust envelope per
push direction or, where no robust terminal set exists, what binds
(:func:`~pwaqr_drake.mpc.tube_terminal.terminal_demand`) and the largest shares certified
without and with the error bound :data:`ERROR_SPLIT`; beside it the nominal MPC, the robust
no-contact envelope (:func:`~.robust_baseline.robust_envelope`), and the step times of closed
loops on the vertex models with the set's disturbances.
"""

import dataclasses
import itertools
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...errors import MethodError
from ...model.control import lqr
from ...model.tighten import planning_cells
from ...mpc.problem import input_rows
from ...mpc.robust import RobustCertifiedMPC
from ...mpc.tube import ErrorTube
from ...mpc.tube_terminal import terminal_demand
from ...systems.box_valkyrie.layout import (COM, HAND_X, UNCOVERED_EVENTS, EVENT_NAMES, VEL,
                                            BoxValkyrieParameters, LAYOUTS, from_pwa_state,
                                            push_state, state_map, state_names)
from ...systems.box_valkyrie.plant import plant_step
from ...systems.box_valkyrie.model import (input_bounds, make_system, planning_parameters,
                                           push_costs, uncertain_system)
from ...systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY, UncertaintyIntervals
from ..contract import DEFAULT_SIZE, Measurement, Size, experiment_size
from ..report import Row
from ..serialize import write_json
from .push_search import PUSH_ANGLES
from .robust_baseline import disturbance_policies, parts, robust_envelope

__all__ = ["ERROR_SPLIT", "HORIZON", "PENETRATION_WEIGHT", "closed_loop_times", "envelope",
           "largest_bound", "largest_fraction", "split_fraction", "VERTICAL_RATIO",
           "part_row", "plant_runs", "robust_mpc", "run", "rows", "scaled", "terminal_law"]

#: The horizon of the robust MPC (the nominal MPC certifies 2.0 m/s at it on the slippery floor).
HORIZON = 3
#: The cost key of :func:`~pwaqr_drake.systems.box_valkyrie.model.push_costs`.
COST = "foot shear 1e+05"
#: The weight (per m^2) of each hand's penetration ``com_x + hand_x`` added to ``Q`` in the
#: terminal LQR: with ``Q`` alone the LQR keeps the hands' offsets from the moving CoM, so a
#: CoM error walks the hands into their walls; with it the hands hold still in the world, where
#: the CoM error does not reach the contact rows.
PENETRATION_WEIGHT = 1e3
#: Closed-loop steps per push of :func:`closed_loop_times`.
STEPS = 40
#: Bisection steps of :func:`largest_fraction`.
FRACTION_STEPS = 6
#: The (horizontal, vertical) fractions of the state-dependent error bound
#: (:func:`split_fraction`) that :func:`run` measures beside the whole-cell tube.
ERROR_SPLIT = (0.45, 0.15)
#: The vertical fraction of the error bound over the horizontal one in :func:`largest_bound`.
VERTICAL_RATIO = 1.0 / 3.0


def terminal_law(params: BoxValkyrieParameters, Q: np.ndarray, R: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``(K, P)``: the LQR of the no-contact mode of ``params``'s model for ``Q`` plus
    :data:`PENETRATION_WEIGHT` on each hand's penetration. ``P`` solves the Riccati equation of
    the larger cost, so ``A_T'P A_T - P + Q + K'R K <= 0``: it is a terminal cost for ``Q``.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The planning parameters.
    Q, R : ndarray
    """
    pwa = make_system(params)
    weighted = np.array(Q, dtype=float)
    for hand in HAND_X.values():
        a = np.zeros(pwa.num_states)
        a[COM[0]], a[hand] = 1.0, 1.0
        weighted += PENETRATION_WEIGHT * np.outer(a, a)
    law = lqr(pwa.A[0], pwa.B[0], weighted, R)
    return law.K, law.P


def robust_mpc(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
               horizon: int = HORIZON, **options) -> RobustCertifiedMPC:
    """The robust certified MPC of a layout on ``intervals`` (module docstring).

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters (e.g. ``LAYOUTS["slippery"]``).
    intervals : UncertaintyIntervals
    horizon : int, default HORIZON
    **options
        Passed to :class:`~pwaqr_drake.mpc.robust.RobustCertifiedMPC` (``margin``,
        ``first_step``, ``search``, ``error_bound``); ``error_split=(horizontal, vertical)``
        is the ``error_bound`` of :func:`split_fraction`.
    """
    options = _resolved(params, intervals, options)
    planned = planning_parameters(params, intervals)
    Q, R = push_costs(planned)[COST]
    K, P = terminal_law(planned, Q, R)
    return RobustCertifiedMPC(uncertain_system(params, intervals), K, P, horizon, Q, R,
                              input_bounds=input_bounds(planned), **options)


def _resolved(params, intervals, options):
    """``options`` with an ``error_split`` turned into its ``error_bound``."""
    options = dict(options)
    split = options.pop("error_split", None)
    if split is not None:
        options["error_bound"] = split_fraction(params, intervals, *split)
    return options


def split_fraction(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
                   horizontal: float, vertical: float) -> np.ndarray:
    """The per-coordinate ``error_bound`` fractions (:meth:`~pwaqr_drake.mpc.tube.ErrorTube.
    fraction_bound`) with ``vertical`` for the coordinates of the error subspace that point
    mostly along the vertical CoM position or velocity and ``horizontal`` for the others: the
    vertical error is what the terminal polytope's foot reach rows must absorb, the horizontal
    one (the hands' forces) what the pushes need.

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    horizontal, vertical : float
        In ``(0, 1]``.
    """
    planned = planning_parameters(params, intervals)
    uncertain = uncertain_system(params, intervals)
    basis = ErrorTube(uncertain, input_rows(input_bounds(planned), uncertain.nominal.num_inputs)
                      ).error_subspace()
    up = {COM[1], VEL[1]}
    return np.array([vertical if int(np.argmax(np.abs(column))) in up else horizontal
                     for column in basis.T])


def envelope(mpc: RobustCertifiedMPC, angles: Sequence[float] = PUSH_ANGLES) -> tuple:
    """Per angle, the largest push speed in the feasible set of ``mpc`` (m/s).

    Parameters
    ----------
    mpc : RobustCertifiedMPC
    angles : Sequence[float], default PUSH_ANGLES
    """
    region = mpc.feasible_set()
    return tuple(float(region.largest_scaling(push_state(angle, 1.0))) for angle in angles)


def closed_loop_times(mpc: RobustCertifiedMPC, speeds: Sequence[float],
                      angles: Sequence[float] = PUSH_ANGLES, fractions=(0.999, 0.5),
                      steps: int = STEPS, seed: int = 0) -> dict:
    """Closed loops of ``mpc`` on its set: from ``fraction * speed`` along each angle, each step
    on a random convex combination of the vertex models of the plant's mode with a random
    disturbance of the set; every step must have a plan and keep the domain.

    Returns the runs, the steps without a plan or outside the domain, and the wall and CPU
    time per step after the first of each run and the wall time of the first steps (ms:
    median, 95th percentile, max), with the load average.

    Parameters
    ----------
    mpc : RobustCertifiedMPC
    speeds : Sequence[float]
        Per angle, the robust envelope.
    angles : Sequence[float], default PUSH_ANGLES
    fractions : tuple, default (0.999, 0.5)
    steps : int, default STEPS
    seed : int, default 0
    """
    uncertain, rng = mpc.uncertain, np.random.default_rng(seed)
    pwa, W = uncertain.nominal, uncertain.disturbance
    wall, cpu, first, failures, runs = [], [], [], 0, 0
    for angle, speed in zip(angles, speeds):
        for fraction in fractions:
            x = push_state(angle, fraction * speed)
            mpc.reset()
            runs += 1
            for k in range(steps):
                start, clock = time.perf_counter(), time.process_time()
                solution = mpc.solve_receding(x)
                # The first step of a run has no stored plan to start from: apart.
                (first if k == 0 else wall).append(time.perf_counter() - start)
                if k > 0:
                    cpu.append(time.process_time() - clock)
                if not solution.success:
                    failures += 1
                    break
                models = uncertain.vertices[pwa.mode_of(x)]
                weights = rng.dirichlet(np.ones(len(models)))
                A, B, c = (sum(w * part for w, part in zip(weights, matrices))
                           for matrices in zip(*models))
                x = A @ x + B @ solution.inputs[0] + c
                if W is not None:
                    x = x + W.matrix @ W.sample(rng, 1)[0]
                if not pwa.domain.PointInSet(x, 1e-9):
                    failures += 1
                    break
    load = Path("/proc/loadavg").read_text().split()[:3] if Path("/proc/loadavg").exists() else []
    def ms(values):
        return [1e3 * float(np.median(values)), 1e3 * float(np.percentile(values, 95)),
                1e3 * float(np.max(values))]
    return {"runs": runs, "failures": failures, "steps": len(wall) + len(first),
            "wall_ms": ms(wall), "cpu_ms": ms(cpu), "first_ms": ms(first), "load": load}


def plant_runs(mpc: RobustCertifiedMPC, params: BoxValkyrieParameters,
               intervals: UncertaintyIntervals, speeds: Sequence[float],
               angles: Sequence[float] = PUSH_ANGLES, fractions=(0.99, 0.5),
               random_bodies: int = 2, steps: int = 30, seed: int = 0) -> dict:
    """``mpc`` on the 20-state plant (:func:`~pwaqr_drake.systems.box_valkyrie.plant.plant_step`)
    with the 16 corner bodies of ``intervals`` and ``random_bodies`` random ones (constant over a
    run), each disturbance of :func:`~.robust_baseline.disturbance_policies`, from ``fraction *
    speed`` along each angle: a step without a plan, out of the planned mode or with an
    uncovered event fails the run (counted per kind).

    Parameters
    ----------
    mpc : RobustCertifiedMPC
    params : BoxValkyrieParameters
        The nominal parameters.
    intervals : UncertaintyIntervals
        The set ``mpc`` is robust for.
    speeds : Sequence[float]
        Per angle, the robust envelope.
    angles : Sequence[float], default PUSH_ANGLES
    fractions : tuple, default (0.99, 0.5)
    random_bodies : int, default 2
    steps : int, default 30
    seed : int, default 0
    """
    generator = np.random.default_rng(seed)
    bodies = intervals.corners(params) + [intervals.sample(params, generator)
                                          for _ in range(random_bodies)]
    sources = disturbance_policies(intervals, params.time_step, seed)
    T, t = state_map(params)
    pwa = mpc.pwa
    failures = {"no plan": 0, "mode": 0, **dict.fromkeys(UNCOVERED_EVENTS, 0)}
    runs = failed = 0
    for angle, speed in zip(angles, speeds):
        for fraction in fractions:
            start = from_pwa_state(params, push_state(angle, fraction * speed))
            for body, source in itertools.product(bodies, sources):
                x, kinds = start.copy(), set()
                mpc.reset()
                for k in range(steps):
                    z = T @ x + t
                    solution = mpc.solve_receding(z)
                    if not solution.success:
                        kinds.add("no plan")
                        break
                    x, events = plant_step(params, x, solution.inputs[0], source.step_value(k),
                                           body)
                    kinds |= {name for name, e in zip(EVENT_NAMES, events)
                              if e and name in UNCOVERED_EVENTS}
                    planned = (solution.modes[1] if len(solution.modes) > 1 else
                               mpc.problem.pieces[solution.terminal_piece].mode)
                    if pwa.mode_of(T @ x + t) != planned:
                        kinds.add("mode")
                    if kinds:
                        break
                runs += 1
                failed += bool(kinds)
                for kind in kinds:
                    failures[kind] += 1
    return {"runs": runs, "failed": failed, "failures": failures}


def part_row(params: BoxValkyrieParameters, intervals: UncertaintyIntervals, horizon: int,
             angles: Sequence[float], **options) -> dict:
    """The robust MPC on one set: its envelope per angle and build time, or what binds.

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    horizon : int
    angles : Sequence[float]
    **options
        Passed to :func:`robust_mpc` (e.g. ``error_bound``, a fraction).
    """
    start = time.perf_counter()
    try:
        mpc = robust_mpc(params, intervals, horizon, **options)
    except MethodError as error:
        planned = planning_parameters(params, intervals)
        Q, R = push_costs(planned)[COST]
        K, _ = terminal_law(planned, Q, R)
        uncertain = uncertain_system(params, intervals)
        inputs = input_rows(input_bounds(planned), uncertain.nominal.num_inputs)
        tube = ErrorTube(uncertain, inputs)
        options = _resolved(params, intervals, options)
        if options.get("error_bound") is not None:
            tube = ErrorTube(uncertain, inputs, tube.fraction_bound(options["error_bound"], 0))
        demand = terminal_demand(tube, K, 0, horizon,
                                 planning_cells(uncertain.nominal, 1e-4)[0], inputs)
        names = state_names()
        return {"certified": False, "message": str(error),
                "binding": [{"row": {names[j]: float(row[j]) for j in np.flatnonzero(row)},
                             "bound": bound, "tube": tube, "invariant": need}
                            for row, bound, tube, need in demand[:3]]}
    built = time.perf_counter() - start
    return {"certified": True, "envelope": list(envelope(mpc, angles)), "build_s": built,
            "terminal_rows": mpc.terminal.rows, "mpc": mpc}


def scaled(nominal: UncertaintyIntervals, part: UncertaintyIntervals,
           fraction: float) -> UncertaintyIntervals:
    """``part`` shrunk toward ``nominal`` (a set of points): every interval end and the
    disturbance bound moved to ``nominal + fraction (part - nominal)``.

    Parameters
    ----------
    nominal, part : UncertaintyIntervals
    fraction : float
        In ``[0, 1]``.
    """
    def toward(a, b):
        return tuple(x + fraction * (y - x) for x, y in zip(a, b))
    return UncertaintyIntervals(
        toward(nominal.foot_friction, part.foot_friction), toward(nominal.friction, part.friction),
        toward(nominal.stiffness, part.stiffness), toward(nominal.mass, part.mass),
        nominal.disturbance + fraction * (part.disturbance - nominal.disturbance))


def _bisect(row_of, steps):
    """The largest ``f`` in ``(0, 1]`` found by ``steps`` bisection steps with
    ``row_of(f)["certified"]``, and that row (0 and None when none is)."""
    low, high, best = 0.0, 1.0, None
    for _ in range(steps):
        fraction = 0.5 * (low + high)
        row = row_of(fraction)
        if row["certified"]:
            low, best = fraction, row
        else:
            high = fraction
    return low, best


def largest_fraction(params: BoxValkyrieParameters, part: UncertaintyIntervals, horizon: int,
                     angles: Sequence[float], steps: int = FRACTION_STEPS, **options) -> dict:
    """The largest fraction of ``part`` (:func:`scaled` toward the nominal body) whose robust
    MPC exists, by bisection, with its envelope: how far each part of the set can go.

    Parameters
    ----------
    params : BoxValkyrieParameters
    part : UncertaintyIntervals
    horizon : int
    angles : Sequence[float]
    steps : int, default FRACTION_STEPS
    **options
        Passed to :func:`part_row`.
    """
    nominal = UncertaintyIntervals((params.foot_friction,) * 2, (params.friction,) * 2,
                                   (params.stiffness,) * 2, (params.mass,) * 2)
    low, best = _bisect(lambda f: part_row(params, scaled(nominal, part, f), horizon, angles,
                                           **options), steps)
    return {"fraction": low,
            "envelope": None if best is None else best["envelope"]}


def largest_bound(params: BoxValkyrieParameters, intervals: UncertaintyIntervals, horizon: int,
                  angles: Sequence[float], steps: int = FRACTION_STEPS,
                  vertical: float = VERTICAL_RATIO) -> dict:
    """The largest horizontal ``error_bound`` fraction ``f`` (:func:`split_fraction`, the
    vertical one ``vertical * f``) whose robust MPC on ``intervals`` exists, by bisection on
    ``(0, 1]``, with its envelope: a larger bound lets the plans use larger forces (a larger
    envelope) until the terminal polytope no longer exists.

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
        The set (e.g. a share of issue 27's, :func:`scaled`).
    horizon : int
    angles : Sequence[float]
    steps : int, default FRACTION_STEPS
    vertical : float, default VERTICAL_RATIO
        The vertical fraction over the horizontal one.
    """
    low, best = _bisect(lambda f: part_row(params, intervals, horizon, angles,
                                           error_bound=split_fraction(params, intervals, f,
                                                                      vertical * f)), steps)
    return {"horizontal": low, "vertical": vertical * low,
            "envelope": None if best is None else best["envelope"]}


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE, layout: str = "slippery",
        intervals: UncertaintyIntervals = SLIPPERY_UNCERTAINTY,
        angles: Sequence[float] = PUSH_ANGLES) -> Measurement:
    """The robust envelopes per part of ``intervals`` (module docstring); writes
    ``out_dir/box_valkyrie_robust_mpc[_quick].json``.

    Parameters
    ----------
    out_dir : path-like
    size : Size or str
        Quick: horizon 3 only, the robust no-contact envelopes (of the whole set and of friction
        with the disturbance) with 5 bisection steps at rate 0.9; full: horizons 2 and 3,
        their default search.
    layout : str, default "slippery"
    intervals : UncertaintyIntervals, default SLIPPERY_UNCERTAINTY
    angles : Sequence[float], default PUSH_ANGLES
    """
    size = experiment_size(size)
    quick = size is Size.QUICK
    params = LAYOUTS[layout]
    sets = parts(params, intervals)
    sets["friction and disturbance"] = dataclasses.replace(
        sets["friction"], disturbance=intervals.disturbance)
    sets["nominal"] = dataclasses.replace(sets["friction"], foot_friction=(params.foot_friction,)
                                          * 2, friction=(params.friction,) * 2)
    horizons = (HORIZON,) if quick else (2, HORIZON)
    document = {"layout": layout, "quick": quick, "angles": list(angles), "parts": {}}
    for horizon in horizons:
        for name, part in sets.items():
            row = part_row(params, part, horizon, angles)
            mpc = row.pop("mpc", None)
            if mpc is not None and name in ("all", "friction and disturbance"):
                row["closed_loop"] = closed_loop_times(mpc, row["envelope"], angles)
            if mpc is None:
                row["largest"] = largest_fraction(params, part, horizon, angles)
                # The state-dependent bound (docs/math.md, "State-dependent error bounds").
                row["largest_bounded"] = largest_fraction(params, part, horizon, angles,
                                                          error_split=ERROR_SPLIT)
            document["parts"][f"N={horizon} {name}"] = row
    document["no_contact"] = {}
    for name in ("all", "friction and disturbance"):
        start = time.perf_counter()
        baseline = (robust_envelope(params, sets[name], angles, rates=(0.9,), steps=5) if quick
                    else robust_envelope(params, sets[name], angles))
        document["no_contact"][name] = {"envelope": list(baseline.envelope),
                                        "speed": baseline.speed, "rate": baseline.rate,
                                        "seconds": time.perf_counter() - start}
    out = Path(out_dir)
    path = out if out.suffix == ".json" else out / (
        f"box_valkyrie_robust_mpc{'_quick' if quick else ''}.json")
    write_json(path, document)
    return Measurement.of("box_valkyrie.robust_mpc", size, document, path)


def rows(result: Measurement) -> list[Row]:
    """Per part and horizon, the robust envelope horizontally (0 and 180 degrees) or what binds;
    the robust no-contact envelope; the closed-loop step times.

    Parameters
    ----------
    result : Measurement
    """
    doc, out = result.document, []
    angles = list(doc["angles"])
    for name, part in doc["parts"].items():
        if part["certified"]:
            values = dict(zip(angles, part["envelope"]))
            ours = f"{min(values.get(0.0, np.inf), values.get(180.0, np.inf)):.3f} m/s"
            note = "per direction " + ", ".join(f"{a:g}: {v:.3f}" for a, v in values.items())
        else:
            largest = part["largest"]
            ours = "none"
            note = (f"{part['message']}; certified up to {100 * largest['fraction']:.1f} % of "
                    "this part" + ("" if largest["envelope"] is None else
                                   f" (envelope {min(largest['envelope']):.3f} m/s)"))
        out.append(Row("box_valkyrie.robust_mpc", f"robust envelope, {name}", ours, None, note))
        if "largest_bounded" in part:
            bounded = part["largest_bounded"]
            out.append(Row("box_valkyrie.robust_mpc",
                           f"certified share with error_split={ERROR_SPLIT}, {name}",
                           f"{100 * bounded['fraction']:.1f} %", None,
                           "no share certified" if bounded["envelope"] is None else
                           f"envelope there {min(bounded['envelope']):.3f} m/s"))
        if "closed_loop" in part:
            loop = part["closed_loop"]
            out.append(Row("box_valkyrie.robust_mpc", f"step time, {name}",
                           f"{loop['wall_ms'][0]:.2f} ms", None,
                           f"p95 {loop['wall_ms'][1]:.2f} ms, max {loop['wall_ms'][2]:.1f} ms "
                           f"wall, CPU median {loop['cpu_ms'][0]:.2f} ms; first steps median "
                           f"{loop['first_ms'][0]:.1f} ms, max {loop['first_ms'][2]:.1f} ms; "
                           f"{loop['failures']} of {loop['runs']} runs failed, load "
                           f"{' '.join(loop['load'])}"))
    for name, baseline in doc["no_contact"].items():
        out.append(Row("box_valkyrie.robust_mpc", f"robust no-contact envelope, {name}",
                       f"{min(baseline['envelope']):.3f} m/s", None,
                       ", ".join(f"{a:g}: {v:.3f}" for a, v in zip(angles, baseline["envelope"]))))
    return out

