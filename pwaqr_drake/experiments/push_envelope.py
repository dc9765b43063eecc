"""Box Valkyrie: certified and measured push envelopes, with and without the walls.

For a layout (:data:`~pwaqr_drake.systems.box_valkyrie.layout.LAYOUTS`) and a set of push
directions (:data:`PUSH_ANGLES`, horizontal and with a vertical component, both ways):

* the **feet-only bound** (:func:`feet_only_bound`): the largest push that any controller
  which does not touch the walls can recover without its feet slipping, lifting or leaving
  their reach, from the impulse the floor's friction cones can give (``docs/box_valkyrie.md``,
  "Push envelopes");
* the **best no-contact controller**: constrained SDP4 (:func:`~pwaqr_drake.synthesize_pl`
  with ``must_contain``) on the model restricted to the no-contact cell
  (:func:`no_contact_system`), so that its certified region keeps the hands off the walls, the
  friction cones, reach and force rows of the domain (the successor rows of the region) hold
  along every run; the push speed is maximized by continuation (:func:`certified_envelope`),
  for each cost of :func:`costs`;
* the **contact controller**: constrained SDP4* on the 4-mode model, the same pushes, the
  same constraints, the same costs;
* today's SDP2* (:func:`~pwaqr_drake.experiments.box_valkyrie.synthesize`, no constraints
  in the synthesis) with its certified region under the same rows;
* all measured on the contact plant: the largest push of a grid each recovers per direction,
  and every certified push (fractions of the certified envelope) simulated.

The certified envelope of a controller in a direction is the largest speed ``v`` with the
push state ``v d`` (CoM velocity along ``d``, everything else at equilibrium) in its
certified region (:meth:`~pwaqr_drake.analysis.region.CertifiedRegion.largest_scaling`).
"""

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..analysis.constraints import RowKind
from ..analysis.region import certified_region
from ..errors import ModelError
from ..model.control import PiecewiseAffineControlLaw
from ..model.pwa import PiecewiseAffineSystem
from ..synthesis.pl import synthesize_pl
from ..synthesis.results import PLSynthesisResult
from ..systems.box_valkyrie.layout import (FEET, FOOT, LAYOUTS, NUM_STATES, VEL,
                                           BoxValkyrieParameters, state_names)
from ..systems.box_valkyrie.model import (FOOT_SHEAR_WEIGHT, cone_gaps, cost_matrices, make_system,
                                          penetration_slabs)
from .box_valkyrie import PushRun, largest_recovered, simulate_push, synthesize
from .serialize import write_json

#: Push directions in degrees from +x (to the right), counter-clockwise: horizontal and 30
#: degrees up and down, to the right and to the left.
PUSH_ANGLES = (0.0, 30.0, -30.0, 180.0, 150.0, 210.0)
#: Fractions of a controller's certified envelope simulated on the plant per direction.
CERTIFIED_FRACTIONS = (0.25, 0.5, 0.75, 1.0)
#: The push-speed search (:func:`certified_envelope`): rungs of the continuation (m/s), and
#: the bisection steps after it, for the no-contact SDP4 (seconds per solve) and the contact
#: SDP4* (half a minute to a minute and a half per solve).
LADDER_STEP = 0.1
BISECTION_STEPS = 5
CONTACT_BISECTION_STEPS = 4


def push_direction(angle: float) -> np.ndarray:
    """The unit CoM velocity ``(vx, vz)`` of a push ``angle`` degrees from +x."""
    radians = np.deg2rad(angle)
    return np.array([np.cos(radians), np.sin(radians)])


def push_state(angle: float, speed: float) -> np.ndarray:
    """The PWA state (12,) of a push: CoM velocity ``speed`` along :func:`push_direction`,
    every other state at the equilibrium."""
    x = np.zeros(NUM_STATES)
    x[VEL] = speed * push_direction(angle)
    return x


