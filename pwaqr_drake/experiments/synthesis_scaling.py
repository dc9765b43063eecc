"""Offline synthesis time of SDP2 (23) against modes, states and inputs, per solver back end.

The family is :func:`pwaqr_drake.testing.certifiable_family`: modes near a common ``A_0``
with a common quadratic certificate by construction (so every member is certifiable and
the timings measure synthesis, not failure), cells are slabs along ``x_1``, ``S`` is all
``s^2`` pairs, ``Q = I``, ``R = I``. Each case is timed twice per back end: the whole
:func:`pwaqr_drake.synthesize_pl` as a user calls it (``"full"``: preconditioned first pass,
a recentred pass where needed, gain refinement, certificate) and one pass with
``refine=False`` (``"one pass"``). A (back end, pipeline) series skips the remaining, larger
cases once one exceeds ``max_seconds``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..plotting import legend_outside
from ..records import CompactRepr
from ..synthesis.pl import synthesize_pl
from ..testing import certifiable_family
from .contract import DEFAULT_SIZE, Size, experiment_size
from .report import Row
from .serialize import write_json

#: ``(modes, states, inputs)``: the cases of issue 11's table, then an ``n`` sweep.
FULL_CASES = ((2, 8, 2), (4, 8, 2), (8, 8, 2), (2, 16, 4), (4, 12, 4), (4, 16, 4),
              (8, 12, 4), (4, 20, 8), (8, 20, 8),
              (4, 4, 4), (4, 8, 4), (4, 20, 4), (2, 20, 2), (6, 8, 2))
QUICK_CASES = ((2, 4, 2), (3, 4, 2), (4, 4, 2))
PIPELINES = ("full", "one pass")


@dataclass(frozen=True)
class ScalingRecord:
    """One synthesis of one family member.

    ``total_time`` is the wall time of the call (build, every pass, refinement,
    certificate); ``iterations`` sums the interior-point iterations of the passes.
    ``skipped`` records a case not run because a smaller one of the series was too slow.
    """

    solver: str
    pipeline: str
    num_modes: int
    num_states: int
    num_inputs: int
    num_transitions: int
    build_time: float | None
    solve_time: float | None
    total_time: float | None
    passes: int
    iterations: int | None
    success: bool
    status: str
    skipped: bool


@dataclass(frozen=True, eq=False, repr=False)
class ScalingResult(CompactRepr):
    """Every record of a run, with the settings and the files written.

    Attributes
    ----------
    size : Size
    solvers : tuple of str
    max_seconds : float
    wall_time : float
    records : tuple of ScalingRecord
    json, figure : Path
    """

    size: Size
    solvers: tuple
    max_seconds: float
    wall_time: float
    records: tuple
    json: Path
    figure: Path


def time_case(solver: str, pipeline: str, case: tuple) -> ScalingRecord:
    """Synthesize SDP2 for one family member with one back end and pipeline.

    Parameters
    ----------
    solver, pipeline : str
    case : tuple
    """
    s, n, m = case
    pwa = certifiable_family(s, n, m)
    start = time.perf_counter()
    result = synthesize_pl(pwa, np.eye(n), np.eye(m), solver=solver,
                           refine=pipeline == "full")
    total = time.perf_counter() - start
    passes = result.report.passes
    iterations = [p.iterations for p in passes]
    return ScalingRecord(
        solver=solver, pipeline=pipeline, num_modes=s, num_states=n, num_inputs=m,
        num_transitions=s * s, build_time=result.report.build_time,
        solve_time=result.report.solve_time, total_time=total, passes=len(passes),
        iterations=(sum(iterations) if iterations and None not in iterations else None),
        success=result.success, status=result.report.status, skipped=False)


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE,
        solvers: Sequence[str] = ("clarabel", "drake-clarabel"), max_seconds: float = 300.0,
        progress: Callable[[str], object] | None = print) -> ScalingResult:
    """Time every case of :data:`QUICK_CASES` or :data:`FULL_CASES` (module docstring);
    write ``synthesis_scaling[_quick].json`` and ``.png`` into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
    size : Size or str
        Quick: :data:`QUICK_CASES`; full: :data:`FULL_CASES`.
    solvers : sequence of str
        The back ends timed.
    max_seconds : float
        A series skips its remaining cases after one this slow.
    progress : callable or None
        Called with one line per case (None: silent).
    """
    size = experiment_size(size)
    cases = QUICK_CASES if size is Size.QUICK else FULL_CASES
    records = []
    start = time.perf_counter()
    for solver in solvers:
        for pipeline in PIPELINES:
            too_slow = False
            for case in cases:
                if too_slow:
                    s, n, m = case
                    records.append(ScalingRecord(solver, pipeline, s, n, m, s * s, None, None,
                                                 None, 0, None, False, "skipped", True))
                    continue
                record = time_case(solver, pipeline, case)
                records.append(record)
                if progress is not None:
                    progress(f"{solver:14s} {pipeline:8s} s={case[0]} n={case[1]:2d} "
                             f"m={case[2]} |S|={case[0] ** 2:2d}  {record.total_time:8.2f} s "
                             f"({record.passes} passes, {record.iterations} iterations) "
                             f"certified={record.success}")
                too_slow = record.total_time > max_seconds
    out_dir = Path(out_dir)
    suffix = "_quick" if size is Size.QUICK else ""
    result = ScalingResult(size=size, solvers=tuple(solvers), max_seconds=max_seconds,
                           wall_time=time.perf_counter() - start, records=tuple(records),
                           json=out_dir / f"synthesis_scaling{suffix}.json",
                           figure=plot(records, out_dir / f"synthesis_scaling{suffix}.png"))
    write_json(result.json, result)
    return result


def rows(result: ScalingResult) -> list[Row]:
    """Per back end and pipeline, the largest case timed and its seconds.

    Parameters
    ----------
    result : ScalingResult
    """
    found = []
    for solver in result.solvers:
        for pipeline in PIPELINES:
            timed = [r for r in result.records if (r.solver, r.pipeline) == (solver, pipeline)
                     and not r.skipped]
            if timed:
                last = max(timed, key=lambda r: r.total_time)
                found.append(Row("synthesis_scaling", f"SDP2 {solver}, {pipeline}: slowest case "
                                 f"(s, n, m) = ({last.num_modes}, {last.num_states}, "
                                 f"{last.num_inputs})", f"{last.total_time:.2f} s", None,
                                 f"certified {last.success}"))
    return found


def plot(records: Sequence[ScalingRecord], path: Path) -> Path:
    """Total seconds against ``|S|`` and against ``n``, one marker per back end and pipeline.

    Parameters
    ----------
    records : sequence of ScalingRecord
    path : path-like
        The PNG written.
    """
    from matplotlib.figure import Figure

    figure = Figure(figsize=(11, 4), layout="constrained")
    axes = figure.subplots(1, 2, sharey=True)
    series = sorted({(r.solver, r.pipeline) for r in records})
    for index, (solver, pipeline) in enumerate(series):
        rows = [r for r in records
                if (r.solver, r.pipeline) == (solver, pipeline) and not r.skipped]
        style = dict(marker="o" if pipeline == "full" else "s", linestyle="none",
                     color=f"C{index}", label=f"{solver}, {pipeline}")
        axes[0].plot([r.num_transitions for r in rows], [r.total_time for r in rows], **style)
        axes[1].plot([r.num_states for r in rows], [r.total_time for r in rows], **style)
    for ax, label in zip(axes, ("|S| (mode pairs)", "n (states)")):
        ax.set_xlabel(label)
        ax.set_yscale("log")
    axes[0].set_xscale("log")
    axes[0].set_ylabel("SDP2 synthesis time, whole call (s)")
    legend_outside(axes[1], title="solver, pipeline", fontsize="x-small")
    figure.suptitle("SDP2 synthesis time on the certifiable family")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    return path
