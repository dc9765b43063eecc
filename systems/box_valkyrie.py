"""The "box Valkyrie" of Section V-C (figs. 6-8): multi-contact push recovery.

A point-mass body (the centre of mass, CoM) and four massless, velocity-controlled limbs
(left foot, right foot, left hand, right hand) move in the x-z plane. The floor is z = 0, the
walls are x = -wall_x and x = +wall_x. Each limb touches one surface: the feet the floor, the
left hand the left wall, the right hand the right wall. The contact model is fig. 8: a limb
out of contact is one point p; in contact it splits into a non-penetrating point p1 on the
surface and a penetrating point p2, and the surface pushes the body with ``k (p1 - p2)``
(normal part ``F_N = k * penetration``, tangential part ``F_f = -k (p2 - p1)_t``). p2 is kept
in the "reflected friction cone" ``|(p2 - p1)_t| <= mu * penetration``; where p2 would leave
it, p1 slides along the surface.

Two descriptions of the same system live here (derivation in ``docs/box_valkyrie.md``):

* :class:`BoxValkyriePlant`, the physical model as a Drake discrete ``LeafSystem`` with the
  paper's 20 absolute states (:func:`plant_state_names`) and 8 inputs (the world-frame
  velocity of every limb's p2, :func:`input_names`). It applies the contact rules
  (:func:`plant_step`) and counts the events the PWA model does not cover.
* :func:`make_system`, the 4-mode :class:`~pwaqr_drake.PiecewiseAffineSystem` for synthesis,
  in 12 equilibrium-relative states (:func:`state_names`), generated from the parameters.

Why 12 PWA states and not 20 (NOTES.md, "a well-posedness trap"). A sticking contact point
p1 is conserved: as a state it is a unit row of ``A`` with a zero row of ``B``, an
uncontrollable eigenvalue 1. The feet's p1 are therefore parameters (the paper keeps the feet
at their equilibrium points) and only the foot displacement ``d = p2 - p1`` is a state. The
same holds for the height of a hand's contact point on its wall: any state that determines it
(e.g. the hand height relative to the CoM next to ``dz = p2_z - p1_z``) makes each hand-contact
mode unstabilizable, and with both hands on the walls there are two such directions, which no
single-slab S-procedure condition (20) can cover (its ``F' F`` has rank 1), so the pair (3, 3)
would be infeasible. The hand heights are thus not PWA states: the wall sees the hand only
through its penetration (x) and its tangential displacement ``dz`` (the friction force). The
feet's p1_z and the hands' p1_x lie on their surfaces and carry no information.

Both descriptions use the same time stepping: forces at the start of the step, symplectic
Euler for the CoM (velocity first), explicit Euler for the limb points.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry.optimization import HPolyhedron
from pydrake.math import DiscreteAlgebraicRiccatiEquation
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import AffineSystem, LogVectorOutput

from pwaqr_drake import (MethodError, ModelError, OutsideDomainError, PiecewiseAffineControlLaw,
                         PiecewiseAffineSystem, ShapeError, synthesize_pl)
from pwaqr_drake.cells import automatic_slabs
from pwaqr_drake.drake_systems import PiecewiseLinearController, build_closed_loop

#: Limb order of every limb-indexed array.
LIMBS = ("lfoot", "rfoot", "lhand", "rhand")
FEET = ("lfoot", "rfoot")
HANDS = ("lhand", "rhand")
NUM_PLANT_STATES = 20
NUM_STATES = 12
NUM_INPUTS = 8

#: PWA modes; mode 0 contains the origin.
MODE_NAMES = ("no_hand_contact", "left_hand_contact", "right_hand_contact", "both_hands_contact")
_MODE_CONTACTS = ((False, False), (True, False), (False, True), (True, True))

#: Events counted by :class:`BoxValkyriePlant`. The first two are transitions inside the PWA
#: model; the others (:data:`UNCOVERED_EVENTS`) leave its assumptions.
EVENT_NAMES = ("hand_contact_made", "hand_contact_broken", "foot_lift", "sliding", "reach",
               "overload", "speed")
UNCOVERED_EVENTS = ("foot_lift", "sliding", "reach", "overload", "speed")

# Indices of the PWA state (state_names()).
_COM, _VEL = np.array([0, 1]), np.array([2, 3])
_FOOT = {"lfoot": np.array([4, 5]), "rfoot": np.array([6, 7])}
_HAND_X = {"lhand": 8, "rhand": 9}
_SHEAR = {"lhand": 10, "rhand": 11}
# The left hand's wall is x = -wall_x, the right hand's x = +wall_x.
_SIDE = {"lhand": -1.0, "rhand": 1.0}
# Inputs: the (x, z) velocity of each limb's p2, in LIMBS order.
_INPUT = {limb: np.array([2 * k, 2 * k + 1]) for k, limb in enumerate(LIMBS)}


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
    foot_reach: tuple = (0.25, 0.1)
    hand_reach: tuple = (0.25, 0.25)
    max_normal_force: float = 2500.0
    max_speed: float = 2.0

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

    @property
    def foot_preload(self):
        """Normal force on each foot at equilibrium, ``m g / 2`` (N)."""
        return 0.5 * self.mass * self.gravity

    @property
    def foot_penetration(self):
        """Penetration of each foot's p2 at equilibrium, ``m g / 2k`` (m)."""
        return self.foot_preload / self.stiffness

    @property
    def max_penetration(self):
        """Penetration at which a limb carries ``max_normal_force`` (m)."""
        return self.max_normal_force / self.stiffness

    @property
    def hand_gap(self):
        """Distance from a hand's rest point to its wall (m)."""
        return self.wall_x - self.hand_x


