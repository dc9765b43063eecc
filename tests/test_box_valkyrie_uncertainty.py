"""The box Valkyrie under uncertainty: intervals, robust cones, the models they generate,
and the plant with another body and a disturbance port."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from pwaqr_drake import ModelError, OptionError, ShapeError
from pwaqr_drake.drake.disturbance import DisturbanceSource
from pwaqr_drake.systems import box_valkyrie as bv

PARAMS = bv.LAYOUTS["slippery"]
SET = bv.SLIPPERY_UNCERTAINTY


def test_intervals_are_checked():
    with pytest.raises(ModelError, match="mass: low = 2.0 exceeds high = 1.0"):
        bv.UncertaintyIntervals((0.1, 0.2), (0.5, 0.6), (1.0, 2.0), (2.0, 1.0))
    with pytest.raises(ShapeError, match="stiffness must be an interval"):
        bv.UncertaintyIntervals((0.1, 0.2), (0.5, 0.6), 3.0, (1.0, 2.0))
    with pytest.raises(OptionError, match="foot_friction"):
        bv.UncertaintyIntervals((-0.1, 0.2), (0.5, 0.6), (1.0, 2.0), (1.0, 2.0))
    with pytest.raises(ModelError, match="outside its interval"):
        SET.body(PARAMS, 0.25, 0.7, 2e4, 130.0)
    relative = bv.UncertaintyIntervals.relative(PARAMS, foot_friction=(0.9, 1.0),
                                                friction=(0.9, 1.0), stiffness=(0.9, 1.1),
                                                mass=(0.95, 1.05), disturbance=0.01)
    assert np.allclose(relative.stiffness, SET.stiffness) and np.allclose(relative.mass, SET.mass)
    assert len(SET.corners(PARAMS)) == 16


def test_cones_at_the_least_friction_hold_for_every_friction():
    """Sampled states inside the robust rows are inside every limb's cone for frictions
    sampled in the interval, and the rows are the cones of the least friction (a state on
    their boundary leaves the cone of any lower friction)."""
    rows = bv.robust_cone_rows(PARAMS, SET)
    generator = np.random.default_rng(0)
    delta = PARAMS.foot_penetration
    inside = 0
    for _ in range(4000):
        x = np.zeros(12)
        view = bv.PwaState(x)
        view.lfoot_dx, view.rfoot_dx = generator.uniform(-0.25, 0.25, 2) * delta
        view.lfoot_dz, view.rfoot_dz = generator.uniform(-1.0, 1.0, 2) * delta
        view.com_x = generator.uniform(-0.02, 0.02)
        view.lhand_x = -(PARAMS.hand_gap + generator.uniform(0, 0.02)) - view.com_x
        view.rhand_x = PARAMS.hand_gap + generator.uniform(0, 0.02) - view.com_x
        view.lhand_dz, view.rhand_dz = generator.uniform(-0.015, 0.015, 2)
        for limb, (H, h) in rows.items():
            if not np.all(H @ x <= h):
                continue
            inside += 1
            for mu_foot, mu_hand in zip(generator.uniform(*SET.foot_friction, 5),
                                        generator.uniform(*SET.friction, 5)):
                if limb in bv.FEET:
                    dx, dz = x[bv.layout.FOOT[limb]]
                    assert abs(dx) <= mu_foot * (delta - dz) + 1e-15
                else:
                    side = bv.layout.SIDE[limb]
                    penetration = side * (x[bv.layout.COM[0]] + x[bv.layout.HAND_X[limb]]) \
                        - PARAMS.hand_gap
                    assert abs(x[bv.layout.SHEAR[limb]]) <= mu_hand * penetration + 1e-15
    assert inside > 1000
    # The left foot at the edge of the robust cone: dx = mu_min * delta.
    x = np.zeros(12)
    bv.PwaState(x).lfoot_dx = SET.foot_friction[0] * delta
    H, h = rows["lfoot"]
    assert np.max(H @ x - h) == pytest.approx(0.0, abs=1e-15)
    assert abs(x[bv.layout.FOOT["lfoot"][0]]) > 0.99 * SET.foot_friction[0] * delta


def test_models_are_exactly_the_segment_in_k_over_m():
    """The dynamics depend on the body through k / m only, affinely: a body between the two
    vertex ratios has the convex combination of the vertex models; the model's own body
    reproduces the nominal mode exactly (c_0 = 0)."""
    uncertain = bv.uncertain_system(PARAMS, SET)
    planned = bv.planning_parameters(PARAMS, SET)
    assert planned.foot_friction == 0.18 and planned.friction == 0.63
    assert planned.max_penetration == pytest.approx(PARAMS.max_normal_force / 2.2e4)
    low, high = (1.8e4 / 136.5, 2.2e4 / 123.5)
    body = SET.body(PARAMS, 0.19, 0.65, 2.05e4, 128.0)
    t = (body.stiffness / body.mass - low) / (high - low)
    for mode, contacts in enumerate(bv.layout.MODE_CONTACTS):
        (A0, B0, c0), (A1, B1, c1) = uncertain.vertices[mode]
        A, B, c = bv.mode_dynamics(planned, *contacts, body=body)
        assert np.allclose(A, (1 - t) * A0 + t * A1, atol=1e-13)
        assert np.allclose(c, (1 - t) * c0 + t * c1, atol=1e-13)
        assert np.array_equal(B, B0) and np.array_equal(B, B1)
    nominal = bv.make_system(PARAMS)
    A, B, c = bv.mode_dynamics(PARAMS, False, False)
    assert np.array_equal(A, nominal.A[0]) and not np.any(c)
    # The equilibrium shift of a stiffer, lighter body: upward CoM velocity per step.
    assert uncertain.offsets(0)[1][bv.layout.VEL[1]] == pytest.approx(
        PARAMS.time_step * PARAMS.gravity * (high / (2e4 / 130.0) - 1.0))


def test_perturbed_plant_follows_its_vertex_model():
    """The plant with another body, inside the no-contact cell, steps exactly as
    ``mode_dynamics(params, body=...)`` says (in the model's coordinates)."""
    generator = np.random.default_rng(1)
    for body in SET.corners(PARAMS)[:4] + [SET.sample(PARAMS, generator)]:
        A, B, c = bv.mode_dynamics(PARAMS, False, False, body=body)
        x = np.zeros(12)
        view = bv.PwaState(x)
        view.com_vx, view.com_vz = generator.uniform(-0.2, 0.2, 2)
        view.lfoot_dx, view.rfoot_dx = generator.uniform(-0.1, 0.1, 2) * PARAMS.foot_penetration
        u = generator.uniform(-0.01, 0.01, 8)
        w = generator.uniform(-0.01, 0.01, 2)
        x_next, events = bv.plant_step(PARAMS, bv.from_pwa_state(PARAMS, x), u, w, body)
        assert not np.any(events[[bv.EVENT_NAMES.index(e) for e in bv.UNCOVERED_EVENTS]])
        E = bv.disturbance_set(SET).matrix
        assert np.max(np.abs(bv.to_pwa_state(PARAMS, x_next) - (A @ x + B @ u + c + E @ w))) \
            < 1e-13


def test_nominal_plant_is_unchanged_and_a_disturbance_shifts_the_velocity_by_w():
    generator = np.random.default_rng(2)
    x, _ = bv.equilibrium(PARAMS)
    bv.PlantState(x).com_vx = 0.3
    for _ in range(20):
        u = generator.uniform(-0.05, 0.05, 8)
        plain, events = bv.plant_step(PARAMS, x, u)
        same, same_events = bv.plant_step(PARAMS, x, u, np.zeros(2), PARAMS)
        assert np.array_equal(plain, same) and np.array_equal(events, same_events)
        w = generator.uniform(-0.01, 0.01, 2)
        pushed, _ = bv.plant_step(PARAMS, x, u, w)
        assert np.allclose(pushed[bv.layout.PLANT_VEL] - plain[bv.layout.PLANT_VEL], w,
                           rtol=0, atol=1e-16)
        others = np.setdiff1d(np.arange(20), bv.layout.PLANT_VEL)
        assert np.array_equal(pushed[others], plain[others])
        x = plain
    with pytest.raises(ShapeError, match="disturbance must have shape"):
        bv.plant_step(PARAMS, x, np.zeros(8), np.zeros(3))


def run(plant, source=None, steps=10):
    builder = DiagramBuilder()
    builder.AddSystem(plant)
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(8)))
    builder.Connect(zero.get_output_port(), plant.get_input_port_u())
    if source is not None:
        builder.AddSystem(source)
        builder.Connect(source.get_output_port_w(), plant.get_disturbance_input_port())
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(steps * PARAMS.time_step - 1e-9)
    context = plant.GetMyContextFromRoot(simulator.get_context())
    return plant.get_output_port_x().Eval(context)