def feet_only_bound(params: BoxValkyrieParameters, angle: float = 0.0) -> float:
    """The largest push speed along ``angle`` that the feet alone can possibly recover.

    Necessary for any controller, linear or not, that keeps the hands off the walls and the
    feet in their friction cones, on the floor and in their reach (``docs/box_valkyrie.md``,
    "Push envelopes"). With ``N_k`` the feet's total normal force and ``F_k`` their
    horizontal force at step ``k``, the cones give ``|F_k| <= mu_foot N_k``, and the vertical
    momentum ``m (vz_(k+1) - vz_k) = dt (N_k - m g)``; summing, against the push direction,
    ``vx_k >= vx_0 - mu g k dt - mu (vz_k - vz_0)`` and, with ``com_x+ = com_x + dt vx+``,

        com_x(N) >= (vx_0 + mu vz_0) N dt - mu g dt^2 N (N + 1) / 2 - mu (com_z(N) - com_z(0)).

    The feet stay in their reach and cones only while ``com_x <= foot_reach_x + mu_foot
    max_penetration`` (the foot's p2 at most ``mu_foot max_penetration`` past its fixed p1)
    and ``com_z - com_height <= foot_reach_z + m g / 2k`` (the foot's p2 at or below the
    floor), so the push must satisfy ``max_N (right side) <= x_max`` with the rise at its
    largest. Returns the largest such speed (the right side grows with the speed); pushes
    with ``vx_0 + mu vz_0 <= 0`` (straight down) have no horizontal bound (inf).
    """
    d = push_direction(angle)
    mu, dt, g = params.foot_friction, params.time_step, params.gravity
    along = abs(d[0]) + mu * d[1]
    if along <= 0:
        return float("inf")
    rise = params.foot_reach[1] + params.foot_penetration
    budget = params.foot_reach[0] + mu * params.max_penetration + mu * rise
    # max over integer N of a N - b N (N + 1) / 2 with a = along v dt, b = mu g dt^2 is
    # budget exactly when v solves it for the maximizing N; the maximum is increasing in v,
    # so the largest v is the least over N of (budget + b N (N + 1) / 2) / (along dt N).
    b = mu * g * dt * dt
    steps = np.arange(1, 10_000)
    return float(np.min((budget + b * steps * (steps + 1) / 2) / (along * dt * steps)))


def no_contact_system(params: BoxValkyrieParameters) -> PiecewiseAffineSystem:
    """The box Valkyrie restricted to its no-contact cell: mode 0's dynamics, with that cell
    (both hands short of their walls, inside the domain) as the one cell and the domain.

    A certified region of this system keeps every successor in the cell, so its runs never
    touch a wall; a controller for it is linear (``c_0 = 0``)."""
    pwa = make_system(params)
    cell = pwa.cells[0]
    return PiecewiseAffineSystem([pwa.A[0]], [pwa.B[0]], [pwa.c[0]], cells=[cell], domain=cell)


