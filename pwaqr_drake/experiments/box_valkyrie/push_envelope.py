"""Box Valkyrie: certified and measured push envelopes, with and without the walls.

Per layout (:data:`~pwaqr_drake.systems.box_valkyrie.layout.LAYOUTS`) and push direction
(:data:`~.push_search.PUSH_ANGLES`), per controller, the certified envelope and the one
measured on the 20-state contact plant (:mod:`.push_runs`):

* the PL controllers of :mod:`.push_search`: the best certified no-contact SDP4, the contact
  SDP4* and today's SDP2*, with the feet-only bound;
* the contact-aware certified MPC (:mod:`.push_mpc`) at each horizon of the size, its time
  per control step, and (one horizon) the same pushes planned without the margin;
* the model limit (:func:`~.model_limit.model_limit`: the largest push with any admissible
  plan back to rest, with and without contact, and what binds);
* the MIQP baseline on a few pushes, with a time cap per step.

:func:`run` writes the figure (:func:`.push_report.plot`) and JSON; :func:`rows` reports the
numbers for ``pwaqr-drake reproduce``, naming the size that produced them. Progress: one tqdm
bar per layout, advanced per controller and direction and redrawn every few seconds during a
long solve (:func:`.progress.heartbeat`); Drake's solver notes are counted, not printed
(:func:`.progress.solver_notes_counted`).
"""

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from tqdm.auto import tqdm

from ...errors import OptionError, SolverFailure
from ...model.control import PiecewiseAffineControlLaw
from ...records import CompactRepr
from ...systems.box_valkyrie.layout import LAYOUTS, BoxValkyrieParameters
from ...systems.box_valkyrie.model import feet_only_bound, make_system, push_costs, speed_limit
from ..model_limit import ModelLimit, model_limit
from ..progress import heartbeat, solver_notes_counted
from ..serialize import write_json
from .push_mpc import (MARGIN, MIQPBaseline, MPCEnvelope, MarginRegression, margin_regression,
                       miqp_baseline, mpc_envelope)
from .push_report import plot, rows
from .push_runs import DirectionRuns, EnvelopeSummary, measure
from .push_search import (BISECTION_STEPS, CONTACT_BISECTION_STEPS, PUSH_ANGLES,
                          CertifiedEnvelope, certified_envelope, sdp2_star_envelope)

__all__ = ["SIZES", "ControllerEnvelope", "LayoutEnvelopes", "ModelLimits", "PushEnvelopeResult",
           "Size", "layout_envelopes", "model_limits", "plant_law", "plot", "rows", "run"]


@dataclass(frozen=True)
class Size:
    """How much :func:`run` does.

    Attributes
    ----------
    name : str
        ``"quick"`` or ``"full"``.
    layouts : tuple of str
        The default layouts.
    costs : int
        How many costs of
        :func:`~pwaqr_drake.systems.box_valkyrie.model.push_costs` the no-contact search tries.
    no_contact_search, contact_search : tuple or None
        ``(bisection steps, rung)`` of :func:`.push_search.certified_envelope` (None: the
        contact SDP4* is not run).
    grid_step : float
        The measurement grid of the plant runs (m/s).
    horizons : tuple of int
        The certified MPC's horizons.
    regression : bool
        Plan the certified pushes without the margin (the last horizon).
    miqp : (tuple of int, tuple of (float, float)) or None
        The MIQP baseline's horizons and pushes (slippery layout only).
    """

    name: str
    layouts: tuple[str, ...]
    costs: int
    no_contact_search: tuple
    contact_search: tuple | None
    grid_step: float
    horizons: tuple[int, ...]
    regression: bool
    miqp: tuple | None


#: The MIQP baseline's pushes (angle, speed): beyond the no-contact model limit.
MIQP_PUSHES = ((0.0, 1.2), (0.0, 1.6))
#: The sizes: ``quick`` for the main job (the slippery floor, all six directions, one cost,
#: no contact SDP4* (its search takes minutes), the certified MPC at N = 3, the model limit),
#: ``full`` for every layout, controller and horizon.
SIZES = {
    "quick": Size("quick", ("slippery",), 1, (2, 0.25), None, 0.25, (3,), True,
                  ((2,), MIQP_PUSHES[:1])),
    "full": Size("full", ("slippery", "braced", "slippery_fast", "slippery_limbs"), 2,
                 (BISECTION_STEPS,), (CONTACT_BISECTION_STEPS,), 0.1, (2, 3), True,
                 ((2, 4), MIQP_PUSHES)),
}


