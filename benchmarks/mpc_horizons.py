"""Box Valkyrie: the certified MPC against its horizon N (enumeration and branch and bound).

Run ``python3 benchmarks/mpc_horizons.py [--quick] [--out DIR] [--cases layout:N[:search]
...] [--steps K]``. Per case (layout of ``pwaqr_drake.systems.box_valkyrie.LAYOUTS``, horizon
``N``, ``search`` ``enumerate`` or ``branch-and-bound``; by default the enumeration up to
:data:`ENUMERATE_UP_TO` and the branch and bound beyond): the certified MPC of
``push_mpc.certified_mpc`` (the bounded first step) into the no-contact SDP4 terminal set,
its Farkas cuts prepared as in ``mpc_realtime.py`` (``CertifiedMPC.prepare``, with shorter
rollouts and fewer pushes: :data:`PREPARE_FRACTIONS`, :data:`ROLLOUT`),
its certified envelope per push direction (``CertifiedMPC.feasible_set(pruned=True)``, the
feasible set through prefixes: the enumeration's envelope) against the model limit with contact
(``experiments.model_limit.model_limit``, the same margin), and the closed loop **on the
model** (not the contact plant: ``mpc_realtime.py`` runs the plant) from the pushes at
25/50/75/100 % of the envelope in every direction for ``K`` steps, a fresh plan per push.
Reported per case: the sequences visited and QPs per step, median / p99 / max of the step in
wall-clock and CPU time (``time.thread_time``; the cyclic garbage collector frozen after the
setup and held off during each step), the first steps apart, the build, prepare and envelope
times, and the load average.

Writes ``DIR/mpc_horizons.json`` (``DIR`` = ``benchmarks/results/mpc_horizons[_quick]``) and
prints a Markdown table.
"""

import argparse
import gc
import json
import os
import time
from pathlib import Path

import numpy as np

from pwaqr_drake.experiments.box_valkyrie.push_mpc import MARGIN, certified_mpc
from pwaqr_drake.experiments.box_valkyrie.push_runs import CERTIFIED_FRACTIONS
from pwaqr_drake.experiments.box_valkyrie.push_search import PUSH_ANGLES, certified_envelope
from pwaqr_drake.experiments.model_limit import model_limit
from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS, push_state
from pwaqr_drake.systems.box_valkyrie.model import push_costs

#: Horizons up to this one are enumerated by default; longer ones use the branch and bound.
ENUMERATE_UP_TO = 5
DEFAULT_CASES = ("slippery:3", "slippery:4", "slippery:5", "slippery:6",
                 "slippery_fast:3", "slippery_fast:4", "slippery_fast:5", "slippery_fast:6",
                 "corridor:3", "corridor:4", "corridor:5", "corridor:6")
QUICK_CASES = ("slippery:3", "slippery:4:branch-and-bound")
#: The pushes the cuts are prepared at (fractions of the envelope), and the rollout steps
#: per search (the branch and bound's steps cost more: fewer).
PREPARE_FRACTIONS = tuple(np.linspace(0.04, 1.0, 8))
ROLLOUT = {"enumerate": 30, "branch-and-bound": 5}


def stats(values) -> dict:
    """Median, p99 and max of ``values``."""
    values = np.asarray(values, dtype=float)
    return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99)),
            "max": float(np.max(values))}


def closed_loop(mpc, x, steps):
    """``steps`` receding-horizon steps of ``mpc`` on its own model from ``x`` (a fresh
    plan): per step ``(wall s, CPU s, solution)``; stops at a failed step or the origin."""
    pwa, out = mpc.pwa, []
    mpc.reset()
    for _ in range(steps):
        gc.disable()
        wall, cpu = time.perf_counter(), time.thread_time()
        solution = mpc.solve_receding(x)
        cpu, wall = time.thread_time() - cpu, time.perf_counter() - wall
        gc.enable()
        out.append((wall, cpu, solution))
        if not solution.success:
            break
        i = pwa.mode_of(x)
        x = pwa.A[i] @ x + pwa.B[i] @ solution.inputs[0] + pwa.c[i]
    return out


