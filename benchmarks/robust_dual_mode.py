"""The box Valkyrie's robust certified MPC in dual mode (:class:`~pwaqr_drake.mpc.dual_mode.
DualModeMPC`) on issue 27's whole set: its time per control step, the first step of a push
apart, against the old tube MPC and the nominal certified MPC in the same run.

The configuration is that of ``tests/test_dual_mode.py`` on the slippery floor
(:data:`~pwaqr_drake.systems.box_valkyrie.uncertainty.SLIPPERY_UNCERTAINTY`): ``N = 3``, the
terminal law of :func:`~pwaqr_drake.experiments.box_valkyrie.robust_mpc.terminal_law` as the
plant-side terminal law and as the tube's feedback, the per-mode error-bound fractions
:data:`FRACTIONS`. Recorded: the build time (wall and CPU) and the envelope per push direction
(``largest_scaling`` of the horizon-``N`` feasible set) and its time; closed loops from
:data:`FRACTIONS_OF_ENVELOPE` of the envelope along every direction of ``PUSH_ANGLES``, each
step on a vertex model of the plant's mode (chosen at random) or a random convex combination
of them, with a vertex or a random disturbance of the set (:data:`PLANTS`); per step the wall
clock and the CPU time (``time.process_time``), split into the first planned step (horizon
``N``, no incumbent), the later planned steps (horizons ``N - 1 .. 1`` with the corrected tail
of the last plan) and the terminal law's steps: median, 95th percentile and max, with the load
average. The full run also sweeps the first step of a push (no stored plan) over
:data:`SWEEP_FRACTIONS` of the envelope along the 24 directions of :data:`SWEEP_ANGLES` (240
pushes; its worst case and the slowest push). Each is also timed with the Farkas cuts of
:meth:`DualModeMPC.prepare` at :data:`PREPARE_FRACTIONS` of the envelope along the six or the
24 directions (offline; their count and time recorded; no prepared state is a measured one) and
with ``search="branch-and-bound"`` (:data:`VARIANTS`).

Baselines in the same run, the same protocol: the old tube MPC (:class:`~pwaqr_drake.mpc.
robust.RobustCertifiedMPC`, receding with the shift) with ``error_split=`` :data:`OLD_SPLIT` on
:data:`OLD_SHARE` of the set (:func:`~pwaqr_drake.experiments.box_valkyrie.robust_mpc.scaled`;
on the whole set it has no terminal set), on that share's plants; the nominal certified MPC
(:class:`~pwaqr_drake.mpc.certified.CertifiedMPC`, the same horizon, costs and ``T``'s terminal
piece, no tube) on the nominal model. The cyclic garbage collector is frozen after each setup
and held off during each step (as a control thread would).

Run ``python3 benchmarks/robust_dual_mode.py [--quick] [--out DIR_OR_JSON]``; writes
``benchmarks/results/robust_dual_mode[_quick].json``. Quick: one direction, one fraction, the
vertex plants, the default variant, no sweep (about 10 s); the full run about 2 minutes.
"""

import argparse
import gc
import itertools
import time
from pathlib import Path

import numpy as np

from pwaqr_drake.experiments.box_valkyrie import robust_mpc as rm
from pwaqr_drake.experiments.serialize import write_json
from pwaqr_drake.model.uncertainty import UncertainPWA
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.dual_mode import DualModeMPC
from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS, push_state
from pwaqr_drake.systems.box_valkyrie.model import (input_bounds, planning_parameters,
                                                    push_costs, uncertain_system)
from pwaqr_drake.systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY, UncertaintyIntervals

RESULTS = Path(__file__).resolve().parent / "results"
HORIZON = 3
#: The per-mode error-bound fractions (rows: modes; columns: the error subspace's horizontal
#: velocity, vertical velocity, hand-relative position, vertical position).
FRACTIONS = [[0.05, 0.1, 1.0, 0.1], [0.82, 0.1, 0.82, 0.1], [0.82, 0.1, 0.82, 0.1],
             [0.5, 0.1, 1.0, 0.1]]