def costs(params: BoxValkyrieParameters) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The costs tried for both controllers: the experiment's :func:`cost_matrices`
    (foot shear weight :data:`FOOT_SHEAR_WEIGHT`) and the same with foot shear weight 1."""
    Q, R = cost_matrices(params)
    cheap = Q.copy()
    for foot in FEET:
        cheap[FOOT[foot][0], FOOT[foot][0]] = 1.0
    return {f"foot shear {FOOT_SHEAR_WEIGHT:.0e}": (Q, R), "foot shear 1": (cheap, R)}


@dataclass(frozen=True)
class CertifiedEnvelope:
    """A push-maximizing constrained synthesis (:func:`certified_envelope`).

    Attributes
    ----------
    controller : str
        ``"no contact"`` (SDP4 on :func:`no_contact_system`), ``"contact"`` (SDP4* on the
        4-mode model) or ``"SDP2*"`` (today's controller, unconstrained: no search).
    cost : str
        The key of :func:`costs`.
    speed : float
        The largest searched speed at which the synthesis, with every push of ``angles`` at
        that speed in ``must_contain``, was certified (0 when none was).
    angles : tuple of float
    envelope : tuple of float
        Per angle, the certified envelope of the controller found at ``speed``
        (``largest_scaling`` of its region; at least ``speed``).
    rho : float
        Its region's level; None without a controller.
    binding : str
        Its region's binding row and cell.
    solves : int
    message : str
        The message of the synthesis at ``speed`` (or of the last failure).
    result : PLSynthesisResult or None
        Not written to JSON.
    """

    controller: str
    cost: str
    speed: float
    angles: tuple[float, ...]
    envelope: tuple[float, ...]
    rho: float | None
    binding: str
    solves: int
    message: str
    result: PLSynthesisResult | None = field(default=None, repr=False, compare=False,
                                             metadata={"json": False})

    @property
    def law(self) -> PiecewiseAffineControlLaw | None:
        """The certified control law (None when none was certified)."""
        return None if self.result is None else self.result.law


def _synthesize(pwa, Q, R, method, angles, speed, slabs, gaps, seed):
    pushes = [push_state(angle, speed) for angle in angles]
    return synthesize_pl(pwa, Q, R, method=method, x0=pushes[0], must_contain=pushes,
                         slabs=slabs, gaps=gaps, multipliers_from=seed)


def certified_envelope(params: BoxValkyrieParameters, controller: str, cost: str,
                       angles=PUSH_ANGLES, steps: int = BISECTION_STEPS,
                       rung: float = LADDER_STEP) -> CertifiedEnvelope:
    """The largest push speed for which the constrained synthesis is certified, by
    continuation.

    ``controller`` ``"no contact"``: SDP4 on :func:`no_contact_system`; ``"contact"``: SDP4*
    on the 4-mode model with the :func:`penetration_slabs` and the hands' cone gaps
    (``gaps=``, which the constraint LMIs then see). The pushes of ``angles`` at the
    speed are ``must_contain`` (the first also ``x0``); the domain's rows (friction cones,
    reach, force, speed) hold on the region as its successor rows. The speed climbs by
    ``rung`` from ``rung`` (at most to ``max_speed``) while the synthesis is certified, each
    solve seeded with the cell multipliers of the last certified one (``multipliers_from``),
    then ``steps`` bisection steps between the last certified and the first failed speed
    (or ``max_speed``), seeded likewise (a first rung that fails is bisected from 0,
    unseeded). A certified solve has its exact region, bounded by the gaps, containing every
    push; the envelope is measured on that region. A failed solve (infeasible or a numerical
    failure) counts as infeasible: the search assumes that feasibility is monotone in the
    speed, which the LMIs with given multipliers are (a smaller push lies in the same
    ellipsoid) but the multipliers and the solver's reports need not be.

    Raises
    ------
    ModelError
        An unknown ``controller``, or ``rung`` not positive.
    """
    if controller == "no contact":
        pwa, method, slabs, gaps = no_contact_system(params), "SDP4", None, ()
    elif controller == "contact":
        pwa, method = make_system(params), "SDP4*"
        slabs, gaps = penetration_slabs(pwa), cone_gaps(params)
    else:
        raise ModelError(f"controller must be 'no contact' or 'contact'; got {controller!r}")
    Q, R = costs(params)[cost]
    best, message, solves = None, "", 0

    def attempt(speed):
        nonlocal best, message, solves
        result = _synthesize(pwa, Q, R, method, angles, speed, slabs, gaps,
                             None if best is None else best[1])
        solves += 1
        message = result.message
        if not result.success:
            return False
        # Certified means the exact region, bounded by the gaps, contains every push.
        best = (speed, result, result.region)
        return True

    if not rung > 0:
        raise ModelError(f"rung must be positive; got {rung!r}")
    rungs = int(np.floor(params.max_speed / rung + 1e-9))
    low, high = 0.0, params.max_speed
    for k in range(1, rungs + 1):
        if not attempt(k * rung):
            high = k * rung
            break
        low = k * rung
    for _ in range(steps if high - low > 1e-6 else 0):
        middle = 0.5 * (low + high)
        if attempt(middle):
            low = middle
        else:
            high = middle
    if best is None:
        return CertifiedEnvelope(controller, cost, 0.0, tuple(angles), (0.0,) * len(angles),
                                 None, "", solves, message)
    speed, result, region = best
    envelope = tuple(region.largest_scaling(push_state(angle, 1.0)) for angle in angles)
    return CertifiedEnvelope(controller, cost, float(speed), tuple(angles), envelope,
                             float(region.rho), describe_binding(region), solves,
                             result.message, result)


def sdp2_star_envelope(params: BoxValkyrieParameters, angles=PUSH_ANGLES) -> CertifiedEnvelope:
    """Today's SDP2* (no constraints in its synthesis) and its certified envelope: the
    region of :func:`~pwaqr_drake.analysis.region.certified_region` under the domain's rows."""
    result = synthesize(params)
    if not result.success:
        return CertifiedEnvelope("SDP2*", "foot shear", 0.0, tuple(angles),
                                 (0.0,) * len(angles), None, "", 1, result.message)
    region = gap_checked_region(params, make_system(params), result)
    envelope = tuple(region.largest_scaling(push_state(angle, 1.0)) for angle in angles)
    return CertifiedEnvelope("SDP2*", f"foot shear {FOOT_SHEAR_WEIGHT:.0e}", 0.0, tuple(angles),
                             envelope, float(region.rho), describe_binding(region), 1,
                             result.message, result)