#: Weight of each foot's horizontal displacement dx in Q (per m^2). The foot friction force
#: is ``k dx``, so this is 1e5 / k^2 = 2.5e-4 per N^2 of foot shear at k = 2e4: the floor
#: friction is the scarce budget (its cone is a hard limit of the plant), the wall force
#: (priced only through the hand offset, weight 1) is cheap, so decelerating with the hand
#: is preferred. With weight 1 the feet take the whole push at once and slide at 0.4 m/s.
FOOT_SHEAR_WEIGHT = 1.0e5


#: Cost of (12) used for synthesis (the paper gives none): the CoM position and velocity
#: dominate, foot shear is expensive, the other limb coordinates keep the posture, and R
#: prices limb speed.
def cost_matrices(params=BoxValkyrieParameters()):
    """``(Q, R)`` of the push-recovery experiment.

    ``Q`` weights the CoM position (100 per m^2) and velocity (10), the feet's horizontal
    displacements (:data:`FOOT_SHEAR_WEIGHT`, their friction force is ``k dx``), their
    vertical displacements (1), the hand offsets (1) and the wall displacements (1); ``R``
    weights every limb speed by 0.1 (s/m)^2, so the limbs may move fast to shape the forces.
    """
    q = np.ones(NUM_STATES)
    q[_COM] = 100.0
    q[_VEL] = 10.0
    for foot in FEET:
        q[_FOOT[foot][0]] = FOOT_SHEAR_WEIGHT
    return np.diag(q), 0.1 * np.eye(NUM_INPUTS)


def state_names():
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


def input_names():
    """The 8 inputs: the world-frame velocity (x, z) of each limb's p2 (m/s)."""
    return [f"{limb}_v{axis}" for limb in LIMBS for axis in "xz"]


def plant_state_names():
    """The 20 absolute states of :class:`BoxValkyriePlant`: CoM (x, z), its velocity, and
    p1 (x, z), p2 (x, z) of every limb in :data:`LIMBS` order."""
    names = ["com_x", "com_z", "com_vx", "com_vz"]
    return names + [f"{limb}_{point}_{axis}" for limb in LIMBS for point in ("p1", "p2")
                    for axis in "xz"]


def equilibrium(params=BoxValkyrieParameters()):
    """``(x*, u*)`` in plant coordinates: the CoM at rest at (0, com_height), the feet with p1
    on the floor at x = -+foot_x and p2 pressed ``m g / 2k`` into it, the hands as single
    points at (-+hand_x, hand_z), zero limb velocities."""
    delta = params.foot_penetration
    p2 = np.array([[-params.foot_x, -delta], [params.foot_x, -delta],
                   [-params.hand_x, params.hand_z], [params.hand_x, params.hand_z]])
    p1 = p2.copy()
    p1[:2, 1] = 0.0
    limbs = np.stack([p1, p2], axis=1)
    return (np.concatenate([[0.0, params.com_height, 0.0, 0.0], limbs.ravel()]),
            np.zeros(NUM_INPUTS))


class _Surface:
    """The plane ``p[axis] = level``; the penetration of p is ``sign * (level - p[axis])``."""

    def __init__(self, axis, level, sign):
        self.axis, self.tangent, self.level, self.sign = axis, 1 - axis, level, sign

    def penetration(self, point):
        return self.sign * (self.level - point[self.axis])

    def project(self, point):
        projected = np.array(point, dtype=float)
        projected[self.axis] = self.level
        return projected


