"""The box Valkyrie model (systems/box_valkyrie/): layout, well-posedness, plant vs. PWA."""

import numpy as np
import pytest
from pydrake.math import DiscreteAlgebraicRiccatiEquation
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator

from pwaqr_drake import ModelError
from pwaqr_drake.synthesis.coordinates import decoupled_groups
from pwaqr_drake.systems import box_valkyrie as bv

PARAMS = bv.BoxValkyrieParameters()
UNCOVERED = [bv.EVENT_NAMES.index(name) for name in bv.UNCOVERED_EVENTS]


@pytest.fixture(scope="module")
def pwa():
    return bv.make_system(PARAMS)


def test_layout(pwa):
    assert (pwa.num_modes, pwa.num_states, pwa.num_inputs) == (4, 12, 8)
    assert len(bv.state_names()) == 12 and len(bv.input_names()) == 8
    assert len(bv.plant_state_names()) == 20
    assert pwa.origin_modes == (0,) and pwa.domain.IsBounded()
    assert not np.any(pwa.c[0]) and np.all(np.any(c) for c in pwa.c[1:3])
    # One hand on its wall: extrapolated to the origin the wall pulls with k * hand_gap.
    dv = PARAMS.time_step * PARAMS.stiffness * PARAMS.hand_gap / PARAMS.mass
    assert pwa.c[2][2] == pytest.approx(dv) and pwa.c[1][2] == pytest.approx(-dv)


def test_bad_parameters_are_refused():
    with pytest.raises(ModelError, match="between the walls"):
        bv.BoxValkyrieParameters(hand_x=0.6)
    with pytest.raises(ModelError, match="positive"):
        bv.BoxValkyrieParameters(stiffness=0.0)


@pytest.mark.parametrize("mode", range(4))
def test_every_mode_is_stabilizable(pwa, mode):
    # PBH at every eigenvalue on or outside the unit circle, then the DARE.
    A, B = pwa.A[mode], pwa.B[mode]
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1 - 1e-9:
            assert np.linalg.matrix_rank(np.hstack([A - lam * np.eye(12), B])) == 12
    K, _ = DiscreteTimeLinearQuadraticRegulator(A, B, np.eye(12), np.eye(8))
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1


def linearized_plant(x, u, eps=1e-7):
    base = bv.plant_step(PARAMS, x, u)[0]
    A = np.column_stack([(bv.plant_step(PARAMS, x + eps * e, u)[0] - base) / eps
                         for e in np.eye(20)])
    B = np.column_stack([(bv.plant_step(PARAMS, x, u + eps * e)[0] - base) / eps
                         for e in np.eye(8)])
    return A, B


def test_absolute_20_state_layout_is_not_stabilizable():
    # The paper's 20 absolute states at the equilibrium: each sticking foot's p1_x is a
    # unit row of A with a zero row of B (a conserved anchor), so the DARE must refuse.
    x_star, u_star = bv.equilibrium(PARAMS)
    A, B = linearized_plant(x_star, u_star)
    names = bv.plant_state_names()
    for anchor in ("lfoot_p1_x", "rfoot_p1_x"):
        i = names.index(anchor)
        assert np.allclose(A[i], np.eye(20)[i]) and np.allclose(B[i], 0)
    with pytest.raises((RuntimeError, SystemExit), match="IsStabilizable"):
        DiscreteAlgebraicRiccatiEquation(A=A, B=B, Q=np.eye(20), R=np.eye(8))


def test_hand_height_would_be_an_uncontrollable_contact_mode():
    # With the right hand sticking on its wall, its p1_z is conserved by the plant: the
    # reason why the hand heights are not PWA states (module docstring).
    x_star, u = bv.equilibrium(PARAMS)
    x = x_star.copy()
    view = bv.PlantState(x)
    view.rhand_p1_x = PARAMS.wall_x          # rhand p1 on the wall, p2 1 cm into it
    view.rhand_p2_x = PARAMS.wall_x + 0.01
    A, B = linearized_plant(x, u)
    i = bv.plant_state_names().index("rhand_p1_z")
    assert np.allclose(A[i], np.eye(20)[i]) and np.allclose(B[i], 0)


def test_synthesis_splits_into_an_x_and_a_z_problem(pwa):
    Q, R = pwa.per_mode_costs(*bv.cost_matrices(PARAMS))
    groups = decoupled_groups(pwa, Q, R, None, bv.penetration_slabs(pwa))
    names = np.array(bv.state_names())
    assert [sorted(names[x]) for x, _ in groups] == [
        sorted(["com_x", "com_vx", "lfoot_dx", "rfoot_dx", "lhand_x", "rhand_x"]),
        sorted(["com_z", "com_vz", "lfoot_dz", "rfoot_dz", "lhand_dz", "rhand_dz"])]


def sample_state(rng, mode):
    """A random PWA state near the equilibrium with the hand contacts of ``mode``."""
    x = np.zeros(12)
    view = bv.PwaState(x)
    view.com_x, view.com_z = rng.uniform(-0.05, 0.05, 2)
    view.com_vx, view.com_vz = rng.uniform(-0.3, 0.3, 2)
    scale = PARAMS.foot_penetration
    view.lfoot_dx, view.rfoot_dx = rng.uniform(-0.5, 0.5, 2) * scale * PARAMS.foot_friction
    view.lfoot_dz, view.rfoot_dz = rng.uniform(-0.5, 0.5, 2) * scale
    view.lhand_x, view.rhand_x = rng.uniform(-0.05, 0.05, 2)
    for side, hand, contact in ((-1, "lhand", mode in (1, 3)), (1, "rhand", mode in (2, 3))):
        if contact:
            penetration = rng.uniform(0.0, 0.02)
            setattr(view, f"{hand}_x", side * (PARAMS.hand_gap + penetration) - view.com_x)
            setattr(view, f"{hand}_dz", rng.uniform(-1.0, 1.0) * PARAMS.friction * penetration)
    return x


