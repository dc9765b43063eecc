"""Offline synthesis time of SDP2 (23) versus the number of modes, transitions and states.

The paper argues that its SDPs scale with the transition set ``S`` (at most quadratic in the
number of modes) instead of the number of mode sequences. This script draws synthetic PWA
families and times :func:`pwaqr_drake.synthesize_pl` (SDP2, one pass: ``refine=False``),
reporting the program build time and the solver time separately, per solver:

* the cells are ``s`` slabs along ``x_1`` (breakpoints evenly spaced in [-1, 1]), so a mode
  can only switch to its neighbours; ``S`` is either all ``s^2`` pairs (``"all"``) or the
  ``3 s - 2`` neighbour pairs (``"neighbours"``). The neighbour set times the smaller SDP
  only: one step can cross a middle slab, so the certificate finds sampled transitions
  outside it and reports the result uncertified;
* every mode is linear (``c_i = 0``, as SDP2 requires), ``A_i = A_0 + 0.02 G_i / sqrt(n)``
  around a common ``A_0 = I + 0.1 G_0 / sqrt(n)`` (``G`` standard normal; the ``sqrt(n)``
  keeps the spectrum comparable across ``n``), and all modes share ``B`` (n x 2,
  standard normal), seeded by ``(s, n)``. Independent ``A_i = I + 0.1 G_i`` made most
  families uncertifiable (near-infeasible SDPs that Clarabel ends as ``AlmostSolved``),
  which times the solver's failure, not the synthesis.

Usage::

    python3 benchmarks/synthesis_scaling.py --quick      # s = 2, 3, 4; n = 4 (seconds)
    python3 benchmarks/synthesis_scaling.py              # s = 2..16, n = 4..20
    python3 benchmarks/synthesis_scaling.py --solvers clarabel csdp --max-solve 120

A (solver, S) series stops growing ``n`` for a given ``s`` once one solve exceeds
``--max-solve`` seconds (the rest are recorded as skipped). Writes
``synthesis_scaling[_quick].json`` and a PNG to ``--out``.
"""

import argparse
import json
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from pwaqr_drake import PiecewiseAffineSystem, box, synthesize_pl

RESULTS = Path(__file__).resolve().parent / "results"
INPUTS = 2
QUICK = {"modes": (2, 3, 4), "states": (4,), "solvers": ("clarabel",)}
FULL = {"modes": (2, 4, 8, 16), "states": (4, 8, 12, 16, 20), "solvers": ("clarabel", "csdp")}


def synthetic_pwa(num_modes, num_states, seed=0, num_inputs=INPUTS):
    """The synthetic family of the module docstring (slab cells along ``x_1``), with
    ``num_inputs`` columns of the shared ``B`` (drawn last, so the modes do not depend on it)."""
    rng = np.random.default_rng([seed, num_modes, num_states])
    edges = np.linspace(-1.0, 1.0, num_modes + 1)
    big = 1e3  # the other coordinates are unbounded in every cell
    cells = []
    for i in range(num_modes):
        lower = np.full(num_states, -big)
        upper = np.full(num_states, big)
        lower[0] = -big if i == 0 else edges[i]
        upper[0] = big if i == num_modes - 1 else edges[i + 1]
        cells.append(box(lower, upper))
    spread = 1.0 / np.sqrt(num_states)   # keeps the spectral radius of A_0 - I near 0.1
    common = np.eye(num_states) + 0.1 * spread * rng.standard_normal((num_states, num_states))
    A = [common + 0.02 * spread * rng.standard_normal((num_states, num_states))
         for _ in range(num_modes)]
    B = rng.standard_normal((num_states, num_inputs))
    return PiecewiseAffineSystem(A, [B] * num_modes, cells=cells)


def neighbour_transitions(num_modes):
    """``{(i, j) : |i - j| <= 1}``, the transitions the slab cells allow (3 s - 2 pairs)."""
    return tuple((i, j) for i in range(num_modes) for j in range(num_modes) if abs(i - j) <= 1)


