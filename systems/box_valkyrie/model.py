"""The 4-mode PWA model (1) of the box Valkyrie, generated from its parameters.

The modes follow the plant's time stepping (forces at the start of the step, symplectic
Euler for the CoM, explicit Euler for the limb points) inside the assumptions the plant
flags; the derivation is in ``docs/box_valkyrie.md``.
"""

from dataclasses import replace

import numpy as np
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake.model.cells import Slab, automatic_slabs
from pwaqr_drake.model.pwa import PiecewiseAffineSystem
from pwaqr_drake.model.uncertainty import DisturbanceSet, UncertainPWA

from .layout import (COM, FEET, FOOT, HAND_X, HANDS, INPUT, MODE_CONTACTS, NUM_INPUTS,
                     NUM_STATES, SHEAR, SIDE, VEL, BoxValkyrieParameters, push_direction,
                     push_state)
from .uncertainty import UncertaintyIntervals

#: Weight of each foot's horizontal displacement dx in Q (per m^2). The foot friction force
#: is ``k dx``, so this is 1e5 / k^2 = 2.5e-4 per N^2 of foot shear at k = 2e4: the floor
#: friction is the scarce budget (its cone is a hard limit of the plant), the wall force
#: (priced only through the hand offset, weight 1) is cheap, so decelerating with the hand
#: is preferred. With weight 1 the feet take the whole push at once and slide at 0.4 m/s.
FOOT_SHEAR_WEIGHT = 1.0e5


def cost_matrices(params: BoxValkyrieParameters = BoxValkyrieParameters()
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, R)`` of the cost (12) of the push-recovery experiment (the paper gives none).

    ``Q`` weights the CoM position (100 per m^2) and velocity (10), the feet's horizontal
    displacements (:data:`FOOT_SHEAR_WEIGHT`, their friction force is ``k dx``), their
    vertical displacements (1), the hand offsets (1) and the wall displacements (1); ``R``
    weights every limb speed by 0.1 (s/m)^2, so the limbs may move fast to shape the forces.

    Parameters
    ----------
    params : BoxValkyrieParameters, default BoxValkyrieParameters()
    """
    q = np.ones(NUM_STATES)
    q[COM] = 100.0
    q[VEL] = 10.0
    for foot in FEET:
        q[FOOT[foot][0]] = FOOT_SHEAR_WEIGHT
    return np.diag(q), 0.1 * np.eye(NUM_INPUTS)


def _unit(index):
    return np.eye(NUM_STATES)[index]


def _penetration_row(params, hand):
    """``(a, b)`` with the hand's penetration into its wall ``= a @ x + b``."""
    return SIDE[hand] * (_unit(COM[0]) + _unit(HAND_X[hand])), -params.hand_gap


