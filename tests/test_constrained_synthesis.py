"""synthesize_pl with input_bounds, state_constraints and must_contain (the constraint LMIs)."""

import dataclasses

import numpy as np
import pytest
from test_region import gapped_line, modes_of, polygon_edges, step_and_check, values

import pwaqr_drake.synthesis.constraint_lmis as lmis_module
from pwaqr_drake import (MethodError, ModelError, PiecewiseAffineSystem, ShapeError, box,
                         certified_region, synthesize_pl)
from pwaqr_drake.analysis.constraints import RegionConstraints
from pwaqr_drake.model.cells import cell_region
from pwaqr_drake.synthesis.coordinates import decoupled_groups
from pwaqr_drake.systems import bemporad_morari, spring_wall

DOUBLE_INTEGRATOR = (np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]]))


def grid_in_region(region, count=201):
    lower, upper = -region.pwa.domain.b()[2:], region.pwa.domain.b()[:2]
    axes = [np.linspace(lower[k], upper[k], count) for k in range(2)]
    X = np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2)
    modes = modes_of(region.pwa, X)
    keep = (modes >= 0)
    keep[keep] = values(region, X[keep], modes[keep]) <= region.rho
    return X[keep], modes[keep]


@pytest.fixture(scope="module")
def bemporad_morari_sdp4():
    return bemporad_morari.synthesize(method="SDP4", x0=np.array([9.0, 9.0]))


def test_bemporad_morari_never_exceeds_its_input_limit_in_its_region(bemporad_morari_sdp4):
    result = bemporad_morari_sdp4
    assert result.success, result.message
    region = result.region
    assert region.contains(np.array([9.0, 9.0])) and region.rho >= result.gamma
    assert abs(result.law(np.array([9.0, 9.0]))[0]) <= 1.0
    X, modes = grid_in_region(region)
    assert len(X) > 5000          # a large part of the 201 x 201 grid of the box
    largest = 0.0
    for _ in range(80):
        u = np.concatenate([X[modes == i] @ result.K[i].T for i in range(2)])
        largest = max(largest, float(np.max(np.abs(u))))
        successors, bad = step_and_check(region, X, modes)
        assert not np.any(bad)
        X, modes = successors, modes_of(region.pwa, successors)
        assert np.all(values(region, X, modes) <= region.rho * (1 + 1e-12))
    assert largest <= 1.0
    assert largest > 0.9          # the limit is used, not avoided by a timid gain


def test_unconstrained_bemporad_morari_exceeds_the_limit_where_the_constrained_one_does_not(
        bemporad_morari_sdp4):
    free = bemporad_morari.synthesize(method="SDP4", x0=np.array([9.0, 9.0]), input_bounds=None)
    assert free.success and free.region is None
    assert abs(free.law(np.array([9.0, 9.0]))[0]) > 2.0
    assert bemporad_morari_sdp4.gamma > free.gamma     # the limit costs something


def test_region_level_for_sdp2():
    result = bemporad_morari.synthesize(method="SDP2", must_contain=[[9.0, 9.0], [-9.0, 9.0]],
                                        region_level=400.0)
    assert result.success, result.message
    assert result.region.rho >= 400.0
    assert result.region.contains(np.array([9.0, 9.0]))
    assert result.region.contains(np.array([-9.0, 9.0]))
    assert result.gains_refined is False     # refinement ignores the constraint LMIs
    # At the default level 1 the states cannot be in {V <= 1}: V >= x'Q x = 162 there.
    low = bemporad_morari.synthesize(method="SDP2", must_contain=[[9.0, 9.0]])
    assert not low.success and "may make the problem infeasible" in low.message
    assert low.law is None


def test_infeasible_constraints_are_reported():
    # From [10, 10] mode 0 reaches x_2 = 10.93 + u: no |u| <= 0.5 keeps it in the box.
    result = bemporad_morari.synthesize(method="SDP4", x0=np.array([10.0, 10.0]),
                                        input_bounds=(np.array([-0.5]), np.array([0.5])))
    assert not result.success and result.law is None
    assert "kInfeasibleConstraints" in result.message
    assert "may make the problem infeasible" in result.message


def test_single_linear_mode_constraint_is_exact():
    # One mode on R^n: the piece is the whole ellipsoid, so the LMI is tight at the optimum.
    pwa = PiecewiseAffineSystem.from_linear(*DOUBLE_INTEGRATOR)
    free = synthesize_pl(pwa, np.eye(2), np.eye(1), method="SDP4", x0=np.array([5.0, 0.0]))
    limited = synthesize_pl(pwa, np.eye(2), np.eye(1), method="SDP4", x0=np.array([5.0, 0.0]),
                            input_bounds=(np.array([-2.0]), np.array([2.0])))
    assert limited.success, limited.message
    assert limited.gamma > 1.2 * free.gamma
    assert limited.region.rho == pytest.approx(limited.gamma, rel=1e-5)
    assert limited.region.binding.row.kind == "input"


