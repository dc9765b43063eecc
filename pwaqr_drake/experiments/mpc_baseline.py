"""The paper's argument against hybrid MPC, measured (the ``mpc_baseline`` experiment).

Closed-loop cost and online seconds per step of the PL and PWA laws, certified short-horizon
MPC and MIQP MPC side by side (:func:`.comparison.compare`), the MIQP back ends' times on
the pendulum-and-wall problem, and the box Valkyrie's push recovery: a short form of
:mod:`.mpc_vs_sdp`.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..records import CompactRepr
from ..systems.box_valkyrie.layout import BoxValkyrieParameters, layout_name
from .comparison import (REFERENCE_HORIZON, BackendRecord, MethodRecord, PushRecord,
                         backend_times, box_valkyrie_push_recovery, compare)
from .contract import DEFAULT_SIZE, Size, experiment_size
from .progress import stage
from .registry import BenchmarkSystem, benchmark_systems
from .report import Row
from .sweep import run_tasks


@dataclass(frozen=True, eq=False, repr=False)
class SystemComparison(CompactRepr):
    """:func:`.comparison.compare` on one system: its records and certified-MPC checks."""

    system: BenchmarkSystem
    records: tuple[MethodRecord, ...]
    checks: dict


@dataclass(frozen=True, eq=False, repr=False)
class MPCBaselineResult(CompactRepr):
    """What :func:`run` measured."""

    comparisons: tuple[SystemComparison, ...]
    backends: tuple[BackendRecord, ...]
    pushes: tuple[PushRecord, ...]


def compare_system(system: BenchmarkSystem, quick: bool) -> SystemComparison:
    """:func:`.comparison.compare` on ``system`` at the experiment's horizons.

    Parameters
    ----------
    system : BenchmarkSystem
    quick : bool
    """
    records, checks = compare(system, miqp_horizons=(10,) if quick else (5, 10),
                              certified_horizons=(1, 2, 3) if quick else (1, 2, 3, 4, 5))
    return SystemComparison(system, records, checks)


def run(out_dir: Path | str | None = None, size: Size | str = DEFAULT_SIZE,
        executor=None) -> MPCBaselineResult:
    """The side-by-side comparison (quick: the 4-cell system and the pendulum; one task per
    system on ``executor``, :func:`.sweep.run_tasks`), the back-end times on the
    pendulum-and-wall MIQP and the box Valkyrie's push recovery (``out_dir`` is unused: the
    experiment writes no file).

    Parameters
    ----------
    out_dir : Path or str, optional
    size : Size or str, default DEFAULT_SIZE
    executor : Executor or dask Client, optional
    """
    quick = experiment_size(size) is Size.QUICK
    systems = benchmark_systems(quick)
    comparisons = run_tasks(compare_system, [(system, quick) for system in
                                             (systems[:2] if quick else systems)],
                            executor, description="side-by-side comparisons")
    stage("MIQP back ends on the pendulum and wall")
    pendulum = systems[1]
    backends = backend_times(pendulum, (10,) if quick else (10, 20), pendulum.states)
    pushes, miqp_pushes = ([1.0], None) if quick else (np.round(np.arange(0.2, 2.01, 0.2), 3),
                                                       [0.6, 1.2])
    recovery = box_valkyrie_push_recovery(pushes, certified_horizons=(1,) if quick else (1, 2),
                                          miqp_horizon=2 if quick else 5,
                                          miqp_pushes=miqp_pushes, steps=40 if quick else 100)
    return MPCBaselineResult(tuple(comparisons), backends, recovery)


def rows(result: MPCBaselineResult) -> list[Row]:
    """The report rows of :mod:`pwaqr_drake.reproduce` (experiment ``mpc``).

    Parameters
    ----------
    result : MPCBaselineResult
    """
    rows = []
    for comparison in result.comparisons:
        name, count = comparison.system.name, len(comparison.system.states)
        for r in comparison.records:
            label = r.method + (f" N={r.horizon}" if r.horizon else "")
            # Without a reference cost (the reference MIQP failed from every state) there is
            # no ratio: say so rather than print nan.
            rows.append(Row("mpc", f"{name}: {label}: closed-loop cost / MIQP MPC"
                                   f"(N={REFERENCE_HORIZON}), median over {count} states",
                            r.cost_ratio if np.isfinite(r.cost_ratio) else "no reference",
                            note=f"{r.median_step_time:.3g} s per step (max "
                                 f"{r.max_step_time:.3g})" + (f", {r.solver}" if r.solver else "")
                            + (f", {r.failures} failed" if r.failures else "")))
        for horizon, check in comparison.checks.items():
            rows.append(Row("mpc", f"{name}: certified MPC N={horizon}: sampled J_N decrease",
                            "passed" if check.passed else "FAILED",
                            note=f"worst {check.worst:.2e}, J_N / V <= "
                                 f"{check.worst_bound_ratio:.3f}"))
    for r in result.backends:
        quantity = (f"{r.system}: MIQP N={r.horizon} (DARE + terminal set), {r.solver}: "
                    "max seconds")
        if r.error:
            rows.append(Row("mpc", quantity, "refused", note=r.error[:120]))
            continue
        rows.append(Row("mpc", quantity, float(np.max(r.seconds)),
                        note=f"proven optimal {sum(r.optimal)}/{len(r.optimal)}, feasible "
                             f"{sum(r.feasible)}"))
    for r in result.pushes:
        label = r.controller + (f" N={r.horizon}" if r.horizon else "")
        # The pushes run on the default layout (box_valkyrie_push_recovery).
        floor = layout_name(BoxValkyrieParameters())
        rows.append(Row("mpc", f"box_valkyrie ({floor} floor): {label}: pushes recovered "
                               "(largest m/s), cost sum",
                        f"{sum(r.recovered)}/{len(r.recovered)} ({r.largest_recovered:g}), "
                        f"{np.sum(r.costs):.4g}", note=f"{r.median_step_time:.3g} s per step"))
    return rows
