"""Certifying given gains in P alone, and the local P/K alternation, against the joint SDPs.

Two sections, both written to ``certify_gains[_quick].json``:

* ``synthetic``: the certifiable family of ``benchmarks/synthesis_scaling.py``
  (:func:`pwaqr_drake.testing.certifiable_family`: modes around a common
  ``A_0 = I + 0.1 G / sqrt(n)`` with a common quadratic certificate by construction, a shared
  standard-normal ``B`` with ``m`` columns, ``s`` slab cells along ``x_1``, all ``s^2``
  pairs in ``S``), ``Q = I``, ``R = I``. For each ``(s, n, m)``: the time and outcome
  of :func:`pwaqr_drake.certify_gains` on the per-mode LQR gains (:func:`lqr_gains`), of
  :func:`pwaqr_drake.synthesize_local` (trace objective) from them, and, up to
  ``--sdp2-max-states`` (default: with ``--quick`` only), of
  ``synthesize_pl(method="SDP2")`` in the same run (the full grid times at most two K-steps
  of the local method, without annealing), with the
  ratios of the local law to SDP2: ``sum trace(P_i^-1)`` (at most 1: the local law is
  feasible for SDP2, which maximizes ``sum trace(W_i)``) and ``sum trace(P_i)``.
* ``robot`` (full run only): the box Valkyrie of Section V-C: the per-mode LQR gains
  certified, the local law from them (with the discount annealing) against SDP2* (the
  ``sum trace(W)`` ratio, at most 1, and the CPU-time ratio).
* ``small``: the 4-cell system of Section V-B from ``[-4, -5]`` and the spring wall from
  ``[2, 0]``: the local bound at ``x0`` over SDP1's (SDP1*'s) optimum ``gamma`` (at least 1:
  a restriction) and over SDP2's (SDP2*'s) bound at ``x0``, with the times.

Usage::

    python3 benchmarks/certify_gains.py --quick    # small sizes, seconds
    python3 benchmarks/certify_gains.py            # (4,12,4) (4,20,8) (4,30,8) (8,20,8)

Timings on a shared machine are noisy; compare the ratios measured in one run.
"""

import argparse
import json
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pwaqr_drake import (CertificateOptions, certify_gains, lqr_gains, synthesize_local,
                         synthesize_pl)
from pwaqr_drake.experiments.box_valkyrie import recovery as box_valkyrie_experiment
from pwaqr_drake.systems import box_valkyrie, four_cell, spring_wall
from pwaqr_drake.testing import certifiable_family

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
QUICK = ((2, 4, 2), (3, 6, 2))
FULL = ((4, 12, 4), (4, 20, 8), (4, 30, 8), (8, 20, 8))
#: K-steps of the local method on the synthetic family, and whether it may anneal: the full
#: grid's P-steps take minutes, so there it times two K-steps from the LQR gains.
LOCAL_ITERATIONS = {True: 30, False: 2}
ANNEAL = {True: True, False: False}
#: Samples per cell of the certificates (the decrease LMIs are checked exactly regardless).
SAMPLES = 50


@dataclass(frozen=True)
class Run:
    """One solve: wall and CPU time of this process (build + solve + certificate; the solver
    runs single-threaded in-process, so CPU time is the figure to trust on a loaded machine),
    outcome and bound."""

    seconds: float
    cpu_seconds: float
    success: bool
    status: str
    bound: float | None


@dataclass(frozen=True)
class SyntheticRecord:
    """One member of the synthetic family (``sdp2`` None above ``--sdp2-max-states``)."""

    num_modes: int
    num_states: int
    num_inputs: int
    lqr_seconds: float
    certify: Run
    local: Run
    local_iterations: int
    local_history: list
    sdp2: Run | None
    trace_w_ratio: float | None
    trace_p_ratio: float | None


@dataclass(frozen=True)
class SmallRecord:
    """A paper-sized system: bounds at ``x0`` of the local law, SDP1 and SDP2."""

    system: str
    x0: list
    local: Run
    local_iterations: int
    sdp1: Run
    sdp2: Run
    local_over_sdp1: float | None
    local_over_sdp2: float | None


def timed(function, *args, **kwargs):
    """``(value, (wall seconds, CPU seconds))``."""
    start, cpu = time.perf_counter(), time.process_time()
    value = function(*args, **kwargs)
    return value, (time.perf_counter() - start, time.process_time() - cpu)


def status(result):
    return f"{result.report.solution_result} ({result.report.status})"


def traces(P, inverse=False):
    return float(sum(np.trace(np.linalg.inv(p) if inverse else p) for p in P))


def run_synthetic(s, n, m, sdp2_max_states, max_iterations, anneal):
    pwa = certifiable_family(s, n, m)
    Q, R = np.eye(n), np.eye(m)
    gains, (lqr_seconds, _) = timed(lqr_gains, pwa, Q, R)
    certified, seconds = timed(certify_gains, pwa, gains, Q, R, samples_per_cell=SAMPLES)
    certify = Run(*seconds, certified.success, status(certified), certified.bound)
    local, seconds = timed(synthesize_local, pwa, Q, R, initial_gains=gains,
                           max_iterations=max_iterations, anneal=anneal,
                           certificate=CertificateOptions(samples_per_cell=SAMPLES))
    local_run = Run(*seconds, local.success, status(local), local.bound)
    sdp2 = w_ratio = p_ratio = None
    if n <= sdp2_max_states:
        joint, seconds = timed(synthesize_pl, pwa, Q, R, method="SDP2",
                              certificate=CertificateOptions(samples_per_cell=SAMPLES))
        sdp2 = Run(*seconds, joint.success, status(joint), traces(joint.P) if joint.P else None)
        if joint.success and local.success:
            w_ratio = traces(local.P, inverse=True) / traces(joint.W)
            p_ratio = traces(local.P) / traces(joint.P)
    return SyntheticRecord(s, n, m, lqr_seconds, certify, local_run, local.iterations,
                           list(local.history), sdp2, w_ratio, p_ratio)


