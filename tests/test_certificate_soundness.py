"""Soundness of the certificate: no tolerance certifies an unstable loop, the cell cover is
checked, near misses are polished, and bad options are refused (issue 18, items 4, 5, 9, 10)."""

import re

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import (CertificateOptions, GainCertificateOptions, MismatchError, ModelError,
                         OptionError, OutsideDomainError, PiecewiseAffineControlLaw,
                         PiecewiseAffineSystem, PWASynthesisOptions, box, certified_region,
                         certify, certify_gains, synthesize_local, synthesize_pl)
from pwaqr_drake.model.cover import uncovered_pieces
from pwaqr_drake.systems import spring_wall

LINE = HPolyhedron.MakeBox([-1.0], [1.0])


def line(a):
    return PiecewiseAffineSystem([np.array([[a]])], [np.array([[1.0]])], [np.zeros(1)], [LINE],
                                 LINE)


@pytest.mark.parametrize("growth", [1e-7, 1e-6, 5e-7, 1e-9, 1e-11])
def test_no_stage_cost_does_not_certify_a_growing_loop(growth):
    # x+ = (1 + growth) x with Q = 0, K = 0: V = p x^2 grows by (2 growth) V, within the
    # relative tolerance 1e-6 of the decrease check; only the strict-decrease rule refuses it.
    result = certify_gains(line(1.0 + growth), [np.zeros((1, 1))], np.zeros((1, 1)), np.eye(1))
    assert not result.success
    assert "not strictly negative" in result.message


def test_zero_state_cost_certifies_stabilizing_gains_only():
    # Q = 0, R = 1: stabilizing gains still get a certificate, and the certified loop
    # contracts (independent check: the closed-loop spectral radius, and V decreasing
    # strictly at random states). The 1-D closed loop scaled to spectral radius 1 + 1e-7,
    # with no control, is refused (on main it was certified).
    systems = [(np.array([[2.0]]), np.array([[1.0]])),
               (np.array([[1.1, 1.0], [0.0, 0.9]]), np.array([[0.0], [1.0]]))]
    for A, B in systems:
        n = A.shape[0]
        pwa = PiecewiseAffineSystem.from_linear(A, B)
        Q, R = np.zeros((n, n)), np.eye(1)
        for result in (synthesize_pl(pwa, Q, R, method="SDP1", x0=np.ones(n)),
                       synthesize_pl(pwa, Q, R, method="SDP3")):
            assert result.success, result.message
            closed = A + B @ result.K[0]
            assert max(abs(np.linalg.eigvals(closed))) < 1.0
            P = result.P[0]
            x = np.random.default_rng(0).normal(size=(200, n))
            assert np.all(np.einsum("ki,ij,kj->k", x @ closed.T, P, x @ closed.T)
                          < np.einsum("ki,ij,kj->k", x, P, x))
            if n == 1:
                grown = line(float(closed[0, 0]) * (1 + 1e-7) / abs(closed[0, 0]))
                assert not certify_gains(grown, [np.zeros((1, 1))], Q, R).success


# --- item 5: the cell cover -------------------------------------------------------------

SQUARE = HPolyhedron.MakeBox([-1.0, -1.0], [1.0, 1.0])
DRIFT = np.array([[1.0, 0.2], [0.0, 1.0]])
PUSH = np.array([[0.0], [0.2]])


def halfplanes(*rows):
    """Cells of SQUARE: each row (a, b) is the cell {a'x <= b} within the square."""
    return [HPolyhedron(np.array([a], dtype=float), np.array([b], dtype=float)).Intersection(
        SQUARE) for a, b in rows]


