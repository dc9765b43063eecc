"""Section IV (not evaluated in the paper): the PWA controller of the BMIs (29) against SDP2*.

On each contact-wall system three certified controllers are compared on the same seeded
initial states (uniform in 0.6 x the domain box):

* ``SDP2*``: the PL controller of (23) on (19)/(20), the start of the alternation;
* ``PL-BMI``: :func:`pwaqr_drake.synthesis.pwa_bmi.synthesize_pwa` with ``affine=False``
  (``q = r = b = 0``): the same P-space cell terms and objective, a PL controller;
* ``PWA``: the full alternation (``u = K_i x + b_i``, ``V = x'P x + 2 q'x + r``).

Recorded per controller: the summed closed-loop cost (12) over the runs that stayed in the
domain, the summed certified bound ``V(x0)``, the same two sums over the runs that hit the
wall (visit mode 1), whether every run converged and stayed within its bound. The printed
(29) (``cell_bounds=False``) is solved once per system to record that it is infeasible.
"""

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis.evaluation import initial_states_in_domain, run_closed_loop
from ..records import CompactRepr
from ..synthesis.pl import synthesize_pl
from ..synthesis.pwa_bmi import AlternationStep, IterationRecord, synthesize_pwa
from ..synthesis.results import PWASynthesisResult
from .contact_walls import SYSTEMS
from .contract import DEFAULT_SIZE, Size, experiment_size
from .progress import stage
from .report import Row
from .sweep import run_tasks

#: Initial states per system, their box (a fraction of the domain's) and seed.
STATE_COUNT = {"quick": 50, "full": 400}
SAMPLE_FRACTION, SAMPLE_SEED = 0.6, 3
STEPS = 400
#: Runs ending within this norm of the origin have converged.
CONVERGED = 1e-6


@dataclass(frozen=True)
class Evaluation:
    """One controller's runs from the seeded states (sums over the runs that stayed in the
    domain, and over those of them that hit the wall)."""

    cost: float
    bound: float
    wall_cost: float
    wall_bound: float
    runs: int
    stayed: int
    wall_hits: int
    all_converged: bool
    all_within_bound: bool


@dataclass(frozen=True)
class ControllerRecord:
    """A synthesized controller: its certificate, time, and (if certified) evaluation.

    ``iterations`` is the alternation's (empty for SDP2*); ``seconds`` its synthesis time.
    """

    name: str
    success: bool
    message: str
    seconds: float
    iterations: tuple[IterationRecord, ...]
    evaluation: Evaluation | None

    @property
    def k_steps(self) -> int:
        """The alternation's K-steps."""
        return sum(1 for step in self.iterations if step.step is AlternationStep.K)


@dataclass(frozen=True, eq=False, repr=False)
class PwaControllerResult(CompactRepr):
    """The three controllers on one system, and the printed (29)'s outcome.

    ``pwa_result`` is the full PWA synthesis (its ``q``, ``r``, ``b`` and the certificate's
    cell minima), kept out of the JSON.
    """

    system: str
    sdp2_star: ControllerRecord
    pl_bmi: ControllerRecord
    pwa: ControllerRecord
    printed_29_success: bool
    printed_29_message: str
    pwa_result: PWASynthesisResult | None = field(default=None, repr=False, compare=False,
                                                  metadata={"json": False})

    @property
    def controllers(self) -> tuple[ControllerRecord, ...]:
        return (self.sdp2_star, self.pl_bmi, self.pwa)


def evaluate(pwa, module, law, bound, states) -> Evaluation:
    """Simulate ``law`` from every state; sums of cost (12) and bound ``bound(x0)``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    module : module
    law : PiecewiseAffineControlLaw
    bound : float
    states : array_like, shape (N, n)
    """
    runs = run_closed_loop(pwa, law, states, STEPS, module.Q, module.R)
    bounds = np.array([bound(x0) for x0 in states])
    stayed = np.isfinite(runs.costs)
    hits = runs.visiting(1) & stayed
    return Evaluation(
        cost=float(runs.costs[stayed].sum()), bound=float(bounds[stayed].sum()),
        wall_cost=float(runs.costs[hits].sum()), wall_bound=float(bounds[hits].sum()),
        runs=int(len(states)), stayed=int(stayed.sum()), wall_hits=int(hits.sum()),
        all_converged=bool(np.all(runs.converged(CONVERGED)[stayed])),
        all_within_bound=bool(np.all(runs.costs[stayed] <= bounds[stayed] * (1 + 1e-9))))