@pytest.mark.parametrize("mode", range(4))
def test_plant_matches_pwa_inside_its_assumptions(pwa, mode):
    # On a release step the PWA contact mode keeps the released hand's dz while the plant
    # recombines; the no-contact dynamics ignore that coordinate, so it is not compared.
    rng = np.random.default_rng(mode)
    compared = 0
    while compared < 100:
        x = sample_state(rng, mode)
        if pwa.mode_of(x) != mode:
            continue
        u = rng.uniform(-0.1, 0.1, 8)
        x_plant, events = bv.plant_step(PARAMS, bv.from_pwa_state(PARAMS, x), u)
        if np.any(events[UNCOVERED]):
            continue
        expected = pwa.A[mode] @ x + pwa.B[mode] @ u + pwa.c[mode]
        got = bv.to_pwa_state(PARAMS, x_plant)
        after = bv.PlantState(x_plant)
        keep = bv.PwaState(np.ones(12, bool))
        keep.lhand_dz = after.lhand_p2_x <= -PARAMS.wall_x       # still on its wall
        keep.rhand_dz = after.rhand_p2_x >= PARAMS.wall_x
        keep = np.asarray(keep)
        assert np.max(np.abs(expected - got)[keep]) < 1e-12
        compared += 1


def test_state_maps(pwa):
    rng = np.random.default_rng(3)
    T, t = bv.state_map(PARAMS)
    for mode in range(4):
        x = sample_state(rng, mode)
        plant = bv.from_pwa_state(PARAMS, x)
        assert np.allclose(bv.to_pwa_state(PARAMS, plant), x, atol=1e-14)
        assert np.allclose(T @ plant + t, x, atol=1e-14)


def events_of(x, u):
    return dict(zip(bv.EVENT_NAMES, bv.plant_step(PARAMS, x, u)[1]))


def test_plant_flags_foot_lift_sliding_and_reach():
    x_star, u = bv.equilibrium(PARAMS)
    lift = u.copy()
    bv.LimbVelocities(lift).lfoot_vz = 1.0
    assert events_of(x_star, lift)["foot_lift"] == 1
    slide = u.copy()
    bv.LimbVelocities(slide).rfoot_vx = 1.0     # right foot 5 cm sideways, beyond mu * 3.2 cm
    x_next = bv.plant_step(PARAMS, x_star, slide)[0]
    assert events_of(x_star, slide)["sliding"] == 1
    p1, p2 = bv.limb_points(x_next)[bv.LIMBS.index("rfoot")]
    assert p2[0] - p1[0] == pytest.approx(PARAMS.foot_friction * -p2[1])   # on the cone
    reach = u.copy()
    bv.LimbVelocities(reach).lhand_vz = 6.0     # left hand up 0.3 m, past its reach
    assert events_of(x_star, reach)["reach"] == 1


def test_plant_splits_and_recombines_a_hand():
    x_star, _ = bv.equilibrium(PARAMS)
    u = np.zeros(8)
    rhand = bv.LIMBS.index("rhand")
    bv.LimbVelocities(u).rhand_vx = (PARAMS.hand_gap + 0.01) / PARAMS.time_step
    x1 = bv.plant_step(PARAMS, x_star, u)[0]
    assert events_of(x_star, u)["hand_contact_made"] == 1
    p1, p2 = bv.limb_points(x1)[rhand]
    assert p1[0] == PARAMS.wall_x and p1[1] == p2[1]
    bv.LimbVelocities(u).rhand_vx = -0.02 / PARAMS.time_step
    x2 = bv.plant_step(PARAMS, x1, u)[0]
    assert events_of(x1, u)["hand_contact_broken"] == 1
    p1, p2 = bv.limb_points(x2)[rhand]
    assert np.array_equal(p1, p2) and bv.PlantState(x2).com_vx < 0   # the wall pushed left


def test_leaf_system_steps_like_plant_step():
    plant = bv.BoxValkyriePlant(PARAMS)
    simulator = Simulator(plant)
    context = simulator.get_mutable_context()
    x0, _ = bv.equilibrium(PARAMS)
    x0 = x0.copy()
    bv.PlantState(x0).com_vx = 0.2
    plant.SetState(context, x0)
    u = np.full(8, 0.01)
    plant.get_input_port_u().FixValue(context, u)
    simulator.AdvanceTo(3 * PARAMS.time_step)
    expected = x0
    for _ in range(3):
        expected = bv.plant_step(PARAMS, expected, u)[0]
    assert np.allclose(plant.get_output_port_x().Eval(context), expected, atol=1e-14)


def test_named_views_match_the_name_lists():
    x = np.arange(20.0)
    assert bv.PlantState(x).rhand_p2_x == bv.plant_state_names().index("rhand_p2_x")
    limbs = bv.limb_points(x)
    assert limbs.shape == (4, 2, 2)
    assert limbs[bv.LIMBS.index("lhand"), 0, 1] == bv.plant_state_names().index("lhand_p1_z")
    np.testing.assert_array_equal(bv.plant_state(x[:2], x[2:4], limbs), x)
    assert bv.PwaState(np.arange(12.0)).rhand_dz == bv.state_names().index("rhand_dz")