def test_a_gap_in_the_cover_bounds_the_certified_region():
    # The cells x_1 <= 0.3 and x_1 >= 0.5 leave the strip 0.3 < x_1 < 0.5 in no cell. On
    # main the region ignored it (783 of 13054 grid states of the region stepped into it).
    cells = halfplanes(([1.0, 0.0], 0.3), ([-1.0, 0.0], -0.5))
    pwa = PiecewiseAffineSystem([DRIFT] * 2, [PUSH] * 2, cells=cells, domain=SQUARE)
    (H, h), = pwa.uncovered_pieces()
    assert np.all(H @ [0.4, 0.9] <= h) and not np.all(H @ [0.2, 0.0] <= h)
    result = synthesize_pl(pwa, np.eye(2), np.eye(1), method="SDP2",
                           input_bounds=([-1.0], [1.0]))
    assert result.success, result.message
    grid = np.linspace(-1.0, 1.0, 121)
    states = np.array([[a, b] for a in grid for b in grid])
    inside = states[[result.region.contains(x) for x in states]]
    assert len(inside) > 500
    successors = np.array([pwa.step(x, result.law(x)) for x in inside])
    assert not np.any((successors[:, 0] > 0.3 + 1e-9) & (successors[:, 0] < 0.5 - 1e-9))


def test_results_record_the_given_gaps_and_regions_add_the_uncovered_ones():
    # The synthesis saw the strip 0.3 < x_1 < 0.5 through the cover check, not as a given gap:
    # a region computed with the strip given (or not) is the same, and is bounded by it.
    cells = halfplanes(([1.0, 0.0], 0.3), ([-1.0, 0.0], -0.5))
    pwa = PiecewiseAffineSystem([DRIFT] * 2, [PUSH] * 2, cells=cells, domain=SQUARE)
    bounds = ([-1.0], [1.0])
    result = synthesize_pl(pwa, np.eye(2), np.eye(1), method="SDP2", input_bounds=bounds)
    assert result.success, result.message
    wider = ((np.array([[-1.0, 0.0], [1.0, 0.0]]), np.array([-0.25, 0.55])),)
    assert pwa.uncovered_pieces(wider) == ()
    blind = certified_region(result, pwa, input_bounds=bounds)
    given = certified_region(result, pwa, input_bounds=bounds, gaps=wider)
    assert blind.rho == pytest.approx(result.region.rho, rel=1e-9)
    assert 0.0 < given.rho <= blind.rho
    grid = np.linspace(-1.0, 1.0, 81)
    inside = [x for x in (np.array([a, b]) for a in grid for b in grid) if blind.contains(x)]
    successors = np.array([pwa.step(x, result.law(x)) for x in inside])
    assert len(inside) > 200
    assert not np.any((successors[:, 0] > 0.3 + 1e-9) & (successors[:, 0] < 0.5 - 1e-9))
    # A gap given to the synthesis must be given to the region too.
    extra = ((np.array([[0.0, 1.0]]), np.array([-0.9])),)
    seeing = synthesize_pl(pwa, np.eye(2), np.eye(1), method="SDP2", input_bounds=bounds,
                           gaps=extra)
    with pytest.raises(MismatchError, match="gap 0 of the synthesis is not among the given"):
        certified_region(seeing, pwa, input_bounds=bounds)


def test_overlapping_cells_are_refused_with_a_point_in_both():
    cells = halfplanes(([1.0, 0.0], 0.5), ([-1.0, 0.0], -0.3))
    with pytest.raises(ModelError, match="cells 0 and 1 overlap") as raised:
        PiecewiseAffineSystem([DRIFT] * 2, [PUSH] * 2, cells=cells, domain=SQUARE)
    point = np.array([float(v) for v in
                      re.search(r"state \[([^\]]*)\]", str(raised.value)).group(1).split()])
    for cell in cells:
        assert np.all(cell.A() @ point < cell.b())


def test_cells_sharing_a_boundary_neither_overlap_nor_leave_a_gap():
    cells = halfplanes(([1.0, 0.0], 0.3), ([-1.0, 0.0], -0.3))
    pwa = PiecewiseAffineSystem([DRIFT] * 2, [PUSH] * 2, cells=cells, domain=SQUARE)
    assert pwa.uncovered_pieces() == ()


def test_the_cover_of_the_box_valkyrie_is_its_cone_gaps():
    # The pieces the cover check finds lie in the model's own cone gaps, and nothing of the
    # domain is left once those are subtracted as well.
    from pwaqr_drake.systems.box_valkyrie import BoxValkyrieParameters, cone_gaps, make_system
    pwa = make_system()
    gaps = cone_gaps(BoxValkyrieParameters())
    pieces = pwa.uncovered_pieces()
    assert pieces and pwa.uncovered_pieces(gaps) == ()
    for H, h in pieces:
        piece = HPolyhedron(np.vstack([H, pwa.domain.A()]), np.concatenate([h, pwa.domain.b()]))
        assert uncovered_pieces(piece, [HPolyhedron(*gap) for gap in gaps]) == ()