def _record(name, result, seconds, iterations, pwa, module, states):
    evaluation = (evaluate(pwa, module, result.law, result.cost_bound, states)
                  if result.success else None)
    return ControllerRecord(name, result.success, result.message, seconds,
                            tuple(iterations), evaluation)


def run_system(name: str, quick: bool = True) -> PwaControllerResult:
    """SDP2*, PL-BMI, PWA and the printed (29) on system ``name`` of
    :data:`~.contact_walls.SYSTEMS`.

    Parameters
    ----------
    name : str
    quick : bool, default True
    """
    module = SYSTEMS[name]
    pwa = module.make_system()
    states = initial_states_in_domain(pwa, SAMPLE_FRACTION,
                                      STATE_COUNT["quick" if quick else "full"], SAMPLE_SEED)
    stage(f"{name}: SDP2*")
    began = time.perf_counter()
    start = synthesize_pl(pwa, module.Q, module.R, method="SDP2*")
    start_time = time.perf_counter() - began
    if not start.success:
        failed = _record("SDP2*", start, start_time, (), pwa, module, states)
        return PwaControllerResult(name, failed, failed, failed, False, start.message)
    stage(f"{name}: the PWA alternation")
    full = synthesize_pwa(pwa, module.Q, module.R, start=start)
    stage(f"{name}: the PL-BMI alternation")
    plain = synthesize_pwa(pwa, module.Q, module.R, start=start, affine=False)
    stage(f"{name}: the printed (29)")
    printed = synthesize_pwa(pwa, module.Q, module.R, start=start, cell_bounds=False)
    stage(f"{name}: closed loops from {len(states)} states")
    return PwaControllerResult(
        system=name,
        sdp2_star=_record("SDP2*", start, start_time, (), pwa, module, states),
        pl_bmi=_record("PL-BMI", plain, plain.solve_time, plain.iterations, pwa, module, states),
        pwa=_record("PWA", full, full.solve_time, full.iterations, pwa, module, states),
        printed_29_success=printed.success, printed_29_message=printed.message,
        pwa_result=full)


@dataclass(frozen=True, eq=False, repr=False)
class PwaControllerResults(CompactRepr):
    """:func:`run`: one :class:`PwaControllerResult` per wall system.

    Attributes
    ----------
    size : Size
    systems : tuple of PwaControllerResult
    """

    size: Size
    systems: tuple[PwaControllerResult, ...]


def run(out_dir: Path | str | None = None, size: Size | str = DEFAULT_SIZE,
        executor=None) -> PwaControllerResults:
    """:func:`run_system` on both wall systems, one task each on ``executor``
    (:func:`.sweep.run_tasks`).

    Parameters
    ----------
    out_dir : path-like or None
        Unused: this experiment writes no files.
    size : Size or str
        The number of sampled initial states.
    executor : optional
        A Dask client or ``concurrent.futures`` executor; serial when None.
    """
    size = experiment_size(size)
    return PwaControllerResults(size, tuple(run_tasks(
        run_system, [(name, size is Size.QUICK) for name in SYSTEMS], executor,
        description="wall systems")))


def rows(results: PwaControllerResults) -> list[Row]:
    """The report rows of :mod:`pwaqr_drake.reproduce`: the PWA controller of the BMIs (29)
    against SDP2* on the contact-wall systems (not evaluated in the paper).

    Parameters
    ----------
    results : PwaControllerResults
    """
    rows = []
    for result in results.systems:
        name, ours, start = result.system, result.pwa, result.sdp2_star
        rows.append(Row(name, "PWA (29) certificate", "passed" if ours.success else "FAILED",
                        None, ours.message))
        if not (ours.success and start.success):
            continue
        count = ours.evaluation.runs
        rows += [
            Row(name, f"sum of bounds over {count} runs: PWA / SDP2*",
                ours.evaluation.bound / start.evaluation.bound),
            Row(name, f"sum of costs over {count} runs: PWA / SDP2*",
                ours.evaluation.cost / start.evaluation.cost),
            Row(name, "alternation steps, seconds", f"{len(ours.iterations)}, {ours.seconds:.2f}"),
        ]
    return rows
