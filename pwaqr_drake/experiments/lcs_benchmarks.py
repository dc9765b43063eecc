"""The complementarity benchmarks of Aydinoglu, Preciado & Posa (T-RO 2021), side by side.

For each transcribed ``cdesign`` system (:mod:`pwaqr_drake.systems.cdesign`, docs/lcs.md):
the PWA model of its LCS (modes found, LPs spent), our PL controller (SDP2* where a mode is
affine, else SDP2, :func:`~pwaqr_drake.synthesize_pl`; where SDP2 cannot certify a cone system,
the cone alternation :func:`~pwaqr_drake.synthesize_local` with ``cones=True`` from
:func:`contact_lqr_seed`, or on the 576-mode system that seed's common-V certificate), the
certified MPC of :func:`certified_mpc` with the terminal of our last certified law (on the
576-mode system N = 1 by branch and bound, whose terminal needs no cover LPs: the cells of a
P-matrix LCS are proven to cover the domain, docs/math.md), and the published contact-aware law
``u = K x + L lam`` as a PL law (:meth:`~pwaqr_drake.model.lcs.LCSModes.contact_aware_law`)
certified or refuted by :func:`~pwaqr_drake.certify_gains` with the cone S-procedure (and one
common ``V`` on the 576-mode system, where all ``(i, j)`` pairs would be 331,776 blocks). For each
certified law: how many of 20 initial states drawn as the peer's simulations draw them
(uniform in ``|x_k| <= 0.1``, seeded) lie in the certified region and the worst cost bound
``V(x0)`` over those (a bound only there: outside, a run may leave the domain), the
region's half-width along each state axis (:meth:`CertifiedRegion.largest_scaling`, the
smaller of ``+e_k`` and ``-e_k``), the time, and the licence of the solver it needs.
The default size runs the cart-pole and the partial-feedback example (seconds); the full
size adds the high-dimensional example (minutes). Both add the judge of
:mod:`.walled_cartpole`: SDP2* on the LCS read off Drake's cart-pole between soft walls, its
certified region against the recovery measured on the plant, and its Meshcat recording.
"""

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis.region import certified_region
from ..model.control import lqr
from ..mpc.certified import CertifiedMPC
from ..synthesis.gains import certify_gains
from ..synthesis.local import synthesize_local
from ..synthesis.pl import synthesize_pl
from ..systems.cdesign import benchmarks as cdesign
from .report import Row
from .contract import DEFAULT_SIZE, Size, experiment_size
from .walled_cartpole import JudgeRecord, judge, judge_summary

__all__ = ["BenchmarkRecord", "LCSBenchmarksResult", "LawRecord", "MPCRecord", "run", "rows"]

#: Initial states: as many as this, uniform in the box ``|x_k| <= START_RANGE``, seeded.
START_COUNT, START_RANGE, START_SEED = 20, 0.1, 0

#: Closed-loop steps of the certified MPC from each initial state (3 s at h = 10 ms).
MPC_STEPS = 300

#: The MPC horizon; on the common-V systems (above :data:`COMMON_ABOVE` modes) N = 1, by
#: branch and bound: one N = 2 plan there took 155 s wall at load 4 (docs/lcs.md).
MPC_HORIZON, COMMON_MPC_HORIZON = 2, 1

#: The input-cost divisors tried for the seed of the cone alternation (:func:`contact_lqr_seed`).
SEED_SCALES = (1.0, 10.0, 100.0, 1000.0)

#: Above this many modes the published law is certified with one common V (module docstring).
COMMON_ABOVE = 64

#: Clarabel solves every SDP here; the peer's BMI synthesis needs PenBMI.
OUR_LICENCE = "Clarabel (Apache-2.0)"
PEER_LICENCE = "PenBMI (commercial) for the synthesis; certified here with Clarabel"


@dataclass(frozen=True, eq=False)
class LawRecord:
    """One law on one benchmark: certified or not, and what the certificate gives."""

    law: str
    method: str
    success: bool
    message: str
    seconds: float
    worst_bound: float | None
    starts_in_region: int | None
    half_widths: tuple | None
    licence: str


@dataclass(frozen=True, eq=False)
class MPCRecord:
    """Certified MPC (:class:`~pwaqr_drake.mpc.certified.CertifiedMPC`) with the terminal of
    one of our certified laws, from the peer's initial states: how many have a plan, the
    worst first-plan cost ``J_N(x0)`` (a certified bound on the closed-loop cost), the worst
    closed-loop cost over :data:`MPC_STEPS` steps relative to it (at most 1), failed steps."""

    terminal: str
    horizon: int
    search: str
    feasible: int
    worst_bound: float | None
    worst_ratio: float | None
    failed_steps: int
    seconds: float
    cpu_seconds: float


