"""The adversarial disturbance, perturbed plants and the robust Monte Carlo / price
experiments of the box Valkyrie (issue 27, items 5 and 6), on tiny subsets."""

import dataclasses
import itertools
import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from pwaqr_drake.drake.disturbance import AdversarialDisturbance, binding_disturbance
from pwaqr_drake.errors import OptionError, PwaqrValueError, ShapeError
from pwaqr_drake.experiments.box_valkyrie import robust_contenders as rc
from pwaqr_drake.experiments.box_valkyrie import robust_price as rp
from pwaqr_drake.experiments.box_valkyrie import robust_runs as rr
from pwaqr_drake.experiments.box_valkyrie.recovery import no_contact_lqr
from pwaqr_drake.model.uncertainty import DisturbanceSet
from pwaqr_drake.systems import box_valkyrie as bv
from pwaqr_drake.systems.box_valkyrie.layout import from_pwa_state, push_state, state_map
from pwaqr_drake.systems.box_valkyrie.model import (disturbance_set, make_system,
                                                  planning_parameters)
from pwaqr_drake.systems.box_valkyrie.plant import build_push_recovery, plant_step

PARAMS = bv.LAYOUTS["slippery"]
SET = bv.SLIPPERY_UNCERTAINTY


def brute_force(vertices, E, x, H, h):
    """The vertex with the largest normalized violation over every row, by loops."""
    best, best_value = None, -np.inf
    for v in vertices:
        value = max((H[i] @ (x + E @ v) - h[i]) / np.linalg.norm(H[i]) for i in range(len(h)))
        if value > best_value:
            best, best_value = v, value
    return best


def test_binding_disturbance_is_the_brute_force_worst_vertex():
    generator = np.random.default_rng(3)
    for trial in range(30):
        n, q, r = 4, 3, 6
        W = DisturbanceSet(generator.normal(size=(7, q)), generator.normal(size=(n, q)))
        H, h, x = generator.normal(size=(r, n)), generator.normal(size=r), generator.normal(size=n)
        w = binding_disturbance(W, x, H, h)
        np.testing.assert_array_equal(w, brute_force(W.vertices, W.matrix, x, H, h))
        # Scale-free: a row written 1000 times larger drives the same vertex.
        scaled = np.ones(r)
        scaled[trial % r] = 1e3
        np.testing.assert_array_equal(binding_disturbance(W, x, scaled[:, None] * H,
                                                          scaled * h), w)


def test_binding_disturbance_pushes_the_tight_row():
    # Row 0 is 0.01 from its bound, row 1 is 1 away: the worst vertex pushes along row 0.
    W = DisturbanceSet.box(-np.ones(2), np.ones(2), np.eye(2))
    H, h = np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([1.0, 2.0])
    w = binding_disturbance(W, np.array([0.99, 1.0]), H, h)
    assert w[0] == 1.0


def test_adversary_in_the_loop_matches_a_hand_loop():
    """The Diagram (plant with a corner body, the adversary fed the PWA state and the law's
    input) against plant_step with the adversary's value computed by hand."""
    W = disturbance_set(SET)
    planning = make_system(planning_parameters(PARAMS, SET))
    body = SET.corners(PARAMS)[2]
    law = no_contact_lqr(PARAMS)
    adversary = AdversarialDisturbance(W, planning)
    loop, plant, logger, _ = build_push_recovery(law, PARAMS, body=body, disturbance=adversary)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    x = from_pwa_state(PARAMS, push_state(0.0, 0.3))
    plant.SetState(plant.GetMyMutableContextFromRoot(context), x)
    simulator.AdvanceTo(5 * PARAMS.time_step)
    logged = logger.FindLog(context).data().T
    T, t = state_map(PARAMS)
    for k in range(5):
        z = T @ x + t
        u = law(z)
        i = planning.locate(z)
        z_next = planning.A[i] @ z + planning.B[i] @ u + planning.c[i]
        cell = planning.cells[planning.locate(z_next)]
        w = brute_force(W.vertices, W.matrix, z_next, cell.A(), cell.b())
        np.testing.assert_array_equal(adversary.value(z, u), w)
        x, _ = plant_step(PARAMS, x, u, w, body)
        np.testing.assert_allclose(logged[k + 1], x, atol=1e-12)