def run_case(layout, horizon, search, steps, terminals, angles=PUSH_ANGLES) -> dict:
    """One layout, horizon and search: the record of the module docstring."""
    params = LAYOUTS[layout]
    if layout not in terminals:
        terminals[layout] = certified_envelope(params, "no contact",
                                               next(iter(push_costs(params))), angles, 2, 0.25)
    start = time.perf_counter()
    mpc = certified_mpc(params, terminals[layout], horizon, search=search)
    built = time.perf_counter()
    # The feasible set through prefixes: the enumeration's envelope (tests/
    # test_pruned_feasible_set.py), without its programs for every sequence.
    region = mpc.feasible_set(pruned=True)
    envelope = [float(region.largest_scaling(push_state(a, 1.0))) for a in angles]
    programs = getattr(region, "programs", None)
    del region                                 # its programs are not needed online
    enveloped = time.perf_counter()
    limits = [model_limit(params, a, True, MARGIN).value for a in angles]
    limited = time.perf_counter()
    cuts = mpc.prepare([push_state(a, f * e) for a, e in zip(angles, envelope)
                        for f in PREPARE_FRACTIONS], ROLLOUT[search])
    prepared = time.perf_counter()
    gc.collect()
    gc.freeze()
    runs = [closed_loop(mpc, push_state(a, f * e), steps)
            for a, e in zip(angles, envelope) for f in CERTIFIED_FRACTIONS]
    gc.unfreeze()
    every = [step for run in runs for step in run]
    firsts = [run[0] for run in runs]
    return {
        "layout": layout, "horizon": horizon, "search": search, "angles": list(angles),
        "uptime": os.getloadavg(), "build_seconds": built - start,
        "envelope_seconds": enveloped - built, "model_limit_seconds": limited - enveloped,
        "prepare_seconds": prepared - limited, "cuts": cuts, "certified": envelope,
        "envelope_programs": programs,
        "model_limit": limits,
        "ratio_min": float(min(e / m for e, m in zip(envelope, limits) if m)),
        "steps": len(every), "failed_steps": sum(not s.success for _, _, s in every),
        "sequences": stats([s.sequences for _, _, s in every]),
        "qps": stats([s.qps for _, _, s in every]),
        "first_qps": stats([s.qps for _, _, s in firsts]),
        "wall_ms": stats([1e3 * w for w, _, _ in every]),
        "cpu_ms": stats([1e3 * c for _, c, _ in every]),
        "first_wall_ms": stats([1e3 * w for w, _, _ in firsts]),
        "first_cpu_ms": stats([1e3 * c for _, c, _ in firsts])}


def table(document: dict) -> str:
    """The cases as a Markdown table."""
    lines = [f"load average {document['uptime']}",
             "| layout | N | search | envelope / model limit (min over directions) | "
             "sequences visited median / max | QPs per step median / max | wall median / "
             "p99 / max ms | CPU median / p99 / max ms | CPU first-step max ms | prepare s | "
             "envelope s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in document["cases"]:
        w, p, f = c["wall_ms"], c["cpu_ms"], c["first_cpu_ms"]
        lines.append(
            f"| {c['layout']} | {c['horizon']} | {c['search']} | {100 * c['ratio_min']:.1f} % | "
            f"{c['sequences']['median']:.0f} / {c['sequences']['max']:.0f} | "
            f"{c['qps']['median']:.0f} / {c['qps']['max']:.0f} | {w['median']:.2f} / "
            f"{w['p99']:.2f} / {w['max']:.1f} | {p['median']:.2f} / {p['p99']:.2f} / "
            f"{p['max']:.1f} | {f['max']:.1f} | {c['prepare_seconds']:.0f} | "
            f"{c['envelope_seconds']:.0f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the slippery floor at N = 3, and N = 4 by branch and bound")
    parser.add_argument("--out", type=Path, default=None, help="output directory")
    parser.add_argument("--cases", nargs="+", default=None,
                        help="layout:horizon[:search] (search enumerate or branch-and-bound)")
    parser.add_argument("--steps", type=int, default=20, help="closed-loop steps per push")
    parser.add_argument("--angles", nargs="+", type=float, default=list(PUSH_ANGLES),
                        help="push directions in degrees (default push_search.PUSH_ANGLES)")
    args = parser.parse_args(argv)
    out = args.out or (Path(__file__).parent / "results"
                       / ("mpc_horizons_quick" if args.quick else "mpc_horizons"))
    document = {"uptime": os.getloadavg(), "steps": args.steps, "cases": []}
    terminals = {}
    for case in args.cases or (QUICK_CASES if args.quick else DEFAULT_CASES):
        layout, horizon, *search = case.split(":")
        horizon = int(horizon)
        search = search[0] if search else ("enumerate" if horizon <= ENUMERATE_UP_TO
                                           else "branch-and-bound")
        document["cases"].append(run_case(layout, horizon, search, args.steps, terminals,
                                          tuple(args.angles)))
        print(table(document), flush=True)
        # Written after every case: a long run keeps what it measured.
        out.mkdir(parents=True, exist_ok=True)
        (out / "mpc_horizons.json").write_text(json.dumps(document, indent=2))
    print(f"wrote {out / 'mpc_horizons.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
