"""Parameters and state layout of the box Valkyrie: names, named views, coordinate maps.

Two state vectors describe the same body (``docs/box_valkyrie.md``):

* the plant's 20 absolute states (:func:`plant_state_names`): CoM (x, z), its velocity, and
  p1 (x, z), p2 (x, z) of every limb in :data:`LIMBS` order;
* the PWA model's 12 equilibrium-relative states (:func:`state_names`).

:data:`PlantState`, :data:`PwaState` and :data:`LimbVelocities` are Drake ``namedview``
classes over those vectors (``PlantState(x).com_vx = push``); wrapped around the transpose
of a logged trajectory they give each state as a time series
(``PlantState(states.T).rhand_p2_x``). Every index used in the model and the plant is
looked up by name here, so the ordering is written down once.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common.containers import namedview

from pwaqr_drake.errors import ModelError, ShapeError
from pwaqr_drake.validation import real

#: Limb order of every limb-indexed array.
LIMBS = ("lfoot", "rfoot", "lhand", "rhand")
FEET = ("lfoot", "rfoot")
HANDS = ("lhand", "rhand")
#: The two points of a limb (fig. 8): p1 on the surface, p2 the penetrating one.
POINTS = ("p1", "p2")
NUM_PLANT_STATES = 20
NUM_STATES = 12
NUM_INPUTS = 8

#: PWA modes; mode 0 contains the origin.
MODE_NAMES = ("no_hand_contact", "left_hand_contact", "right_hand_contact", "both_hands_contact")
#: Per mode: (left hand in contact, right hand in contact).
MODE_CONTACTS = ((False, False), (True, False), (False, True), (True, True))

#: Events counted by the plant. The first two are transitions inside the PWA model; the
#: others (:data:`UNCOVERED_EVENTS`) leave its assumptions. ``limb_speed`` is a commanded
#: limb velocity above :attr:`BoxValkyrieParameters.max_limb_speed` (never, without one).
EVENT_NAMES = ("hand_contact_made", "hand_contact_broken", "foot_lift", "sliding", "reach",
               "overload", "speed", "limb_speed")
UNCOVERED_EVENTS = ("foot_lift", "sliding", "reach", "overload", "speed", "limb_speed")


@dataclass(frozen=True)
class BoxValkyrieParameters:
    """Physical and modelling parameters (SI units). The paper gives none of them.

    Attributes
    ----------
    mass : float
        Valkyrie weighs about 129 kg.
    gravity : float
    stiffness : float
        Contact stiffness k of every limb. The p1-p2 split is a virtual spring standing for
        the limb's force, so it is chosen soft enough that the foot preload shows
        (``m g / 2k`` = 3.2 cm) and the states stay centimetre-scale.
    friction : float
        Coulomb coefficient mu of the hands on the walls.
    foot_friction : float
        Coulomb coefficient of the feet on the floor: the budget that a balance controller
        exhausts first (lower it for a smooth floor).
    time_step : float
        0.05 s: the paper's "about 30 time steps" is then 1.5 s.
    com_height : float
        Nominal CoM height; the nominal CoM is at x = 0.
    foot_x : float
        Feet at x = -foot_x and +foot_x.
    hand_x, hand_z : float
        Nominal hand points (+-hand_x, hand_z): chest height, arms held out with the palms
        2 cm short of the walls (braced, as in a narrow corridor). With a 10 cm gap the PL
        controller of SDP2* never reaches the wall for pushes the feet cannot handle: the
        wall's affine term ``k * hand_gap`` (2000 N at 10 cm) makes the contact mode costly
        to certify (docs/box_valkyrie.md, "Design").
    wall_x : float
        Walls at x = -wall_x and +wall_x (the paper's 0.5).
    foot_reach, hand_reach : (float, float)
        Half-widths (x, z) of the box, centred at the limb's nominal offset from the CoM, that
        its p2 must stay in relative to the CoM (the limb's workspace). The PWA domain holds
        the x reach of the hands and both reaches of the feet; the plant flags all of them.
    max_normal_force : float
        Largest normal force of a limb (about 2 m g); bounds every penetration.
    max_speed : float
        Bound on each CoM velocity component: the range in which the PWA model is claimed
        valid (it bounds the domain).
    max_limb_speed : float or None
        Bound on each component of each commanded limb velocity (every input of the model,
        :func:`input_names`), or None for no bound. The PWA model is unchanged by it: it is
        the input bound ``|u_i| <= max_limb_speed`` (:func:`~.model.input_bounds`) that the
        controllers impose, and the plant flags a larger command (``"limb_speed"``). No
        Valkyrie actuator specification is used here: the 2 m/s of the ``"slippery_limbs"``
        layout is a design choice, the same number as the CoM speed range of the default
        layout.
    """

    mass: float = 130.0
    gravity: float = 9.81
    stiffness: float = 2.0e4
    friction: float = 0.7
    foot_friction: float = 0.7
    time_step: float = 0.05
    com_height: float = 1.0
    foot_x: float = 0.2
    hand_x: float = 0.48
    hand_z: float = 1.2
    wall_x: float = 0.5
    foot_reach: tuple[float, float] = (0.25, 0.1)
    hand_reach: tuple[float, float] = (0.25, 0.25)
    max_normal_force: float = 2500.0
    max_speed: float = 2.0
    max_limb_speed: float | None = None

    def __post_init__(self):
        positive = ("mass", "gravity", "stiffness", "friction", "foot_friction", "time_step",
                    "com_height", "max_normal_force", "max_speed")
        bad = [name for name in positive if not getattr(self, name) > 0]
        if bad:
            raise ModelError(f"box Valkyrie parameters must be positive: {', '.join(bad)}")
        if not 0 < self.hand_x < self.wall_x:
            raise ModelError(f"the hands (x = +-{self.hand_x}) must rest between the walls "
                             f"(x = +-{self.wall_x}) and out of contact")
        if len(self.foot_reach) != 2 or len(self.hand_reach) != 2:
            raise ShapeError("foot_reach and hand_reach are (x, z) half-widths")
        if self.foot_penetration >= self.max_penetration:
            raise ModelError("max_normal_force must exceed the foot preload m g / 2")
        if self.max_limb_speed is not None:
            real(self.max_limb_speed, "max_limb_speed (m/s, or None for no bound)", lower=0.0,
                 strict=True)

    @property
    def foot_preload(self) -> float:
        """Normal force on each foot at equilibrium, ``m g / 2`` (N)."""
        return 0.5 * self.mass * self.gravity

    @property
    def foot_penetration(self) -> float:
        """Penetration of each foot's p2 at equilibrium, ``m g / 2k`` (m)."""
        return self.foot_preload / self.stiffness

    @property
    def max_penetration(self) -> float:
        """Penetration at which a limb carries ``max_normal_force`` (m)."""
        return self.max_normal_force / self.stiffness

    @property
    def hand_gap(self) -> float:
        """Distance from a hand's rest point to its wall (m)."""
        return self.wall_x - self.hand_x


#: Named parameter sets (``docs/box_valkyrie.md``, "Push envelopes"). ``"braced"`` is the
#: default :class:`BoxValkyrieParameters` (floor friction 0.7: the feet alone can stop nearly
#: every push the 2 m/s speed range admits); ``"slippery"`` is the same body on a wet or
#: polished floor (foot friction 0.2, the range of wet tiles), where they provably cannot
#: (``pwaqr_drake.systems.box_valkyrie.model.feet_only_bound``: 1.14 m/s for a horizontal
#: push). ``"slippery_limbs"`` adds the limb speed limit of 2 m/s per limb axis
#: (:attr:`BoxValkyrieParameters.max_limb_speed`, a design choice); ``"slippery_fast"`` is
#: the slippery floor with the model's speed range raised to 4 m/s (``max_speed``), where the
#: model limit of a push is no longer the speed range itself. ``"corridor"`` is the slippery
#: floor with the palms 20 cm from the walls (``hand_x`` 0.30): a plan must reach out over
#: several steps before a wall force helps.
LAYOUTS = {"braced": BoxValkyrieParameters(),
           "slippery": BoxValkyrieParameters(foot_friction=0.2),
           "slippery_limbs": BoxValkyrieParameters(foot_friction=0.2, max_limb_speed=2.0),
           "slippery_fast": BoxValkyrieParameters(foot_friction=0.2, max_speed=4.0),
           "corridor": BoxValkyrieParameters(foot_friction=0.2, hand_x=0.3)}


def state_names() -> list[str]:
    """The 12 PWA states, all relative to the equilibrium.

    ``com_x, com_z, com_vx, com_vz``; ``{l,r}foot_d{x,z}``: the foot displacement p2 - p1
    minus its equilibrium value (0, -m g / 2k), so that the foot force is
    ``(0, m g / 2) - k d``; ``{l,r}hand_x``: the hand's p2_x relative to the CoM minus its
    nominal offset; ``{l,r}hand_dz``: the hand's tangential displacement p2_z - p1_z on its
    wall (the wall friction is ``-k dz``), zero out of contact.
    """
    names = ["com_x", "com_z", "com_vx", "com_vz"]
    names += [f"{foot}_d{axis}" for foot in FEET for axis in "xz"]
    return names + ["lhand_x", "rhand_x", "lhand_dz", "rhand_dz"]


def input_names() -> list[str]:
    """The 8 inputs: the world-frame velocity (x, z) of each limb's p2 (m/s)."""
    return [f"{limb}_v{axis}" for limb in LIMBS for axis in "xz"]


def plant_state_names() -> list[str]:
    """The 20 absolute states of the plant: CoM (x, z), its velocity, and p1 (x, z),
    p2 (x, z) of every limb in :data:`LIMBS` order."""
    names = ["com_x", "com_z", "com_vx", "com_vz"]
    return names + [f"{limb}_{point}_{axis}" for limb in LIMBS for point in POINTS
                    for axis in "xz"]


#: Named views (Drake ``namedview``) of the plant state, the PWA state and the input.
PlantState = namedview("PlantState", plant_state_names())
PwaState = namedview("PwaState", state_names())
LimbVelocities = namedview("LimbVelocities", input_names())


def _indices(names, *wanted):
    return np.array([names.index(name) for name in wanted])


_PLANT, _PWA, _INPUTS = plant_state_names(), state_names(), input_names()

#: Plant-state indices of the CoM position and velocity.
PLANT_COM = _indices(_PLANT, "com_x", "com_z")
PLANT_VEL = _indices(_PLANT, "com_vx", "com_vz")
#: Plant-state indices of every limb point, shape (limb, point, axis) = (4, 2, 2).
LIMB_POINTS = np.array([[_indices(_PLANT, f"{limb}_{point}_x", f"{limb}_{point}_z")
                         for point in POINTS] for limb in LIMBS])

#: PWA-state indices (:func:`state_names`).
COM = _indices(_PWA, "com_x", "com_z")
VEL = _indices(_PWA, "com_vx", "com_vz")
FOOT = {foot: _indices(_PWA, f"{foot}_dx", f"{foot}_dz") for foot in FEET}
HAND_X = {hand: _PWA.index(f"{hand}_x") for hand in HANDS}
SHEAR = {hand: _PWA.index(f"{hand}_dz") for hand in HANDS}
#: Input indices of each limb's (x, z) velocity.
INPUT = {limb: _indices(_INPUTS, f"{limb}_vx", f"{limb}_vz") for limb in LIMBS}
#: The left hand's wall is x = -wall_x, the right hand's x = +wall_x.
SIDE = {"lhand": -1.0, "rhand": 1.0}


def limb_points(x_plant: np.ndarray) -> np.ndarray:
    """The limb points of plant state(s) ``x_plant`` (..., 20) as (..., limb, point, axis)
    = (..., 4, 2, 2), in :data:`LIMBS` and :data:`POINTS` order (a copy).

    Parameters
    ----------
    x_plant : ndarray
    """
    return np.asarray(x_plant, dtype=float)[..., LIMB_POINTS]


def plant_state(com: np.ndarray, velocity: np.ndarray, limbs: np.ndarray) -> np.ndarray:
    """The plant state (20,) of a CoM position and velocity (2,) and limb points (4, 2, 2).

    Parameters
    ----------
    com, velocity, limbs : ndarray
    """
    x = np.zeros(NUM_PLANT_STATES)
    x[PLANT_COM], x[PLANT_VEL], x[LIMB_POINTS] = com, velocity, limbs
    return x


def equilibrium(params: BoxValkyrieParameters = BoxValkyrieParameters()
                ) -> tuple[np.ndarray, np.ndarray]:
    """``(x*, u*)`` in plant coordinates: the CoM at rest at (0, com_height), the feet with p1
    on the floor at x = -+foot_x and p2 pressed ``m g / 2k`` into it, the hands as single
    points at (-+hand_x, hand_z), zero limb velocities.

    Parameters
    ----------
    params : BoxValkyrieParameters, default BoxValkyrieParameters()
    """
    delta = params.foot_penetration
    p2 = {"lfoot": (-params.foot_x, -delta), "rfoot": (params.foot_x, -delta),
          "lhand": (-params.hand_x, params.hand_z), "rhand": (params.hand_x, params.hand_z)}
    limbs = np.array([[p2[limb], p2[limb]] for limb in LIMBS])
    for k, limb in enumerate(LIMBS):
        if limb in FEET:
            limbs[k, 0, 1] = 0.0           # the foot's p1 on the floor
    return (plant_state([0.0, params.com_height], [0.0, 0.0], limbs), np.zeros(NUM_INPUTS))


class Surface:
    """The plane ``p[axis] = level``; the penetration of p is ``sign * (level - p[axis])``.

    Parameters
    ----------
    axis : int
    level, sign : float
    """

    def __init__(self, axis: int, level: float, sign: float) -> None:
        self.axis, self.tangent, self.level, self.sign = axis, 1 - axis, level, sign

    def penetration(self, point: np.ndarray) -> float:
        """Depth of ``point`` behind the surface (negative in front of it).

        Parameters
        ----------
        point : ndarray
        """
        return self.sign * (self.level - point[self.axis])

    def project(self, point: np.ndarray) -> np.ndarray:
        """``point`` moved along the surface normal onto the surface.

        Parameters
        ----------
        point : ndarray
        """
        projected = np.array(point, dtype=float)
        projected[self.axis] = self.level
        return projected


def surfaces(params: BoxValkyrieParameters) -> tuple[Surface, ...]:
    """The surface each limb touches, in :data:`LIMBS` order: floor, floor, left wall, right
    wall.

    Parameters
    ----------
    params : BoxValkyrieParameters
    """
    return (Surface(1, 0.0, 1.0), Surface(1, 0.0, 1.0),
            Surface(0, -params.wall_x, 1.0), Surface(0, params.wall_x, -1.0))


def nominal_offsets(params: BoxValkyrieParameters) -> np.ndarray:
    """Each limb's nominal p2 relative to the nominal CoM, shape (4, 2).

    Parameters
    ----------
    params : BoxValkyrieParameters
    """
    x_star, _ = equilibrium(params)
    return limb_points(x_star)[:, POINTS.index("p2")] - x_star[PLANT_COM]


def to_pwa_state(params: BoxValkyrieParameters, x_plant: np.ndarray) -> np.ndarray:
    """The PWA state (12,) of an absolute plant state (20,); an affine map (:func:`state_map`).

    It uses the feet's actual p1, so after a foot slid it still gives the foot forces, but
    the PWA model (feet anchored at their equilibrium points) no longer applies.

    Parameters
    ----------
    params : BoxValkyrieParameters
    x_plant : ndarray
    """
    x_plant = np.asarray(x_plant, dtype=float)
    x_star, _ = equilibrium(params)
    limbs, limbs_star = limb_points(x_plant), limb_points(x_star)
    offsets = nominal_offsets(params)
    x = np.zeros(NUM_STATES)
    x[COM] = x_plant[PLANT_COM] - x_star[PLANT_COM]
    x[VEL] = x_plant[PLANT_VEL]
    for k, limb in enumerate(LIMBS):
        p1, p2 = limbs[k]
        if limb in FEET:
            x[FOOT[limb]] = (p2 - p1) - (limbs_star[k, 1] - limbs_star[k, 0])
        else:
            x[HAND_X[limb]] = p2[0] - x_plant[PLANT_COM[0]] - offsets[k, 0]
            x[SHEAR[limb]] = p2[1] - p1[1]
    return x


def from_pwa_state(params: BoxValkyrieParameters, x_pwa: np.ndarray,
                   hand_heights: np.ndarray | None = None) -> np.ndarray:
    """An absolute plant state (20,) with PWA state ``x_pwa`` (12,).

    The feet's p1 are at their equilibrium points. The hand heights are not PWA states; they
    are ``hand_heights`` (the world z of the left and right p2) or, when omitted, the nominal
    height relative to the CoM. A hand at or past its wall gets p1 on the wall at
    ``p2_z - hand_dz``; a hand out of contact is one point (its ``hand_dz`` is ignored).

    Parameters
    ----------
    params : BoxValkyrieParameters
    x_pwa : ndarray
    hand_heights : ndarray, optional
    """
    x_pwa = np.asarray(x_pwa, dtype=float)
    if x_pwa.shape != (NUM_STATES,):
        raise ShapeError(f"x_pwa must have shape ({NUM_STATES},); got {x_pwa.shape}")
    x_star, _ = equilibrium(params)
    walls, offsets = surfaces(params), nominal_offsets(params)
    com = x_star[PLANT_COM] + x_pwa[COM]
    heights = dict(zip(HANDS, com[1] + offsets[2:, 1] if hand_heights is None
                       else np.asarray(hand_heights, dtype=float)))
    limbs = limb_points(x_star)
    for k, limb in enumerate(LIMBS):
        if limb in FEET:
            limbs[k, 1] += x_pwa[FOOT[limb]]
            continue
        p2 = np.array([com[0] + offsets[k, 0] + x_pwa[HAND_X[limb]], heights[limb]])
        p1 = p2.copy()
        if walls[k].penetration(p2) >= 0.0:
            p1 = walls[k].project(p2)
            p1[1] = p2[1] - x_pwa[SHEAR[limb]]
        limbs[k] = (p1, p2)
    return plant_state(com, x_pwa[VEL], limbs)


def state_map(params: BoxValkyrieParameters = BoxValkyrieParameters()
              ) -> tuple[np.ndarray, np.ndarray]:
    """``(T, t)`` with ``to_pwa_state(x) = T x + t``, shapes (12, 20) and (12,).

    Parameters
    ----------
    params : BoxValkyrieParameters, default BoxValkyrieParameters()
    """
    t = to_pwa_state(params, np.zeros(NUM_PLANT_STATES))
    T = np.column_stack([to_pwa_state(params, e) - t for e in np.eye(NUM_PLANT_STATES)])
    return T, t


def push_direction(angle: float) -> np.ndarray:
    """The unit CoM velocity ``(vx, vz)`` of a push ``angle`` degrees from +x.

    Parameters
    ----------
    angle : float
    """
    radians = np.deg2rad(angle)
    return np.array([np.cos(radians), np.sin(radians)])


def push_state(angle: float, speed: float) -> np.ndarray:
    """The PWA state (12,) of a push: CoM velocity ``speed`` along :func:`push_direction`,
    every other state at the equilibrium.

    Parameters
    ----------
    angle, speed : float
    """
    x = np.zeros(NUM_STATES)
    x[VEL] = speed * push_direction(angle)
    return x


def layout_name(params: BoxValkyrieParameters) -> str:
    """The name of ``params`` in :data:`LAYOUTS` (``"braced"``, ``"slippery"``, ...), or
    ``"custom"``.

    Parameters
    ----------
    params : BoxValkyrieParameters
    """
    return next((name for name, layout in LAYOUTS.items() if layout == params), "custom")