def test_disturbance_sources_drive_the_plant_port():
    W = bv.disturbance_set(SET)
    steps = 10
    # Unconnected port: the plant without disturbance, exactly as plant_step.
    expected, _ = bv.equilibrium(PARAMS)
    for _ in range(steps):
        expected = bv.plant_step(PARAMS, expected, np.zeros(8))[0]
    calm = run(bv.BoxValkyriePlant(PARAMS), steps=steps)
    assert np.array_equal(calm, expected)
    # With the limbs still and the feet sticking, the forces do not depend on the CoM, so
    # the velocity differs by the sum of the disturbances applied.
    random = DisturbanceSource.random(W, PARAMS.time_step, seed=3)
    values = np.array([random.step_value(k) for k in range(steps)])
    assert np.all(np.abs(values) <= SET.disturbance) and np.ptp(values) > 0
    assert np.array_equal(values[4], DisturbanceSource.random(W, PARAMS.time_step, 3)
                          .step_value(4))
    pushed = run(bv.BoxValkyriePlant(PARAMS), random, steps)
    assert np.allclose(pushed[bv.layout.PLANT_VEL] - calm[bv.layout.PLANT_VEL],
                       values.sum(axis=0), rtol=0, atol=1e-14)
    worst = DisturbanceSource.worst_vertex(W, PARAMS.time_step, np.array([1.0, -2.0]))
    assert np.array_equal(worst.step_value(7), [SET.disturbance, -SET.disturbance])
    adversary = DisturbanceSource(W, PARAMS.time_step, lambda k: np.array([0.01, 0.0, 0.0]))
    with pytest.raises(ShapeError, match="policy's value at step 0"):
        adversary.step_value(0)
    with pytest.raises(ShapeError, match="DisturbanceSet"):
        DisturbanceSource(np.zeros((2, 2)), PARAMS.time_step, lambda k: np.zeros(2))
    heavy = dataclasses.replace(PARAMS, mass=136.5)
    sinking = run(bv.BoxValkyriePlant(PARAMS, body=heavy), steps=steps)
    assert sinking[bv.layout.PLANT_VEL[1]] < calm[bv.layout.PLANT_VEL[1]] - 1e-3
