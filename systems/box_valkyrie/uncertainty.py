"""What the box Valkyrie does not know exactly: intervals of its physical parameters and a
bound on an additive disturbance (``docs/box_valkyrie.md``, "Uncertainty"), and the set of
the slippery floor that the robust designs are measured on.
"""

import itertools
from dataclasses import dataclass, replace

import numpy as np

from pwaqr_drake.errors import ModelError, ShapeError
from pwaqr_drake.validation import real

from .layout import BoxValkyrieParameters

__all__ = ["SLIPPERY_UNCERTAINTY", "UncertaintyIntervals"]


def _interval(value, name):
    """``value`` as a checked interval ``(low, high)`` with ``0 < low <= high``.

    Raises
    ------
    ShapeError
        Not a pair.
    OptionError
        An end that is not a positive finite number.
    ModelError
        ``low > high``.
    """
    if isinstance(value, (str, bytes)) or np.shape(np.asarray(value, dtype=object)) != (2,):
        raise ShapeError(f"{name} must be an interval (low, high); got {value!r}")
    low, high = (real(v, f"{name} (an interval (low, high))", lower=0.0, strict=True)
                 for v in value)
    if not low <= high:
        raise ModelError(f"{name}: low = {low} exceeds high = {high}")
    return low, high


@dataclass(frozen=True)
class UncertaintyIntervals:
    """What the robot does not know exactly: intervals of its physical parameters and a bound
    on an additive disturbance (``docs/box_valkyrie.md``, "Uncertainty").

    Attributes
    ----------
    foot_friction, friction : (float, float)
        The floor's and the walls' Coulomb coefficients.
    stiffness : (float, float)
        The contact stiffness k (N/m) of every limb.
    mass : (float, float)
        The body mass (kg).
    disturbance : float
        Bound on each CoM velocity component's change per step by an outside force
        (m/s per step): ``w`` in the box ``|w_i| <= disturbance``, added to the CoM velocity
        at the end of each step (:func:`~.plant.plant_step`); 0 for none.
    """

    foot_friction: tuple[float, float]
    friction: tuple[float, float]
    stiffness: tuple[float, float]
    mass: tuple[float, float]
    disturbance: float = 0.0

    def __post_init__(self):
        for name in ("foot_friction", "friction", "stiffness", "mass"):
            object.__setattr__(self, name, _interval(getattr(self, name), name))
        object.__setattr__(self, "disturbance",
                           real(self.disturbance, "disturbance (m/s per step)", lower=0.0))

    @classmethod
    def relative(cls, params: BoxValkyrieParameters, foot_friction=(1.0, 1.0),
                 friction=(1.0, 1.0), stiffness=(1.0, 1.0), mass=(1.0, 1.0),
                 disturbance: float = 0.0) -> "UncertaintyIntervals":
        """Intervals given as factors of the values of ``params`` (``stiffness=(0.9, 1.1)``
        is +-10 %).

        Parameters
        ----------
        params : BoxValkyrieParameters
            The nominal values.
        foot_friction, friction, stiffness, mass : (float, float)
            Factors ``(low, high)`` of the nominal value.
        disturbance : float
            As :attr:`disturbance` (m/s per step).
        """
        def scaled(factors, value, name):
            low, high = _interval(factors, name)
            return low * value, high * value
        return cls(scaled(foot_friction, params.foot_friction, "foot_friction"),
                   scaled(friction, params.friction, "friction"),
                   scaled(stiffness, params.stiffness, "stiffness"),
                   scaled(mass, params.mass, "mass"), disturbance)

    def body(self, params: BoxValkyrieParameters, foot_friction: float, friction: float,
             stiffness: float, mass: float) -> BoxValkyrieParameters:
        """``params`` with the given physical values (each checked to lie in its interval).

        Parameters
        ----------
        params : BoxValkyrieParameters
        foot_friction, friction, stiffness, mass : float
        """
        values = {"foot_friction": foot_friction, "friction": friction,
                  "stiffness": stiffness, "mass": mass}
        for name, value in values.items():
            low, high = getattr(self, name)
            if not low <= real(value, name) <= high:
                raise ModelError(f"{name} = {value} lies outside its interval [{low}, {high}]")
        return replace(params, **values)

    def sample(self, params: BoxValkyrieParameters,
               generator: np.random.Generator) -> BoxValkyrieParameters:
        """A body with each physical value uniform in its interval.

        Parameters
        ----------
        params : BoxValkyrieParameters
        generator : numpy.random.Generator
        """
        return self.body(params, *(generator.uniform(*getattr(self, name)) for name in
                                   ("foot_friction", "friction", "stiffness", "mass")))

    def corners(self, params: BoxValkyrieParameters) -> list[BoxValkyrieParameters]:
        """The 16 bodies at the corners of the four intervals.

        Parameters
        ----------
        params : BoxValkyrieParameters
        """
        return [self.body(params, *values) for values in
                itertools.product(self.foot_friction, self.friction, self.stiffness, self.mass)]


#: The uncertainty set of the slippery floor (issue 27's "Done when"): foot friction
#: 0.18-0.20, hand friction 0.63-0.70, contact stiffness +-10 %, body mass +-5 %, and a
#: disturbance of up to 0.01 m/s per step on each CoM velocity component.
SLIPPERY_UNCERTAINTY = UncertaintyIntervals(
    foot_friction=(0.18, 0.20), friction=(0.63, 0.70), stiffness=(1.8e4, 2.2e4),
    mass=(123.5, 136.5), disturbance=0.01)