def gap_checked_region(params: BoxValkyrieParameters, pwa: PiecewiseAffineSystem, result):
    """The certified region of ``result`` with the hands' cone gaps
    (:func:`~pwaqr_drake.systems.box_valkyrie.model.cone_gaps`): the 4-mode cells do not
    cover the domain, and a successor in a gap slides on the plant. For a result synthesized
    without ``gaps=`` (today's SDP2*) this can be smaller than a region that assumes covering
    cells. The no-contact system's one cell is its domain (no gaps)."""
    gaps = cone_gaps(params) if pwa.num_modes > 1 else ()
    return certified_region(result, pwa, gaps=gaps)


def describe_binding(region) -> str:
    """The binding row of a certified region in state names, e.g. ``"successor in cell 0:
    -1 rfoot_dx + 0.2 rfoot_dz <= 0.00638"`` (a state or successor row ``a'x <= b``)."""
    binding = region.binding
    if binding is None:
        return "none"
    head = f"{binding.row} in cell {binding.mode}"
    if binding.row.kind is RowKind.SUCCESSOR:
        a, b = region.pwa.domain.A()[binding.row.index], region.pwa.domain.b()[binding.row.index]
    elif binding.row.kind is RowKind.STATE:
        a, b = region.constraints.G[binding.row.index], region.constraints.g[binding.row.index]
    else:
        return head
    terms = " + ".join(f"{c:.3g} {name}" for c, name in zip(a, state_names()) if c != 0)
    return f"{head}: {terms} <= {b:.3g}"


def plant_law(params: BoxValkyrieParameters, envelope: CertifiedEnvelope
              ) -> PiecewiseAffineControlLaw:
    """The law run on the contact plant: the contact controller as synthesized, the
    no-contact gain in every cell of the 4-mode model (like the no-contact LQR)."""
    pwa = make_system(params)
    if envelope.controller != "no contact":
        return envelope.law
    return PiecewiseAffineControlLaw(pwa, [envelope.law.K[0]] * pwa.num_modes)


def run_push(law, params: BoxValkyrieParameters, angle: float, speed: float) -> PushRun:
    """:func:`simulate_push` of a push along ``angle`` at ``speed``, without the state log."""
    vx, vz = speed * push_direction(angle)
    return replace(simulate_push(law, float(vx), params, vertical=float(vz)),
                   plant_states=None)


@dataclass(frozen=True)
class DirectionRuns:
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


def measure(params: BoxValkyrieParameters, envelope: CertifiedEnvelope, grid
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


@dataclass(frozen=True)
class ControllerEnvelope:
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


@dataclass(frozen=True)
class LayoutEnvelopes:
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


def plot(layouts, path) -> Path:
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


@dataclass(frozen=True)
class PushEnvelopeResult:
    """What :func:`run` measured: one :class:`LayoutEnvelopes` per layout, and the files."""

    quick: bool
    layouts: tuple[LayoutEnvelopes, ...]
    figure: Path
    json: Path


def run(out_dir, quick: bool = True, layouts=("slippery", "braced")) -> PushEnvelopeResult:
    """The envelopes of every layout; writes ``out_dir/push_envelope.png`` and
    ``out_dir/push_envelope.json``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = tuple(layout_envelopes(name, quick) for name in layouts)
    figure = plot(results, out_dir / "push_envelope.png")
    outcome = PushEnvelopeResult(quick=bool(quick), layouts=results, figure=figure,
                                 json=out_dir / "push_envelope.json")
    write_json(outcome.json, outcome)
    return outcome