def _surfaces(params):
    """Floor, floor, left wall, right wall (LIMBS order)."""
    return (_Surface(1, 0.0, 1.0), _Surface(1, 0.0, 1.0),
            _Surface(0, -params.wall_x, 1.0), _Surface(0, params.wall_x, -1.0))


def _nominal_offsets(params):
    """Each limb's nominal p2 relative to the nominal CoM, shape (4, 2)."""
    x_star, _ = equilibrium(params)
    return x_star[4:].reshape(4, 2, 2)[:, 1] - x_star[0:2]


def to_pwa_state(params, x_plant):
    """The PWA state (12,) of an absolute plant state (20,); an affine map (:func:`state_map`).

    It uses the feet's actual p1, so after a foot slid it still gives the foot forces, but
    the PWA model (feet anchored at their equilibrium points) no longer applies.
    """
    x_plant = np.asarray(x_plant, dtype=float)
    x_star, _ = equilibrium(params)
    limbs, limbs_star = x_plant[4:].reshape(4, 2, 2), x_star[4:].reshape(4, 2, 2)
    x = np.zeros(NUM_STATES)
    x[_COM] = x_plant[0:2] - x_star[0:2]
    x[_VEL] = x_plant[2:4]
    for k, foot in enumerate(FEET):
        x[_FOOT[foot]] = (limbs[k, 1] - limbs[k, 0]) - (limbs_star[k, 1] - limbs_star[k, 0])
    offsets = _nominal_offsets(params)
    for k, hand in ((2, "lhand"), (3, "rhand")):
        x[_HAND_X[hand]] = limbs[k, 1, 0] - x_plant[0] - offsets[k, 0]
        x[_SHEAR[hand]] = limbs[k, 1, 1] - limbs[k, 0, 1]
    return x


def from_pwa_state(params, x_pwa, hand_heights=None):
    """An absolute plant state (20,) with PWA state ``x_pwa`` (12,).

    The feet's p1 are at their equilibrium points. The hand heights are not PWA states; they
    are ``hand_heights`` (the world z of the left and right p2) or, when omitted, the nominal
    height relative to the CoM. A hand at or past its wall gets p1 on the wall at
    ``p2_z - hand_dz``; a hand out of contact is one point (its ``hand_dz`` is ignored).
    """
    x_pwa = np.asarray(x_pwa, dtype=float)
    if x_pwa.shape != (NUM_STATES,):
        raise ShapeError(f"x_pwa must have shape ({NUM_STATES},); got {x_pwa.shape}")
    x_star, _ = equilibrium(params)
    surfaces, offsets = _surfaces(params), _nominal_offsets(params)
    com = x_star[0:2] + x_pwa[_COM]
    heights = com[1] + offsets[2:, 1] if hand_heights is None else np.asarray(hand_heights)
    limbs = x_star[4:].reshape(4, 2, 2).copy()
    for k, foot in enumerate(FEET):
        limbs[k, 1] += x_pwa[_FOOT[foot]]
    for k, hand, height in ((2, "lhand", heights[0]), (3, "rhand", heights[1])):
        p2 = np.array([com[0] + offsets[k, 0] + x_pwa[_HAND_X[hand]], height])
        p1 = p2.copy()
        if surfaces[k].penetration(p2) >= 0.0:
            p1 = surfaces[k].project(p2)
            p1[1] = p2[1] - x_pwa[_SHEAR[hand]]
        limbs[k] = (p1, p2)
    return np.concatenate([com, x_pwa[_VEL], limbs.ravel()])


def state_map(params=BoxValkyrieParameters()):
    """``(T, t)`` with ``to_pwa_state(x) = T x + t``, shapes (12, 20) and (12,)."""
    t = to_pwa_state(params, np.zeros(NUM_PLANT_STATES))
    T = np.column_stack([to_pwa_state(params, e) - t for e in np.eye(NUM_PLANT_STATES)])
    return T, t


def _unit(index):
    return np.eye(NUM_STATES)[index]


def _penetration_row(params, hand):
    """``(a, b)`` with the hand's penetration into its wall ``= a @ x + b``."""
    return _SIDE[hand] * (_unit(_COM[0]) + _unit(_HAND_X[hand])), -params.hand_gap