def test_bad_adversary_inputs():
    W = disturbance_set(SET)
    pwa = make_system(PARAMS)
    with pytest.raises(ShapeError, match="DisturbanceSet"):
        AdversarialDisturbance("W", pwa)
    with pytest.raises(ShapeError, match="PiecewiseAffineSystem"):
        AdversarialDisturbance(W, None)
    with pytest.raises(ShapeError, match="12 rows"):
        AdversarialDisturbance(DisturbanceSet(W.vertices, np.eye(2)), pwa)
    with pytest.raises(ShapeError, match="rows must be a callable"):
        AdversarialDisturbance(W, pwa, rows=3)
    with pytest.raises(ShapeError, match="H must have shape"):
        binding_disturbance(W, np.zeros(12), np.ones((3, 5)), np.ones(3))
    with pytest.raises(PwaqrValueError, match="state"):
        binding_disturbance(W, np.zeros(3), np.ones((3, 12)), np.ones(3))
    with pytest.raises(ShapeError, match="DisturbanceSet"):
        binding_disturbance(np.eye(2), np.zeros(12), np.ones((3, 12)), np.ones(3))


def test_run_bodies_lie_in_the_set():
    bodies = rr.run_bodies(PARAMS, SET, None, 36, seed=4)
    assert len(bodies) == 36 and bodies[0][0] == "corner 0" and bodies[-1][0] == "random 19"
    for name in ("foot_friction", "friction", "stiffness", "mass"):
        low, high = getattr(SET, name)
        values = np.array([getattr(b, name) for _, b in bodies])
        assert np.all((low <= values) & (values <= high)), name
        # The corners are exactly the ends; the drawn bodies are inside.
        assert set(values[:16]) == {low, high} and np.all((values[16:] > low)
                                                           & (values[16:] < high))
    corners = {tuple(getattr(b, n) for n in ("foot_friction", "friction", "stiffness", "mass"))
               for _, b in bodies[:16]}
    assert corners == set(itertools.product(SET.foot_friction, SET.friction, SET.stiffness,
                                            SET.mass))
    assert bodies[16][1].time_step == PARAMS.time_step and bodies[16][1].wall_x == PARAMS.wall_x


TINY = rr.MonteCarloSize("tiny", (1.0,), (0.0,), (1,), 2, 40, 1, (0.9,), (1, 0.5))


def test_monte_carlo_end_to_end_on_a_tiny_subset(tmp_path):
    """A robust law certified at 0.3 m/s (one bisection step on a 0.6 m/s range) and the
    nominal certified MPC on 2 bodies x 2 policies: the robust law recovers every run; the
    nominal MPC's runs are counted, each failure with a reason."""
    robust = rc.robust_law(dataclasses.replace(PARAMS, max_speed=0.6), SET, (0.0,), 1, (0.9,))
    assert robust.envelope[0] >= 0.3 * (1 - 1e-6)
    result = rr.run(tmp_path, TINY, robust=[(robust, SET, "")])
    (block,) = result.blocks
    mine, nominal = block.contenders
    assert mine.runs == nominal.runs == 4 and result.bodies == 2
    assert mine.recovered == 4 and mine.uncovered_runs == 0 and mine.no_plan_runs == 0
    assert nominal.runs - nominal.recovered == len(nominal.failures)
    assert nominal.uncovered_runs == sum(": " in f and "plan" not in f and "rest" not in f
                                         for f in nominal.failures)
    assert mine.step_times is None and nominal.step_times.runs == 4
    document = json.loads(result.json.read_text())
    assert document["blocks"][0]["contenders"][0]["recovered"] == 4
    table = {row.quantity: row for row in rr.rows(result)}
    assert table["robust no-contact PL: runs recovered on perturbed plants"].ours == "4/4"
    assert f"{nominal.recovered}/4" == table[
        "nominal certified MPC N=3: runs recovered on perturbed plants"].ours
    with pytest.raises(OptionError, match="directions"):
        rr.run(tmp_path, rr.SIZES[rr.Size.QUICK], robust=[(robust, SET, "")])