@dataclass(frozen=True, eq=False, repr=False)
class ModelLimits(CompactRepr):
    """:func:`~.model_limit.model_limit` per push direction, without and with contact
    (the planning margin of the certified MPC, the layout's limb limit).

    Attributes
    ----------
    margin : float
    no_contact, contact : tuple of ModelLimit
    """

    margin: float
    no_contact: tuple[ModelLimit, ...]
    contact: tuple[ModelLimit, ...]


def model_limits(params: BoxValkyrieParameters, angles: Sequence[float],
                 margin: float = MARGIN, progress: Callable[[], None] = lambda: None
                 ) -> ModelLimits:
    """The model limit along every angle, without and with contact (``progress()`` after
    each angle)."""
    limits = []
    for angle in angles:
        limits.append(tuple(model_limit(params, angle, contact, margin)
                            for contact in (False, True)))
        progress()
    return ModelLimits(float(margin), *(tuple(pair) for pair in zip(*limits)))


def plant_law(params: BoxValkyrieParameters, envelope: CertifiedEnvelope
              ) -> PiecewiseAffineControlLaw:
    """The law run on the contact plant: the contact controller as synthesized, the
    no-contact gain in every cell of the 4-mode model (like the no-contact LQR)."""
    pwa = make_system(params)
    if envelope.controller != "no contact":
        return envelope.law
    return PiecewiseAffineControlLaw(pwa, [envelope.law.K[0]] * pwa.num_modes)


@dataclass(frozen=True, eq=False, repr=False)
class ControllerEnvelope(EnvelopeSummary, CompactRepr):
    """One PL controller of a layout: its synthesis and its plant runs."""

    synthesis: CertifiedEnvelope
    directions: tuple[DirectionRuns, ...]


@dataclass(frozen=True, eq=False, repr=False)
class LayoutEnvelopes(CompactRepr):
    """The envelopes of one layout (:func:`layout_envelopes`).

    Attributes
    ----------
    layout : str
        The key of :data:`~pwaqr_drake.systems.box_valkyrie.layout.LAYOUTS`.
    size : str
        The :data:`SIZES` key that produced the numbers.
    params : BoxValkyrieParameters
    angles, feet_only_bound, speed_limit : tuple of float
        The push directions, and per direction the feet-only bound and the domain's speed
        limit.
    attempts : tuple of CertifiedEnvelope
        Every push-maximizing synthesis tried (each controller with each cost).
    pl : dict of str to ControllerEnvelope
        The best certified no-contact SDP4 (``"no contact"``), the contact SDP4*
        (``"contact"``, full size) and SDP2* (``"SDP2*"``; none of the last two where the
        layout limits the limb speed, which they cannot impose).
    mpc : tuple of MPCEnvelope
        The certified MPC per horizon.
    model_limit : ModelLimits
    regression : MarginRegression or None
    miqp : tuple of MIQPBaseline
        Per horizon (the slippery layout only).
    failures : tuple of str
        The certified MPCs that could not be built (a solver without a confirmed answer in
        their terminal level or envelope: :class:`~pwaqr_drake.errors.SolverFailure`).
    solver_notes : int
        Drake's INFO notes of solves without a solution (counted, not printed).
    seconds : float
    """

    layout: str
    size: str
    params: BoxValkyrieParameters
    angles: tuple[float, ...]
    feet_only_bound: tuple[float, ...]
    speed_limit: tuple[float, ...]
    attempts: tuple[CertifiedEnvelope, ...]
    pl: dict
    mpc: tuple[MPCEnvelope, ...]
    model_limit: ModelLimits
    regression: MarginRegression | None
    miqp: tuple[MIQPBaseline, ...]
    failures: tuple[str, ...]
    solver_notes: int
    seconds: float

    @property
    def controllers(self) -> dict[str, EnvelopeSummary]:
        """Every measured controller by name: the PL ones, then the MPCs."""
        return {**self.pl, **{m.name: m for m in self.mpc}}