def mode_dynamics(params, left_contact, right_contact):
    """``(A, B, c)`` of one mode, from the time stepping of :func:`plant_step`.

    The net force on the CoM is affine in x, ``F = G x + g``: each foot gives
    ``(0, m g / 2) - k d`` (the preload is written ``m g / 2`` so that it cancels gravity
    exactly); a hand in contact gives the normal force ``-side * k * (a x + b)`` with
    ``a x + b`` its penetration (``b = -hand_gap`` makes ``c != 0``: extrapolated to the
    origin, the wall pulls with ``k * hand_gap``) and the friction ``-k dz``. Then
    ``v+ = v + dt F / m``, ``com+ = com + dt v+``, ``d+ = d + dt u_foot``,
    ``hand_x+ = hand_x + dt (u_hand_x - v_x+)`` (measured from the moving CoM), and
    ``dz+ = dz + dt u_hand_z`` in contact, 0 out of contact (the hand recombines).
    """
    dt, m, k = params.time_step, params.mass, params.stiffness
    G = np.zeros((2, NUM_STATES))
    g = np.array([0.0, -m * params.gravity])
    for foot in FEET:
        G -= k * _unit(_FOOT[foot])
        g[1] += params.foot_preload
    for hand, contact in zip(HANDS, (left_contact, right_contact)):
        if contact:
            a, b = _penetration_row(params, hand)
            G[0] -= _SIDE[hand] * k * a
            g[0] -= _SIDE[hand] * k * b
            G[1] -= k * _unit(_SHEAR[hand])
    A, B, c = np.zeros((NUM_STATES, NUM_STATES)), np.zeros((NUM_STATES, NUM_INPUTS)), np.zeros(NUM_STATES)
    A_v, c_v = _unit(_VEL) + dt / m * G, dt / m * g
    A[_VEL], c[_VEL] = A_v, c_v
    A[_COM], c[_COM] = _unit(_COM) + dt * A_v, dt * c_v
    inputs = np.eye(NUM_INPUTS)
    for foot in FEET:
        A[_FOOT[foot]] = _unit(_FOOT[foot])
        B[_FOOT[foot]] = dt * inputs[_INPUT[foot]]
    for hand, contact in zip(HANDS, (left_contact, right_contact)):
        row = _HAND_X[hand]
        A[row] = _unit(row) - dt * A_v[0]
        B[row] = dt * inputs[_INPUT[hand][0]]
        c[row] = -dt * c_v[0]
        if contact:
            A[_SHEAR[hand], _SHEAR[hand]] = 1.0
            B[_SHEAR[hand]] = dt * inputs[_INPUT[hand][1]]
    return A, B, c


def domain_inequalities(params):
    """``(H, h)`` of the domain: where the PWA model holds.

    Rows: each foot's friction cone ``|dx| <= mu_foot * (delta - dz)`` (which also keeps it
    on the floor) and its force bound; each foot's reach box relative to the CoM; each
    hand's x reach, penetration bound and ``|dz| <= mu * max_penetration``; the CoM speed
    range. The hands' friction cones hold only in contact, so they belong to the cells.
    """
    mu, delta = params.foot_friction, params.foot_penetration
    rows, rhs = [], []
    for foot in FEET:
        dx, dz = _unit(_FOOT[foot][0]), _unit(_FOOT[foot][1])
        rows += [dx + mu * dz, -dx + mu * dz, -dz]
        rhs += [mu * delta, mu * delta, params.max_penetration - delta]
        for axis, half_width in enumerate(params.foot_reach):
            offset = _unit(_FOOT[foot][axis]) - _unit(_COM[axis])
            rows += [offset, -offset]
            rhs += [half_width, half_width]
    for hand in HANDS:
        reach = _unit(_HAND_X[hand])
        a, b = _penetration_row(params, hand)
        shear = _unit(_SHEAR[hand])
        rows += [reach, -reach, a, shear, -shear]
        rhs += [params.hand_reach[0]] * 2 + [params.max_penetration - b]
        rhs += [params.friction * params.max_penetration] * 2
    for axis in _VEL:
        rows += [_unit(axis), -_unit(axis)]
        rhs += [params.max_speed] * 2
    return np.array(rows), np.array(rhs)


def cell_inequalities(params, left_contact, right_contact):
    """``(H, h)`` of one mode's cell (without the domain rows).

    A hand is in contact where its p2 is at or past its wall with ``|dz| <= mu *
    penetration``, and out of contact where p2 is at or short of the wall. The cells cover
    the domain except where a hand in contact is outside its cone: the plant slides there.
    """
    rows, rhs = [], []
    mu = params.friction
    for hand, contact in zip(HANDS, (left_contact, right_contact)):
        a, b = _penetration_row(params, hand)
        if contact:
            shear = _unit(_SHEAR[hand])
            rows += [-a, shear - mu * a, -shear - mu * a]
            rhs += [b, mu * b, mu * b]
        else:
            rows.append(a)
            rhs.append(-b)
    return np.array(rows), np.array(rhs)


