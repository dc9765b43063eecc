"""Box Valkyrie: certified and measured push envelopes, with and without the walls.

The controllers of :mod:`.push_search` (the best certified no-contact controller, the
contact controller and today's SDP2*, with the feet-only bound) measured on the contact
plant: the largest push of a grid each recovers per direction, and every certified push
(:data:`CERTIFIED_FRACTIONS` of the certified envelope) simulated; :func:`run` per layout
with a figure and JSON, :func:`rows` for ``pwaqr-drake reproduce``.
"""

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..model.control import PiecewiseAffineControlLaw
from ..records import CompactRepr
from ..systems.box_valkyrie.layout import LAYOUTS, BoxValkyrieParameters
from ..systems.box_valkyrie.model import make_system
from .box_valkyrie import PushRun, largest_recovered, simulate_push
from .push_search import (BISECTION_STEPS, CONTACT_BISECTION_STEPS, PUSH_ANGLES, CertifiedEnvelope,
                          certified_envelope, costs, feet_only_bound, push_direction,
                          sdp2_star_envelope)
from .report import Row
from .serialize import write_json

#: Fractions of a controller's certified envelope simulated on the plant per direction.
CERTIFIED_FRACTIONS = (0.25, 0.5, 0.75, 1.0)


def plant_law(params: BoxValkyrieParameters, envelope: CertifiedEnvelope
              ) -> PiecewiseAffineControlLaw:
    """The law run on the contact plant: the contact controller as synthesized, the
    no-contact gain in every cell of the 4-mode model (like the no-contact LQR)."""
    pwa = make_system(params)
    if envelope.controller != "no contact":
        return envelope.law
    return PiecewiseAffineControlLaw(pwa, [envelope.law.K[0]] * pwa.num_modes)


def run_push(law: PiecewiseAffineControlLaw, params: BoxValkyrieParameters, angle: float,
             speed: float) -> PushRun:
    """:func:`simulate_push` of a push along ``angle`` at ``speed``, without the state log."""
    vx, vz = speed * push_direction(angle)
    return replace(simulate_push(law, float(vx), params, vertical=float(vz)),
                   plant_states=None)


@dataclass(frozen=True, eq=False, repr=False)
class DirectionRuns(CompactRepr):
    """The plant runs of one controller along one push direction.

    Attributes
    ----------
    angle : float
    feet_only_bound : float
        :func:`feet_only_bound` along the angle.
    certified : float
        The certified envelope along the angle.
    certified_runs : tuple of PushRun
        The pushes at :data:`CERTIFIED_FRACTIONS` of ``certified``.
    all_certified_recovered : bool
        Every one of them recovered without an uncovered event.
    grid_runs : tuple of PushRun
        The pushes of the measurement grid.
    measured : float
        The largest push of the grid below which every push recovered.
    """

    angle: float
    feet_only_bound: float
    certified: float
    certified_runs: tuple[PushRun, ...]
    all_certified_recovered: bool
    grid_runs: tuple[PushRun, ...]
    measured: float


def measure(params: BoxValkyrieParameters, envelope: CertifiedEnvelope, grid: Sequence[float]
            ) -> tuple[DirectionRuns, ...]:
    """Simulate the controller of ``envelope`` on the contact plant: every certified push
    (:data:`CERTIFIED_FRACTIONS` of its envelope) and the pushes of ``grid`` per angle."""
    law = plant_law(params, envelope)
    rows = []
    for angle, certified in zip(envelope.angles, envelope.envelope):
        certified_runs = tuple(run_push(law, params, angle, fraction * certified)
                               for fraction in CERTIFIED_FRACTIONS if certified > 0)
        grid_runs = tuple(run_push(law, params, angle, speed) for speed in grid)
        measured = largest_recovered([replace(r, push=float(speed))
                                      for r, speed in zip(grid_runs, grid)])
        rows.append(DirectionRuns(
            angle=float(angle), feet_only_bound=feet_only_bound(params, angle),
            certified=float(certified), certified_runs=certified_runs,
            all_certified_recovered=all(r.recovered for r in certified_runs),
            grid_runs=grid_runs, measured=float(measured)))
    return tuple(rows)


