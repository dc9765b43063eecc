"""Box Valkyrie: the certified MPC's time per control step in the worst case, first steps apart.

Run ``python3 benchmarks/mpc_realtime.py [--quick] [--out DIR] [--cases layout:N ...]
[--methods exact bounded bounded+cuts bounded/branch-and-bound] [--angles DEG ...]
[--realtime]``. Per case (layout of
``pwaqr_drake.systems.box_valkyrie.LAYOUTS`` and horizon ``N``): the no-contact SDP4 of the
push-envelope experiment as the terminal set (``push_search.certified_envelope`` at the quick
size), the contact-aware certified MPC (``push_mpc.certified_mpc``), its certified envelope per
push direction, and every certified push of the envelope on the contact plant
(``push_runs.measure``: 25/50/75/100 % of the envelope), once per method (``first_step`` and
``search`` options of ``CertifiedMPC``), in the same run. Reported per method: median, p99 and max of every step, the first
steps of the pushes separately (no stored plan to shift), the count of QPs and cone solves of
the first steps, the mode sequences visited, the CPU time of the solving thread beside the
wall clock (the machine is shared: the CPU time does not count other processes' turns), and
each time in units of the PL law's step on the same machine in the same
run (``experiments.law_step``: the machine-independent unit). ``uptime`` is recorded with
the timings: the machine is shared. ``--angles`` replaces the push directions
(``push_search.PUSH_ANGLES``, degrees) of the terminal set, the envelope and the runs: fewer
directions make a smaller problem (the test of the script runs one).

The cyclic garbage collector is frozen after the setup and held off during each step (as
a control thread would); ``--realtime`` asks for ``SCHED_FIFO`` (recorded in the output, with
the refusal when it is not permitted). ``bounded+cuts`` prepares the Farkas cuts of
:mod:`pwaqr_drake.mpc.farkas_cuts` offline (:data:`PREPARE_FRACTIONS`; their count and time
are recorded).

Writes ``DIR/mpc_realtime.json`` (``DIR`` = ``benchmarks/results/mpc_realtime[_quick]``) and
prints a Markdown table.
"""

import argparse
import gc
import json
import os
import time
from pathlib import Path

import numpy as np

from pwaqr_drake.experiments import law_step
from pwaqr_drake.experiments.box_valkyrie.push_mpc import certified_mpc, controller_of
from pwaqr_drake.experiments.box_valkyrie.push_runs import measure
from pwaqr_drake.experiments.box_valkyrie.push_search import PUSH_ANGLES, certified_envelope
from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS, push_state
from pwaqr_drake.systems.box_valkyrie.model import push_costs

#: The control period of the box Valkyrie (s).
PERIOD = 0.05
DEFAULT_CASES = ("slippery:3", "slippery_fast:5", "corridor:3")
QUICK_CASES = ("slippery:3",)
#: The CertifiedMPC options compared: the cone re-solves, the bounded first step, the bounded
#: first step with the Farkas cuts prepared offline (``+cuts``, :meth:`CertifiedMPC.prepare`
#: at :data:`PREPARE_FRACTIONS` of the envelope along every push direction and on
#: :data:`ROLLOUT` steps of the model's closed loop from each), and the bounded
#: first step with the branch and bound over mode sequences.
METHODS = ("exact", "bounded", "bounded+cuts", "bounded/branch-and-bound")
#: The pushes the cuts are prepared at, as fractions of the certified envelope (none of them
#: the 25/50/75 % pushes that are measured; 100 % is the envelope's boundary).
PREPARE_FRACTIONS = tuple(np.linspace(0.04, 1.0, 12))
#: Steps of the closed loop on the model from each of them that may learn cuts too.
ROLLOUT = 60


def law_unit() -> float:
    """The PL law's step on the box Valkyrie in seconds (``law_step.measure``, this run)."""
    pwa, law = law_step.systems()["box_valkyrie"]
    return law_step.measure("box_valkyrie", pwa, law, *law_step.QUICK)["law_step_us"] * 1e-6


