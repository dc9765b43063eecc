"""Conjecture 1 benchmark: SDP2 (23) against the DARE, and synthesis time, versus n.

Conjecture 1 of the paper says that SDP2 applied to a linear system returns the stabilizing
DARE solution. For each state dimension ``n`` this script draws seeded random systems with
:func:`pwaqr_drake.testing.random_stabilizable_system` (the distribution of the test suite;
``m`` uniform in ``1..min(4, n)``, every other ``Q`` diagonal and rank deficient), solves
SDP2 with each solver, and records the relative Frobenius errors of ``K`` and ``P`` against
the gain and DARE solution of Drake's ``DiscreteTimeLinearQuadraticRegulator``, the build
and solve times, and whether the result was certified.

Usage::

    python3 benchmarks/conjecture1.py --quick               # n = 2..8, 5 systems each
    python3 benchmarks/conjecture1.py                       # n = 2..20, 20 systems each
    python3 benchmarks/conjecture1.py --solvers csdp scs --max-n 10 --out results/solvers.json

Writes a JSON file (``--out``) with every record and the per-(solver, n) summary, a PNG of
the error distribution and the times next to it, and prints the summary table. The JSON is
rewritten after each ``n`` (``config.finished_n``), so an interrupted long run keeps what
it has measured.
"""

import argparse
import json
import os
import platform
import sys
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from tqdm import tqdm

from pwaqr_drake import PiecewiseAffineSystem, lqr, synthesize_pl
from pwaqr_drake.sdp.solvers import make_solver, solver_names
from pwaqr_drake.testing import random_stabilizable_system

RESULTS = Path(__file__).resolve().parent / "results"
#: (largest n, systems per n) of the two modes.
QUICK = (8, 5)
FULL = (20, 20)


def relative_error(value, reference):
    """``|value - reference|_F / |reference|_F``."""
    return float(np.linalg.norm(value - reference) / np.linalg.norm(reference))


def draw_systems(n, count, seed):
    """``count`` systems of dimension ``n``.

    Each ``n`` has its own generator seeded by ``(seed, n)``, so the quick run's systems are
    the first ones of the full run's and a system does not change when the range of ``n`` does.
    """
    rng = np.random.default_rng([seed, n])
    systems = []
    for index in range(count):
        m = int(rng.integers(1, min(4, n) + 1))
        systems.append(random_stabilizable_system(rng, n, m, diagonal_q=index % 2 == 0))
    return systems


def solve_one(A, B, Q, R, K_dare, P_dare, solver):
    """SDP2 on ``x+ = A x + B u`` with ``solver``, compared with the DARE; a JSON-ready dict.

    The errors are computed whenever the solver returned gains, certified or not, so that a
    near miss is visible; they are None when it returned none. ``cpu_time`` is the process
    CPU time of the whole call (build, solves, certificate): unlike the wall-clock build and
    solve times it is not inflated when other jobs share the machine.
    """
    start = time.process_time()
    result = synthesize_pl(PiecewiseAffineSystem.from_linear(A, B), Q, R, solver=solver)
    cpu_time = time.process_time() - start
    returned = len(result.K) == 1
    return {
        "solver": solver,
        "success": result.success,
        "status": f"{result.report.solution_result} ({result.report.status})",
        "message": None if result.success else result.message,
        "recentred": result.recentred,
        "gains_refined": result.gains_refined,
        "K_error": relative_error(result.K[0], K_dare) if returned else None,
        "P_error": relative_error(result.P[0], P_dare) if returned else None,
        "build_time": result.report.build_time,
        "solve_time": result.report.solve_time,
        "cpu_time": cpu_time,
    }


def run_n(n, count, seed, solvers, bar):
    """The records of dimension ``n``: one per (system, solver)."""
    records = []
    for index, (A, B, Q, R) in enumerate(draw_systems(n, count, seed)):
        start = time.perf_counter()
        reference = lqr(A, B, Q, R)   # Drake's LQR, in the paper's sign u = K x
        K_dare, P_dare = reference.K, reference.P
        system = {"n": n, "m": B.shape[1], "index": index, "q_rank": int(np.linalg.matrix_rank(Q)),
                  "dare_time": time.perf_counter() - start,
                  "dare_condition": float(np.linalg.cond(P_dare))}
        for solver in solvers:
            records.append({**system, **solve_one(A, B, Q, R, K_dare, P_dare, solver)})
        bar.update()
    return records


def summarize(records):
    """Per (solver, n): counts, max/median errors (over the systems that returned gains), mean times."""
    summary = []
    for solver in dict.fromkeys(r["solver"] for r in records):
        for n in sorted({r["n"] for r in records if r["solver"] == solver}):
            group = [r for r in records if r["solver"] == solver and r["n"] == n]
            row = {"solver": solver, "n": n, "systems": len(group),
                   "certified": sum(r["success"] for r in group),
                   "returned": sum(r["K_error"] is not None for r in group)}
            for key in ("K_error", "P_error"):
                values = [r[key] for r in group if r[key] is not None]
                row[f"{key}_max"] = max(values) if values else None
                row[f"{key}_median"] = float(np.median(values)) if values else None
            for key in ("build_time", "solve_time", "cpu_time", "dare_time"):
                row[f"{key}_mean"] = float(np.mean([r[key] for r in group]))
            summary.append(row)
    return summary