@dataclass(frozen=True, eq=False, repr=False)
class ControllerEnvelope(CompactRepr):
    """One controller of a layout: its synthesis and its plant runs."""

    synthesis: CertifiedEnvelope
    directions: tuple[DirectionRuns, ...]

    @property
    def certified(self) -> float:
        """The least certified envelope over the directions."""
        return min(d.certified for d in self.directions)

    @property
    def measured(self) -> float:
        """The least measured envelope over the directions."""
        return min(d.measured for d in self.directions)

    @property
    def all_certified_recovered(self) -> bool:
        """Every certified push of every direction recovered on the plant."""
        return all(d.all_certified_recovered for d in self.directions)


@dataclass(frozen=True, eq=False, repr=False)
class LayoutEnvelopes(CompactRepr):
    """The envelopes of one layout (:func:`layout_envelopes`).

    Attributes
    ----------
    layout : str
        The key of :data:`~pwaqr_drake.systems.box_valkyrie.layout.LAYOUTS`.
    params : BoxValkyrieParameters
    feet_only_bound : tuple of float
        Per angle of :data:`PUSH_ANGLES` (or the quick subset).
    attempts : tuple of CertifiedEnvelope
        Every push-maximizing synthesis tried (each controller with each cost).
    no_contact, contact, sdp2_star : ControllerEnvelope
        The best certified no-contact and contact controllers (largest least envelope) and
        today's SDP2*, measured.
    """

    layout: str
    params: BoxValkyrieParameters
    feet_only_bound: tuple[float, ...]
    attempts: tuple[CertifiedEnvelope, ...]
    no_contact: ControllerEnvelope
    contact: ControllerEnvelope
    sdp2_star: ControllerEnvelope

    @property
    def certified_ratio(self) -> float:
        """Contact over no-contact least certified envelope (inf if the latter is 0)."""
        return _ratio(self.contact.certified, self.no_contact.certified)

    @property
    def measured_ratio(self) -> float:
        """Contact over no-contact least measured envelope."""
        return _ratio(self.contact.measured, self.no_contact.measured)

    @property
    def controllers(self) -> dict[str, ControllerEnvelope]:
        """The three controllers by name."""
        return {"no contact": self.no_contact, "contact": self.contact,
                "SDP2*": self.sdp2_star}


def _ratio(a, b):
    return float(a / b) if b > 0 else float("inf")


def measurement_grid(params: BoxValkyrieParameters, quick: bool) -> np.ndarray:
    """The push speeds of the plant measurement: 0.1 to ``max_speed`` by 0.1 (quick: 0.2)."""
    step = 0.2 if quick else 0.1
    return np.round(np.arange(step, params.max_speed + 1e-9, step), 3)


def layout_envelopes(layout: str, quick: bool = True) -> LayoutEnvelopes:
    """Certified and measured envelopes of the best no-contact controller, the contact
    controller and today's SDP2* in one layout.

    The no-contact search (seconds per solve) tries every cost of :func:`costs` with
    :data:`BISECTION_STEPS` steps after the ladder; the contact one (SDP4* over 16 pairs)
    the experiment's cost with :data:`CONTACT_BISECTION_STEPS`. Quick: the horizontal
    pushes only (angles 0 and 180), the experiment's cost, rungs of 0.25 m/s and 2 steps
    (no contact) and of 0.5 m/s and none (contact), and a coarser grid.
    """
    params = LAYOUTS[layout]
    angles = (0.0, 180.0) if quick else PUSH_ANGLES
    names = list(costs(params))
    no_contact = tuple(certified_envelope(params, "no contact", cost, angles,
                                          *((2, 0.25) if quick else (BISECTION_STEPS,)))
                       for cost in (names[:1] if quick else names))
    contact = (certified_envelope(params, "contact", names[0], angles,
                                  *((0, 0.5) if quick else (CONTACT_BISECTION_STEPS,))),)
    grid = measurement_grid(params, quick)
    chosen = {"no contact": max(no_contact, key=lambda a: (min(a.envelope), a.speed)),
              "contact": contact[0], "SDP2*": sdp2_star_envelope(params, angles)}
    measured = {name: ControllerEnvelope(envelope, measure(params, envelope, grid))
                for name, envelope in chosen.items()}
    return LayoutEnvelopes(layout=layout, params=params,
                           feet_only_bound=tuple(feet_only_bound(params, a) for a in angles),
                           attempts=no_contact + contact, no_contact=measured["no contact"],
                           contact=measured["contact"], sdp2_star=measured["SDP2*"])