def make_system(params=BoxValkyrieParameters()):
    """The 4-mode PWA model (1) of the box Valkyrie, generated from ``params``.

    Modes :data:`MODE_NAMES`; mode 0 contains the origin and has ``c_0 = 0``; the
    hand-contact modes have affine terms from the walls (both cancel in mode 3 at the
    symmetric nominal pose, whose cell still excludes the origin).
    """
    H_dom, h_dom = domain_inequalities(params)
    A, B, c, cells = [], [], [], []
    for contacts in _MODE_CONTACTS:
        A_i, B_i, c_i = mode_dynamics(params, *contacts)
        H, h = cell_inequalities(params, *contacts)
        A.append(A_i)
        B.append(B_i)
        c.append(c_i)
        cells.append(HPolyhedron(np.vstack([H, H_dom]), np.concatenate([h, h_dom])))
    return PiecewiseAffineSystem(A, B, c, cells=cells, domain=HPolyhedron(H_dom, h_dom))


def penetration_slabs(pwa):
    """One slab per hand-contact cell: the penetration facet of :func:`cell_inequalities`
    (for mode 3, the left hand's), bounded by the domain.

    One slab containing the cell is a valid S-procedure bound of (20) by itself, and each
    further slab adds an LMI per pair that must hold too (:mod:`pwaqr_drake.cells`). The
    penetration slab involves only x-axis states, so the synthesis splits into an x and a
    z problem (:func:`pwaqr_drake.synthesis.decoupled_groups`); the friction-facet slabs
    would couple them.
    """
    z_states = [_COM[1], _VEL[1], _FOOT["lfoot"][1], _FOOT["rfoot"][1],
                _SHEAR["lhand"], _SHEAR["rhand"]]
    slabs = {}
    for mode, found in automatic_slabs(pwa).items():
        slabs[mode] = tuple(s for s in found if not np.any(s.F[z_states]))[:1]
    return slabs