def test_the_cover_check_stops_at_its_lp_limit():
    cells = halfplanes(([1.0, 0.0], 0.3), ([-1.0, 0.0], -0.5))
    with pytest.raises(ModelError, match="more than 3 LPs"):
        uncovered_pieces(SQUARE, cells, limit=3)


# --- item 9: a near miss of the certificate is polished -------------------------------

def test_a_near_miss_of_sdp1_star_is_polished_and_holds_by_sampling():
    # Well scaled, the first pass is not recentred; Clarabel stops AlmostSolved and the
    # certificate misses by 65 tolerances (worst pair margin 6.5e-5). On main: a failure.
    pwa = spring_wall.make_system()
    Q, R = spring_wall.Q, spring_wall.R
    result = synthesize_pl(pwa, Q, R, method="SDP1*", x0=np.array([-0.6168, 0.6047]))
    assert result.success, result.message
    assert [p.kind for p in result.report.passes] == ["first", "polish"]
    assert result.certificate.passed and result.certificate.worst_pair_margin <= 1e-6
    # Independently: V(x+) - V(x) + x'Qx + u'Ru <= 1e-6 (|V(x+)| + V(x) + l) at states
    # drawn in each cell, stepped with the system's own matrices.
    rng = np.random.default_rng(3)
    states = rng.uniform(-1.0, 1.0, size=(20000, 2)) * 2.0
    modes = pwa.modes_of(states)
    checked = 0
    for x, i in zip(states, modes):
        if i < 0:
            continue
        u = result.K[i] @ x
        successor = pwa.A[i] @ x + pwa.B[i] @ u + pwa.c[i]
        j = pwa.modes_of(successor[None])[0]
        if j < 0:
            continue
        now, after = x @ result.P[i] @ x, successor @ result.P[j] @ successor
        stage = x @ Q @ x + u @ R @ u
        assert after - now + stage <= 1e-6 * (abs(after) + now + stage), (x, i, j)
        checked += 1
    assert checked > 1000


def test_a_near_miss_that_survives_the_polish_says_what_to_try(monkeypatch):
    import pwaqr_drake.synthesis.pl as synthesis
    # Make the polish ineffective (it returns its input unsolved): the message advises.
    monkeypatch.setattr(synthesis, "_recentre", lambda passes, problem, solved, kind:
                        (solved, False))
    result = synthesize_pl(spring_wall.make_system(), spring_wall.Q, spring_wall.R,
                           method="SDP1*", x0=np.array([-0.6168, 0.6047]))
    assert not result.success and "try precondition=False" in result.message


# --- item 10: options are checked, nothing untyped escapes ----------------------------

@pytest.mark.parametrize("options", [
    dict(tolerance="1e-6"), dict(tolerance=np.inf),
    dict(refine="no"),
    dict(input_bounds=([-5.0], [5.0]), region_level="1"),
    dict(input_bounds=([-5.0], [5.0]), region_level=np.inf),
])
def test_synthesize_pl_refuses_bad_options(options):
    with pytest.raises(OptionError):
        synthesize_pl(line(1.2), np.eye(1), np.eye(1), **options)


def test_verbose_is_a_flag_or_a_number_of_seconds(capsys):
    for verbose in (False, True, 0.5, 2):
        assert synthesize_pl(line(1.2), np.eye(1), np.eye(1), verbose=verbose).success
    for verbose in ("yes", -1.0, np.nan):
        with pytest.raises(OptionError, match="verbose"):
            synthesize_pl(line(1.2), np.eye(1), np.eye(1), verbose=verbose)


@pytest.mark.parametrize("options", [
    dict(max_iterations=-1), dict(max_iterations="3"), dict(max_iterations=2.0),
    dict(rtol=np.nan), dict(rtol="1e-6"), dict(anneal="yes"),
    dict(certificate={"tolerance": np.inf}),
])
def test_synthesize_local_refuses_bad_options(options):
    with pytest.raises(OptionError):
        synthesize_local(line(1.2), np.eye(1), np.eye(1), **options)