def mode_dynamics(params: BoxValkyrieParameters, left_contact: bool, right_contact: bool,
                  body: BoxValkyrieParameters | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, c)`` of one mode of (1), from the time stepping of the plant.

    With ``body``, the dynamics of that body (its mass and stiffness) in the coordinates of
    ``params`` (the states relative to the equilibrium of ``params``): each foot then gives
    ``(0, k_body delta) - k_body d`` with ``delta = m g / 2k`` of ``params``, so that
    ``c != 0`` in mode 0 when ``k_body / m_body != k / m`` (the body's equilibrium is
    elsewhere). Only the ratio ``k_body / m_body`` enters, affinely.

    The net force on the CoM is affine in x, ``F = G x + g``: each foot gives
    ``(0, m g / 2) - k d`` (the preload is written ``m g / 2`` so that it cancels gravity
    exactly); a hand in contact gives the normal force ``-side * k * (a x + b)`` with
    ``a x + b`` its penetration (``b = -hand_gap`` makes ``c != 0``: extrapolated to the
    origin, the wall pulls with ``k * hand_gap``) and the friction ``-k dz``. Then
    ``v+ = v + dt F / m``, ``com+ = com + dt v+``, ``d+ = d + dt u_foot``,
    ``hand_x+ = hand_x + dt (u_hand_x - v_x+)`` (measured from the moving CoM), and
    ``dz+ = dz + dt u_hand_z`` in contact, 0 out of contact (the hand recombines).

    Parameters
    ----------
    params : BoxValkyrieParameters
    left_contact, right_contact : bool
    body : BoxValkyrieParameters, optional
        The body (mass and stiffness) of the plant when it differs from ``params``'s.
    """
    dt, m, k = params.time_step, params.mass, params.stiffness
    # The preload is written m g / 2 for the model's own body, so that it cancels gravity
    # exactly (k (m g / 2k) need not round to m g / 2).
    preload = params.foot_preload
    if body is not None:
        m, k = body.mass, body.stiffness
        preload = k * params.foot_penetration
    contacts = dict(zip(HANDS, (left_contact, right_contact)))
    G = np.zeros((2, NUM_STATES))
    g = np.array([0.0, -m * params.gravity])
    for foot in FEET:
        G -= k * _unit(FOOT[foot])
        g[1] += preload
    for hand in HANDS:
        if contacts[hand]:
            a, b = _penetration_row(params, hand)
            G[0] -= SIDE[hand] * k * a
            g[0] -= SIDE[hand] * k * b
            G[1] -= k * _unit(SHEAR[hand])
    A = np.zeros((NUM_STATES, NUM_STATES))
    B = np.zeros((NUM_STATES, NUM_INPUTS))
    c = np.zeros(NUM_STATES)
    A_v, c_v = _unit(VEL) + dt / m * G, dt / m * g
    A[VEL], c[VEL] = A_v, c_v
    A[COM], c[COM] = _unit(COM) + dt * A_v, dt * c_v
    inputs = np.eye(NUM_INPUTS)
    for foot in FEET:
        A[FOOT[foot]] = _unit(FOOT[foot])
        B[FOOT[foot]] = dt * inputs[INPUT[foot]]
    for hand in HANDS:
        row = HAND_X[hand]
        A[row] = _unit(row) - dt * A_v[0]
        B[row] = dt * inputs[INPUT[hand][0]]
        c[row] = -dt * c_v[0]
        if contacts[hand]:
            A[SHEAR[hand], SHEAR[hand]] = 1.0
            B[SHEAR[hand]] = dt * inputs[INPUT[hand][1]]
    return A, B, c


def domain_inequalities(params: BoxValkyrieParameters) -> tuple[np.ndarray, np.ndarray]:
    """``(H, h)`` of the domain: where the PWA model holds.

    Rows: each foot's friction cone ``|dx| <= mu_foot * (delta - dz)`` (which also keeps it
    on the floor) and its force bound; each foot's reach box relative to the CoM; each
    hand's x reach, penetration bound and ``|dz| <= mu * max_penetration``; the CoM speed
    range. The hands' friction cones hold only in contact, so they belong to the cells.

    Parameters
    ----------
    params : BoxValkyrieParameters
    """
    mu, delta = params.foot_friction, params.foot_penetration
    rows, rhs = [], []
    for foot in FEET:
        dx, dz = _unit(FOOT[foot][0]), _unit(FOOT[foot][1])
        rows += [dx + mu * dz, -dx + mu * dz, -dz]
        rhs += [mu * delta, mu * delta, params.max_penetration - delta]
        for axis, half_width in enumerate(params.foot_reach):
            offset = _unit(FOOT[foot][axis]) - _unit(COM[axis])
            rows += [offset, -offset]
            rhs += [half_width, half_width]
    for hand in HANDS:
        reach = _unit(HAND_X[hand])
        a, b = _penetration_row(params, hand)
        shear = _unit(SHEAR[hand])
        rows += [reach, -reach, a, shear, -shear]
        rhs += [params.hand_reach[0]] * 2 + [params.max_penetration - b]
        rhs += [params.friction * params.max_penetration] * 2
    for axis in VEL:
        rows += [_unit(axis), -_unit(axis)]
        rhs += [params.max_speed] * 2
    return np.array(rows), np.array(rhs)


def cell_inequalities(params: BoxValkyrieParameters, left_contact: bool, right_contact: bool
                      ) -> tuple[np.ndarray, np.ndarray]:
    """``(H, h)`` of one mode's cell (without the domain rows).

    A hand is in contact where its p2 is at or past its wall with ``|dz| <= mu *
    penetration``, and out of contact where p2 is at or short of the wall. The cells cover
    the domain except where a hand in contact is outside its cone: the plant slides there.

    Parameters
    ----------
    params : BoxValkyrieParameters
    left_contact, right_contact : bool
    """
    rows, rhs = [], []
    mu = params.friction
    for hand, contact in zip(HANDS, (left_contact, right_contact)):
        a, b = _penetration_row(params, hand)
        if contact:
            shear = _unit(SHEAR[hand])
            rows += [-a, shear - mu * a, -shear - mu * a]
            rhs += [b, mu * b, mu * b]
        else:
            rows.append(a)
            rhs.append(-b)
    return np.array(rows), np.array(rhs)


def cone_gaps(params: BoxValkyrieParameters) -> list[tuple[np.ndarray, np.ndarray]]:
    """The parts of the domain in no cell: a hand at or past its wall outside its friction
    cone, ``penetration >= 0`` and ``dz >= mu penetration`` (or ``-dz >= ...``), four
    polyhedra ``(H, h)`` (``{H x <= h}``, domain rows not repeated). The plant slides there;
    :func:`pwaqr_drake.analysis.region.certified_region` takes them as ``gaps``.

    Parameters
    ----------
    params : BoxValkyrieParameters
    """
    gaps = []
    for hand in HANDS:
        a, b = _penetration_row(params, hand)
        for sign in (1.0, -1.0):
            shear = sign * _unit(SHEAR[hand])
            gaps.append((np.array([-a, params.friction * a - shear]),
                         np.array([b, -params.friction * b])))
    return gaps


def input_bounds(params: BoxValkyrieParameters) -> tuple[np.ndarray, np.ndarray] | None:
    """The limb speed limit as input bounds ``(lower, upper)``, each of shape (8,), or None.

    Every input is one component of a limb's commanded velocity (:func:`~.layout.input_names`),
    so the bound is ``|u_i| <= params.max_limb_speed`` for all eight; None when the parameters
    set no limit. It is the form the controllers take (``input_bounds=`` of
    :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`, :class:`~pwaqr_drake.mpc.hybrid.HybridMPC`
    and the constrained syntheses), and the plant flags a command beyond it
    (:func:`~.plant.plant_step`, event ``"limb_speed"``).

    Parameters
    ----------
    params : BoxValkyrieParameters
    """
    if params.max_limb_speed is None:
        return None
    upper = np.full(NUM_INPUTS, params.max_limb_speed)
    return -upper, upper


def make_system(params: BoxValkyrieParameters = BoxValkyrieParameters()
                ) -> PiecewiseAffineSystem:
    """The 4-mode PWA model (1) of the box Valkyrie, generated from ``params``.

    Modes :data:`~.layout.MODE_NAMES`; mode 0 contains the origin and has ``c_0 = 0``; the
    hand-contact modes have affine terms from the walls (both cancel in mode 3 at the
    symmetric nominal pose, whose cell still excludes the origin).

    Parameters
    ----------
    params : BoxValkyrieParameters, default BoxValkyrieParameters()
    """
    H_dom, h_dom = domain_inequalities(params)
    A, B, c, cells = [], [], [], []
    for contacts in MODE_CONTACTS:
        A_i, B_i, c_i = mode_dynamics(params, *contacts)
        H, h = cell_inequalities(params, *contacts)
        A.append(A_i)
        B.append(B_i)
        c.append(c_i)
        cells.append(HPolyhedron(np.vstack([H, H_dom]), np.concatenate([h, h_dom])))
    return PiecewiseAffineSystem(A, B, c, cells=cells, domain=HPolyhedron(H_dom, h_dom))


def penetration_slabs(pwa: PiecewiseAffineSystem) -> dict[int, tuple[Slab, ...]]:
    """One slab per hand-contact cell for the S-procedure of (19)/(20): the penetration
    facet of :func:`cell_inequalities` (for mode 3, the left hand's), bounded by the domain.

    One slab containing the cell is a valid bound by itself, and each further slab adds an
    LMI per pair that must hold too (:mod:`pwaqr_drake.model.cells`). The penetration slab involves
    only x-axis states, so the synthesis splits into an x and a z problem
    (:func:`pwaqr_drake.synthesis.pl.decoupled_groups`); the friction-facet slabs would couple
    them.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    """
    z_states = [COM[1], VEL[1], FOOT["lfoot"][1], FOOT["rfoot"][1], SHEAR["lhand"],
                SHEAR["rhand"]]
    slabs = {}
    for mode, found in automatic_slabs(pwa).items():
        slabs[mode] = tuple(s for s in found if not np.any(s.F[z_states]))[:1]
    return slabs


def speed_limit(params: BoxValkyrieParameters, angle: float) -> float:
    """The largest push speed along ``angle`` whose push state lies in the model's domain
    (the speed range ``max_speed`` per axis: ``2 / cos 30 = 2.309`` m/s at 30 degrees on a
    2 m/s range); no push beyond it is certified or measured.

    Parameters
    ----------
    params : BoxValkyrieParameters
    angle : float
    """
    domain = make_system(params).domain
    rate = domain.A() @ push_state(angle, 1.0)
    return float(np.min(domain.b()[rate > 0] / rate[rate > 0]))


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

    Parameters
    ----------
    params : BoxValkyrieParameters
    angle : float, default 0.0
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
    touch a wall; a controller for it is linear (``c_0 = 0``).

    Parameters
    ----------
    params : BoxValkyrieParameters
    """
    pwa = make_system(params)
    cell = pwa.cells[0]
    return PiecewiseAffineSystem([pwa.A[0]], [pwa.B[0]], [pwa.c[0]], cells=[cell], domain=cell)


def push_costs(params: BoxValkyrieParameters) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The costs the push envelopes try for each controller: :func:`cost_matrices`
    (foot shear weight :data:`FOOT_SHEAR_WEIGHT`) and the same with foot shear weight 1.

    Parameters
    ----------
    params : BoxValkyrieParameters
    """
    Q, R = cost_matrices(params)
    cheap = Q.copy()
    for foot in FEET:
        cheap[FOOT[foot][0], FOOT[foot][0]] = 1.0
    return {f"foot shear {FOOT_SHEAR_WEIGHT:.0e}": (Q, R), "foot shear 1": (cheap, R)}
def planning_parameters(params: BoxValkyrieParameters,
                        intervals: UncertaintyIntervals) -> BoxValkyrieParameters:
    """The parameters whose model's cones and force bounds hold for every body of
    ``intervals``: the least foot and hand friction, and the largest normal force scaled by
    ``k / k_max`` (a penetration of ``F / k_max`` carries at most ``F`` for every stiffness).

    A friction cone ``|shear| <= mu_min * penetration`` holds for every ``mu >= mu_min``,
    since the penetration is non-negative where it applies; the penetration and the shear
    are geometric (``p1``, ``p2``), so the rows do not depend on the stiffness or the mass.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters.
    intervals : UncertaintyIntervals
    """
    return replace(params, foot_friction=intervals.foot_friction[0],
                   friction=intervals.friction[0],
                   max_normal_force=params.max_normal_force * params.stiffness
                   / intervals.stiffness[1])


def robust_cone_rows(params: BoxValkyrieParameters, intervals: UncertaintyIntervals
                     ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per limb, the rows ``(H, h)`` (``H x <= h`` in the PWA state) of its friction cone at
    the least friction of ``intervals`` (:func:`planning_parameters`): a state that
    satisfies them is inside the limb's cone for every friction of the interval. The feet's
    rows are those of the domain, the hands' those of the contact cells (they apply where the
    hand is on its wall).

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters.
    intervals : UncertaintyIntervals
    """
    planned = planning_parameters(params, intervals)
    mu_foot, mu_hand, delta = planned.foot_friction, planned.friction, planned.foot_penetration
    rows = {}
    for foot in FEET:
        dx, dz = _unit(FOOT[foot][0]), _unit(FOOT[foot][1])
        rows[foot] = (np.array([dx + mu_foot * dz, -dx + mu_foot * dz]),
                      np.array([mu_foot * delta, mu_foot * delta]))
    for hand in HANDS:
        a, b = _penetration_row(planned, hand)
        shear = _unit(SHEAR[hand])
        rows[hand] = (np.array([shear - mu_hand * a, -shear - mu_hand * a]),
                      np.array([mu_hand * b, mu_hand * b]))
    return rows


def disturbance_set(intervals: UncertaintyIntervals) -> DisturbanceSet | None:
    """The box ``|w_i| <= intervals.disturbance`` on the CoM velocity (x, z), entering the PWA
    state through its velocity rows; None for no disturbance.

    Parameters
    ----------
    intervals : UncertaintyIntervals
    """
    if not intervals.disturbance > 0:
        return None
    E = np.zeros((NUM_STATES, 2))
    E[VEL, [0, 1]] = 1.0
    bound = intervals.disturbance * np.ones(2)
    return DisturbanceSet.box(-bound, bound, E)


def uncertain_system(params: BoxValkyrieParameters,
                     intervals: UncertaintyIntervals) -> UncertainPWA:
    """The box Valkyrie with the uncertainty of ``intervals``.

    The nominal system is :func:`make_system` of :func:`planning_parameters` (cones at the
    least friction, force bounds at the largest stiffness). The dynamics depend on the body
    through ``k / m`` only, affinely (:func:`mode_dynamics`), so the models of every mode are
    exactly the segment between the bodies of the least and the largest ratio: two vertex
    models per mode. The disturbance is :func:`disturbance_set`.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters.
    intervals : UncertaintyIntervals
    """
    planned = planning_parameters(params, intervals)
    (k_low, k_high), (m_low, m_high) = intervals.stiffness, intervals.mass
    bodies = (replace(params, stiffness=k_low, mass=m_high),
              replace(params, stiffness=k_high, mass=m_low))
    vertices = tuple(tuple(mode_dynamics(planned, *contacts, body=body) for body in bodies)
                     for contacts in MODE_CONTACTS)
    return UncertainPWA(make_system(planned), vertices, disturbance_set(intervals))