def plot(layouts: Sequence[LayoutEnvelopes], path: Path | str) -> Path:
    """Certified (bars) and measured (black markers) envelopes per controller, direction
    and layout, with the feet-only bound (red)."""
    figure = Figure(figsize=(5.5 * len(layouts), 3.8), layout="constrained")
    axes = figure.subplots(1, len(layouts), squeeze=False)[0]
    markers = {"no contact": "x", "contact": "_", "SDP2*": "1"}
    for ax, result in zip(axes, layouts):
        angles = [d.angle for d in result.contact.directions]
        x = np.arange(len(angles))
        for offset, (label, controller) in zip((-0.27, 0.0, 0.27), result.controllers.items()):
            ax.bar(x + offset, [d.certified for d in controller.directions], width=0.25,
                   label=f"{label}: certified", alpha=0.7)
            ax.plot(x + offset, [d.measured for d in controller.directions],
                    "k" + markers[label], markersize=12, linestyle="none",
                    label=f"{label}: measured")
        bound = np.minimum(result.feet_only_bound, result.params.max_speed)
        ax.plot(x, bound, "r.--", label="feet-only bound (capped at the speed range)")
        ax.set_xticks(x, [f"{a:g}°" for a in angles])
        ax.set_ylabel("push speed [m/s]")
        ax.set_title(f"'{result.layout}': floor friction {result.params.foot_friction}")
        ax.set_ylim(0, result.params.max_speed * 1.05)
    axes[0].legend(fontsize=6, loc="upper left")
    path = Path(path)
    figure.savefig(path, dpi=120)
    return path


@dataclass(frozen=True, eq=False, repr=False)
class PushEnvelopeResult(CompactRepr):
    """What :func:`run` measured: one :class:`LayoutEnvelopes` per layout, and the files."""

    quick: bool
    layouts: tuple[LayoutEnvelopes, ...]
    figure: Path
    json: Path


def run(out_dir: Path | str, quick: bool = True, layouts: Sequence[str] | None = None
        ) -> PushEnvelopeResult:
    """The envelopes of every layout (default: ``"slippery"``, and ``"braced"`` unless
    ``quick``); writes ``out_dir/push_envelope.png`` and ``out_dir/push_envelope.json``."""
    if layouts is None:
        layouts = ("slippery",) if quick else ("slippery", "braced")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = tuple(layout_envelopes(name, quick) for name in layouts)
    figure = plot(results, out_dir / "push_envelope.png")
    outcome = PushEnvelopeResult(quick=bool(quick), layouts=results, figure=figure,
                                 json=out_dir / "push_envelope.json")
    write_json(outcome.json, outcome)
    return outcome


def rows(result: PushEnvelopeResult) -> list[Row]:
    """The report rows of :mod:`pwaqr_drake.reproduce`: the feet-only bound, the best
    certified no-contact controller, the certified contact controller and SDP2*, certified
    and on the plant, per layout."""
    rows = []
    for layout in result.layouts:
        name = f"push_envelope ({layout.layout})"
        rows.append(Row(name, "feet-only bound, horizontal push [m/s]",
                        layout.feet_only_bound[0], None, "any controller off the walls"))
        for label, controller in layout.controllers.items():
            rows.append(Row(name, f"{label}: least certified / measured envelope [m/s]",
                            f"{controller.certified:.3f} / {controller.measured:.2f}", None,
                            "every certified push recovered: "
                            f"{controller.all_certified_recovered}"))
    rows.append(Row("push_envelope", "figure", result.figure.name))
    return rows
