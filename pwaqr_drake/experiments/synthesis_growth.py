"""SDP2 synthesis time and peak memory against modes and states, in the pair, shared and hub forms.

The family is :func:`pwaqr_drake.testing.certifiable_family` with its box as the domain
(``bounded=True``: the cells tile it, so the cover check is cheap at 64 cells), ``S`` all
``s^2`` pairs, ``Q = I``, ``R = I``, the whole :func:`pwaqr_drake.synthesize_pl` as a user
calls it. Each case runs in a fresh process (its peak resident memory is that process's
high-water mark, :func:`peak_resident_memory`) once per ``pair_form``: ``"pair"`` (one block per pair), ``"shared"`` (a
successor bound per mode, exact) and ``"hub"`` (the bounds through one common ``U``,
sufficient; :mod:`pwaqr_drake.synthesis.successor`), in the same run, with the ratios of each
form over the shared one (the exact form the hub replaces). Each certified result is
re-checked after the solve as every synthesis is (by the pair checks and by sampling,
:func:`~pwaqr_drake.certify_law`); the record keeps the worst sampled decrease and the sum of
``trace W_i`` (the objective (23), to compare the forms' optima). A case the memory estimate
refuses (:mod:`pwaqr_drake.synthesis.size`) is
recorded as refused, with the estimate. The machine's load average is recorded with each
time: on a shared machine the wall time grows with it, the CPU time much less.
"""

from __future__ import annotations

import dataclasses
import os
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from enum import Enum
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from .contract import DEFAULT_SIZE, Size, experiment_size
from .report import Row
from .serialize import write_json

#: ``(modes, states, inputs)``: modes at 12 states and 4 inputs, states at 4 modes and 4
#: inputs, then the sizes of issue 28.
FULL_CASES = ((2, 12, 4), (4, 12, 4), (8, 12, 4), (16, 12, 4), (4, 8, 4), (4, 16, 4),
              (4, 20, 4), (4, 20, 8), (16, 20, 8), (64, 12, 4))
QUICK_CASES = ((2, 6, 2), (4, 6, 2), (2, 8, 2), (4, 8, 2))
FORMS = ("pair", "shared", "hub")


class CaseStatus(Enum):
    """How one synthesis of the benchmark ended."""

    CERTIFIED = "certified"
    FAILED = "failed"
    #: By the memory estimate, before anything was built.
    REFUSED = "refused"


@dataclass(frozen=True)
class GrowthRecord:
    """One synthesis: ``status`` is a :class:`CaseStatus` (``REFUSED``: by the
    memory estimate, before building); times in seconds, memory in bytes."""

    pair_form: str
    num_modes: int
    num_states: int
    num_inputs: int
    num_transitions: int
    wall_time: float | None
    cpu_time: float | None
    peak_memory: float | None
    estimated_memory: float
    load_average: float
    passes: int
    iterations: int | None
    status: CaseStatus
    message: str
    #: The objective (23), ``sum_i trace W_i``, and the certificate's worst sampled decrease
    #: (None when refused or failed).
    trace: float | None = None
    worst_sample: float | None = None


@dataclass(frozen=True, eq=False)
class GrowthResult:
    """Every record of a run; ``ratios`` maps ``"s,n,m"`` to ``{form: {"wall", "cpu",
    "memory", "trace"}}``, each form's over the shared form's (where both were certified);
    ``json`` the file it was written to."""

    quick: bool
    memory_limit: float | None
    records: tuple
    ratios: dict
    wall_time: float
    json: Path | None = None