def format_table(summary):
    """The summary as a fixed-width text table."""
    def number(value):
        return "-" if value is None else f"{value:.1e}"

    lines = [f"{'solver':<9}{'n':>3}{'cert':>7}  {'K err med':>9} {'K err max':>9}  "
             f"{'P err med':>9} {'P err max':>9}  {'build s':>8} {'solve s':>8} {'CPU s':>8} "
             f"{'DARE s':>8}"]
    for row in summary:
        lines.append(
            f"{row['solver']:<9}{row['n']:>3}{row['certified']:>4}/{row['systems']:<2}  "
            f"{number(row['K_error_median']):>9} {number(row['K_error_max']):>9}  "
            f"{number(row['P_error_median']):>9} {number(row['P_error_max']):>9}  "
            f"{row['build_time_mean']:>8.3f} {row['solve_time_mean']:>8.3f} "
            f"{row['cpu_time_mean']:>8.3f} {row['dare_time_mean']:>8.4f}")
    return "\n".join(lines)


def plot(records, summary, path):
    """Errors of every system (left) and mean times (right) against n, one colour per solver."""
    # A bare Figure needs no pyplot backend, so the script also runs without a display.
    figure = Figure(figsize=(12, 4.5), layout="constrained")
    errors, times = figure.subplots(1, 2)
    solvers = list(dict.fromkeys(r["solver"] for r in records))
    for colour, solver in zip(("C0", "C1", "C2", "C3"), solvers):
        mine = [r for r in records if r["solver"] == solver and r["K_error"] is not None]
        # Offset the solvers sideways so that their clouds do not hide each other.
        shift = 0.15 * (solvers.index(solver) - (len(solvers) - 1) / 2)
        for key, marker in (("K_error", "o"), ("P_error", "x")):
            errors.scatter([r["n"] + shift for r in mine], [max(r[key], 1e-16) for r in mine],
                           marker=marker, s=14, color=colour, alpha=0.6,
                           label=f"{solver}: {key[0]}")
        rows = [row for row in summary if row["solver"] == solver]
        errors.plot([row["n"] for row in rows], [row["K_error_median"] for row in rows],
                    color=colour, lw=1)
        times.plot([row["n"] for row in rows],
                   [row["build_time_mean"] + row["solve_time_mean"] for row in rows],
                   "o-", color=colour, label=f"{solver}: SDP2 build + solve (wall)")
        times.plot([row["n"] for row in rows], [row["cpu_time_mean"] for row in rows],
                   ":", color=colour, label=f"{solver}: whole call (CPU)")
    rows = [row for row in summary if row["solver"] == solvers[0]]
    times.plot([row["n"] for row in rows], [row["dare_time_mean"] for row in rows], "k--",
               label="DARE (Drake)")
    errors.set(yscale="log", xlabel="n", ylabel="relative Frobenius error vs DARE",
               title="Conjecture 1: SDP2 (23) vs DARE (line: median K error)")
    times.set(yscale="log", xlabel="n", ylabel="mean time per system [s]",
              title="Synthesis time")
    errors.legend(fontsize="small", ncol=2)
    times.legend(fontsize="small")
    for axes in (errors, times):
        axes.grid(True, which="both", alpha=0.3)
    figure.savefig(path, dpi=120)


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"n = 2..{QUICK[0]} with {QUICK[1]} systems each "
                             f"(default: n = 2..{FULL[0]} with {FULL[1]} each)")
    parser.add_argument("--out", type=Path,
                        help="JSON output; the PNG is written next to it (default: "
                             "results/conjecture1.json, or results/conjecture1_quick.json with "
                             "--quick, so that a quick run does not overwrite a full one)")
    parser.add_argument("--solvers", nargs="*", default=[],
                        choices=[name for name in solver_names() if name != "clarabel"],
                        help="solvers to run besides Clarabel")
    parser.add_argument("--max-n", type=int, default=None,
                        help="largest n (default: that of the mode); the other solvers are far "
                             "slower than Clarabel, so runs with --solvers may want a smaller one")
    parser.add_argument("--seed", type=int, default=2017)
    return parser.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    max_n, count = QUICK if args.quick else FULL
    max_n = max_n if args.max_n is None else args.max_n
    out = args.out or RESULTS / ("conjecture1_quick.json" if args.quick else "conjecture1.json")
    solvers = ["clarabel", *dict.fromkeys(args.solvers)]
    for solver in solvers:
        make_solver(solver)  # fail now, not after an hour, if a solver is unavailable
    out.parent.mkdir(parents=True, exist_ok=True)
    config = {"quick": args.quick, "n": [2, max_n], "systems_per_n": count, "seed": args.seed,
              "solvers": solvers, "finished_n": None, "wall_time": None}
    environment = {"python": platform.python_version(), "platform": platform.platform(),
                   "cpus": os.cpu_count(), "drake": version("drake"), "numpy": np.__version__}

    start = time.perf_counter()
    records = []
    with tqdm(total=(max_n - 1) * count, desc="systems", unit="system") as bar:
        for n in range(2, max_n + 1):
            records += run_n(n, count, args.seed, solvers, bar)
            config.update(finished_n=n, wall_time=time.perf_counter() - start)
            summary = summarize(records)
            out.write_text(json.dumps({"config": config, "environment": environment,
                                       "summary": summary, "records": records}, indent=1))
    plot(records, summary, out.with_suffix(".png"))
    print(format_table(summary))
    print(f"{len(records)} solves in {config['wall_time']:.1f} s; "
          f"wrote {out} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
