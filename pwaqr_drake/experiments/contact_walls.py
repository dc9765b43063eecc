"""Affine contact modes (not in the paper): the cell-bounded methods on the two wall systems.

For the spring wall and the pendulum and wall (:mod:`pwaqr_drake.systems`):

* every cell-bounded method (SDP1*-SDP4*, eqs. (21), (23)-(25) on (19)/(20), and
  ``"stabilize"``, (10)/(11)) from the fixed :data:`X0` (:func:`method_record`);
* SDP2* from seeded initial states in 0.6 x the domain box (:func:`sample_record`);
* SDP2* against the LQR of the free mode 0 applied in every cell, the controller that
  ignores contact, for the system's cost and for the contact cost ``Q_wall = 100 Q`` on the
  wall cell (:func:`lqr_comparison`). A run that leaves the domain or does not converge
  counts as a failure with infinite cost.
"""

from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np

from ..analysis.evaluation import ClosedLoopRuns, initial_states_in_domain, run_closed_loop
from ..model.cells import automatic_slabs
from ..model.fingerprint import check_result
from ..model.pwa import PiecewiseAffineSystem
from ..records import CompactRepr
from ..synthesis.methods import get_method
from ..synthesis.pl import synthesize_pl
from ..synthesis.results import PLSynthesisResult
from ..systems import pendulum_wall, spring_wall
from .baselines import free_mode_lqr
from .contract import DEFAULT_SIZE, Size, experiment_size
from .progress import stage
from .report import Row
from .sweep import run_tasks

SYSTEMS = {"spring_wall": spring_wall, "pendulum_wall": pendulum_wall}
#: Fixed initial states; both lie in the wall cell (also those of tests/test_contact_walls.py).
X0 = {"spring_wall": np.array([2.0, 0.0]), "pendulum_wall": np.array([0.2, 0.5])}
METHODS = ("SDP1*", "SDP2*", "SDP3*", "SDP4*", "stabilize")
#: Steps simulated per run: every certified closed loop here is below CONVERGED well before.
STEPS = 400
#: A run has converged when ``|x_STEPS| <= CONVERGED``; the remaining cost is then
#: negligible and the summed stage costs are the cost (12).
CONVERGED = 1e-6
SAMPLE_FRACTION, SAMPLE_SEED = 0.6, 7
SAMPLE_COUNT = {"quick": 20, "full": 100}
#: ``Q_wall = CONTACT_WEIGHT * Q`` on the wall cell in the contact-cost comparison.
CONTACT_WEIGHT = 100.0
WALL_MODE = 1


@dataclass(frozen=True)
class Spread:
    """Minimum, median and maximum of some values (None where not finite or no values)."""

    min: float | None
    median: float | None
    max: float | None

    @classmethod
    def of(cls, values) -> "Spread":
        """The least, median and largest of ``values`` (None for an empty or non-finite one).

        Parameters
        ----------
        values : array_like
        """
        values = np.asarray(values, dtype=float)
        if not values.size:
            return cls(None, None, None)
        return cls(*(_finite_or_none(f(values)) for f in (np.min, np.median, np.max)))


def _finite_or_none(value):
    value = float(value)
    return value if np.isfinite(value) else None


@dataclass(frozen=True)
class MethodRecord:
    """One cell-bounded method on one system, evaluated from the fixed x0.

    ``multipliers`` holds ``(i, j, slab, lambda)``: the P-space S-procedure multipliers of
    (9); ``margin_t`` is the stabilize margin; ``cost``, ``hits_wall`` and ``bound`` (14)
    are None unless certified (``bound`` also for ``"stabilize"``, which certifies no cost).
    """

    method: str
    success: bool
    message: str
    status: str
    build_time: float
    solve_time: float
    gamma: float | None
    margin_t: float | None
    multipliers: tuple[tuple[int, int, int, float], ...]
    worst_pair_margin: float | None
    worst_sample: float | None
    x0: tuple[float, ...]
    cost: float | None
    hits_wall: bool | None
    bound: float | None


@dataclass(frozen=True)
class SampleRecord:
    """SDP2* from many initial states: convergence, cost / bound (14), wall hits."""

    count: int
    converged: int
    hits_wall: int
    cost_over_bound: Spread


@dataclass(frozen=True, eq=False, repr=False)
class LqrComparison(CompactRepr):
    """SDP2* (synthesized for the per-mode cost) against the mode-0 LQR on the same states.

    ``ratio_on_hits`` is the cost ratio SDP2* / LQR over the runs in which either controller
    hits the wall (both failing counts as a tie); ``K_lqr`` and ``K_sdp2`` are None when
    SDP2* failed.
    """

    cost: str
    success: bool
    message: str
    K_lqr: np.ndarray | None = None
    K_sdp2: tuple[np.ndarray, ...] | None = None
    hits_sdp2: int = 0
    hits_lqr: int = 0
    hits_either: int = 0
    failures_sdp2: int = 0
    failures_lqr: int = 0
    sdp2_wins: int = 0
    ratio_on_hits: Spread = Spread(None, None, None)
    ratio_all_runs: Spread = Spread(None, None, None)