def plant_step(params, x, u):
    """One step of the physical box Valkyrie with its contact rules.

    Parameters
    ----------
    params : BoxValkyrieParameters
    x : array_like, shape (20,)
        Absolute state (:func:`plant_state_names`).
    u : array_like, shape (8,)
        Commanded velocity of each limb's p2.

    Returns
    -------
    x_next : ndarray, shape (20,)
    events : ndarray, shape (len(EVENT_NAMES),)
        1.0 for each event that happened in the step.

    Notes
    -----
    A limb is in contact when its p2 is at or past its surface; the force of the step is
    ``k (p1 - p2)`` of the limbs in contact at its start. After the limbs move: a limb that
    reaches its surface splits, p1 being the projection of p2 (the projection, not the
    crossing point, keeps the first contact step affine); a limb whose p2 leaves the surface
    recombines (p1 = p2; for a foot a ``foot_lift``); a limb in contact whose p2 leaves the
    reflected cone slides: p1 is dragged along the surface until p2 is on the cone.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.shape != (NUM_PLANT_STATES,) or u.shape != (NUM_INPUTS,):
        raise ShapeError(f"plant_step needs x of shape ({NUM_PLANT_STATES},) and u of shape "
                         f"({NUM_INPUTS},); got {x.shape} and {u.shape}")
    k, m, dt = params.stiffness, params.mass, params.time_step
    surfaces = _surfaces(params)
    com, vel = x[0:2], x[2:4]
    limbs = x[4:].reshape(4, 2, 2).copy()
    in_contact = [s.penetration(p2) >= 0.0 for s, (_, p2) in zip(surfaces, limbs)]
    force = np.array([0.0, -m * params.gravity])
    for (p1, p2), contact in zip(limbs, in_contact):
        if contact:
            force += k * (p1 - p2)
    vel_next = vel + dt * force / m
    com_next = com + dt * vel_next

    events = dict.fromkeys(EVENT_NAMES, False)
    offsets = _nominal_offsets(params)
    reaches = (params.foot_reach,) * 2 + (params.hand_reach,) * 2
    frictions = (params.foot_friction,) * 2 + (params.friction,) * 2
    for index, surface in enumerate(surfaces):
        p1 = limbs[index, 0]
        p2 = limbs[index, 1] + dt * u[_INPUT[LIMBS[index]]]
        penetration = surface.penetration(p2)
        is_hand = index >= 2
        if penetration < 0.0:
            p1 = p2
            if in_contact[index]:
                events["hand_contact_broken" if is_hand else "foot_lift"] = True
        elif not in_contact[index]:
            p1 = surface.project(p2)
            events["hand_contact_made"] = True
        else:
            shear = p2[surface.tangent] - p1[surface.tangent]
            limit = frictions[index] * penetration
            if abs(shear) > limit:
                p1 = p1.copy()
                p1[surface.tangent] = p2[surface.tangent] - np.sign(shear) * limit
                events["sliding"] = True
        if penetration > params.max_penetration:
            events["overload"] = True
        if np.any(np.abs(p2 - com_next - offsets[index]) > np.asarray(reaches[index])):
            events["reach"] = True
        limbs[index] = (p1, p2)
    if np.any(np.abs(vel_next) > params.max_speed):
        events["speed"] = True
    return (np.concatenate([com_next, vel_next, limbs.ravel()]),
            np.array([float(events[name]) for name in EVENT_NAMES]))


class BoxValkyriePlant(LeafSystem):
    """The box Valkyrie with its contact rules as a discrete-time Drake System.

    Ports
    -----
    input ``u`` (8)
        Commanded velocity of each limb's p2 (:func:`input_names`).
    output ``x`` (20)
        The absolute state (:func:`plant_state_names`); no direct feedthrough.
    output ``events`` (len(EVENT_NAMES))
        Per event, the number of steps in which it happened since the initial state.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The update period is ``params.time_step``, the one :func:`make_system` assumes.
    """

    def __init__(self, params=BoxValkyrieParameters()):
        LeafSystem.__init__(self)
        self._params = params
        x_star, _ = equilibrium(params)
        self._u_port = self.DeclareVectorInputPort(name="u", size=NUM_INPUTS)
        self._x_index = self.DeclareDiscreteState(x_star)
        self._events_index = self.DeclareDiscreteState(len(EVENT_NAMES))
        self._x_port = self.DeclareStateOutputPort(name="x", state_index=self._x_index)
        self._events_port = self.DeclareStateOutputPort(name="events",
                                                        state_index=self._events_index)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=params.time_step, offset_sec=0.0,
                                                update=self._update)

    @property
    def params(self):
        """The :class:`BoxValkyrieParameters`."""
        return self._params

    def get_input_port_u(self):
        """The input port ``u``."""
        return self._u_port

    def get_output_port_x(self):
        """The state output port ``x``."""
        return self._x_port

    def get_output_port_events(self):
        """The event-count output port ``events``."""
        return self._events_port

    def SetState(self, context, x):
        """Set the absolute state of ``context`` (this System's own) and zero the counts."""
        x = np.asarray(x, dtype=float)
        if x.shape != (NUM_PLANT_STATES,):
            raise ShapeError(f"x must have shape ({NUM_PLANT_STATES},); got {x.shape}")
        context.SetDiscreteState(self._x_index, x)
        context.SetDiscreteState(self._events_index, np.zeros(len(EVENT_NAMES)))

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._x_index).get_value()
        counts = context.get_discrete_state(self._events_index).get_value()
        x_next, events = plant_step(self._params, x, self._u_port.Eval(context))
        discrete_state.set_value(self._x_index, x_next)
        discrete_state.set_value(self._events_index, counts + events)


# --- Controllers on the plant, push recovery, reproduction -------------------------------

#: A push is recovered when, within this many steps, the CoM is back within
#: SETTLE_POSITION of the origin with speed below SETTLE_SPEED and stays there, and no
#: event of UNCOVERED_EVENTS happened.
RECOVERY_STEPS = 200
SETTLE_POSITION = 0.01
SETTLE_SPEED = 0.01


def synthesize(params=BoxValkyrieParameters(), method="SDP2*", solver=None, refine=True):
    """SDP2* (23) on (19)/(20) for :func:`make_system` with all 16 pairs, the
    :func:`penetration_slabs` and :func:`cost_matrices`; returns the PLSynthesisResult."""
    pwa = make_system(params)
    Q, R = cost_matrices(params)
    return synthesize_pl(pwa, Q, R, method=method, slabs=penetration_slabs(pwa),
                         solver=solver, refine=refine)


def no_contact_lqr(params=BoxValkyrieParameters()):
    """The baseline: the DARE gain of mode 0 (no hand contact) applied in every cell."""
    pwa = make_system(params)
    Q, R = cost_matrices(params)
    A, B = pwa.A[0], pwa.B[0]
    P = DiscreteAlgebraicRiccatiEquation(A=A, B=B, Q=Q, R=R)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return PiecewiseAffineControlLaw(pwa, [K] * pwa.num_modes)