@dataclass(frozen=True, eq=False)
class BenchmarkRecord:
    """The model of one benchmark, its laws and the certified MPC on the last of ours."""

    name: str
    states: int
    contacts: int
    modes: int
    lps: int
    time_step: float
    model_seconds: float
    laws: tuple
    load_average: tuple
    mpc: MPCRecord | None = None


def starts(n: int) -> np.ndarray:
    """The initial states of the comparison (module docstring).

    Parameters
    ----------
    n : int
        The number of states.
    """
    return np.random.default_rng(START_SEED).uniform(-START_RANGE, START_RANGE, (START_COUNT, n))


def law_record(law, method, result, pwa, seconds, licence) -> LawRecord:
    """The record of a result; bound and region only for a certified one.

    Parameters
    ----------
    law : str
        ``"ours"`` or ``"peer"``.
    method : str
        How the law was found (e.g. ``"SDP2"``).
    result : object
        The result of :func:`~pwaqr_drake.synthesize_pl` or :func:`~pwaqr_drake.certify_gains`.
    pwa : PiecewiseAffineSystem
    seconds : float
        The wall time of the synthesis or certificate.
    licence : str
        The licence of the solvers behind the law.
    """
    if not result.success:
        return LawRecord(law, method, False, result.message, seconds, None, None, None, licence)
    # V(x0) bounds the cost only from the certified region, where the run stays in the domain.
    found = certified_region(result, pwa)
    x0 = [x for x in starts(pwa.num_states) if found.contains(x)]
    bound = max((float(x @ result.P[pwa.mode_of(x)] @ x) for x in x0), default=None)
    eye = np.eye(pwa.num_states)
    widths = tuple(min(found.largest_scaling(e), found.largest_scaling(-e)) for e in eye)
    return LawRecord(law, method, True, result.message, seconds, bound, len(x0), widths, licence)


def certified_mpc(pwa, result, Q, R, terminal: str, horizon: int = MPC_HORIZON,
                  search: str = "enumerate") -> MPCRecord:
    """:class:`MPCRecord` of certified MPC of ``horizon`` with ``result``'s terminal, run in
    closed loop on the PWA model from the peer's initial states (:func:`starts`).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    result : object
        A certified synthesis result of ``pwa`` for ``Q``, ``R``.
    Q, R : array_like
    terminal : str
        Which law gives the terminal (for the report).
    horizon : int, default MPC_HORIZON
    search : str, default "enumerate"
        As :class:`~pwaqr_drake.mpc.certified.CertifiedMPC` takes it.
    """
    start, cpu = time.perf_counter(), time.process_time()
    mpc = CertifiedMPC(pwa, result, horizon, Q, R, search=search)
    Q, R = pwa.per_mode_costs(Q, R)
    bounds, ratios, failed = [], [], 0
    for x in starts(pwa.num_states):
        mpc.reset()
        solution = mpc.solve_receding(x)
        if not solution.success:
            continue
        bounds.append(solution.cost)
        cost = 0.0
        for step in range(MPC_STEPS):
            if step:
                solution = mpc.solve_receding(x)
                if not solution.success:
                    failed += 1
                    break
            u, i = solution.inputs[0], pwa.mode_of(x)
            cost += float(x @ Q[i] @ x + u @ R[i] @ u)
            x = pwa.step(x, u)
        ratios.append(cost / bounds[-1])
    return MPCRecord(terminal, horizon, search, len(bounds), max(bounds, default=None),
                     max(ratios, default=None), failed, time.perf_counter() - start,
                     time.process_time() - cpu)


def contact_lqr_seed(pwa, Q, R, common: bool = False) -> tuple:
    """``(gains, s, result)``: the LQR gain of the mode with the most active contacts for
    ``Q`` and ``R / s``, used in every mode, for the first ``s`` of :data:`SEED_SCALES` whose
    cone certificate (:func:`~pwaqr_drake.certify_gains`, ``cones=True``) passes, with that
    result; ``(None, None, None)`` if none does. With the contacts active the bodies are
    coupled, so that mode is stabilizable where the contact-free one is not; a cheaper input
    (larger ``s``) makes the gain stiff enough to hold in the cones of every mode.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
        A model built with :meth:`~pwaqr_drake.PiecewiseAffineSystem.from_lcs`.
    Q, R : array_like
    common : bool, default False
        Certify with one common ``V`` (:func:`~pwaqr_drake.certify_gains`).
    """
    Q, R = pwa.per_mode_costs(Q, R)
    sets = pwa.lcs.active_sets
    i = max(range(pwa.num_modes), key=lambda k: len(sets[k]))
    for scale in SEED_SCALES:
        gains = [lqr(pwa.A[i], pwa.B[i], Q[i], R[i] / scale).K] * pwa.num_modes
        result = certify_gains(pwa, gains, Q, R, cones=True, common=common)
        if result.success:
            return gains, scale, result
    return None, None, None