def test_price_sets_and_bad_levels():
    sets = rp.price_sets(PARAMS)
    assert [(p, lv) for p, lv, _ in sets][:2] == [("none", 0.0), ("friction", 0.05)]
    assert len(sets) == 1 + 3 + 2 + 2 + 2 + 1 and sets[-1][2] is SET
    by = {(p, lv): s for p, lv, s in sets}
    assert by[("friction", 0.2)].foot_friction == pytest.approx((0.16, 0.2))
    assert by[("friction", 0.2)].friction == pytest.approx((0.56, 0.7))
    assert by[("stiffness", 0.1)].stiffness == pytest.approx((1.8e4, 2.2e4))
    assert by[("mass", 0.1)].mass == pytest.approx((0.9 * PARAMS.mass, 1.1 * PARAMS.mass))
    assert by[("disturbance", 0.02)].disturbance == 0.02 and by[("mass", 0.05)].disturbance == 0
    with pytest.raises(OptionError, match="unknown part"):
        rp.price_sets(PARAMS, {"gravity": (0.1,)})
    with pytest.raises(OptionError, match=r"\[0, 1\)"):
        rp.price_sets(PARAMS, {"mass": (1.5,)})


def test_price_curve_on_one_set(tmp_path):
    """The curve's machinery with a stub envelope (the robust solve is tested above): rows per
    set, the horizontal envelope the least of 0 and 180 degrees, the figure written."""
    spec = rp.PriceSize("tiny", {"mass": (0.05,)}, False, (0.0, 30.0, 180.0), 1, (0.9,))

    def stub(params, intervals, angles, size):
        spread = intervals.mass[1] - intervals.mass[0]
        return [1.0 - spread / 100, 0.5, 0.9 - spread / 100]

    result = rp.run(tmp_path, spec, envelopes={"stub": stub})
    assert [p.part for p in result.points] == ["none", "mass"]
    assert result.points[0].horizontal == pytest.approx(0.9)
    assert result.points[1].horizontal == pytest.approx(0.9 - 0.1 * PARAMS.mass / 100)
    assert result.figure.exists() and result.json.exists()
    assert len(rp.rows(result)) == 3


def test_the_report_summary_says_what_the_runs_measured():
    from pwaqr_drake.experiments.report import Row
    from pwaqr_drake.report_summary import summary
    name = "robust_runs (slippery, quick)"
    part = "plants of foot friction 0.18-0.2, disturbance 0.01 m/s per step; the robust MPC ..."
    text = " ".join(summary([
        Row(name, "robust certified MPC N=3: runs recovered on perturbed plants", "36/36", None,
            part),
        Row(name, "nominal certified MPC N=3: runs recovered on perturbed plants", "12/36", None,
            part),
        Row(name, "robust no-contact PL: runs recovered on perturbed plants", "36/36", None,
            "plants of the whole set; uncovered events in 0 runs"),
        Row(name, "nominal certified MPC N=3: runs recovered on perturbed plants", "0/36"),
    ]).split())
    assert ("on plants of foot friction 0.18-0.2, disturbance 0.01 m/s per step (bodies at the "
            "corners of that set and drawn from it, random and adversarial disturbances), the "
            "robust certified MPC N=3, certified on that set, recovers 36/36 of its certified "
            "pushes; the nominal certified MPC N=3, certified on the nominal model only, 12/36 "
            "of the same runs") in text
    assert ("on plants of the whole set (bodies at the corners of that set and drawn from it, "
            "random and adversarial disturbances), the robust no-contact PL, certified on that "
            "set, recovers 36/36") in text


def test_the_certified_part_and_the_set_in_words():
    part = rc.certified_part(PARAMS, SET)
    assert part.foot_friction == SET.foot_friction and part.friction == SET.friction
    assert part.disturbance == SET.disturbance
    assert part.stiffness == (PARAMS.stiffness,) * 2 and part.mass == (PARAMS.mass,) * 2
    assert rc.describe_set(SET) == ("foot friction 0.18-0.2, hand friction 0.63-0.7, stiffness "
                                    "18-22 kN/m, mass 123.5-136.5 kg, disturbance 0.01 m/s per "
                                    "step")
    assert "stiffness 20 kN/m, mass 130 kg" in rc.describe_set(part)
    # The part has 4 distinct corners (the frictions'): each once, then drawn bodies.
    bodies = rr.run_bodies(PARAMS, part, None, 6)
    assert [label for label, _ in bodies] == ["corner 0", "corner 4", "corner 8", "corner 12",
                                             "random 0", "random 1"]