def peak_resident_memory() -> float:
    """This process's peak resident memory in bytes: Linux's ``VmHWM``, the high-water mark
    of the process image, which starts afresh at ``exec`` (``ru_maxrss`` does not: it keeps
    the resident size of the process that forked, so a worker spawned by a large parent, a
    test session of a gigabyte, would report the parent's size); ``ru_maxrss`` elsewhere."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return 1e3 * float(line.split()[1])
    except OSError:
        pass
    return 1e3 * resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def run_case(case: tuple, form: str, memory_limit: float | None) -> GrowthRecord:
    """Synthesize SDP2 on one family member in this process (the child of :func:`run`).

    Parameters
    ----------
    case : (int, int, int)
        ``(modes, states, inputs)``.
    form : str
        The ``pair_form``.
    memory_limit : float or None
        As for :func:`run`.
    """
    from ..synthesis.pl import synthesize_pl
    from ..errors import ProblemTooLargeError
    from ..synthesis.size import estimate_memory
    from ..synthesis.methods import get_method
    from ..synthesis.successor import pair_form, shared_modes
    from ..testing import certifiable_family

    s, n, m = case
    pwa = certifiable_family(s, n, m, bounded=True)
    transitions = pwa.all_transitions()
    groups = [(np.arange(n), np.arange(m))]
    method = get_method("SDP2")
    estimate = estimate_memory(pwa, method, transitions, {}, groups,
                               shared_modes(pwa, method, transitions, {}, pair_form(form))).total
    load = os.getloadavg()[0]
    common = dict(pair_form=form, num_modes=s, num_states=n, num_inputs=m,
                  num_transitions=len(transitions), estimated_memory=estimate, load_average=load)
    start, cpu = time.perf_counter(), time.process_time()
    try:
        result = synthesize_pl(pwa, np.eye(n), np.eye(m), pair_form=form,
                               memory_limit=memory_limit)
    except ProblemTooLargeError as error:
        return GrowthRecord(**common, wall_time=None, cpu_time=None, peak_memory=None, passes=0,
                            iterations=None, status=CaseStatus.REFUSED, message=str(error))
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    iterations = [p.iterations for p in result.report.passes]
    return GrowthRecord(
        **common, wall_time=wall, cpu_time=cpu,
        peak_memory=peak_resident_memory(),
        passes=len(iterations),
        iterations=sum(iterations) if iterations and None not in iterations else None,
        status=CaseStatus.CERTIFIED if result.success else CaseStatus.FAILED,
        message=result.message,
        trace=float(sum(np.trace(w) for w in result.W)) if result.success else None,
        worst_sample=(float(result.certificate.worst_sample) if result.success else None))


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE, cases=None, forms=FORMS,
        memory_limit: float | None = None, progress=print) -> GrowthResult:
    """Every case of :data:`QUICK_CASES` or :data:`FULL_CASES` (or ``cases``) per form; writes
    ``out_dir/synthesis_growth[_quick].json``.

    Parameters
    ----------
    out_dir : path-like
    size : Size or str
        ``quick``: :data:`QUICK_CASES`; ``full``: :data:`FULL_CASES`.
    cases : sequence of (int, int, int), optional
        ``(modes, states, inputs)`` instead of the size's cases.
    forms : sequence of str
        The ``pair_form`` values to run each case with.
    memory_limit : float, optional
        GB above which a case is refused (``PLSynthesisOptions.memory_limit``).
    progress : callable or None
        Called with one line per case.
    """
    quick = experiment_size(size) is Size.QUICK
    cases = tuple(cases) if cases is not None else (QUICK_CASES if quick else FULL_CASES)
    records, start = [], time.perf_counter()
    for case in cases:
        for form in forms:
            with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:
                record = pool.submit(run_case, case, form, memory_limit).result()
            records.append(record)
            if progress is not None:
                progress(f"{form:6s} s={case[0]:2d} n={case[1]:2d} m={case[2]} "
                         f"|S|={record.num_transitions:4d}  {record.status.value:9s} "
                         f"wall {record.wall_time or 0:7.1f} s cpu {record.cpu_time or 0:7.1f} s "
                         f"peak {(record.peak_memory or 0) / 1e9:5.2f} GB "
                         f"(estimate {record.estimated_memory / 1e9:5.2f}) "
                         f"load {record.load_average:.1f}"
                         + (f" trace {record.trace:.6g}" if record.trace else ""))
    result = GrowthResult(quick=quick, memory_limit=memory_limit, records=tuple(records),
                          ratios=ratios(records), wall_time=time.perf_counter() - start)
    path = write(result, out_dir)
    return dataclasses.replace(result, json=path)


def rows(result: GrowthResult) -> list[Row]:
    """One row per case and form: the status, wall and CPU seconds and the peak memory.

    Parameters
    ----------
    result : GrowthResult
    """
    return [Row("synthesis_growth", f"SDP2 (s, n, m) = ({r.num_modes}, {r.num_states}, "
                f"{r.num_inputs}), {r.pair_form} form", r.status.value, None,
                f"wall {r.wall_time or 0:.1f} s, CPU {r.cpu_time or 0:.1f} s, peak "
                f"{(r.peak_memory or 0) / 1e9:.2f} GB (estimate "
                f"{r.estimated_memory / 1e9:.2f} GB), load {r.load_average:.1f}")
            for r in result.records]


def ratios(records) -> dict:
    """``{"s,n,m": {form: {"wall", "cpu", "memory", "trace"}}}``: each other form over the
    shared form, where both certified.

    Parameters
    ----------
    records : sequence of GrowthRecord
    """
    by_case = {}
    for r in records:
        if r.status is CaseStatus.CERTIFIED:
            by_case.setdefault((r.num_modes, r.num_states, r.num_inputs), {})[r.pair_form] = r
    out = {}
    for (s, n, m), forms in by_case.items():
        base = forms.get("shared")
        if base is None:
            continue
        out[f"{s},{n},{m}"] = {
            form: {"wall": r.wall_time / base.wall_time, "cpu": r.cpu_time / base.cpu_time,
                   "memory": r.peak_memory / base.peak_memory, "trace": r.trace / base.trace}
            for form, r in forms.items() if form != "shared"}
    return out


def write(result: GrowthResult, out_dir: Path) -> Path:
    """``synthesis_growth[_quick].json`` in ``out_dir``.

    Parameters
    ----------
    result : GrowthResult
    out_dir : Path
    """
    suffix = "_quick" if result.quick else ""
    return write_json(Path(out_dir) / f"synthesis_growth{suffix}.json", result)
