"""Hybrid MPC (MIQP) against the offline SDP controllers: online time and closed-loop cost.

The paper claims that MIQP hybrid MPC "scales badly with the number of time steps and is too
slow for online computation" while the SDP controllers are computed offline. This module
measures, for every system of :func:`~.registry.benchmark_systems` that takes part in a section:

* ``online``: seconds per control step of the PL controller (mode lookup + gain, the SDP2 or
  SDP2* law) and of one MIQP solve of :class:`pwaqr_drake.mpc.hybrid.HybridMPC` at each
  horizon, in both formulations, from each initial state; the ratio of the medians;
* ``cost``: closed-loop cost (12), summed until convergence, of SDP1/2/4 (or the starred
  methods) and of receding-horizon MPC from each initial state; the ratio MPC / SDP;
* ``fig4``: the Fig. 4 sweep (least-cost method of SDP1-SDP4 per initial state) of the 4-cell
  system, on the chosen executor;
* ``side_by_side``: :func:`pwaqr_drake.experiments.comparison.compare` on the 4-cell and the
  two wall systems: closed-loop cost and online seconds per step of the PL law, the PWA law,
  certified short-horizon MPC (N = 1..3) and MIQP MPC (N = 5, 10, 20, best back end), with
  the cost ratio to MIQP MPC(N = 10) and the sampled certificate of certified MPC;
* ``backends``: time to proven optimality of every MIQP back end on the 4-cell problem (N = 5,
  10, 20) and on the pendulum-and-wall problem at N = 10 and 20 with the DARE terminal cost
  and the LQR-invariant terminal set;
* ``box_valkyrie``: push recovery on the box Valkyrie's contact plant of the SDP2* law,
  certified MPC and MIQP MPC (recovered pushes, cost, seconds per step).

:func:`run` writes ``mpc_vs_sdp[_quick].json`` (``mpc_vs_sdp_<sections>[_quick].json`` for
a subset of the sections) and PNG plots to its folder; ``benchmarks/mpc_vs_sdp.py`` is its
command line. A system is one :class:`~.registry.BenchmarkSystem` of the registry.
"""

import json
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from ..errors import OptionError
from ..plotting import legend_outside
from .comparison import MethodRecord
from .contract import DEFAULT_SIZE, Measurement, Size, experiment_size
from .mpc_sections import (CostRecord, OnlineRecord, backends_section, box_valkyrie_section,
                           cost_section, default_solver, fig4_section, online_section,
                           side_by_side_section)
from .registry import BenchmarkSystem, benchmark_systems
from .report import Row
from .sweep import SweepResult, dask_client, plot_best

#: The sections of :func:`run`, in order.
SECTIONS = ("online", "cost", "fig4", "side_by_side", "backends", "box_valkyrie")