def test_certify_gains_checks_its_certificate_options_before_the_solve():
    with pytest.raises(OptionError, match="tolerance"):
        certify_gains(line(0.5), [np.zeros((1, 1))], np.eye(1), np.eye(1),
                      certificate=CertificateOptions(tolerance=np.inf))


@pytest.mark.parametrize("flat", [dict(tolerance=1e-6), dict(samples_per_cell=10), dict(seed=1)])
def test_certify_gains_refuses_the_old_flat_certificate_keywords(flat):
    # The certificate's settings live in certify_gains's options, as in the other syntheses;
    # the error names the keyword and where it goes.
    name = next(iter(flat))
    with pytest.raises(OptionError, match=rf"unknown option\(s\) '{name}'.*certificate="):
        certify_gains(line(0.5), [np.zeros((1, 1))], np.eye(1), np.eye(1), **flat)


def test_certify_gains_reads_its_settings_from_options_and_overrides():
    # A stable line, u = 0: the certificate is P = 1 / (1 - a^2) (the Lyapunov equation).
    options = GainCertificateOptions(certificate=CertificateOptions(samples_per_cell=7, seed=3))
    result = certify_gains(line(0.5), [np.zeros((1, 1))], np.eye(1), np.eye(1), options=options)
    assert result.success and result.P[0][0, 0] == pytest.approx(1 / 0.75, rel=1e-5)
    with pytest.raises(OptionError, match="options must be a GainCertificateOptions"):
        certify_gains(line(0.5), [np.zeros((1, 1))], np.eye(1), np.eye(1),
                      options=CertificateOptions())
    with pytest.raises(OptionError, match="solver_options must be a dict"):
        certify_gains(line(0.5), [np.zeros((1, 1))], np.eye(1), np.eye(1), options=options,
                      solver_options=[1])


@pytest.mark.parametrize("options", [
    dict(max_iterations="3"), dict(max_iterations=True), dict(points_per_cell=2.0),
    dict(seed=-1), dict(affine="no"), dict(rtol=np.inf),
])
def test_pwa_synthesis_options_refuse_bad_values(options):
    with pytest.raises(OptionError):
        PWASynthesisOptions(**options)


@pytest.mark.parametrize("options", [
    dict(tolerance="1e-6"), dict(tolerance=np.inf), dict(strict="no"),
    dict(sample_radius=np.inf), dict(convergence_tolerance="1e-6"),
])
def test_certificate_options_refuse_bad_values(options):
    with pytest.raises(OptionError):
        CertificateOptions(**options)


@pytest.mark.parametrize("settings, match", [
    ({"bogus": 1}, "unknown Clarabel setting 'bogus'; valid settings: .*max_iter"),
    ({"max_iter": "abc"}, "'max_iter' must be an integer"),
    ({"max_iter": 3.5}, "'max_iter' must be an integer"),
    ({"max_iter": -1}, "'max_iter' must be an integer >= 0"),
    ({"tol_gap_abs": -1e-8}, "'tol_gap_abs' must be a real number >= 0"),
    ({"verbose": "yes"}, "'verbose'"),
    ({"direct_solve_method": "bogus"}, "Clarabel refused its settings"),
])
def test_bad_clarabel_settings_are_refused_by_name(settings, match):
    with pytest.raises(OptionError, match=match):
        synthesize_pl(line(1.2), np.eye(1), np.eye(1), solver_options=settings)


def test_certify_with_non_finite_values_fails_instead_of_raising():
    pwa = line(0.5)
    law = PiecewiseAffineControlLaw(pwa, [np.zeros((1, 1))])
    certificate = certify(pwa, (np.eye(1),), (np.eye(1),), law, [np.full((1, 1), np.nan)],
                          pwa.all_transitions())
    assert not certificate.passed and "non-finite" in certificate.summary()


def test_taylor_pwa_refuses_a_time_step_that_is_not_a_number():
    from pwaqr_drake import taylor_pwa
    from pwaqr_drake.model.polyhedra import whole_space
    from pwaqr_drake.systems import cartpole
    plant = cartpole.make_plant()
    origin = cartpole.upright_operating_point()
    with pytest.raises(ModelError, match="time_step"):
        taylor_pwa(plant, [origin], [whole_space(4)], origin, "0.01",
                   input_port=plant.get_actuation_input_port())


