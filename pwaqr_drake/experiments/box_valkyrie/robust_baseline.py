"""Box Valkyrie: the robust no-contact certified envelope on an uncertainty set, measured.

The baseline of issue 27's comparison: the no-contact subsystem
(:func:`~pwaqr_drake.systems.box_valkyrie.model.no_contact_system`, both hands short of their walls) with the
uncertainty of :class:`~pwaqr_drake.systems.box_valkyrie.uncertainty.UncertaintyIntervals`
(:func:`robust_no_contact_system`), its robust PL certificate (SDP4 with the pushes of
every direction in ``must_contain`` and the robust invariance LMIs of
:func:`~pwaqr_drake.synthesis.robust.add_invariance_lmis`) and its robust region
(:func:`~pwaqr_drake.analysis.robust.robust_region`): :func:`robust_envelope` is the
largest common push speed for which that region contains every push, found by bisection,
and the envelope per direction is the region's extent along it. :func:`measure` runs the
certified law on perturbed 20-state plants (:func:`~pwaqr_drake.systems.box_valkyrie.plant.
plant_step` with bodies drawn from the set and at its corners, random and constant vertex
disturbances): what the certificate claims (no plant event, the state in ``L`` at every step)
is counted, not assumed. :func:`parts` splits the set into its parts (friction, stiffness,
mass, disturbance) to show which part binds.
"""

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ...drake.disturbance import DisturbanceSource
from ...model.uncertainty import DisturbanceSet, UncertainPWA
from ...records import CompactRepr
from ...synthesis.pl import synthesize_pl
from ...synthesis.results import PLSynthesisResult
from ...systems.box_valkyrie.layout import (EVENT_NAMES, BoxValkyrieParameters, from_pwa_state,
                                            push_state, state_map, state_names)
from ...systems.box_valkyrie.model import (disturbance_set, no_contact_system, planning_parameters,
                                           push_costs, uncertain_system)
from ...systems.box_valkyrie.plant import plant_step
from ...systems.box_valkyrie.uncertainty import UncertaintyIntervals
from .push_search import PUSH_ANGLES, describe_binding

__all__ = ["RATES", "RobustEnvelope", "RobustRuns", "measure", "parts", "robust_envelope",
           "robust_no_contact_system"]

#: The rates of the robust invariance LMIs tried (None: none imposed, the best when there is
#: no additive term); the best envelope is kept.
RATES = (None, 0.9, 0.95)
#: Bisection steps on the common push speed in ``[0, max_speed]``.
SPEED_STEPS = 7
#: The share of a push's speed that :func:`measure` runs: just inside the envelope.
INSIDE = 1.0 - 1e-9


def robust_no_contact_system(params: BoxValkyrieParameters,
                             intervals: UncertaintyIntervals) -> UncertainPWA:
    """The no-contact subsystem of :func:`~pwaqr_drake.systems.box_valkyrie.model.
    uncertain_system`: the cell of :func:`planning_parameters` and mode 0's vertex models.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters.
    intervals : UncertaintyIntervals
    """
    full = uncertain_system(params, intervals)
    return UncertainPWA(no_contact_system(planning_parameters(params, intervals)),
                        (full.vertices[0],), full.disturbance)


@dataclass(frozen=True, eq=False, repr=False)
class RobustEnvelope(CompactRepr):
    """The robust no-contact envelope (:func:`robust_envelope`).

    Attributes
    ----------
    intervals : UncertaintyIntervals
    rate : float or None
        The invariance rate of the best certificate (None: without invariance LMIs, or none
        certified, then ``speed`` is 0).
    speed : float
        The largest searched common speed whose pushes the robust region contains.
    angles, envelope : tuple of float
        Per direction, the robust region's extent along the push (m/s).
    rho, rho_min, contraction : float or None
        Of the robust region (:class:`~pwaqr_drake.analysis.robust.RobustRegion`).
    binding : str
        Its binding row (vertex model, cell, row in state names).
    ultimate : dict
        Per CoM state, the half-width of the set the state converges to.
    solves : int
    message : str
        Of the best synthesis, or of the last failure.
    """

    intervals: UncertaintyIntervals
    rate: float | None
    speed: float
    angles: tuple
    envelope: tuple
    rho: float | None
    rho_min: float | None
    contraction: float | None
    binding: str
    ultimate: dict
    solves: int
    message: str
    result: PLSynthesisResult | None = field(default=None, repr=False,
                                             metadata={"json": False})