def test_post_solve_check_catches_constraint_lmis_that_promise_too_much(monkeypatch):
    # A negative margin loosens the LMIs by 1%: the exact region then falls short of gamma.
    monkeypatch.setattr(lmis_module, "CONSTRAINT_MARGIN", -1e-2)
    pwa = PiecewiseAffineSystem.from_linear(*DOUBLE_INTEGRATOR)
    result = synthesize_pl(pwa, np.eye(2), np.eye(1), method="SDP4", x0=np.array([5.0, 0.0]),
                           input_bounds=(np.array([-2.0]), np.array([2.0])))
    assert not result.success and result.law is None
    assert "below the level" in result.message and "certificate passed" in result.message


def test_state_constraints_couple_decoupled_groups():
    # Two double integrators side by side: decoupled, until a state row links them.
    A, B = DOUBLE_INTEGRATOR
    pwa = PiecewiseAffineSystem.from_linear(np.kron(np.eye(2), A), np.kron(np.eye(2), B))
    Q, R = pwa.per_mode_costs(np.eye(4), np.eye(2))
    assert len(decoupled_groups(pwa, Q, R)) == 2
    assert len(decoupled_groups(pwa, Q, R, coupled=[np.array([0, 2])])) == 1
    G, g = np.array([[1.0, 0.0, 1.0, 0.0]]), np.array([3.0])
    x0 = np.array([2.0, 0.0, 0.0, 0.0])
    result = synthesize_pl(pwa, np.eye(4), np.eye(2), method="SDP4", x0=x0,
                           state_constraints=(G, g))
    assert result.success, result.message
    assert result.region.contains(x0) and result.region.rho >= result.gamma
    # The constraint binds: the exact region touches the row G x = 3.
    assert result.region.binding.row.kind == "state"
    assert G @ result.region.binding.state == pytest.approx(g, rel=1e-9)


def test_spring_wall_sdp4_star_with_a_force_limit():
    # Moving towards the wall at 1 m/s; from [2, 0] (in contact) |u| <= 4 is infeasible for
    # the ellipsoid conditions (the contact mode's gain is constrained on its whole ellipsoid).
    pwa = spring_wall.make_system()
    x0 = np.array([0.5, 1.0])
    limits = (np.array([-4.0]), np.array([4.0]))
    result = synthesize_pl(pwa, spring_wall.Q, spring_wall.R, method="SDP4*", x0=x0,
                           input_bounds=limits)
    assert result.success, result.message
    assert result.region.contains(x0) and result.region.binding.row.kind == "input"
    X, modes = grid_in_region(result.region, 101)
    u = np.concatenate([X[modes == i] @ result.K[i].T for i in range(2)])
    assert np.max(np.abs(u)) <= 4.0


@pytest.mark.parametrize("kwargs, match", [
    ({"method": "stabilize", "input_bounds": bemporad_morari.INPUT_BOUNDS},
     "'stabilize' normalizes"),
    ({"method": "SDP4", "x0": np.ones(2), "input_bounds": bemporad_morari.INPUT_BOUNDS,
      "region_level": 2.0}, "SDP4 certifies the level gamma"),
    ({"method": "SDP2", "region_level": 2.0}, "region_level goes with"),
    ({"method": "SDP2", "input_bounds": (np.array([0.5]), np.array([1.0]))},
     r"input 0 >= u_min has bound -0.5 <= 0 at the origin"),
])
def test_bad_constraint_arguments_are_refused(kwargs, match):
    pwa = bemporad_morari.make_system()
    with pytest.raises(MethodError, match=match):
        synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, **kwargs)


def test_successor_rows_keep_the_region_in_the_domain():
    # A tiny domain binds through the successor rows: no input limit, no state row.
    pwa = PiecewiseAffineSystem([DOUBLE_INTEGRATOR[0]], [DOUBLE_INTEGRATOR[1]],
                                cells=[box([-1.0, -1.0], [1.0, 1.0])],
                                domain=box([-1.0, -1.0], [1.0, 1.0]))
    result = synthesize_pl(pwa, np.eye(2), np.eye(1), method="SDP4", x0=np.array([0.5, 0.0]),
                           must_contain=[[0.0, 0.5]])
    assert result.success, result.message
    assert result.region.binding.row.kind == "successor"
    assert result.region.contains(np.array([0.0, 0.5]))