FRACTIONS_OF_ENVELOPE = (0.999, 0.7, 0.4)
#: (model, disturbance): a vertex model or a random convex combination, a vertex or a random
#: point of the disturbance set.
PLANTS = tuple(itertools.product(("vertex", "random"), ("vertex", "random")))
#: DualModeMPC options compared (name: constructor options, the directions the cuts are
#: prepared along: None for no cuts, "push" for the closed loops' six, "sweep" for the 24 of
#: the first-step sweep, "rollout" for those and the later stages at the states of
#: :func:`rollout_states`).
VARIANTS = {"default": ({}, None), "+cuts": ({}, "push"), "+cuts (24 directions)": ({}, "sweep"),
            "+cuts (24 directions, rollout)": ({}, "rollout"),
            "branch-and-bound": ({"search": "branch-and-bound"}, None),
            "branch-and-bound+cuts": ({"search": "branch-and-bound"}, "sweep")}
#: The pushes the cuts are prepared at, as fractions of the envelope (none of them measured).
PREPARE_FRACTIONS = tuple(np.linspace(0.05, 0.95, 10))
#: The share of the whole set and the error split of the old tube MPC's baseline: a share it
#: certifies with that split (``largest_fraction``'s answer for it, not re-bisected here).
OLD_SHARE, OLD_SPLIT = 0.406, (0.45, 0.15)
STEPS = 12
#: The first-step sweep (full run): pushes at these fractions of the envelope along every one
#: of :data:`SWEEP_ANGLES` (degrees), each the first step of a push (no stored plan).
SWEEP_ANGLES = tuple(np.arange(0.0, 360.0, 15.0))
SWEEP_FRACTIONS = tuple(np.linspace(0.1, 0.999, 10))


def load():
    """The load average (1, 5, 15 min)."""
    return Path("/proc/loadavg").read_text().split()[:3]