def build_push_recovery(law, params=BoxValkyrieParameters(), meshcat=None):
    """The :class:`BoxValkyriePlant` in closed loop with a PWA control law.

    The law acts on the PWA state, an affine function of the plant state
    (:func:`state_map`), computed by an ``AffineSystem`` between the plant and the
    :class:`~pwaqr_drake.drake_systems.PiecewiseLinearController`.

    Returns
    -------
    (ClosedLoop, plant, plant_logger, visualizer)
        ``visualizer`` is a :class:`BoxValkyrieVisualizer` on ``meshcat``, or None.
    """
    T, t = state_map(params)
    builder = DiagramBuilder()
    plant = builder.AddSystem(BoxValkyriePlant(params))
    to_pwa = builder.AddSystem(AffineSystem(D=T, y0=t))
    builder.Connect(plant.get_output_port_x(), to_pwa.get_input_port())
    plant_logger = LogVectorOutput(plant.get_output_port_x(), builder,
                                   publish_period=params.time_step)
    visualizer = None
    if meshcat is not None:
        from pwaqr_drake.systems.box_valkyrie_meshcat import BoxValkyrieVisualizer
        visualizer = builder.AddSystem(BoxValkyrieVisualizer(meshcat, params))
        builder.Connect(plant.get_output_port_x(), visualizer.get_input_port_x())
    loop = build_closed_loop(plant, PiecewiseLinearController(law), params.time_step,
                             builder=builder, input_port=plant.get_input_port_u(),
                             state_port=to_pwa.get_output_port())
    return loop, plant, plant_logger, visualizer


def simulate_push(law, push, params=BoxValkyrieParameters(), steps=RECOVERY_STEPS,
                  meshcat=None):
    """Push the body to the right (initial CoM x-velocity ``push``) and simulate.

    Returns
    -------
    dict
        ``recovered``, ``settle_steps`` (first step after which the CoM stays within
        :data:`SETTLE_POSITION` and :data:`SETTLE_SPEED`; None if never), ``events``
        (counts), ``first_uncovered`` ((step, names) or None), ``right_hand_contact_steps``,
        ``max_com_x``, ``cost`` (the cost (12) in PWA coordinates), ``left_domain`` (the
        step at which the state left the PWA domain, where a PWA control law is undefined
        and the run stops; None if never) and ``plant_states``.
    """
    loop, plant, plant_logger, _ = build_push_recovery(law, params, meshcat)
    x0, _ = equilibrium(params)
    x0 = x0.copy()
    x0[2] = push
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    plant.SetState(plant.GetMyMutableContextFromRoot(context), x0)
    left_domain = None
    try:
        simulator.AdvanceTo(steps * params.time_step)
    except OutsideDomainError:
        # The law has no mode for the state (e.g. a bounce off the wall faster than
        # max_speed): the push is not recovered; keep the states up to there.
        left_domain = len(plant_logger.FindLog(context).data().T)
    states = plant_logger.FindLog(context).data().T
    plant_context = plant.GetMyContextFromRoot(context)
    if left_domain is not None:
        states = np.vstack([states, plant.get_output_port_x().Eval(plant_context)])
    events = plant.get_output_port_events().Eval(plant_context)
    return _summarize(params, states, events, push, left_domain)


def _summarize(params, states, events, push, left_domain=None):
    Q, R = cost_matrices(params)
    T, t = state_map(params)
    pwa_states = states @ T.T + t
    steps = np.array([plant_step(params, a, _implied_input(params, a, b))[1]
                      for a, b in zip(states[:-1], states[1:])])
    uncovered = [EVENT_NAMES.index(name) for name in UNCOVERED_EVENTS]
    flagged = np.flatnonzero(steps[:, uncovered].any(axis=1))
    first = None
    if flagged.size:
        step = int(flagged[0])
        first = (step, [name for name in UNCOVERED_EVENTS if steps[step, EVENT_NAMES.index(name)]])
    away = ((np.abs(pwa_states[:, 0:2]).max(axis=1) > SETTLE_POSITION)
            | (np.linalg.norm(pwa_states[:, 2:4], axis=1) > SETTLE_SPEED))
    settle = None if away[-1] else (int(np.flatnonzero(away)[-1]) + 1 if away.any() else 0)
    inputs = np.diff(states[:, 4:].reshape(len(states), 4, 2, 2)[:, :, 1], axis=0)
    inputs = inputs.reshape(len(states) - 1, NUM_INPUTS) / params.time_step
    cost = float(np.einsum("ka,ab,kb->", pwa_states[:-1], Q, pwa_states[:-1])
                 + np.einsum("ka,ab,kb->", inputs, R, inputs))
    return {
        "push": float(push),
        "recovered": bool(first is None and settle is not None and left_domain is None),
        "settle_steps": settle,
        "events": dict(zip(EVENT_NAMES, (float(v) for v in events))),
        "first_uncovered": first,
        "right_hand_contact_steps": int(np.sum(states[:, 18] >= params.wall_x)),
        "max_com_x": float(states[:, 0].max()),
        "cost": cost,
        "left_domain": left_domain,
        "plant_states": states,
    }


