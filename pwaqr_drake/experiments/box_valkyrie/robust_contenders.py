"""Box Valkyrie: the certified controllers of the robust Monte Carlo experiment.

A :class:`Contender` is a controller whose certified pushes :mod:`.robust_runs` runs on
perturbed plants: its name, the controller (a law, or an MPC of the receding-horizon
protocol, given a fresh :class:`~pwaqr_drake.drake.systems.MPCController` per run), its
certified envelope per direction and the model or set it is certified on.
:func:`robust_certified_mpc` is the robust certified MPC (tube MPC) of :mod:`.robust_mpc`, or
where its terminal set does not exist the one with the plant-side terminal set of
:mod:`.robust_dual`;
:func:`robust_law` the robust no-contact PL law of :mod:`.robust_baseline`; :func:`nominal_mpc`
the nominal contact-aware certified MPC of :mod:`.push_mpc`, certified on the nominal model
only.
"""

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass

from ...drake.systems import MPCController
from ...errors import OptionError
from ...model.control import PiecewiseAffineControlLaw
from ...mpc.dual_mode import DualModeMPC
from ...mpc.solution import RecedingHorizon
from ...records import CompactRepr
from ...systems.box_valkyrie.layout import BoxValkyrieParameters, push_state
from ...systems.box_valkyrie.model import make_system, push_costs
from ...systems.box_valkyrie.uncertainty import UncertaintyIntervals
from .push_mpc import certified_mpc
from .push_search import PUSH_ANGLES, certified_envelope
from .robust_baseline import RATES, SPEED_STEPS, robust_envelope
from .robust_dual import robust_controller
from .robust_mpc import envelope as robust_mpc_envelope

__all__ = ["NOMINAL_HORIZON", "Contender", "certified_part", "describe_set", "nominal_mpc",
           "robust_certified_mpc", "robust_law"]

#: The nominal certified MPC's horizon.
NOMINAL_HORIZON = 3


@dataclass(frozen=True, eq=False, repr=False)
class Contender(CompactRepr):
    """A certified controller whose pushes are run.

    Attributes
    ----------
    name : str
    controller : PiecewiseAffineControlLaw or RecedingHorizon
        A law, or an MPC (each run gets a fresh ``MPCController`` of it).
    angles, envelope : tuple of float
        Its certified envelope per push direction (m/s).
    certifies : str
        On which model or set the envelope is certified.
    seconds : float
        Building it and its envelope.
    """

    name: str
    controller: object
    angles: tuple
    envelope: tuple
    certifies: str
    seconds: float

    def fresh(self):
        """A controller for one run: the law, or a new ``MPCController`` of the MPC."""
        if isinstance(self.controller, RecedingHorizon):
            return MPCController(self.controller)
        return self.controller


def robust_law(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
               angles: Sequence[float] = PUSH_ANGLES, steps: int = SPEED_STEPS,
               rates: Sequence = RATES) -> Contender:
    """The robust no-contact PL law (:func:`~.robust_baseline.robust_envelope`: certified on
    every model and disturbance of ``intervals``), its gain in every cell of the 4-mode model.

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    angles : Sequence[float], default PUSH_ANGLES
    steps : int, default SPEED_STEPS
    rates : Sequence, default RATES
    """
    start = time.perf_counter()
    envelope = robust_envelope(params, intervals, angles, rates, steps)
    if envelope.result is None:
        raise OptionError(f"the robust no-contact synthesis certifies no push: "
                          f"{envelope.message}")
    pwa = make_system(params)
    law = PiecewiseAffineControlLaw(pwa, [envelope.result.K[0]] * pwa.num_modes)
    return Contender("robust no-contact PL", law, tuple(angles), envelope.envelope,
                     describe_set(intervals), time.perf_counter() - start)


def nominal_mpc(params: BoxValkyrieParameters, angles: Sequence[float] = PUSH_ANGLES,
                horizon: int = NOMINAL_HORIZON, terminal_search: tuple = (2, 0.25)) -> Contender:
    """The nominal contact-aware certified MPC (:func:`~.push_mpc.certified_mpc`), certified on
    the nominal model only; its envelope is ``largest_scaling`` of its feasible set.

    Parameters
    ----------
    params : BoxValkyrieParameters
    angles : Sequence[float], default PUSH_ANGLES
    horizon : int, default NOMINAL_HORIZON
    terminal_search : tuple, default (2, 0.25)
        ``(steps, rung)`` of the terminal no-contact SDP4's search.
    """
    start = time.perf_counter()
    terminal = certified_envelope(params, "no contact", next(iter(push_costs(params))),
                                  angles, *terminal_search)
    mpc = certified_mpc(params, terminal, horizon)
    region = mpc.feasible_set()
    envelope = tuple(float(region.largest_scaling(push_state(a, 1.0))) for a in angles)
    return Contender(f"nominal certified MPC N={horizon}", mpc, tuple(angles), envelope,
                     "the nominal model only", time.perf_counter() - start)


def describe_set(intervals: UncertaintyIntervals) -> str:
    """The set in words: each interval and the disturbance bound.

    Parameters
    ----------
    intervals : UncertaintyIntervals
    """
    def span(name, scale=1.0, unit=""):
        low, high = getattr(intervals, name)
        if low == high:
            return f"{name.replace('_', ' ')} {low * scale:g}{unit}"
        return f"{name.replace('_', ' ')} {low * scale:g}-{high * scale:g}{unit}"
    return ", ".join([span("foot_friction"), span("friction").replace("friction", "hand friction"),
                      span("stiffness", 1e-3, " kN/m"), span("mass", 1.0, " kg"),
                      f"disturbance {intervals.disturbance:g} m/s per step"])


def certified_part(params: BoxValkyrieParameters,
                   intervals: UncertaintyIntervals) -> UncertaintyIntervals:
    """``intervals`` with the nominal stiffness and mass: its friction and disturbance parts,
    the part of the stated set the robust MPC certifies when the whole set is refused.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters.
    intervals : UncertaintyIntervals
    """
    return dataclasses.replace(intervals, stiffness=(params.stiffness,) * 2,
                               mass=(params.mass,) * 2)


def robust_certified_mpc(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
                         angles: Sequence[float] = PUSH_ANGLES, terminal: str = "auto",
                         horizon: int | None = None) -> Contender:
    """The robust certified MPC (:func:`~.robust_dual.robust_controller`: by default the tube
    MPC of :func:`~.robust_mpc.robust_mpc`, or the plant-terminal one of
    :func:`~.robust_dual.dual_mode_mpc` where the former has no terminal set) on ``intervals``
    and its envelope (its feasible set's ``largest_scaling`` per angle).

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    angles : Sequence[float], default PUSH_ANGLES
    terminal : {"auto", "nominal", "plant"}, default "auto"
    horizon : int, optional
        By default the builder's.

    Raises
    ------
    MethodError
        The robust MPC is not certified on ``intervals`` (its reason).
    """
    start = time.perf_counter()
    mpc = robust_controller(params, intervals, terminal, horizon)
    envelope = robust_mpc_envelope(mpc, angles)
    plant = isinstance(mpc, DualModeMPC)
    name = (f"robust certified MPC N={mpc.horizon if plant else mpc.problem.horizon}"
            + (", plant terminal" if plant else ""))
    return Contender(name, mpc, tuple(angles), envelope, describe_set(intervals),
                     time.perf_counter() - start)