def _json_safe(value):
    """``value`` with every NaN float replaced by None, recursively (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and np.isnan(value):
        return None
    return value


def make_executor(name: str, workers: int) -> tuple[object, Callable[[], object]]:
    """``(executor or None, closer)`` for ``"serial"``, ``"process"`` or ``"dask"``.

    Parameters
    ----------
    name : str
    workers : int
    """
    if name == "serial":
        return None, lambda: None
    if name == "process":
        executor = ProcessPoolExecutor(workers)
        return executor, executor.shutdown
    return dask_client("local", workers)


def plot_side_by_side(records: Sequence[MethodRecord], out: Path, suffix: str) -> Path:
    """Cost ratio to MIQP MPC(N = 10) against the median online seconds per step.

    Parameters
    ----------
    records : Sequence[MethodRecord]
    out : Path
    suffix : str
    """
    figure = Figure(figsize=(8.5, 4.5), layout="constrained")
    ax = figure.subplots()
    markers = {"four_cell": "o", "pendulum_wall": "s", "spring_wall": "^"}
    methods = sorted({(r.method, r.horizon or 0) for r in records}, key=str)
    for index, (method, horizon) in enumerate(methods):
        rows = [r for r in records if r.method == method and (r.horizon or 0) == horizon
                and np.isfinite(r.cost_ratio)]
        for row in rows:
            ax.scatter(row.median_step_time, row.cost_ratio, color=colormaps["tab20"](index % 20),
                       marker=markers.get(row.system, "x"),
                       label=f"{method}" + (f" N={horizon}" if horizon else "")
                       if row is rows[0] else None)
    ax.set_xscale("log")
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xlabel("online time per step, median (s)")
    ax.set_ylabel("closed-loop cost / MIQP MPC(N=10)")
    ax.set_title("Cost against online time (o: 4-cell, s: pendulum wall, ^: spring wall)")
    legend_outside(ax, fontsize="x-small")
    path = out / f"mpc_cost_vs_time{suffix}.png"
    figure.savefig(path, dpi=120)
    return path


def plot(online: Sequence[OnlineRecord], costs: Sequence[CostRecord],
         fig4_result: SweepResult | None, out: Path, suffix: str) -> list[Path]:
    """Write the online-time, cost-ratio and Fig. 4 plots; return their paths.

    Parameters
    ----------
    online : Sequence[OnlineRecord]
    costs : Sequence[CostRecord]
    fig4_result : SweepResult
    out : Path
    suffix : str
    """
    paths = []
    figure = Figure(figsize=(8.5, 4), layout="constrained")
    ax = figure.subplots()
    for index, name in enumerate(sorted({r.system for r in online})):
        sdp = [r for r in online if r.system == name and r.horizon is None][0]
        ax.axhline(sdp.median_time, color=f"C{index}", linestyle=":",
                   label=f"{name}: {sdp.controller} law")
        for marker, formulation in zip("os", ("big-M", "convex-hull")):
            rows = [r for r in online if r.system == name and r.formulation == formulation]
            if rows:
                ax.plot([r.horizon for r in rows], [r.median_time for r in rows],
                        marker=marker, color=f"C{index}", label=f"{name}: MPC {formulation}")
    ax.set_yscale("log")
    ax.set_xlabel("MPC horizon N (steps)")
    ax.set_ylabel("online time per control step, median (s)")
    ax.set_title("SDP laws (dotted) vs hybrid MPC: online time")
    legend_outside(ax, fontsize="x-small")
    paths.append(out / f"mpc_online_time{suffix}.png")
    figure.savefig(paths[-1], dpi=120)

    if costs:
        paths.append(plot_cost_ratios(costs, out / f"mpc_cost_ratio{suffix}.png"))
    if fig4_result is not None:
        figure = Figure(figsize=(5, 5))
        plot_best(fig4_result, figure.subplots())
        figure.tight_layout()
        paths.append(out / f"fig4{suffix}.png")
        figure.savefig(paths[-1], dpi=120)
    return paths


def plot_cost_ratios(costs: Sequence[CostRecord], path: Path) -> Path:
    """Closed-loop cost of MPC over each SDP controller's, per initial state and system.

    Parameters
    ----------
    costs : Sequence[CostRecord]
    path : Path
    """
    figure = Figure(figsize=(7.5, 4), layout="constrained")
    ax = figure.subplots()
    for offset, record in enumerate(costs):
        values = np.array(record.costs, dtype=float)
        for j, method in enumerate(record.controllers[:-1]):
            ax.scatter(np.full(len(values), offset * 4 + j), values[:, -1] / values[:, j], s=12,
                       color=f"C{j}", label=method if offset == 0 else None)
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xticks([offset * 4 + 1 for offset in range(len(costs))],
                  [record.system for record in costs])
    ax.set_ylabel("closed-loop cost MPC / SDP (one dot per initial state)")
    ax.set_title(f"Hybrid MPC (N = {costs[0].mpc_horizon}) against the SDP controllers")
    legend_outside(ax, title="SDP controller", fontsize="x-small")
    figure.savefig(path, dpi=120)
    return path


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE, solver: str | None = None,
        executor_name: str = "serial", workers: int = 2,
        systems: Sequence[BenchmarkSystem] | None = None,
        sections: Sequence[str] = SECTIONS) -> Measurement:
    """Run the sections and write the JSON and plots into ``out_dir``; the result's document
    is the JSON's, with ``"plots"``, the paths of the plots.

    Parameters
    ----------
    out_dir : path-like
    size : Size or str
    solver : str, optional
        The MIQP back end (:func:`default_solver` when omitted).
    executor_name : {"serial", "process", "dask"}
        Where the sweeps' tasks run (:func:`make_executor`).
    workers : int
        Processes or Dask workers.
    systems : sequence of BenchmarkSystem, optional
        :func:`~.registry.benchmark_systems` of the size when omitted.
    sections : sequence of str
        Which of :data:`SECTIONS` run.

    Raises
    ------
    OptionError
        An unknown section.
    """
    size = experiment_size(size)
    quick = size is Size.QUICK
    solver = solver or default_solver(quick)
    systems = benchmark_systems(quick) if systems is None else systems
    horizons = (5,) if quick else (5, 10, 20)
    formulations = ("convex-hull",) if quick else ("big-M", "convex-hull")
    cost_horizon = 5 if quick else 10
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise OptionError(f"unknown sections {sorted(unknown)}; choose from {SECTIONS}")
    suffix = ("" if tuple(sections) == SECTIONS else "_" + "_".join(sections)) \
        + ("_quick" if quick else "")
    executor, close = make_executor(executor_name, workers)
    start = time.perf_counter()
    try:
        online = [r for s in systems if "online" in s.sections and "online" in sections
                  for r in online_section(s, horizons, formulations, solver, quick)]
        costs = [cost_section(s, cost_horizon, solver, quick, executor)
                 for s in systems if "cost" in s.sections and "cost" in sections]
        fig4 = [fig4_section(s, 3 if quick else 11, executor, executor_name)
                for s in systems if "fig4" in s.sections and "fig4" in sections]
        side, checks = (side_by_side_section(quick) if "side_by_side" in sections
                        else ([], []))
        backends = backends_section(quick) if "backends" in sections else []
        valkyrie = box_valkyrie_section(quick) if "box_valkyrie" in sections else []
    finally:
        close()
    document = {
        "benchmark": "mpc_vs_sdp", "quick": quick, "mpc_solver": solver,
        "executor": executor_name, "wall_time": time.perf_counter() - start,
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "online": [asdict(r) for r in online], "cost": [asdict(r) for r in costs],
        "fig4": [asdict(record) for record, _ in fig4],
        "side_by_side": [asdict(r) for r in side], "certificate_checks": checks,
        "backends": backends, "box_valkyrie": valkyrie,
    }
    path = out / f"mpc_vs_sdp{suffix}.json"
    path.write_text(json.dumps(_json_safe(document), indent=1))
    document["plots"] = ([str(p) for p in plot(online, costs, fig4[0][1] if fig4 else None,
                                                    out, suffix)] if online else [])
    if side:
        document["plots"].append(str(plot_side_by_side(side, out, suffix)))
    return Measurement.of("mpc_vs_sdp", size, document, path)


def rows(result: Measurement) -> list[Row]:
    """The side-by-side costs (over MIQP MPC at N = 10) and online times, one row each.

    Parameters
    ----------
    result : Measurement
    """
    found = [Row("mpc_vs_sdp", f"{r['system']}: {r['controller']} online step"
                 + (f" (N = {r['horizon']}, {r['formulation']})" if r["horizon"] else ""),
                 f"{r['median_time']:.2e} s", None, f"x{r['ratio_to_sdp']:.3g} the law's")
             for r in result.document["online"]]
    found += [Row("mpc_vs_sdp", f"{r['system']}: {r['method']}"
                  + (f" N = {r['horizon']}" if r["horizon"] else "") + " cost / MIQP(N = 10)",
                  r["cost_ratio"], None, f"{r['failures']} failures")
              for r in result.document["side_by_side"]]
    return found


def _f(value, spec):
    """``value`` formatted with ``spec``; "nan" for None or NaN (JSON round trips)."""
    return "nan" if value is None or (isinstance(value, float) and np.isnan(value)) \
        else format(value, spec)


def summary(document: Mapping) -> list[str]:
    """Human-readable lines of the ratios.

    Parameters
    ----------
    document : mapping
        The document of :func:`run`'s result (or its JSON, read back).
    """
    lines = []
    for r in document["online"]:
        label = r["controller"] if r["horizon"] is None else (
            f"{r['controller']} N={r['horizon']} {r['formulation']}")
        lines.append(f"online {r['system']:14s} {label:32s} median {r['median_time']:.2e} s "
                     f"max {r['max_time']:.2e} s  x{r['ratio_to_sdp']:.3g}")
    for r in document["cost"]:
        for method, ratio in r["mpc_over_sdp"].items():
            if ratio is None:
                lines.append(f"cost   {r['system']:14s} MPC / {method}: no converged pair")
                continue
            lines.append(f"cost   {r['system']:14s} MPC(N={r['mpc_horizon']}) / {method:6s} "
                         f"mean {ratio['mean']:.4f} min {ratio['min']:.4f} max {ratio['max']:.4f} "
                         f"({ratio['count']} states)")
    for r in document.get("side_by_side", []):
        label = r["method"] + (f" N={r['horizon']}" if r["horizon"] else "")
        lines.append(f"side   {r['system']:14s} {label:20s} cost/MIQP(N=10) "
                     f"{_f(r['cost_ratio'], '.4f')} median step "
                     f"{_f(r['median_step_time'], '.2e')} s (max {_f(r['max_step_time'], '.2e')})"
                     f" failures {r['failures']}" + (f" {r['solver']}" if r["solver"] else ""))
    for c in document.get("certificate_checks", []):
        lines.append(f"cert   {c['system']:14s} N={c['horizon']} passed {c['passed']} worst "
                     f"{_f(c['worst'], '.2e')} J_N/V <= {_f(c['worst_bound_ratio'], '.3f')} "
                     f"({c['count']} states)")
    for r in document.get("backends", []):
        if r["error"]:
            lines.append(f"solver {r['system']:14s} N={r['horizon']} {r['solver']}: "
                         f"{r['error'][:80]}")
            continue
        lines.append(f"solver {r['system']:14s} N={r['horizon']} {r['solver']:6s} max "
                     f"{_f(max(r['seconds']), '.2f')} s median "
                     f"{_f(float(np.median(r['seconds'])), '.2f')} s, "
                     f"proven {sum(r['optimal'])}/{len(r['optimal'])}, feasible "
                     f"{sum(r['feasible'])}")
    for r in document.get("box_valkyrie", []):
        label = r["controller"] + (f" N={r['horizon']}" if r["horizon"] else "")
        lines.append(f"valk   {label:20s} recovered {sum(r['recovered'])}/{len(r['recovered'])} "
                     f"(largest {r['largest_recovered']:g} m/s) cost "
                     f"{[_f(v, '.2f') for v in r['costs']]} median step "
                     f"{_f(r['median_step_time'], '.2e')} s (max {_f(r['max_step_time'], '.2e')})")
    for r in document["fig4"]:
        counts = {m: r["best"].count(m) for m in r["methods"]}
        lines.append(f"fig4   {r['system']:14s} least-cost counts {counts} "
                     f"({r['wall_time']:.1f} s, {r['executor']})")
    return lines
