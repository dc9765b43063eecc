"""The model limit of a push (pwaqr_drake.experiments.model_limit): the plan LP on systems
whose largest push is known by hand, and the box Valkyrie against its feet-only bound and
its speed range."""

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import ModelError, OptionError, PiecewiseAffineSystem, ShapeError
from pwaqr_drake.experiments import model_limit as ml
from pwaqr_drake.experiments.push_search import feet_only_bound, push_state
from pwaqr_drake.mpc import push_limit
from pwaqr_drake.records import SolveStatus
from pwaqr_drake.systems import box_valkyrie as bv

SLIPPERY = bv.LAYOUTS["slippery"]


def two_cells():
    """x+ = x + u on x <= 1 (mode 0), x+ = x + u - 0.5 on x >= 1 (mode 1), |x| <= 10."""
    cells = [HPolyhedron(np.array([[1.0]]), np.array([1.0])),
             HPolyhedron(np.array([[-1.0]]), np.array([-1.0]))]
    domain = HPolyhedron(np.array([[1.0], [-1.0]]), np.array([10.0, 10.0]))
    return PiecewiseAffineSystem([np.eye(1)] * 2, [np.eye(1)] * 2, [np.zeros(1), [-0.5]],
                                 cells=cells, domain=domain)


UNIT = (np.array([-1.0]), np.array([1.0]))


def test_largest_push_known_by_hand():
    pwa = two_cells()
    # Mode 0 at step 0: the push itself must satisfy x <= 1.
    stay = ml.largest_push(pwa, [1.0], (0, 0, 0), input_bounds=UNIT)
    assert stay.status is SolveStatus.OPTIMAL and stay.value == pytest.approx(1.0, abs=1e-9)
    assert [(b.step, b.text) for b in stay.binding] == [(0, "+1*x0 <= 1")]
    # Mode 1 first: x_1 = t + u_0 - 0.5 <= 1 with u_0 >= -1 gives t <= 2.5, and from x_1 = 1
    # two unit steps reach rest.
    jump = ml.largest_push(pwa, [1.0], (1, 0, 0), input_bounds=UNIT)
    assert jump.value == pytest.approx(2.5, abs=1e-9)
    np.testing.assert_allclose(jump.states[:, 0], [2.5, 1.0, 0.0, 0.0], atol=1e-9)
    texts = {(b.step, b.text): b.dual for b in jump.binding}
    assert texts[(1, "+1*x0 <= 1")] == pytest.approx(1.0)
    assert texts[(0, "u0 >= -1")] == pytest.approx(1.0)
    # Without the rest condition the plan only has to stay in its cells.
    free = ml.largest_push(pwa, [1.0], (1, 0), input_bounds=UNIT, at_rest=False)
    assert free.value == pytest.approx(2.5, abs=1e-9)
    # Two steps suffice (x_1 = 1, then one unit step); one step from mode 1 reaches rest
    # only from t + u_0 - 0.5 = 0, t <= 1.5.
    assert ml.largest_push(pwa, [1.0], (1, 0), input_bounds=UNIT).value == pytest.approx(2.5)
    assert ml.largest_push(pwa, [1.0], (1,), input_bounds=UNIT).value == pytest.approx(1.5)
    # A margin moves every row inward: x_0 >= 1.1, x_1 <= 0.9, so t <= 2.4.
    tight = ml.largest_push(pwa, [1.0], (1, 0, 0), margin=0.1, input_bounds=UNIT)
    assert tight.value == pytest.approx(2.4, abs=1e-9) and tight.margin == 0.1
    # The push range is an upper bound of every sequence: the domain's 10.
    assert ml.push_range(pwa, [1.0]) == pytest.approx(10.0)
    assert ml.push_range(pwa, [1.0], (0,)) == pytest.approx(1.0)


def test_non_optimal_lp_is_never_a_number(monkeypatch):
    pwa = two_cells()
    # Infeasible: a push in mode 1's cell (t >= 1) cannot reach rest in one step with
    # |u| <= 0.1 (t = 0.5 - u_0 <= 0.6).
    infeasible = ml.largest_push(pwa, [1.0], (1,), input_bounds=(-0.1 * UNIT[1], 0.1 * UNIT[1]))
    assert (infeasible.value, infeasible.status, infeasible.binding) == (
        None, SolveStatus.INFEASIBLE, ())
    # Unbounded: no domain, no input bound, no rest condition.
    line = PiecewiseAffineSystem.from_linear(np.eye(1), np.eye(1))
    unbounded = ml.largest_push(line, [1.0], (0, 0), at_rest=False)
    assert (unbounded.value, unbounded.status) == (None, SolveStatus.UNBOUNDED)
    # A solver that says "optimal" with a plan off the dynamics is caught by the re-check.
    real_linprog = push_limit.linprog

    def corrupt(*args, **kwargs):
        res = real_linprog(*args, **kwargs)
        res.x[-1] += 1e-3
        return res
    monkeypatch.setattr(push_limit, "linprog", corrupt)
    corrupted = ml.largest_push(pwa, [1.0], (1, 0, 0), input_bounds=UNIT)
    assert (corrupted.value, corrupted.status, corrupted.reason) == (
        None, SolveStatus.UNRESOLVED, "inaccurate")