def test_cell_multipliers_give_the_largest_row_value_on_the_piece():
    # Lagrange duality: min_nu sqrt((a - H'nu)' W (a - H'nu)) + nu'h = max a'x over the
    # ellipsoid x' W^-1 x <= 1 within the cell; compared with a dense sampling of that piece.
    pwa = bemporad_morari.make_system()
    result = bemporad_morari.synthesize(method="SDP4", x0=np.array([9.0, 9.0]), input_bounds=None)
    constraints = RegionConstraints.from_arguments(pwa, bemporad_morari.INPUT_BOUNDS)
    with_nu = lmis_module.cell_multipliers(pwa, constraints, result.W, result.Y)
    angles = np.linspace(0.0, 2 * np.pi, 20001)
    circle = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    for i in range(2):
        L = np.linalg.cholesky(result.W[i])
        H, h = cell_region(pwa, i)
        # The ellipse (filled) and the cell's edges: the maximum is on one of their boundaries.
        t = np.linspace(0.0, 1.0, 20001)[:, None]
        pieces = np.vstack([s * circle @ L.T for s in np.linspace(0.0, 1.0, 101)]
                           + [p0 + t * (p1 - p0) for p0, p1 in polygon_edges(H, h)])
        inside = np.einsum("ka,ab,kb->k", pieces, np.linalg.inv(result.W[i]), pieces) <= 1.0
        pieces = pieces[inside & np.all(pieces @ H.T <= h + 1e-12, axis=1)]
        K = result.K[i]
        for k, (_, a_x, a_u, _) in enumerate(constraints.rows(pwa, i)):
            alpha = a_x + K.T @ a_u
            nu = with_nu.multipliers[(i, k)]
            d = alpha - H.T @ nu
            dual = np.sqrt(d @ result.W[i] @ d) + nu @ h
            sampled = np.max(pieces @ alpha)
            whole = np.sqrt(alpha @ result.W[i] @ alpha)
            assert sampled - 1e-7 * whole <= dual <= sampled + 1e-4 * whole, (i, k)
            assert dual <= whole * (1 + 1e-7)


def test_cell_multipliers_only_improve_the_constrained_optimum(monkeypatch):
    with_nu = bemporad_morari.synthesize(method="SDP4", x0=np.array([9.0, 9.0]))
    monkeypatch.setattr("pwaqr_drake.synthesis.pl.cell_multipliers",
                        lambda pwa, constraints, W, Y, level: constraints)
    without = bemporad_morari.synthesize(method="SDP4", x0=np.array([9.0, 9.0]))
    assert with_nu.success and without.success
    assert with_nu.gamma < without.gamma * (1 - 1e-3)


def test_gaps_of_the_cell_cover_are_checked_after_the_solve(monkeypatch):
    # x+ = 0.9 x + u on gapped_line: (0.2, 0.4) is in no cell.
    # The LMIs do not see the gap; the post-solve check must, and refuse x0 = 0.9, whether
    # the gap is given or found by the cover check (pwa.uncovered_pieces).
    pwa, gap = gapped_line(0.9)
    arguments = dict(method="SDP4", x0=[0.9], input_bounds=([-10.0], [10.0]))
    for gaps in ([gap], ()):
        seeing = synthesize_pl(pwa, np.eye(1), 100 * np.eye(1), gaps=gaps, **arguments)
        assert not seeing.success and seeing.law is None
        assert "see gaps in the cell cover only through multipliers" in seeing.message
    # Blind to the gap (the cover check switched off), the synthesis certifies rho = inf.
    monkeypatch.setattr(pwa, "uncovered_pieces", lambda covered=(): ())
    blind = synthesize_pl(pwa, np.eye(1), 100 * np.eye(1), **arguments)
    assert blind.success and blind.region.rho == np.inf
    expected = certified_region(blind, pwa, input_bounds=([-10.0], [10.0]), gaps=[gap]).rho
    assert seeing.region is None or seeing.region.rho == pytest.approx(expected, rel=1e-6)
    assert expected == pytest.approx(0.7126, abs=1e-3) and expected < blind.gamma


def _spring_wall_push(speed, **options):
    # A push (position) towards the wall with |u| <= 4, the state required in the region.
    x0 = np.array([speed, 0.0])
    return synthesize_pl(spring_wall.make_system(), spring_wall.Q, spring_wall.R,
                         method="SDP4*", x0=x0, must_contain=[x0],
                         input_bounds=([-4.0], [4.0]), **options)