@dataclass(frozen=True)
class RobotRecord:
    """The box Valkyrie (12 states, 8 inputs, 4 modes, 3 affine): the LQR gains certified,
    the local law (trace objective, annealed) and SDP2*, with SDP2*'s objective ratio."""

    certify_lqr: Run
    local: Run
    local_iterations: int
    discounts: list
    sdp2: Run
    trace_w_ratio: float | None
    cpu_ratio: float


def run_robot():
    pwa = box_valkyrie.make_system()
    Q, R = box_valkyrie.cost_matrices()
    slabs = box_valkyrie.penetration_slabs(pwa)
    certified, seconds = timed(certify_gains, pwa, lqr_gains(pwa, Q, R), Q, R, slabs=slabs)
    certify = Run(*seconds, certified.success, status(certified), certified.bound)
    local, seconds = timed(synthesize_local, pwa, Q, R, slabs=slabs)
    local_run = Run(*seconds, local.success, status(local), local.bound)
    joint, seconds = timed(box_valkyrie_experiment.synthesize)
    sdp2 = Run(*seconds, joint.success, status(joint), traces(joint.P) if joint.P else None)
    ratio = (traces(local.P, inverse=True) / traces(joint.W)
             if local.success and joint.success else None)
    return RobotRecord(certify, local_run, local.iterations, list(local.discounts), sdp2, ratio,
                       local_run.cpu_seconds / sdp2.cpu_seconds)


def run_small(name, module, x0, star):
    pwa = module.make_system()
    local, seconds = timed(synthesize_local, pwa, module.Q, module.R, x0=x0)
    local_run = Run(*seconds, local.success, status(local), local.bound)
    runs = []
    for method, start in (("SDP1", x0), ("SDP2", None)):
        result, seconds = timed(synthesize_pl, pwa, module.Q, module.R, method=method + star,
                                x0=start)
        bound = result.cost_bound(x0) if result.success else None
        runs.append(Run(*seconds, result.success, status(result), bound))
    ratios = [local.bound / run.bound if local.success and run.success else None for run in runs]
    return SmallRecord(name, list(x0), local_run, local.iterations, *runs, *ratios)


def run(quick=False, out=RESULTS, sdp2_max_states=None):
    """Run both sections, write the JSON and return it as a dict."""
    grid = QUICK if quick else FULL
    if sdp2_max_states is None:
        sdp2_max_states = max(n for _, n, _ in grid) if quick else 0
    start = time.perf_counter()
    small = [run_small("four_cell", four_cell, four_cell.PAPER_X0, ""),
             run_small("spring_wall", spring_wall, np.array([2.0, 0.0]), "*")]
    for r in small:
        print(f"{r.system:11s} local {r.local.bound:.6g} ({r.local.cpu_seconds:.2f} s, "
              f"{r.local_iterations} it)  SDP1 {r.sdp1.bound:.6g} ({r.sdp1.cpu_seconds:.2f} s)  "
              f"SDP2 {r.sdp2.bound:.6g} ({r.sdp2.cpu_seconds:.2f} s)  (CPU seconds)", flush=True)
    robot = None
    if not quick:
        robot = run_robot()
        print(f"box Valkyrie: LQR gains certified {robot.certify_lqr.success}; local "
              f"{robot.local.cpu_seconds:.1f} s {robot.local.success} ({robot.local_iterations} "
              f"it, discounts {robot.discounts}); SDP2* {robot.sdp2.cpu_seconds:.1f} s; "
              f"trace W ratio {robot.trace_w_ratio}", flush=True)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"certify_gains{'_quick' if quick else ''}.json"
    synthetic = []

    def write():
        # After every record: the full grid runs for long, and a partial record is kept.
        document = {"benchmark": "certify_gains", "quick": quick,
                    "sdp2_max_states": sdp2_max_states, "samples_per_cell": SAMPLES,
                    "wall_time": time.perf_counter() - start,
                    "complete": len(synthetic) == len(grid),
                    "machine": {"platform": platform.platform(),
                                "python": platform.python_version()},
                    "small": [asdict(r) for r in small],
                    "robot": asdict(robot) if robot else None,
                    "synthetic": [asdict(r) for r in synthetic]}
        path.write_text(json.dumps(document, indent=1))
        return document

    write()
    for s, n, m in grid:
        record = run_synthetic(s, n, m, sdp2_max_states, LOCAL_ITERATIONS[quick], ANNEAL[quick])
        synthetic.append(record)
        joint = (f"SDP2 {record.sdp2.cpu_seconds:7.2f} s {record.sdp2.success} "
                 f"trace W ratio {record.trace_w_ratio}" if record.sdp2 else "SDP2 skipped")
        print(f"s={s} n={n:2d} m={m}: certify {record.certify.cpu_seconds:7.2f} s "
              f"{record.certify.success}  local {record.local.cpu_seconds:7.2f} s "
              f"{record.local.success} ({record.local_iterations} it)  {joint}", flush=True)
        write()
    document = write()
    document["json"] = str(path)
    return document


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--sdp2-max-states", type=int, default=None,
                        help="run the SDP2 baseline up to this n (default: none; all with --quick)")
    args = parser.parse_args()
    print(f"wrote {run(quick=args.quick, out=args.out, sdp2_max_states=args.sdp2_max_states)['json']}")


if __name__ == "__main__":
    main()