def stats(seconds) -> dict:
    """Count, median, 95th percentile and max of ``seconds`` in ms (None when empty)."""
    ms = 1e3 * np.asarray(seconds, dtype=float)
    if ms.size == 0:
        return None
    return {"count": int(ms.size), "median_ms": float(np.median(ms)),
            "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(np.max(ms))}


def timed(build):
    """``(value, wall s, CPU s)`` of ``build()``."""
    start, clock = time.perf_counter(), time.process_time()
    value = build()
    return value, time.perf_counter() - start, time.process_time() - clock


def setup():
    """The planning parameters' costs, terminal law and the whole set's system."""
    params = LAYOUTS["slippery"]
    planned = planning_parameters(params, SLIPPERY_UNCERTAINTY)
    Q, R = push_costs(planned)[rm.COST]
    K, P = rm.terminal_law(planned, Q, R)
    return params, planned, Q, R, K, P, uncertain_system(params, SLIPPERY_UNCERTAINTY)


def envelope(mpc, angles):
    """Per angle the largest push in ``mpc``'s feasible set, with its wall and CPU time."""
    return timed(lambda: [float(mpc.feasible_set().largest_scaling(push_state(a, 1.0)))
                          for a in angles])


def kind_of(mpc, step):
    """The kind of the step just made: ``first`` (horizon ``N``, no incumbent), ``later_h<k>``
    (a plan at horizon ``k < N`` with the tail), ``terminal`` (the law), ``failed`` (no plan);
    ``shift`` for the receding baselines' steps after the first."""
    if isinstance(mpc, DualModeMPC):
        return {None: "failed", 0: "terminal", mpc.horizon: "first"}.get(
            mpc.remaining, f"later_h{mpc.remaining}")
    return "first" if step == 0 else "shift"


def grouped(values: dict) -> dict:
    """``values`` per kind with the groups ``later`` (every ``later_h<k>``), ``planned``
    (every step that made a plan) and ``all``."""
    groups = {"later": [k for k in values if k.startswith("later_h")],
              "planned": [k for k in values if k not in ("terminal", "failed")],
              "all": list(values)}
    return values | {name: [v for k in kinds for v in values[k]]
                     for name, kinds in groups.items() if kinds}


def closed_loops(mpc, uncertain, speeds, angles, fractions, plants, steps, seed=0):
    """Closed loops of ``mpc`` on the plants of ``uncertain`` (module docstring): the wall
    and CPU step times per kind, the runs, the steps without a plan or out of the domain."""
    rng = np.random.default_rng(seed)
    pwa, W = uncertain.nominal, uncertain.disturbance
    corners = None if W is None else W.state_vertices()
    wall, cpu, qps, cones = {}, {}, {}, {}
    runs = failures = 0
    gc.collect()
    gc.freeze()
    for (angle, speed), fraction, (model, disturbance) in itertools.product(
            zip(angles, speeds), fractions, plants):
        x = push_state(angle, fraction * speed)
        mpc.reset()
        runs += 1
        for k in range(steps):
            gc.disable()
            start, clock = time.perf_counter(), time.process_time()
            try:
                solution = mpc.solve_receding(x)
            finally:
                elapsed, used = time.perf_counter() - start, time.process_time() - clock
                gc.enable()
            kind = kind_of(mpc, k)
            wall.setdefault(kind, []).append(elapsed)
            cpu.setdefault(kind, []).append(used)
            qps.setdefault(kind, []).append(solution.qps)
            cones.setdefault(kind, []).append(solution.cones)
            if not solution.success:
                failures += 1
                break
            models = uncertain.vertices[pwa.mode_of(x)]
            if model == "vertex":
                A, B, c = models[rng.integers(len(models))]
            else:
                weights = rng.dirichlet(np.ones(len(models)))
                A, B, c = (sum(w * np.asarray(m[i]) for w, m in zip(weights, models))
                           for i in range(3))
            x = A @ x + B @ solution.inputs[0] + c
            if corners is not None:
                x = x + (corners[rng.integers(len(corners))] if disturbance == "vertex"
                         else W.matrix @ W.sample(rng, 1)[0])
            if not pwa.domain.PointInSet(x, 1e-9):
                failures += 1
                break
    gc.unfreeze()
    return {"runs": runs, "failures": failures, "restarts": getattr(mpc, "restarts", None),
            "wall": {kind: stats(v) for kind, v in grouped(wall).items()},
            "cpu": {kind: stats(v) for kind, v in grouped(cpu).items()},
            "qps_max": {kind: max(v) for kind, v in grouped(qps).items()},
            "cones_max": {kind: max(v) for kind, v in grouped(cones).items()},
            "cone_steps": {kind: sum(c > 0 for c in v) for kind, v in grouped(cones).items()},
            "load": load()}


def first_steps(mpc, angles, speeds):
    """The first step of a push from :data:`SWEEP_FRACTIONS` of the envelope ``speeds`` along
    each of ``angles`` (after the closed loops: what they condensed or learned is kept): wall
    and CPU times, QPs and cones, the steps without a plan, the slowest push."""
    wall, cpu, qps, cones, failures = [], [], [], [], 0
    gc.collect()
    gc.freeze()
    for (angle, speed), fraction in itertools.product(zip(angles, speeds), SWEEP_FRACTIONS):
        mpc.reset()
        gc.disable()
        start, clock = time.perf_counter(), time.process_time()
        try:
            solution = mpc.solve_receding(push_state(angle, fraction * speed))
        finally:
            wall.append(time.perf_counter() - start)
            cpu.append(time.process_time() - clock)
            gc.enable()
        qps.append(solution.qps)
        cones.append(solution.cones)
        failures += not solution.success
    gc.unfreeze()
    slowest = int(np.argmax(cpu))
    return {"pushes": len(wall), "failures": failures, "envelope": speeds,
            "wall": stats(wall), "cpu": stats(cpu),
            "qps_max": max(qps), "cones_max": max(cones),
            "slowest": {"angle": float(angles[slowest // len(SWEEP_FRACTIONS)]),
                        "fraction": float(SWEEP_FRACTIONS[slowest % len(SWEEP_FRACTIONS)]),
                        "qps": qps[slowest], "cones": cones[slowest]}, "load": load()}


def rollout_states(mpc, states):
    """Per planned horizon ``h < N``, the states the dual-mode loop on the nominal model (each
    plan's predicted successor) plans at ``h`` from, starting at each of ``states``: where the
    later stages' cuts are learned (the nominal successors, not the measured plants')."""
    seen = {h: [] for h in range(1, mpc.horizon)}
    for x in states:
        mpc.reset()
        for _ in range(mpc.horizon):
            solution = mpc.solve_receding(x)
            if not solution.success or mpc.remaining == 0:
                break
            if mpc.remaining < mpc.horizon:
                seen[mpc.remaining].append(x)
            x = solution.states[1]
    mpc.reset()
    return seen


def prepared(mpc, states, rollout):
    """The cuts of :meth:`DualModeMPC.prepare` at ``states``, and with ``rollout`` those of
    each later stage at its :func:`rollout_states`: the cuts held."""
    if not rollout:
        return mpc.prepare(states)
    held = [stage.prepare(states) for stage in mpc.stages]      # DualModeMPC.prepare, per stage
    for h, seen in rollout_states(mpc, states).items():
        if seen:
            held[h - 1] = mpc.stages[h - 1].prepare(seen)
    return sum(held)


def dual_mode(quick, angles, fractions, plants):
    """The DualModeMPC per variant: build, envelope, prepare and closed-loop times; and the
    terminal piece of ``T``."""
    params, planned, Q, R, K, P, uncertain = setup()
    rows, sweep = {}, None
    for name, (options, cuts) in itertools.islice(VARIANTS.items(), 1 if quick else None):
        mpc, build_s, build_cpu = timed(lambda: DualModeMPC(
            uncertain, K, P, HORIZON, Q, R, input_bounds=input_bounds(planned),
            error_bound=FRACTIONS, feedback=K, **options))
        speeds, env_s, env_cpu = envelope(mpc, angles)
        row = {"build_s": [build_s, build_cpu], "terminal_rows": mpc.terminal.rows,
               "envelope": speeds, "envelope_s": [env_s, env_cpu], "load_after_build": load()}
        if sweep is None and not quick:
            # The same problem in every variant: one envelope of the 24 directions.
            sweep, sweep_s, sweep_cpu = envelope(mpc, SWEEP_ANGLES)
            row |= {"sweep_envelope": sweep, "sweep_envelope_s": [sweep_s, sweep_cpu]}
        if cuts:
            directions = zip(angles, speeds) if cuts == "push" else zip(SWEEP_ANGLES, sweep)
            count, prep_s, prep_cpu = timed(lambda: prepared(
                mpc, [push_state(a, f * s) for a, s in directions for f in PREPARE_FRACTIONS],
                cuts == "rollout"))
            row |= {"cuts": count, "cuts_along": cuts, "prepare_s": [prep_s, prep_cpu]}
        row["closed_loop"] = closed_loops(mpc, uncertain, speeds, angles, fractions, plants,
                                          STEPS)
        if not quick:
            row["first_steps"] = first_steps(mpc, SWEEP_ANGLES, sweep)
        rows[name] = row
    return rows, mpc.terminal.piece


def baselines(quick, angles, fractions, plants, terminal):
    """The old tube MPC on :data:`OLD_SHARE` of the set and the nominal certified MPC with the
    ``terminal`` piece (``T``'s: invariant for every model of the set, the nominal one too)."""
    params, planned, Q, R, K, P, uncertain = setup()
    nominal = UncertaintyIntervals((params.foot_friction,) * 2, (params.friction,) * 2,
                                   (params.stiffness,) * 2, (params.mass,) * 2)
    share = rm.scaled(nominal, SLIPPERY_UNCERTAINTY, OLD_SHARE)
    old, build_s, build_cpu = timed(lambda: rm.robust_mpc(params, share, HORIZON,
                                                          error_split=OLD_SPLIT))
    speeds, env_s, env_cpu = envelope(old, angles)
    rows = {"old_tube": {"share": OLD_SHARE, "error_split": OLD_SPLIT,
                         "build_s": [build_s, build_cpu], "envelope": speeds,
                         "envelope_s": [env_s, env_cpu],
                         "closed_loop": closed_loops(old, old.uncertain, speeds, angles,
                                                     fractions, plants, STEPS)}}
    if not quick:
        old_sweep, sweep_s, sweep_cpu = envelope(old, SWEEP_ANGLES)
        rows["old_tube"] |= {"sweep_envelope_s": [sweep_s, sweep_cpu],
                             "first_steps": first_steps(old, SWEEP_ANGLES, old_sweep)}
    mpc, build_s, build_cpu = timed(lambda: CertifiedMPC(uncertain.nominal, [terminal], HORIZON,
                                                         Q, R, input_bounds=input_bounds(planned)))
    speeds, env_s, env_cpu = envelope(mpc, angles)
    exact = UncertainPWA(uncertain.nominal, tuple(((a, b, c),) for a, b, c in zip(
        uncertain.nominal.A, uncertain.nominal.B, uncertain.nominal.c)))
    rows["nominal"] = {"build_s": [build_s, build_cpu], "envelope": speeds,
                       "envelope_s": [env_s, env_cpu],
                       "closed_loop": closed_loops(mpc, exact, speeds, angles, fractions,
                                                   (("vertex", "vertex"),), STEPS)}
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="one direction and fraction, vertex plants, default variant")
    parser.add_argument("--out", type=Path, default=RESULTS, help="folder or JSON file")
    args = parser.parse_args(argv)
    angles = (0.0,) if args.quick else rm.PUSH_ANGLES
    fractions = FRACTIONS_OF_ENVELOPE[:1] if args.quick else FRACTIONS_OF_ENVELOPE
    plants = PLANTS[:1] if args.quick else PLANTS
    document = {"quick": args.quick, "horizon": HORIZON, "fractions": FRACTIONS,
                "angles": list(angles), "push_fractions": list(fractions),
                "plants": [list(p) for p in plants], "steps": STEPS, "load_before": load()}
    document["dual_mode"], terminal = dual_mode(args.quick, angles, fractions, plants)
    document["baselines"] = baselines(args.quick, angles, fractions, plants, terminal)
    document["load_after"] = load()
    out = args.out if args.out.suffix == ".json" else args.out / (
        f"robust_dual_mode{'_quick' if args.quick else ''}.json")
    write_json(out, document)
    for name, row in {**document["dual_mode"], **document["baselines"]}.items():
        loop = row["closed_loop"]
        parts = ", ".join(f"{kind} {s['median_ms']:.2f}/{s['p95_ms']:.2f}/{s['max_ms']:.1f} "
                          f"(CPU {loop['cpu'][kind]['median_ms']:.2f}/"
                          f"{loop['cpu'][kind]['max_ms']:.1f}; QPs {loop['qps_max'][kind]}, cones "
                          f"{loop['cones_max'][kind]} in {loop['cone_steps'][kind]} steps)"
                          for kind, s in loop["wall"].items())
        print(f"{name}: envelope {min(row['envelope']):.3f} m/s; {loop['runs']} runs, "
              f"{loop['failures']} failed; ms median/p95/max: {parts}; load {loop['load']}")
        if "first_steps" in row:
            sweep = row["first_steps"]
            print(f"  first-step sweep: {sweep['pushes']} pushes, {sweep['failures']} failed; "
                  f"wall {sweep['wall']['median_ms']:.2f}/{sweep['wall']['p95_ms']:.2f}/"
                  f"{sweep['wall']['max_ms']:.1f}, CPU {sweep['cpu']['median_ms']:.2f}/"
                  f"{sweep['cpu']['p95_ms']:.2f}/{sweep['cpu']['max_ms']:.1f} ms; slowest "
                  f"{sweep['slowest']}; load {sweep['load']}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