def test_an_empty_known_gap_covers_nothing():
    # A known gap with the row 0'x <= -1 is empty: subtracting it must leave the real gap.
    cells = halfplanes(([1.0, 0.0], 0.3), ([-1.0, 0.0], -0.5))
    empty = (np.array([[0.0, 0.0]]), np.array([-1.0]))
    assert len(uncovered_pieces(SQUARE, cells, covered=[empty])) == 1


def test_a_strip_thinner_than_the_overlap_tolerance_is_still_a_gap():
    # Cells x_1 >= 1e-6 and x_1 <= 0 of a 20 x 20 square: mode_of finds no cell for
    # x_1 = 4e-7, so the cover check must report the strip (with the overlap tolerance,
    # 1e-7 of the scale 10, it did not, and a certified region stepped into it).

    cells = [box([1e-6, -10.0], [10.0, 10.0]), box([-10.0, -10.0], [0.0, 10.0])]
    pwa = PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2, cells=cells,
                                domain=box([-10.0, -10.0], [10.0, 10.0]))
    (H, h), = pwa.uncovered_pieces()
    assert np.all(H @ [4e-7, 3.0] <= h) and not np.all(H @ [2e-6, 3.0] <= h + 1e-12)
    with pytest.raises(OutsideDomainError):
        pwa.mode_of(np.array([4e-7, 3.0]))


def test_an_unconstrained_result_on_a_cover_with_a_gap_is_certified_on_its_region(tmp_path):
    # Cells [-5, -1] and [-0.5, 5] of [-5, 5]: (-1, -0.5) lies in no cell. Without
    # constraints the result had no region, and x = -1.88 stepped into the gap.
    pwa = PiecewiseAffineSystem([np.array([[1.1]]), np.array([[0.9]])], [np.eye(1)] * 2,
                                cells=[box([-5.0], [-1.0]), box([-0.5], [5.0])],
                                domain=box([-5.0], [5.0]))
    result = synthesize_pl(pwa, np.eye(1), np.eye(1))
    assert result.success and result.region is not None, result.message
    states = [np.array([x]) for x in np.linspace(-5.0, 5.0, 4001)]
    inside = [x for x in states if result.region.contains(x)]
    assert 500 < len(inside) < len(states)
    for x in inside:
        successor = pwa.step(x, result.law(x))
        assert not -1.0 < successor[0] < -0.5 and result.region.contains(successor)
    outside = next(x for x in states if not result.region.contains(x) and not -1.0 < x[0] < -0.5)
    with pytest.raises(OutsideDomainError, match="outside the certified region"):
        result.cost_bound(outside)
    # The saved result keeps the region, so a bound from outside it is refused after a load.
    from pwaqr_drake.result_file import load_result, save_result
    path = tmp_path / "gap.npz"
    save_result(path, result)
    saved = load_result(path)
    assert saved.cost_bound(pwa, inside[0]) == pytest.approx(result.cost_bound(inside[0]))
    with pytest.raises(OutsideDomainError, match="outside the certified region"):
        saved.cost_bound(pwa, outside)


def test_inputs_in_other_units_certify_the_same_region():
    # u' = 1e6 u: B / 1e6, R / 1e12, bounds x 1e6. Before, R = 1e-12 was refused as not
    # positive definite (an absolute eigenvalue threshold).
    from pwaqr_drake.systems import bemporad_morari as bm
    pwa, t = bm.make_system(), 1e6
    scaled = PiecewiseAffineSystem(list(pwa.A), [B / t for B in pwa.B], cells=pwa.cells,
                                   domain=pwa.domain)
    original = synthesize_pl(pwa, bm.Q, bm.R, input_bounds=bm.INPUT_BOUNDS)
    other = synthesize_pl(scaled, bm.Q, bm.R / t**2,
                          input_bounds=(bm.INPUT_BOUNDS[0] * t, bm.INPUT_BOUNDS[1] * t))
    assert original.success and other.success, other.message
    assert other.region.rho == pytest.approx(original.region.rho, rel=1e-4)