@dataclass(frozen=True)
class ScalingRecord:
    """One synthesis: its size, times and outcome (``skipped`` when past the time cap)."""

    solver: str
    transition_set: str
    num_modes: int
    num_states: int
    num_transitions: int
    build_time: float | None
    solve_time: float | None
    solution_result: str
    certified: bool
    skipped: bool


def run_one(solver, transition_set, s, n):
    pwa = synthetic_pwa(s, n)
    transitions = None if transition_set == "all" else neighbour_transitions(s)
    count = s * s if transitions is None else len(transitions)
    result = synthesize_pl(pwa, np.eye(n), np.eye(INPUTS), method="SDP2", solver=solver,
                           transitions=transitions, refine=False, samples_per_cell=20)
    return ScalingRecord(solver, transition_set, s, n, count, result.report.build_time,
                         result.report.solve_time, result.report.solution_result,
                         result.success, False)


def run(quick=False, out=RESULTS, solvers=None, max_solve=120.0):
    """Run the grid, write JSON and a plot; return the JSON document as a dict."""
    grid = QUICK if quick else FULL
    solvers = tuple(solvers or grid["solvers"])
    records = []
    start = time.perf_counter()
    for solver in solvers:
        for transition_set in ("all", "neighbours"):
            for s in grid["modes"]:
                too_slow = False
                for n in grid["states"]:
                    count = s * s if transition_set == "all" else 3 * s - 2
                    if too_slow:
                        records.append(ScalingRecord(solver, transition_set, s, n, count, None,
                                                     None, "skipped", False, True))
                        continue
                    record = run_one(solver, transition_set, s, n)
                    records.append(record)
                    print(f"{solver:9s} S={transition_set:10s} s={s:2d} n={n:2d} |S|={count:3d} "
                          f"build {record.build_time:7.3f} s solve {record.solve_time:8.3f} s "
                          f"{record.solution_result} certified={record.certified}", flush=True)
                    too_slow = record.solve_time > max_solve
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    suffix = "_quick" if quick else ""
    document = {"benchmark": "synthesis_scaling", "quick": quick, "method": "SDP2",
                "inputs": INPUTS, "max_solve": max_solve,
                "wall_time": time.perf_counter() - start,
                "machine": {"platform": platform.platform(), "python": platform.python_version()},
                "records": [asdict(r) for r in records]}
    path = out / f"synthesis_scaling{suffix}.json"
    path.write_text(json.dumps(document, indent=1))
    document["json"] = str(path)
    document["plot"] = str(plot(records, out / f"synthesis_scaling{suffix}.png"))
    return document


def plot(records, path):
    """Build and solve time against the number of transitions, one line per (solver, n)."""
    figure = Figure(figsize=(10, 4))
    axes = figure.subplots(1, 2, sharey=True)
    series = sorted({(r.solver, r.num_states) for r in records})
    for index, (solver, n) in enumerate(series):
        rows = sorted((r for r in records if (r.solver, r.num_states) == (solver, n)
                       and not r.skipped), key=lambda r: r.num_transitions)
        for ax, key in zip(axes, ("build_time", "solve_time")):
            ax.plot([r.num_transitions for r in rows], [getattr(r, key) for r in rows],
                    marker="o" if solver == "clarabel" else "s", color=f"C{index % 10}",
                    label=f"{solver} n={n}")
    for ax, title in zip(axes, ("SDP build time", "SDP solve time")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("|S| (LMI blocks)")
        ax.set_title(title)
    axes[0].set_ylabel("seconds")
    axes[1].legend(fontsize="x-small", ncol=2)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    return path


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--solvers", nargs="+", default=None)
    parser.add_argument("--max-solve", type=float, default=120.0)
    args = parser.parse_args()
    document = run(quick=args.quick, out=args.out, solvers=args.solvers,
                   max_solve=args.max_solve)
    print(f"wrote {document['json']} and {document['plot']}")


if __name__ == "__main__":
    main()
