"""Box Valkyrie push envelopes, the search: the certified envelope of a controller.

For a layout (:data:`~pwaqr_drake.systems.box_valkyrie.layout.LAYOUTS`) and a set of push
directions (:data:`PUSH_ANGLES`, horizontal and with a vertical component, both ways), with
the model's facts of a push from :mod:`pwaqr_drake.systems.box_valkyrie.model`:

* the **feet-only bound** (:func:`~pwaqr_drake.systems.box_valkyrie.model.feet_only_bound`):
  the largest push that any controller which does not touch the walls can recover without
  its feet slipping, lifting or leaving their reach, from the impulse the floor's friction
  cones can give (``docs/box_valkyrie.md``, "Push envelopes");
* the **best no-contact controller**: constrained SDP4 (:func:`~pwaqr_drake.synthesize_pl`
  with ``must_contain``) on the model restricted to the no-contact cell
  (:func:`~pwaqr_drake.systems.box_valkyrie.model.no_contact_system`), so that its certified
  region keeps the hands off the walls, the friction cones, reach and force rows of the domain (the successor rows of the region) hold
  along every run; the push speed is maximized by continuation (:func:`certified_envelope`),
  for each cost of :func:`~pwaqr_drake.systems.box_valkyrie.model.push_costs`;
* the **contact controller**: constrained SDP4* on the 4-mode model, the same pushes, the
  same constraints, the same costs;
* today's SDP2* (:func:`~.recovery.synthesize`, no constraints in the synthesis) with its certified region under the same rows (:func:`sdp2_star_envelope`).

The certified envelope of a controller in a direction is the largest speed ``v`` with the
push state ``v d`` (CoM velocity along ``d``, everything else at equilibrium) in its
certified region (:meth:`~pwaqr_drake.analysis.region.CertifiedRegion.largest_scaling`).
:mod:`.push_envelope` measures the controllers found here on the contact plant.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ...analysis.constraints import RowKind
from ...analysis.region import CertifiedRegion, certified_region
from ...errors import ModelError
from ...model.control import PiecewiseAffineControlLaw
from ...model.pwa import PiecewiseAffineSystem
from ...records import CompactRepr
from ...synthesis.pl import synthesize_pl
from ...synthesis.results import PLSynthesisResult
from ...systems.box_valkyrie.layout import BoxValkyrieParameters, push_state, state_names
from ...systems.box_valkyrie.model import (FOOT_SHEAR_WEIGHT, cone_gaps, input_bounds, make_system,
                                          no_contact_system, penetration_slabs, push_costs)
from .recovery import synthesize

#: Push directions in degrees from +x (to the right), counter-clockwise: horizontal and 30
#: degrees up and down, to the right and to the left.
PUSH_ANGLES = (0.0, 30.0, -30.0, 180.0, 150.0, 210.0)
#: The push-speed search (:func:`certified_envelope`): rungs of the continuation (m/s), and
#: the bisection steps after it, for the no-contact SDP4 (seconds per solve) and the contact
#: SDP4* (half a minute to a minute and a half per solve).
LADDER_STEP = 0.1
BISECTION_STEPS = 5
CONTACT_BISECTION_STEPS = 4


@dataclass(frozen=True, eq=False, repr=False)
class CertifiedEnvelope(CompactRepr):
    """A push-maximizing constrained synthesis (:func:`certified_envelope`).

    Attributes
    ----------
    controller : str
        ``"no contact"`` (SDP4 on
        :func:`~pwaqr_drake.systems.box_valkyrie.model.no_contact_system`), ``"contact"``
        (SDP4* on the 4-mode model) or ``"SDP2*"`` (today's controller, unconstrained: no search).
    cost : str
        The key of :func:`~pwaqr_drake.systems.box_valkyrie.model.push_costs`.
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
    limbs : bool
        The synthesis imposed the layout's limb speed limit.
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
    limbs: bool = False

    @property
    def law(self) -> PiecewiseAffineControlLaw | None:
        """The certified control law (None when none was certified)."""
        return None if self.result is None else self.result.law


def _synthesize(pwa, Q, R, method, angles, speed, slabs, gaps, seed, input_bounds):
    pushes = [push_state(angle, speed) for angle in angles]
    return synthesize_pl(pwa, Q, R, method=method, x0=pushes[0], must_contain=pushes,
                         slabs=slabs, gaps=gaps, multipliers_from=seed,
                         input_bounds=input_bounds)


def certified_envelope(params: BoxValkyrieParameters, controller: str, cost: str,
                       angles: Sequence[float] = PUSH_ANGLES, steps: int = BISECTION_STEPS,
                       rung: float = LADDER_STEP, limbs: bool = False) -> CertifiedEnvelope:
    """The largest push speed for which the constrained synthesis is certified, by
    continuation.

    ``controller`` ``"no contact"``: SDP4 on
    :func:`~pwaqr_drake.systems.box_valkyrie.model.no_contact_system`; ``"contact"``: SDP4*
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
    Q, R = push_costs(params)[cost]
    bounds = input_bounds(params) if limbs else None
    best, message, solves = None, "", 0

    def attempt(speed):
        nonlocal best, message, solves
        result = _synthesize(pwa, Q, R, method, angles, speed, slabs, gaps,
                             None if best is None else best[1], bounds)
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
                                 None, "", solves, message, limbs=bounds is not None)
    speed, result, region = best
    envelope = tuple(region.largest_scaling(push_state(angle, 1.0)) for angle in angles)
    return CertifiedEnvelope(controller, cost, float(speed), tuple(angles), envelope,
                             float(region.rho), describe_binding(region), solves,
                             result.message, result, limbs=bounds is not None)


def sdp2_star_envelope(params: BoxValkyrieParameters, angles: Sequence[float] = PUSH_ANGLES
                       ) -> CertifiedEnvelope:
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


def gap_checked_region(params: BoxValkyrieParameters, pwa: PiecewiseAffineSystem,
                       result: PLSynthesisResult) -> CertifiedRegion:
    """The certified region of ``result`` with the hands' cone gaps
    (:func:`~pwaqr_drake.systems.box_valkyrie.model.cone_gaps`): the 4-mode cells do not
    cover the domain, and a successor in a gap slides on the plant. For a result synthesized
    without ``gaps=`` (today's SDP2*) this can be smaller than a region that assumes covering
    cells. The no-contact system's one cell is its domain (no gaps)."""
    gaps = cone_gaps(params) if pwa.num_modes > 1 else ()
    return certified_region(result, pwa, gaps=gaps)


def describe_binding(region: CertifiedRegion) -> str:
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