def test_bad_arguments_raise_typed_errors():
    pwa = two_cells()
    with pytest.raises(ModelError, match="nonzero"):
        ml.largest_push(pwa, [0.0], (0,))
    with pytest.raises(ShapeError, match="x_direction"):
        ml.largest_push(pwa, [1.0, 0.0], (0,))
    with pytest.raises(ShapeError, match="modes"):
        ml.largest_push(pwa, [1.0], ())
    with pytest.raises(OptionError, match="modes"):
        ml.largest_push(pwa, [1.0], (0, 2))
    with pytest.raises(OptionError, match="margin"):
        ml.largest_push(pwa, [1.0], (0,), margin=-1.0)
    with pytest.raises(ShapeError, match="input_bounds"):
        ml.largest_push(pwa, [1.0], (0,), input_bounds=(np.zeros(2), np.ones(2)))
    with pytest.raises(OptionError, match="at_rest"):
        ml.largest_push(pwa, [1.0], (0,), at_rest="no")
    with pytest.raises(ShapeError, match="state_names"):
        ml.largest_push(pwa, [1.0], (0,), state_names=["a", "b"])
    with pytest.raises(ModelError, match="BoxValkyrieParameters"):
        ml.model_limit(pwa, 0.0, False)
    with pytest.raises(OptionError, match="steps"):
        ml.model_limit(SLIPPERY, 0.0, False, steps=1)
    with pytest.raises(OptionError, match="contact"):
        ml.model_limit(SLIPPERY, 0.0, "yes")


def test_box_valkyrie_without_contact_is_below_the_feet_only_bound():
    limit = ml.model_limit(SLIPPERY, 0.0, contact=False)
    assert limit.num_lps == 1 and limit.exact
    assert 0.9 < limit.value <= feet_only_bound(SLIPPERY, 0.0)
    # The margin costs a little; the layout's limb limit is imposed and costs nothing here.
    limited = ml.model_limit(bv.LAYOUTS["slippery_limbs"], 0.0, False, margin=1e-4)
    assert limited.value < limit.value and limited.max_limb_speed == 2.0
    assert limited.best.max_input <= 2.0 + 1e-9
    assert limited.value == pytest.approx(ml.model_limit(SLIPPERY, 0.0, False, 1e-4).value)
    # The plan replayed on the PWA model stays in mode 0 and the domain and ends at rest.
    pwa = bv.make_system(SLIPPERY)
    x = push_state(0.0, limit.value)
    for u in limit.best.inputs:
        assert pwa.mode_of(x) == 0
        x = pwa.step(x, u)
    np.testing.assert_allclose(x, 0.0, atol=1e-7)
    # What binds: the feet's forward friction cones from step 1 on.
    first = limit.best.binding[0]
    assert first.step == 1 and "foot_dx +0.2*" in first.text


def test_box_valkyrie_contact_reaches_the_speed_range():
    margin = 1e-4
    limit = ml.model_limit(SLIPPERY, 0.0, contact=True, margin=margin)
    assert limit.num_lps == 56 and limit.failed == ()
    # The speed row com_vx <= 2 (unit norm) of the push state itself binds, less the margin.
    assert limit.value == pytest.approx(SLIPPERY.max_speed - margin, abs=1e-7)
    assert limit.exact and limit.push_range == pytest.approx(SLIPPERY.max_speed - margin)
    assert [(b.step, b.text) for b in limit.best.binding] == [(0, "+1*com_vx <= 1.9999")]
    # The hand is on the right wall, from step 1 or 2; later contact is worth less.
    assert set(limit.best.modes) == {0, 2} and limit.best.modes.index(2) in (1, 2)
    starts = [limit.by_contact_start[a] for a in (3, 4, 5, 6)]
    np.testing.assert_allclose(starts, [1.7654, 1.4896, 1.2975, 1.1617], atol=1e-4)