def robust_envelope(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
                    angles: Sequence[float] = PUSH_ANGLES, rates: Sequence[float] = RATES,
                    steps: int = SPEED_STEPS) -> RobustEnvelope:
    """The largest common push speed (bisection, ``steps`` steps in ``[0, max_speed]``, per
    rate of ``rates``) whose pushes of ``angles`` are all in the robust region of a robust
    SDP4 certificate on :func:`robust_no_contact_system`; each solve is seeded with the cell
    multipliers of the last certified one of its rate.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters.
    intervals : UncertaintyIntervals
    angles : Sequence[float], default PUSH_ANGLES
        The push directions.
    rates : Sequence[float], default RATES
        The robust invariance rates tried (``robust_rate`` of the synthesis).
    steps : int, default SPEED_STEPS
        Bisection steps per rate.
    """
    uncertain = robust_no_contact_system(params, intervals)
    Q, R = next(iter(push_costs(params).values()))
    best, solves, message = None, 0, ""
    for rate in rates:
        low, high, seed = 0.0, params.max_speed, None
        for _ in range(steps):
            speed = 0.5 * (low + high)
            pushes = [push_state(angle, speed) for angle in angles]
            result = synthesize_pl(uncertain, Q, R, "SDP4", x0=pushes[0], must_contain=pushes,
                                   multipliers_from=seed, robust_rate=rate)
            solves += 1
            if not result.success:
                message = result.message
                high = speed
                continue
            low, seed = speed, result
            if best is None or speed > best[1]:
                best = (rate, speed, result)
    if best is None:
        return RobustEnvelope(intervals, None, 0.0, tuple(angles), (0.0,) * len(angles), None,
                              None, None, "", {}, solves, message)
    rate, speed, result = best
    region = result.region
    names = state_names()
    ultimate = {names[k]: float(region.ultimate_bounds[k]) for k in range(4)}
    return RobustEnvelope(
        intervals, rate, float(speed), tuple(angles),
        tuple(region.largest_scaling(push_state(angle, 1.0)) for angle in angles),
        float(region.rho), float(region.rho_min), float(region.contraction),
        f"vertex model {region.binding_model}, {describe_binding(region.region)}", ultimate,
        solves, result.message, result)


@dataclass(frozen=True, eq=False, repr=False)
class RobustRuns(CompactRepr):
    """Runs of a certified law on perturbed plants (:func:`measure`).

    Attributes
    ----------
    runs : int
    failures : int
        Runs with any plant event (a contact made, a foot lifting or sliding, a reach, force
        or speed limit) or a state outside the certified region.
    events : dict
        Per event name, the runs in which it happened.
    left_region : int
        Runs with a state (in the model's coordinates) outside ``L``.
    worst_level : float
        The largest ``V / rho`` seen.
    settled_level : float
        The largest ``V / rho_min`` over the last tenth of the steps of every run.
    """

    runs: int
    failures: int
    events: dict
    left_region: int
    worst_level: float
    settled_level: float


def disturbance_policies(intervals: UncertaintyIntervals, time_step: float,
                         seed: int) -> list[DisturbanceSource]:
    """A random source and one constant source per vertex of the disturbance box (one zero
    source without a disturbance).

    Parameters
    ----------
    intervals : UncertaintyIntervals
    time_step : float
        The period (s) of the steps.
    seed : int
        The seed of the random source.
    """
    W = disturbance_set(intervals)
    if W is None:
        return [DisturbanceSource(DisturbanceSet(np.zeros((1, 2)), np.eye(2)), time_step,
                                  lambda k: np.zeros(2))]
    return [DisturbanceSource.random(W, time_step, seed)] + [
        DisturbanceSource.worst_vertex(W, time_step, vertex) for vertex in W.vertices]