def _implied_input(params, x, x_next):
    """The limb velocities that moved every p2 from ``x`` to ``x_next``."""
    before = x[4:].reshape(4, 2, 2)[:, 1]
    after = x_next[4:].reshape(4, 2, 2)[:, 1]
    return ((after - before) / params.time_step).ravel()


def push_sweep(law, pushes, params=BoxValkyrieParameters(), steps=RECOVERY_STEPS):
    """:func:`simulate_push` for every push, without the state logs."""
    runs = []
    for push in pushes:
        run = simulate_push(law, push, params, steps)
        run.pop("plant_states")
        runs.append(run)
    return runs


def largest_recovered(runs):
    """The largest push of a sweep below which every push was recovered (0 if none)."""
    best = 0.0
    for run in sorted(runs, key=lambda r: r["push"]):
        if not run["recovered"]:
            break
        best = run["push"]
    return best


#: Steps drawn by :func:`reproduce` in the fig. 6-like stills.
POSE_STAMPS = (0, 1, 2, 5, 15, 30)


def shown_push(ours, baseline):
    """The push of fig. 6: the smallest one of the sweep that ``ours`` recovers and the
    ``baseline`` does not (the largest recovered by ``ours`` if there is none; 0 if none)."""
    for a, b in sorted(zip(ours, baseline), key=lambda pair: pair[0]["push"]):
        if a["recovered"] and not b["recovered"]:
            return a["push"]
    return largest_recovered(ours)


def reproduce(out_dir, quick=True, params=BoxValkyrieParameters()):
    """Section V-C: synthesis times, push recovery of SDP2* vs. the no-contact LQR, and the
    Meshcat recording and fig. 6-like stills.

    Writes ``out_dir/box_valkyrie_meshcat.html``, ``out_dir/box_valkyrie_poses.png`` and
    ``out_dir/box_valkyrie.json``.

    Returns
    -------
    dict
        JSON-ready numbers (also written to ``box_valkyrie.json``).

    Raises
    ------
    MethodError
        SDP2* did not return a certified controller.
    """
    from pwaqr_drake.systems.box_valkyrie_meshcat import record_push, save_pose_sequence
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = synthesize(params)
    if not result.success:
        raise MethodError(f"SDP2* on the box Valkyrie failed: {result.message}")
    lqr = no_contact_lqr(params)
    pushes = np.round(np.arange(0.2, 1.61, 0.2) if quick else np.arange(0.1, 2.01, 0.05), 3)
    sdp_runs, lqr_runs = push_sweep(result.controller, pushes, params), push_sweep(lqr, pushes, params)
    show = shown_push(sdp_runs, lqr_runs) or float(pushes[0])
    run = simulate_push(result.controller, show, params)
    # The hand is on the wall at steps 1-2 (fig. 6 samples every 5 steps and would miss it).
    save_pose_sequence(params, run["plant_states"], out_dir / "box_valkyrie_poses.png",
                       stamps=POSE_STAMPS)
    record_push(result.controller, show, out_dir / "box_valkyrie_meshcat.html", params)
    numbers = {
        "quick": bool(quick),
        "layout": {"plant_states": NUM_PLANT_STATES, "pwa_states": NUM_STATES,
                   "inputs": NUM_INPUTS, "modes": len(MODE_NAMES)},
        "sdp2_star": {"success": result.success, "message": result.message,
                      "build_time": result.report.build_time,
                      "solve_time": result.report.solve_time, "solver": result.report.solver},
        "pushes": pushes.tolist(),
        "sdp2_star_runs": sdp_runs,
        "lqr_runs": lqr_runs,
        "largest_recovered": {"sdp2_star": largest_recovered(sdp_runs),
                              "lqr": largest_recovered(lqr_runs)},
        "shown_push": show,
        "shown_settle_steps": run["settle_steps"],
    }
    (out_dir / "box_valkyrie.json").write_text(json.dumps(numbers, indent=1, default=str))
    return numbers
