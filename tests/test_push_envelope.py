"""Push envelopes of the box Valkyrie: the feet-only bound, the certified no-contact
controller and its plant runs (pwaqr_drake.experiments.box_valkyrie.push_envelope)."""

import dataclasses

import numpy as np
import pytest

from pwaqr_drake import ModelError
from pwaqr_drake.experiments.box_valkyrie import push_envelope as pe
from pwaqr_drake.experiments.box_valkyrie import push_runs as pr
from pwaqr_drake.experiments.box_valkyrie import push_search as ps
from pwaqr_drake.systems import box_valkyrie as bv

SLIPPERY = bv.LAYOUTS["slippery"]
BRACED = bv.LAYOUTS["braced"]


def _braking_peak(params, speed):
    """Peak com_x of the hardest feet-only braking of a horizontal push, simulated step by
    step in the model's time stepping: the floor's whole friction mu m g every step."""
    dt, x, v, peak = params.time_step, 0.0, speed, 0.0
    while v > 0:
        v -= dt * params.foot_friction * params.gravity
        x += dt * v
        peak = max(peak, x)
    return peak


def test_layouts_keep_today_as_the_default():
    assert bv.LAYOUTS["braced"] == bv.BoxValkyrieParameters()
    assert SLIPPERY.foot_friction == 0.2
    assert dataclasses.replace(SLIPPERY, foot_friction=0.7) == BRACED


def test_feet_only_bound_against_a_simulated_braking():
    for params in (SLIPPERY, BRACED):
        bound = bv.feet_only_bound(params, 0.0)
        # The bound: com_x(N) >= braking(N) - mu * rise must stay within the reach budget, so
        # the braking at mu g peaks exactly at reach + mu * rise at the bound ...
        rise = params.foot_reach[1] + params.foot_penetration
        budget = (params.foot_reach[0] + params.foot_friction * params.max_penetration
                  + params.foot_friction * rise)
        assert _braking_peak(params, bound) == pytest.approx(budget, rel=1e-9)
        # ... and beyond it past the budget.
        assert _braking_peak(params, 1.001 * bound) > budget
    # Continuous-time limit: v^2 = 2 mu g budget.
    fine = dataclasses.replace(SLIPPERY, time_step=1e-4)
    rise = fine.foot_reach[1] + fine.foot_penetration
    budget = fine.foot_reach[0] + 0.2 * fine.max_penetration + 0.2 * rise
    assert bv.feet_only_bound(fine) == pytest.approx(np.sqrt(2 * 0.2 * fine.gravity * budget),
                                                     rel=1e-3)


def test_feet_only_bound_per_layout_and_direction():
    # Today's floor: above the 2 m/s speed range; the slippery floor: well below it.
    assert bv.feet_only_bound(BRACED, 0.0) == pytest.approx(2.601, abs=1e-3)
    assert bv.feet_only_bound(SLIPPERY, 0.0) == pytest.approx(1.137, abs=1e-3)
    # Mirror symmetric; an upward push is harder for the feet, a downward one easier.
    assert bv.feet_only_bound(SLIPPERY, 180.0) == pytest.approx(bv.feet_only_bound(SLIPPERY))
    assert bv.feet_only_bound(SLIPPERY, 30.0) < bv.feet_only_bound(SLIPPERY, -30.0)
    # Only vx_0 + mu vz_0 matters.
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    for angle, along in ((30.0, c + 0.2 * s), (-30.0, c - 0.2 * s)):
        assert bv.feet_only_bound(SLIPPERY, angle) * along == pytest.approx(
            bv.feet_only_bound(SLIPPERY))
    assert bv.feet_only_bound(SLIPPERY, -90.0) == np.inf


def test_push_state_and_no_contact_system():
    x = bv.push_state(30.0, 2.0)
    view = bv.PwaState(x)
    assert (view.com_vx, view.com_vz) == pytest.approx((np.sqrt(3.0), 1.0))
    assert np.count_nonzero(x) == 2
    free = bv.no_contact_system(SLIPPERY)
    full = bv.make_system(SLIPPERY)
    assert free.num_modes == 1
    assert np.array_equal(free.A[0], full.A[0]) and np.array_equal(free.B[0], full.B[0])
    assert np.array_equal(free.domain.A(), full.cells[0].A())
    with pytest.raises(ModelError, match="controller"):
        ps.certified_envelope(SLIPPERY, "walls", "foot shear 1")
    with pytest.raises(ModelError, match="rung must be positive; got 0.0"):
        ps.certified_envelope(SLIPPERY, "no contact", "foot shear 1", rung=0.0)