@dataclass(frozen=True, eq=False, repr=False)
class ContactWallResult(CompactRepr):
    """Everything measured on one wall system; ``slab`` is the wall cell's ``(F, f)``."""

    system: str
    slab: tuple[tuple[float, ...], float]
    methods: tuple[MethodRecord, ...]
    samples: SampleRecord | None
    lqr: tuple[LqrComparison, ...]

    def method(self, name: str) -> MethodRecord:
        """The record of method ``name``.

        Parameters
        ----------
        name : str
        """
        return next(record for record in self.methods if record.method == name)


def costs_with_failures(runs: ClosedLoopRuns) -> np.ndarray:
    """The runs' costs with ``inf`` for every run that left the domain or did not converge.

    Parameters
    ----------
    runs : ClosedLoopRuns
    """
    return np.where(runs.converged(CONVERGED), runs.costs, np.inf)


def method_record(pwa: PiecewiseAffineSystem, module: ModuleType, method: str,
                  x0: np.ndarray) -> tuple[MethodRecord, PLSynthesisResult]:
    """Synthesize one method and evaluate it from ``x0``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    module : ModuleType
    method : str
    x0 : ndarray
    """
    result = synthesize_pl(pwa, module.Q, module.R, method=method,
                           x0=x0 if get_method(method).needs_x0 else None)
    certificate = result.certificate
    cost = hits = bound = None
    if result.success:
        runs = run_closed_loop(pwa, result.law, [x0], STEPS, module.Q, module.R)
        cost = _finite_or_none(costs_with_failures(runs)[0])
        hits = bool(runs.visiting(WALL_MODE)[0])
        # "stabilize" certifies a decrease of V only, not the cost (12).
        bound = float(result.cost_bound(x0)) if get_method(method).certifies_cost else None
    record = MethodRecord(
        method=method, success=result.success, message=result.message,
        status=str(result.report.status), build_time=result.report.build_time,
        solve_time=result.report.solve_time, gamma=result.gamma, margin_t=result.margin,
        multipliers=tuple((i, j, p, float(value))
                          for (i, j, p), value in sorted(result.multipliers.items())),
        worst_pair_margin=None if certificate is None else certificate.worst_pair_margin,
        worst_sample=None if certificate is None else _finite_or_none(certificate.worst_sample),
        x0=tuple(float(v) for v in x0), cost=cost, hits_wall=hits, bound=bound)
    return record, result


def sample_record(pwa: PiecewiseAffineSystem, module: ModuleType, result: PLSynthesisResult,
                  states: np.ndarray) -> SampleRecord:
    """SDP2* (``result``, which must certify ``pwa`` and ``module.Q``, ``module.R``) from
    every state of ``states``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    module : ModuleType
    result : PLSynthesisResult
    states : ndarray
    """
    check_result(result, pwa, module.Q, module.R, what="sample_record: the result")
    runs = run_closed_loop(pwa, result.law, states, STEPS, module.Q, module.R)
    bounds = np.array([result.cost_bound(x0) for x0 in states])
    return SampleRecord(count=len(states), converged=int(runs.converged(CONVERGED).sum()),
                        hits_wall=int(runs.visiting(WALL_MODE).sum()),
                        cost_over_bound=Spread.of(costs_with_failures(runs) / bounds))


def lqr_comparison(pwa: PiecewiseAffineSystem, module: ModuleType, label: str, Q: np.ndarray,
                   states: np.ndarray) -> LqrComparison:
    """SDP2* for the (per-mode) cost ``Q`` against the mode-0 LQR from every state.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    module : ModuleType
    label : str
    Q, states : ndarray
    """
    Q = pwa.per_mode_costs(Q, module.R)[0]
    result = synthesize_pl(pwa, Q, module.R, method="SDP2*")
    if not result.success:
        return LqrComparison(cost=label, success=False, message=result.message)
    # The LQR knows only the free dynamics and the free-flight cost Q_0.
    lqr = free_mode_lqr(pwa, Q[0], module.R)
    ours = run_closed_loop(pwa, result.law, states, STEPS, Q, module.R)
    theirs = run_closed_loop(pwa, lqr, states, STEPS, Q, module.R)
    hits = ours.visiting(WALL_MODE) | theirs.visiting(WALL_MODE)
    ours_cost, theirs_cost = costs_with_failures(ours), costs_with_failures(theirs)
    with np.errstate(invalid="ignore"):
        ratio = ours_cost[hits] / theirs_cost[hits]
        ratio_all = ours_cost / theirs_cost
    # Both failing (inf / inf = nan) is a tie, not a win.
    ratio = np.where(np.isnan(ratio), 1.0, ratio)
    return LqrComparison(
        cost=label, success=True, message=result.message, K_lqr=lqr.K[0], K_sdp2=result.K,
        hits_sdp2=int(ours.visiting(WALL_MODE).sum()),
        hits_lqr=int(theirs.visiting(WALL_MODE).sum()), hits_either=int(hits.sum()),
        failures_sdp2=int(np.sum(~ours.converged(CONVERGED))),
        failures_lqr=int(np.sum(~theirs.converged(CONVERGED))),
        sdp2_wins=int(np.sum(ratio < 1)), ratio_on_hits=Spread.of(ratio),
        ratio_all_runs=Spread.of(ratio_all))


