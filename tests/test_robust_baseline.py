"""The robust no-contact baseline of the box Valkyrie: one certified solve and its plant runs."""

import dataclasses

import pytest

from pwaqr_drake.experiments.box_valkyrie import robust_baseline as rb
from pwaqr_drake.systems import box_valkyrie as bv

PARAMS = bv.LAYOUTS["slippery"]


def test_parts_split_the_set():
    split = rb.parts(PARAMS, bv.SLIPPERY_UNCERTAINTY)
    assert split["all"] is bv.SLIPPERY_UNCERTAINTY
    assert split["mass"].mass == bv.SLIPPERY_UNCERTAINTY.mass
    assert split["mass"].stiffness == (PARAMS.stiffness,) * 2 and split["mass"].disturbance == 0
    assert split["disturbance"].disturbance == 0.01
    system = rb.robust_no_contact_system(PARAMS, bv.SLIPPERY_UNCERTAINTY)
    assert system.nominal.num_modes == 1 and len(system.vertices[0]) == 2


def test_a_robust_push_recovers_on_every_corner_plant():
    """One bisection step (speed 0.3 on a 0.6 m/s range): certified on the whole set, and every
    run from the certified push, on the 16 corner bodies with a random and each vertex
    disturbance, stays in the robust region with no plant event."""
    params = dataclasses.replace(PARAMS, max_speed=0.6)
    envelope = rb.robust_envelope(params, bv.SLIPPERY_UNCERTAINTY, angles=(0.0,), rates=(0.9,),
                                  steps=1)
    assert envelope.speed == pytest.approx(0.3), envelope.message
    region = envelope.result.region
    assert envelope.envelope[0] >= 0.3 * (1 - 1e-6) and region.rho_min <= region.rho
    runs = rb.measure(params, bv.SLIPPERY_UNCERTAINTY, envelope.result, region,
                      envelope.envelope, angles=(0.0,), fractions=(1.0,), random_bodies=0,
                      steps=20)
    assert runs.runs == 16 * 5 and runs.failures == 0 and runs.left_region == 0
    assert 0.9 < runs.worst_level <= 1.0 + 1e-9