def statistics(seconds, unit) -> dict:
    """Median, p99 and max of ``seconds`` in ms and in law steps."""
    ms = np.asarray(seconds, dtype=float) * 1e3
    stats = {"count": int(ms.size), "median_ms": float(np.median(ms)),
             "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(np.max(ms))}
    stats.update({key.replace("_ms", "_law_steps"): value * 1e-3 / unit
                  for key, value in list(stats.items()) if key.endswith("_ms")})
    return stats


class CPUTimed:
    """An MPC of the receding-horizon protocol whose steps are also timed in the CPU time of
    the calling thread (``time.thread_time``): unlike the wall-clock ``step_times`` of the
    controller, it does not count the time the shared machine gives to other processes."""

    def __init__(self, mpc) -> None:
        self.mpc, self.pwa, self.runs = mpc, mpc.pwa, [[]]

    def solve(self, x0):
        return self.mpc.solve(x0)

    def solve_receding(self, x):
        # The cyclic garbage collector is held off during the step (a control thread runs
        # it between steps); what the setup allocated is frozen out of its scans (main()).
        gc.disable()
        start = time.thread_time()
        try:
            solution = self.mpc.solve_receding(x)
        finally:
            self.runs[-1].append(time.thread_time() - start)
            gc.enable()
        return solution

    def control(self, x):
        return self.solve_receding(x).inputs[0]

    def reset(self) -> None:
        self.mpc.reset()
        self.runs.append([])


def run_case(layout: str, horizon: int, methods, unit: float, angles=PUSH_ANGLES) -> dict:
    """The timings of one layout and horizon, per first-step method, over the pushes of
    ``angles`` (degrees)."""
    params = LAYOUTS[layout]
    start = time.perf_counter()
    terminal = certified_envelope(params, "no contact", next(iter(push_costs(params))),
                                  angles, 2, 0.25)
    synthesized = time.perf_counter()
    mpc = certified_mpc(params, terminal, horizon)
    built = time.perf_counter()
    region = mpc.feasible_set()
    envelope = [float(region.largest_scaling(push_state(a, 1.0))) for a in angles]
    record = {"layout": layout, "horizon": horizon, "angles": list(angles),
              "terminal_seconds": synthesized - start, "build_seconds": built - synthesized,
              "envelope_seconds": time.perf_counter() - built, "certified": envelope,
              "methods": {}}
    for method in methods:
        # "first_step" or "first_step/search" (CertifiedMPC's options).
        first_step, _, search = method.partition("/")
        first_step, cuts, _ = first_step.partition("+")
        mpc = certified_mpc(params, terminal, horizon, first_step=first_step,
                            search=search or "enumerate")
        prepared = time.perf_counter()
        cut_count = mpc.prepare([push_state(a, f * e) for a, e in zip(angles, envelope)
                                 for f in PREPARE_FRACTIONS], ROLLOUT) if cuts else 0
        prepare_seconds = time.perf_counter() - prepared
        gc.collect()
        gc.freeze()
        online = CPUTimed(mpc)
        solutions = []

        def make(online=online):
            controller = controller_of(online)()
            solutions.append(controller)
            return controller

        directions, times = measure(params, make, angles, envelope, None)
        firsts = [run[0] for run in times if run]
        later = [t for run in times for t in run[1:]]
        every = [t for run in times for t in run]
        first_solutions = [c.solutions[0] for c in solutions if c.solutions]
        cpu = [run for run in online.runs if run]
        gc.unfreeze()
        record["methods"][method] = {
            "uptime": os.getloadavg(), "cuts": cut_count, "prepare_seconds": prepare_seconds,
            "all": statistics(every, unit), "first": statistics(firsts, unit),
            "later": statistics(later, unit),
            "cpu_all": statistics([t for run in cpu for t in run], unit),
            "cpu_first": statistics([run[0] for run in cpu], unit),
            "first_qps_max": max(s.qps for s in first_solutions),
            "sequences_median": float(np.median([s.sequences for c in solutions
                                                 for s in c.solutions])),
            "first_cones_max": max(s.cones for s in first_solutions),
            "all_certified_recovered": all(d.all_certified_recovered for d in directions),
            "failed_steps": sum(not s.success for c in solutions for s in c.solutions)}
    return record


def table(document: dict) -> str:
    """The runs as a Markdown table (ms; law steps in brackets)."""
    unit = document["law_step_us"]
    lines = [f"PL law step {unit:.2f} us; load average {document['uptime']}; scheduler "
             f"{document['scheduler']}",
             "| layout | N | method | steps | sequences visited (median) | median ms | p99 ms | "
             "max ms | first median ms | first max ms | CPU median / p99 / max ms | CPU first "
             "max ms | max QPs / cones (first) | max / period |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for case in document["cases"]:
        for method, m in case["methods"].items():
            a, f, c = m["all"], m["first"], m["cpu_all"]
            lines.append(
                f"| {case['layout']} | {case['horizon']} | {method} | {a['count']} | "
                f"{m['sequences_median']:.0f} | "
                f"{a['median_ms']:.2f} ({a['median_law_steps']:.0f}) | {a['p99_ms']:.2f} | "
                f"{a['max_ms']:.1f} ({a['max_law_steps']:.0f}) | {f['median_ms']:.2f} | "
                f"{f['max_ms']:.1f} | {c['median_ms']:.2f} / {c['p99_ms']:.2f} / "
                f"{c['max_ms']:.1f} | {m['cpu_first']['max_ms']:.1f} | "
                f"{m['first_qps_max']} / {m['first_cones_max']} | "
                f"{a['max_ms'] * 1e-3 / PERIOD:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the slippery floor at N = 3")
    parser.add_argument("--out", type=Path, default=None, help="output directory")
    parser.add_argument("--cases", nargs="+", default=None, help="layout:horizon pairs")
    parser.add_argument("--methods", nargs="+", default=list(METHODS),
                        help="first_step[/search] options of CertifiedMPC to compare")
    parser.add_argument("--angles", nargs="+", type=float, default=list(PUSH_ANGLES),
                        help="push directions in degrees (default push_search.PUSH_ANGLES)")
    parser.add_argument("--realtime", action="store_true",
                        help="run under SCHED_FIFO (priority 10) when the system permits it")
    args = parser.parse_args(argv)
    scheduler = "default (SCHED_OTHER)"
    if args.realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            scheduler = "SCHED_FIFO 10"
        except (PermissionError, OSError) as error:
            scheduler = f"default (SCHED_FIFO refused: {error})"
    out = args.out or (Path(__file__).parent / "results"
                       / ("mpc_realtime_quick" if args.quick else "mpc_realtime"))
    cases = args.cases or (QUICK_CASES if args.quick else DEFAULT_CASES)
    unit = law_unit()
    document = {"law_step_us": unit * 1e6, "uptime": os.getloadavg(), "period_ms": PERIOD * 1e3,
                "scheduler": scheduler, "gc": "frozen after setup, disabled during each step",
                "cases": []}
    for case in cases:
        layout, horizon = case.split(":")
        document["cases"].append(run_case(layout, int(horizon), args.methods, unit,
                                           tuple(args.angles)))
        print(table(document), flush=True)
    document["law_step_us_after"] = law_unit() * 1e6
    out.mkdir(parents=True, exist_ok=True)
    (out / "mpc_realtime.json").write_text(json.dumps(document, indent=2))
    print(f"wrote {out / 'mpc_realtime.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