def unstabilizable_origin_mode(pwa) -> str | None:
    """Why no PL certificate can exist, or None: a mode containing the origin with an
    eigenvalue ``|z| >= 1`` that the input cannot move (the PBH test ``rank [A - z I, B] < n``).
    Such a cell's decrease must hold on all of ``R^n`` (no S-procedure on ``I0`` cells), and
    along that eigenvector no input makes ``V`` decrease: the SDPs are infeasible, so they are
    not run (on the partial-feedback example the solver took 55 s to say so).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
        A model built with :meth:`~pwaqr_drake.PiecewiseAffineSystem.from_lcs`.
    """
    n = pwa.num_states
    for i in pwa.origin_modes:
        for z in np.linalg.eigvals(pwa.A[i]):
            if abs(z) >= 1 - 1e-9 and np.linalg.matrix_rank(
                    np.hstack([pwa.A[i] - z * np.eye(n), pwa.B[i]]), tol=1e-9) < n:
                return (f"mode {i} (active contacts {list(pwa.lcs.active_sets[i])}) contains the "
                        f"origin and its eigenvalue {z:.6g} is not stabilizable: without an "
                        "S-procedure on its cone no PL certificate exists (not solved; the "
                        "cone S-procedure is bilinear in SDP2's W, Y: the cone alternation)")
    return None


def run_benchmark(name: str) -> BenchmarkRecord:
    """Model, our controller and the published law of benchmark ``name``.

    Parameters
    ----------
    name : str
        One of :data:`pwaqr_drake.systems.cdesign.NAMES`.
    """
    start = time.perf_counter()
    system = cdesign.load(name)
    model_seconds = time.perf_counter() - start
    pwa, modes = system.pwa, system.pwa.lcs
    affine = any(np.any(c) for c in pwa.c)
    method = "SDP2*" if affine else "SDP2"
    start = time.perf_counter()
    why = unstabilizable_origin_mode(pwa)
    # (record, result) of our certified laws: the certified MPC takes the last one's terminal.
    certified = []
    if why is None:
        result = synthesize_pl(pwa, system.Q, system.R, method=method)
        ours = law_record("ours", method, result, pwa, time.perf_counter() - start, OUR_LICENCE)
        certified += [(ours, result)] if ours.success else []
    else:
        ours = LawRecord("ours", method, False, why, time.perf_counter() - start, None, None,
                         None, OUR_LICENCE)
    K, b = modes.contact_aware_law(*system.contact_law)
    common = pwa.num_modes > COMMON_ABOVE
    start = time.perf_counter()
    peer = certify_gains(pwa, K, system.Q, system.R, b=b, cones=True, common=common)
    peer = law_record("peer", "certify_gains, cones" + (", common V" if common else ""), peer,
                      pwa, time.perf_counter() - start, PEER_LICENCE)
    laws = (ours, peer)
    if why is not None and not affine:
        # Our seed, then (per-mode V) the cone alternation from it (docs/math.md, "Cone
        # synthesis by alternation"); on the 576-mode system one P-step alone takes minutes,
        # so there the seed's common-V certificate is the law.
        start = time.perf_counter()
        gains, scale, result = contact_lqr_seed(pwa, system.Q, system.R, common)
        method = (f"all-contact LQR gain (R / {scale:g})" if gains is not None else
                  "all-contact LQR gain") + (", cones, common V" if common else
                                             ", cone alternation")
        if gains is not None and not common:
            result = synthesize_local(pwa, system.Q, system.R, initial_gains=gains, cones=True)
        if result is None:
            laws += (LawRecord("ours", method, False, f"no seed of R / {SEED_SCALES} certifies",
                               time.perf_counter() - start, None, None, None, OUR_LICENCE),)
        else:
            laws += (law_record("ours", method, result, pwa, time.perf_counter() - start,
                                OUR_LICENCE),)
            certified += [(laws[-1], result)] if laws[-1].success else []
    mpc = (certified_mpc(pwa, certified[-1][1], system.Q, system.R, certified[-1][0].method,
                         *((COMMON_MPC_HORIZON, "branch-and-bound") if common else ()))
           if certified else None)
    return BenchmarkRecord(name=name, states=pwa.num_states,
                           contacts=modes.force_gain[0].shape[0], modes=pwa.num_modes,
                           lps=modes.lps, time_step=modes.time_step, model_seconds=model_seconds,
                           laws=laws, load_average=tuple(os.getloadavg()), mpc=mpc)