@pytest.fixture(scope="module")
def no_contact():
    return ps.certified_envelope(SLIPPERY, "no contact", "foot shear 1", angles=(0.0, 150.0),
                                 steps=3, rung=0.25)


def test_no_contact_envelope_is_certified_below_the_feet_only_bound(no_contact):
    assert no_contact.result.success, no_contact.message
    # Continuation: rungs 0.25, 0.5, 0.75 certified, 1.0 not; 3 bisection steps: 0.8125
    # (measured; 0.875 and 0.84 fail).
    assert no_contact.speed == pytest.approx(0.8125, abs=0.04)
    # What binds is a foot row (its z reach here) at the successor, in state names.
    assert no_contact.binding.startswith("successor row")
    assert "foot_dz" in no_contact.binding
    for angle, envelope in zip(no_contact.angles, no_contact.envelope):
        assert no_contact.speed - 1e-6 <= envelope <= bv.feet_only_bound(SLIPPERY, angle)
        assert no_contact.result.region.contains(bv.push_state(angle, 0.999 * envelope))


def test_every_certified_no_contact_push_recovers_on_the_plant(no_contact):
    law = pe.plant_law(SLIPPERY, no_contact)
    rows, times = pr.measure(SLIPPERY, lambda: law, no_contact.angles, no_contact.envelope, 0.4)
    assert times == []   # a law has no step times
    # The grid runs to the domain's speed limit along each direction (2 / cos 30 at 150).
    assert [len(r.grid_runs) for r in rows] == [5, 5]
    for row in rows:
        assert row.all_certified_recovered
        for run in row.certified_runs:
            assert run.recovered and run.first_uncovered is None and run.left_domain is None
            # The region lies in the no-contact cell: the hands never reach a wall.
            assert run.left_hand_contact_steps == run.right_hand_contact_steps == 0
        # The measured envelope counts the certified pushes too, so it is at least the
        # certified one; nothing beyond the feet-only bound.
        assert row.certified <= row.measured
        assert row.measured <= row.feet_only_bound
    assert rows[1].certified_runs[-1].vertical_push == pytest.approx(
        0.5 * rows[1].certified)


def test_sdp2_star_certified_envelope_is_tiny_but_it_recovers_more():
    envelope = ps.sdp2_star_envelope(BRACED, angles=(0.0,))
    assert envelope.result.success
    # The unconstrained controller's region is bound by a foot cone at the successor.
    assert envelope.envelope[0] == pytest.approx(0.0123, abs=1e-3)
    assert "successor" in envelope.binding
    run = pr.run_push(pe.plant_law(BRACED, envelope), BRACED, 0.0, 1.0)
    assert run.recovered


@pytest.mark.slow
def test_quick_run_writes_figure_and_json(quick_push_envelope):
    result = quick_push_envelope
    layout = result.layouts[0]
    assert result.figure.stat().st_size > 0 and result.json.stat().st_size > 0
    assert layout.size == "quick" and set(layout.pl) == {"no contact", "SDP2*"}
    for controller in layout.controllers.values():
        assert controller.all_certified_recovered
    assert layout.pl["no contact"].certified <= min(layout.feet_only_bound)
    # The certified MPC uses the walls: at N = 3 it certifies the speed range (less the
    # margin) in every direction, above the model's no-contact limit.
    mpc = layout.mpc[0]
    assert mpc.horizon == 3
    assert mpc.certified > max(m.value for m in layout.model_limit.no_contact)
    assert any(r.right_hand_contact_steps + r.left_hand_contact_steps > 0
               for d in mpc.directions for r in d.certified_runs)


def test_cone_gaps_are_the_states_of_the_domain_in_no_cell():
    from pwaqr_drake.errors import OutsideDomainError

    pwa = bv.make_system(BRACED)
    gaps = bv.cone_gaps(BRACED)
    rng = np.random.default_rng(0)
    counts = {"gap": 0, "cell": 0}
    for x in rng.uniform(-0.15, 0.15, (20000, 12)):
        if not pwa.domain.PointInSet(x):
            continue
        in_gap = any(np.all(H @ x < h) for H, h in gaps)   # strictly: off the cone boundary
        try:
            pwa.mode_of(x)
            assert not in_gap
            counts["cell"] += 1
        except OutsideDomainError:
            assert any(np.all(H @ x <= h) for H, h in gaps)
            counts["gap"] += 1
    assert counts["gap"] >= 10 and counts["cell"] >= 30