def measure(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
            result: PLSynthesisResult, region, speeds: Sequence[float],
            angles: Sequence[float] = PUSH_ANGLES, fractions: Sequence[float] = (1.0, 0.5),
            random_bodies: int = 8, steps: int = 60, seed: int = 0) -> RobustRuns:
    """Run ``result``'s law from the pushes ``fraction * speed`` of each angle on perturbed
    plants: the 16 corner bodies and ``random_bodies`` drawn from ``intervals``, each with a
    random disturbance and each constant vertex disturbance, ``steps`` steps; ``region`` (with
    ``contains``, ``rho`` and, when robust, ``rho_min``) is checked at every step.

    An envelope is a supremum (``largest_scaling``): the push at the envelope itself may lie
    outside the region by rounding, so each push is :data:`INSIDE` times its speed.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters.
    intervals : UncertaintyIntervals
        The set the perturbed bodies and disturbances are drawn from.
    result : PLSynthesisResult
        A certified result on the no-contact system (its ``K[0]`` and ``P[0]`` are used).
    region : CertifiedRegion or RobustRegion
    speeds : Sequence[float]
        The envelope speed of each angle.
    angles : Sequence[float], default PUSH_ANGLES
    fractions : Sequence[float], default (1.0, 0.5)
        The fractions of each speed pushed.
    random_bodies : int, default 8
    steps : int, default 60
    seed : int, default 0
        Seeds the random bodies and the random disturbance.
    """
    generator = np.random.default_rng(seed)
    bodies = intervals.corners(params) + [intervals.sample(params, generator)
                                          for _ in range(random_bodies)]
    sources = disturbance_policies(intervals, params.time_step, seed)
    T, t = state_map(params)
    K, P = result.K[0], result.P[0]
    rho_min = getattr(region, "rho_min", region.rho)
    counts = dict.fromkeys(EVENT_NAMES, 0)
    runs = failures = left = 0
    worst = settled = 0.0
    for angle, speed in zip(angles, speeds):
        for fraction in fractions:
            start = from_pwa_state(params, push_state(angle, INSIDE * fraction * speed))
            for body in bodies:
                for source in sources:
                    x, seen, outside = start.copy(), np.zeros(len(EVENT_NAMES)), False
                    for k in range(steps):
                        z = T @ x + t
                        level = float(z @ P @ z)
                        outside |= not region.contains(z)
                        worst = max(worst, level / region.rho)
                        if k >= steps - max(1, steps // 10):
                            settled = max(settled, level / rho_min)
                        x, events = plant_step(params, x, K @ z, source.step_value(k), body)
                        seen += events
                    runs += 1
                    left += outside
                    failures += outside or bool(np.any(seen))
                    for name, count in zip(EVENT_NAMES, seen):
                        counts[name] += bool(count)
    return RobustRuns(runs, failures, counts, left, worst, settled)


def parts(params: BoxValkyrieParameters,
          intervals: UncertaintyIntervals) -> dict[str, UncertaintyIntervals]:
    """The set split into its parts, each alone around the nominal ``params``: friction
    (foot and hand), stiffness, mass and disturbance, and the whole set.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters.
    intervals : UncertaintyIntervals
    """
    nominal = UncertaintyIntervals((params.foot_friction,) * 2, (params.friction,) * 2,
                                   (params.stiffness,) * 2, (params.mass,) * 2)
    return {"friction": dataclasses.replace(nominal, foot_friction=intervals.foot_friction,
                                            friction=intervals.friction),
            "stiffness": dataclasses.replace(nominal, stiffness=intervals.stiffness),
            "mass": dataclasses.replace(nominal, mass=intervals.mass),
            "disturbance": dataclasses.replace(nominal, disturbance=intervals.disturbance),
            "all": intervals}