@dataclass(frozen=True, eq=False)
class LCSBenchmarksResult:
    """The benchmarks and the plant judge."""

    benchmarks: tuple
    judge: JudgeRecord


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE) -> LCSBenchmarksResult:
    """:func:`run_benchmark` on the quick or full set, and the judge of
    :mod:`.walled_cartpole`.

    Parameters
    ----------
    out_dir : path-like
        Where the judge writes its Meshcat recording, ``walled_cartpole.html``.
    size : Size or str
        ``quick``: the cart-pole with soft walls and the partial-feedback example; ``full``:
        also the high-dimensional example and a finer plant grid.
    """
    quick = experiment_size(size) is Size.QUICK
    names = cdesign.NAMES[:2] if quick else cdesign.NAMES
    return LCSBenchmarksResult(benchmarks=tuple(run_benchmark(name) for name in names),
                               judge=judge(quick, out_dir))


def _fmt(value, digits=3):
    return "-" if value is None else f"{value:.{digits}g}"


def rows(result: LCSBenchmarksResult) -> list[Row]:
    """The report rows: per benchmark the model, then each law; then the judge (the paper
    gives none of these).

    Parameters
    ----------
    result : LCSBenchmarksResult
    """
    found = []
    for record in result.benchmarks:
        found.append(Row("lcs_benchmarks", f"{record.name}: modes / LPs (2^m = "
                                           f"{2 ** record.contacts})",
                         f"{record.modes} / {record.lps}", None,
                         f"h = {record.time_step:g} s, model in {record.model_seconds:.1f} s"))
        for law in record.laws:
            widths = ("-" if law.half_widths is None
                      else "[" + ", ".join(_fmt(w, 2) for w in law.half_widths) + "]")
            found.append(Row(
                "lcs_benchmarks", f"{record.name}: {law.law} ({law.method})",
                "certified" if law.success else "not certified", None,
                f"starts in region "
                f"{'-' if law.starts_in_region is None else law.starts_in_region}/{START_COUNT}, "
                f"worst bound over them {_fmt(law.worst_bound)},"
                f" half-widths {widths}, {law.seconds:.1f} s (load "
                f"{record.load_average[0]:.1f}), {law.licence}"
                + ("" if law.success else f": {law.message[:160]}")))
        mpc = record.mpc
        if mpc is not None:
            found.append(Row(
                "lcs_benchmarks", f"{record.name}: certified MPC N = {mpc.horizon}, "
                                  f"{mpc.search} (terminal: {mpc.terminal})",
                f"{mpc.feasible}/{START_COUNT} starts", None,
                f"worst J_N(x0) {_fmt(mpc.worst_bound)}, closed-loop cost / J_N(x0) at most "
                f"{_fmt(mpc.worst_ratio)} over {MPC_STEPS} steps, {mpc.failed_steps} failed "
                f"steps, {mpc.seconds:.1f} s wall / {mpc.cpu_seconds:.1f} s CPU, "
                f"{OUR_LICENCE} + DAQP (MIT)"))
    record = result.judge
    if not record.success:
        found.append(Row("lcs_benchmarks", "Drake walled cart-pole: SDP2*", "not certified",
                         None, record.message[:160]))
        return found
    certified, both, recovered, size = judge_summary(record)
    interval = record.recovered_interval
    found += [
        Row("lcs_benchmarks", "Drake walled cart-pole: SDP2* certified angle half-width (rad)",
            record.certified_half_widths[1], None,
            "half-widths [" + ", ".join(_fmt(w, 2) for w in record.certified_half_widths)
            + "] (x, theta, xdot, thetadot)"),
        Row("lcs_benchmarks", "Drake walled cart-pole: recovered angles at zero offset (rad)",
            "-" if interval is None else f"[{interval[0]:g}, {interval[1]:g}]", None,
            f"{recovered} of {size} grid states recovered on the MultibodyPlant; "
            f"{both} of the {certified} certified ones"),
        Row("lcs_benchmarks", "Drake walled cart-pole: Meshcat recording",
            Path(record.recording).name if record.recording else "-", None,
            "in the output folder: the run from the widest recovered angle at zero offset"),
    ]
    return found