def layout_envelopes(layout: str, size: Size | str = "quick",
                     angles: Sequence[float] = PUSH_ANGLES) -> LayoutEnvelopes:
    """Every controller of the size in one layout, certified and on the plant.

    Raises
    ------
    OptionError
        An unknown layout or size.
    """
    if layout not in LAYOUTS:
        raise OptionError(f"layout must be one of {', '.join(LAYOUTS)}; got {layout!r}")
    size = SIZES[size] if isinstance(size, str) and size in SIZES else size
    if not isinstance(size, Size):
        raise OptionError(f"size must be one of {', '.join(SIZES)}; got {size!r}")
    params, angles = LAYOUTS[layout], tuple(float(a) for a in angles)
    limbs = params.max_limb_speed is not None
    names = list(push_costs(params))[:size.costs]
    contact = size.contact_search is not None and not limbs
    steps = (len(names) + contact + (not limbs) + len(angles) + len(size.horizons) * (1 + len(angles))
             + (1 + len(angles)) * (1 + contact + (not limbs)) + size.regression
             + (len(size.miqp[0]) * len(size.miqp[1]) if size.miqp and layout == "slippery"
                else 0))
    start = time.perf_counter()
    with (tqdm(total=steps, desc=f"push_envelope {layout} ({size.name})", unit="step") as bar,
          heartbeat(bar), solver_notes_counted() as notes):
        def stage(text):
            bar.set_postfix_str(text, refresh=True)

        attempts = []
        for cost in names:
            stage(f"no-contact SDP4, {cost}")
            attempts.append(certified_envelope(params, "no contact", cost, angles,
                                               *size.no_contact_search, limbs=limbs))
            bar.update()
        chosen = {"no contact": max(attempts, key=lambda a: (min(a.envelope), a.speed))}
        if contact:
            stage("contact SDP4*")
            attempts.append(certified_envelope(params, "contact", names[0], angles,
                                               *size.contact_search))
            chosen["contact"] = attempts[-1]
            bar.update()
        if not limbs:
            stage("SDP2*")
            chosen["SDP2*"] = sdp2_star_envelope(params, angles)
            bar.update()
        pl = {}
        for name, envelope in chosen.items():
            stage(f"{name} on the plant")
            directions, _ = measure(params, lambda law=plant_law(params, envelope): law,
                                    angles, envelope.envelope, size.grid_step, bar.update)
            pl[name] = ControllerEnvelope(envelope, directions)
            bar.update()
        terminal = chosen["no contact"]
        mpcs, failures = [], []
        for horizon in size.horizons:
            stage(f"certified MPC N={horizon}")
            try:
                mpcs.append(mpc_envelope(params, terminal, horizon, angles, size.grid_step,
                                         bar.update))
            except SolverFailure as error:
                # No terminal level or envelope without a confirmed solver answer: the MPC
                # is reported as not built, never with a number.
                failures.append(f"certified MPC N={horizon}: {error}")
                bar.update(len(angles))
            bar.update()
        regression = None
        if size.regression and mpcs:
            stage(f"certified MPC N={mpcs[-1].horizon} without the margin")
            regression = margin_regression(params, terminal, mpcs[-1])
            bar.update()
        stage("model limit")
        limit = model_limits(params, angles, progress=bar.update)
        miqp = []
        for horizon in size.miqp[0] if size.miqp and layout == "slippery" else ():
            stage(f"MIQP N={horizon}")
            miqp.append(miqp_baseline(params, terminal, horizon, size.miqp[1], bar.update))
    return LayoutEnvelopes(
        layout=layout, size=size.name, params=params, angles=angles,
        feet_only_bound=tuple(feet_only_bound(params, a) for a in angles),
        speed_limit=tuple(speed_limit(params, a) for a in angles), attempts=tuple(attempts),
        pl=pl, mpc=tuple(mpcs), model_limit=limit, regression=regression, miqp=tuple(miqp),
        failures=tuple(failures), solver_notes=notes.count, seconds=time.perf_counter() - start)


@dataclass(frozen=True, eq=False, repr=False)
class PushEnvelopeResult(CompactRepr):
    """What :func:`run` measured: one :class:`LayoutEnvelopes` per layout, and the files."""

    quick: bool
    size: str
    layouts: tuple[LayoutEnvelopes, ...]
    figure: Path
    json: Path
    seconds: float


def run(out_dir: Path | str, quick: bool = True, layouts: Sequence[str] | None = None
        ) -> PushEnvelopeResult:
    """The envelopes of every layout of the size (:data:`SIZES`: ``"quick"`` when
    ``quick``, else ``"full"``; ``layouts`` overrides its layouts); writes
    ``out_dir/push_envelope.png`` and ``out_dir/push_envelope.json``."""
    size = SIZES["quick" if quick else "full"]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    results = tuple(layout_envelopes(name, size) for name in (layouts or size.layouts))
    figure = plot(results, out_dir / "push_envelope.png")
    outcome = PushEnvelopeResult(quick=bool(quick), size=size.name, layouts=results,
                                 figure=figure, json=out_dir / "push_envelope.json",
                                 seconds=time.perf_counter() - start)
    write_json(outcome.json, outcome)
    return outcome