def test_multipliers_from_continue_past_an_infeasible_first_pass():
    # Cold, the first pass at 1.5 is infeasible (every row on the whole ellipsoid of each
    # piece; measured largest cold push 1.28); seeded by certified solutions at 1.25 and
    # then 1.4 it is certified, and its exact region contains the push.
    cold = _spring_wall_push(1.5)
    assert not cold.success
    assert cold.report.passes[0].solution_result == "kInfeasibleConstraints"
    seed = _spring_wall_push(1.25)
    for speed in (1.4, 1.5):
        assert seed.success, seed.message
        seed = _spring_wall_push(speed, multipliers_from=seed)
    assert seed.success, seed.message
    assert seed.region.contains(np.array([1.5, 0.0])) and seed.region.rho >= seed.gamma
    pwa = spring_wall.make_system()
    X, modes = grid_in_region(seed.region, 101)
    u = np.concatenate([X[modes == i] @ seed.K[i].T for i in range(pwa.num_modes)])
    assert np.max(np.abs(u)) <= 4.0


def test_multipliers_from_its_own_solution_only_improve_the_optimum():
    # Seeded with its own solution the first pass is feasible there (docs/math.md).
    cold = bemporad_morari.synthesize(method="SDP4", x0=np.array([9.0, 9.0]))
    warm = bemporad_morari.synthesize(method="SDP4", x0=np.array([9.0, 9.0]),
                                      multipliers_from=cold)
    assert cold.success and warm.success
    assert warm.gamma <= cold.gamma * (1 + 1e-7)


def test_bad_multipliers_from_are_refused():
    pwa = bemporad_morari.make_system()
    cold = bemporad_morari.synthesize(method="SDP4", x0=np.array([9.0, 9.0]))
    with pytest.raises(MethodError, match="give input_bounds"):
        synthesize_pl(pwa, np.eye(2), np.eye(1), method="SDP4", x0=np.ones(2),
                      multipliers_from=cold)
    with pytest.raises(ShapeError, match="W and Y for each of the 2 modes"):
        bemporad_morari.synthesize(method="SDP4", x0=np.ones(2), multipliers_from=cold.law)
    wrong = dataclasses.replace(cold, W=(np.eye(3),) * 2)
    with pytest.raises(ShapeError, match=r"mode 0 has W of shape \(3, 3\) and Y of shape "
                                         r"\(1, 2\); this system needs \(2, 2\) and \(1, 2\)"):
        bemporad_morari.synthesize(method="SDP4", x0=np.ones(2), multipliers_from=wrong)
    indefinite = dataclasses.replace(cold, W=(np.eye(2), -np.eye(2)))
    with pytest.raises(ModelError, match="W of mode 1 is not positive definite"):
        bemporad_morari.synthesize(method="SDP4", x0=np.ones(2), multipliers_from=indefinite)


def test_gap_rows_keep_successors_out_of_a_gap(monkeypatch):
    # The system of the test above with R = 3: blind to the gap, the controller's exact
    # region with the gap is far below its gamma; seeing it (recentred pass, the row
    # "x+ < 0.2" of the gap aggregated with "x+ <= 0.4" and the cell's facets) mode 1 jumps
    # over the gap (x+ = (0.9 + K_1) x <= 0.2 on its piece) and x0 = 0.9 is certified. The
    # gap is seen whether given or found by the cover check (pwa.uncovered_pieces).
    pwa, gap = gapped_line(0.9)
    limits = ([-10.0], [10.0])
    arguments = dict(method="SDP4", x0=[0.9], input_bounds=limits)
    found = synthesize_pl(pwa, np.eye(1), 3 * np.eye(1), **arguments)
    assert found.success and found.region.rho >= found.gamma
    seeing = synthesize_pl(pwa, np.eye(1), 3 * np.eye(1), gaps=[gap], **arguments)
    assert seeing.success, seeing.message
    with monkeypatch.context() as patch:
        patch.setattr(pwa, "uncovered_pieces", lambda covered=(): ())
        blind = synthesize_pl(pwa, np.eye(1), 3 * np.eye(1), **arguments)
        blind_region = certified_region(blind, pwa, input_bounds=limits, gaps=[gap])
    assert blind.success and blind_region.rho < 0.5 * blind.gamma
    assert seeing.region.rho >= seeing.gamma and seeing.region.contains(np.array([0.9]))
    # Brute force: every grid state of the region steps outside the gap and stays inside.
    X = np.linspace(-1.0, 1.0, 4001)[:, None]
    inside = np.array([seeing.region.contains(x) for x in X])
    successors = np.array([pwa.step(x, seeing.law(x)) for x in X[inside]])
    assert inside.sum() > 1000
    assert not np.any((successors > 0.2) & (successors < 0.4))
    assert all(seeing.region.contains(x) for x in successors)