def run_system(name: str, quick: bool = True) -> ContactWallResult:
    """Every measurement of the module docstring on system ``name`` of :data:`SYSTEMS`.

    Parameters
    ----------
    name : str
    quick : bool, default True
    """
    module = SYSTEMS[name]
    pwa = module.make_system()
    methods, results = [], {}
    for method in METHODS:
        stage(f"{name}: {method}")
        record, results[method] = method_record(pwa, module, method, X0[name])
        methods.append(record)
    states = initial_states_in_domain(pwa, SAMPLE_FRACTION,
                                      SAMPLE_COUNT["quick" if quick else "full"], SAMPLE_SEED)
    sdp2 = results["SDP2*"]
    wall_cost = [module.Q if i != WALL_MODE else CONTACT_WEIGHT * module.Q
                 for i in range(pwa.num_modes)]
    (slab,) = automatic_slabs(pwa)[WALL_MODE]
    return ContactWallResult(
        system=name, slab=(tuple(float(v) for v in slab.F), float(slab.f)),
        methods=tuple(methods),
        samples=sample_record(pwa, module, sdp2, states) if sdp2.success else None,
        lqr=(lqr_comparison(pwa, module, "Q = I", module.Q, states),
             lqr_comparison(pwa, module, f"Q_wall = {CONTACT_WEIGHT:g} Q", wall_cost, states)))


@dataclass(frozen=True, eq=False, repr=False)
class ContactWallsResult(CompactRepr):
    """:func:`run`: one :class:`ContactWallResult` per system of :data:`SYSTEMS`.

    Attributes
    ----------
    size : Size
    systems : tuple of ContactWallResult
    """

    size: Size
    systems: tuple[ContactWallResult, ...]


def run(out_dir: Path | str | None = None, size: Size | str = DEFAULT_SIZE,
        executor=None) -> ContactWallsResult:
    """:func:`run_system` on every system of :data:`SYSTEMS`, one task each on ``executor``
    (:func:`.sweep.run_tasks`).

    Parameters
    ----------
    out_dir : path-like or None
        Unused: this experiment writes no files.
    size : Size or str
        The number of sampled initial states (:data:`SAMPLE_COUNT`).
    executor : optional
        A Dask client or ``concurrent.futures`` executor; serial when None.
    """
    size = experiment_size(size)
    return ContactWallsResult(size, tuple(run_tasks(
        run_system, [(name, size is Size.QUICK) for name in SYSTEMS], executor,
        description="wall systems")))


def rows(results: ContactWallsResult) -> list[Row]:
    """The report rows of :mod:`pwaqr_drake.reproduce`: SDP2* on the spring wall and the
    pendulum (affine contact modes, not in the paper).

    Parameters
    ----------
    results : ContactWallsResult
    """
    rows = []
    for result in results.systems:
        name, sdp2 = result.system, result.method("SDP2*")
        rows.append(Row(name, "SDP2* certificate", "passed" if sdp2.success else "FAILED",
                        None, sdp2.message))
        if result.samples is None:
            continue
        samples = result.samples
        F, f = result.slab
        rows += [
            Row(name, "slab of the wall cell (F, f)", f"{np.round(F, 4)}, {f:.4f}"),
            Row(name, "worst normalized pair margin", sdp2.worst_pair_margin),
            Row(name, f"runs converged / hit the wall (of {samples.count})",
                f"{samples.converged} / {samples.hits_wall}"),
            Row(name, "max cost / certified bound", samples.cost_over_bound.max),
        ]
        for comparison in result.lqr:
            if comparison.success:
                rows.append(Row(name, f"SDP2* / no-contact LQR median cost ratio on wall hits "
                                      f"({comparison.cost})", comparison.ratio_on_hits.median,
                                None, f"SDP2* cheaper in {comparison.sdp2_wins} of "
                                      f"{comparison.hits_either}"))
    return rows
