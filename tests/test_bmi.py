"""PWA controllers with full-form PWQ Lyapunov functions (Section IV, (26)-(29))."""

import numpy as np
import pytest
from conftest import dare_gain

from pwaqr_drake import (CertificateOptions, MethodError, OptionError, PiecewiseAffineSystem,
                         PWASynthesisOptions, ShapeError, box, synthesize_pl)
from pwaqr_drake.analysis.certificate import decrease_matrix
from pwaqr_drake.analysis.evaluation import initial_states_in_box, run_closed_loop
from pwaqr_drake.model.control import PiecewiseAffineControlLaw
from pwaqr_drake.synthesis.options import pwa_synthesis_options
from pwaqr_drake.synthesis.pwa_bmi import synthesize_pwa
from pwaqr_drake.synthesis.pwa_certificate import (cell_facets, certify_pwa, facet_choices,
                                                   minimizer_facets, printed_29_block)
from pwaqr_drake.systems import pendulum_wall, spring_wall

SYSTEMS = {"spring_wall": spring_wall, "pendulum_wall": pendulum_wall}


@pytest.fixture(scope="module", params=sorted(SYSTEMS))
def solved(request):
    module = SYSTEMS[request.param]
    pwa = module.make_system()
    return module, pwa, synthesize_pwa(pwa, module.Q, module.R)


def random_pair(rng, n, m, slack):
    """A random pair whose P-space matrix -M of (28) is ``slack`` (given), with the data."""
    A, B, c = rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=n)
    K, b = rng.normal(size=(m, n)), rng.normal(size=m)
    G = rng.normal(size=(n, n))
    P_j, q_j, r_j = G @ G.T + np.eye(n), rng.normal(size=n), float(rng.normal())
    Q, R = np.diag(rng.uniform(0, 2, n)), np.eye(m) * rng.uniform(0.5, 2)
    # Choose V_i so that -M = slack: [P_i q_i; q_i' r_i] = step' V_j step + stage + slack.
    step = np.vstack([np.hstack([A + B @ K, (B @ b + c)[:, None]]), np.eye(n + 1)[-1]])
    lift = np.eye(n + 1)[:n]
    control = np.hstack([K, b[:, None]])
    Vj = np.block([[P_j, q_j[:, None]], [q_j[None, :], np.array([[r_j]])]])
    Vi = step.T @ Vj @ step + lift.T @ Q @ lift + control.T @ R @ control + slack
    return dict(A=A, B=B, c=c, K=K, b=b, P_i=Vi[:n, :n], q_i=Vi[:n, n], r_i=Vi[n, n],
                P_j=P_j, q_j=q_j, r_j=r_j, Q=Q, R=R)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_printed_29_block_is_psd_exactly_when_28_holds_on_all_of_rn(sign):
    # Independent reference: -M = slack by construction; (29) must be PSD iff slack >= 0.
    rng = np.random.default_rng(29)
    for _ in range(50):
        n, m = int(rng.integers(1, 5)), int(rng.integers(1, 3))
        D = rng.normal(size=(n + 1, n + 1))
        slack = D @ D.T + 1e-3 * np.eye(n + 1)
        if sign < 0:       # one negative direction makes (28) fail somewhere in R^n
            v = rng.normal(size=n + 1)
            slack -= (1.0 + v @ slack @ v / (v @ v)) * np.outer(v, v) / (v @ v)
        data = random_pair(rng, n, m, slack)
        M, _ = decrease_matrix(data["A"], data["B"], data["c"], data["K"], data["b"],
                               data["P_i"], data["P_j"], data["Q"], data["R"],
                               data["q_i"], data["q_j"], data["r_i"], data["r_j"])
        np.testing.assert_allclose(-M, slack, atol=1e-9 * np.abs(slack).max() * 100)
        if np.min(np.linalg.eigvalsh(data["P_i"])) <= 0:
            continue                # W_i = P_i^{-1} must exist for (29)
        W_i, W_j = np.linalg.inv(data["P_i"]), np.linalg.inv(data["P_j"])
        block = printed_29_block(data["A"], data["B"], data["c"], W_i, W_j, data["K"] @ W_i,
                                 data["b"], data["q_i"], data["q_j"], data["r_i"], data["r_j"],
                                 data["Q"], data["R"])
        assert (np.min(np.linalg.eigvalsh(block)) >= -1e-9) == (sign > 0)


def test_printed_29_is_infeasible_for_the_spring_wall_and_the_cell_terms_fix_it(solved):
    module, pwa, result = solved
    printed = synthesize_pwa(pwa, module.Q, module.R, cell_bounds=False, start=result.start)
    assert not printed.success and printed.law is None
    assert "first V-step is infeasible" in printed.message and "printed (29)" in printed.message
    assert result.success, result.message
    # At the certified solution, the printed (29) (all x) fails for the wall's self-loop.
    assert result.certificate.printed_29[(1, 1)] < -1e-3


def test_cell_facets_drop_redundant_rows_and_facet_choices_enumerate_the_product():
    # Cell 1 is p >= 1 written twice and with a redundant p >= 0; the domain adds |x| <= 3.
    cells = [box([-3.0, -3.0], [1.0, 3.0]),
             box([1.0, -3.0], [3.0, 3.0]).Intersection(box([0.0, -5.0], [5.0, 5.0]))]
    pwa = PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2, cells=cells,
                                domain=box([-3.0, -3.0], [3.0, 3.0]))
    facets = cell_facets(pwa)
    H, h = facets[1]
    assert len(h) == 4                          # the box [1, 3] x [-3, 3], nothing else
    assert {tuple(np.round(np.append(row, bound), 9)) for row, bound in zip(H, h)} == {
        (1, 0, 3), (-1, 0, -1), (0, 1, 3), (0, -1, 3)}
    choices = list(facet_choices(pwa))
    assert choices == [{1: (k,)} for k in range(4)]


def test_minimizer_facets_are_the_papers_third_inequality():
    rng = np.random.default_rng(5)
    H = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    h = np.array([-1.0, 3.0, 2.0, 2.0])          # 1 <= p <= 3, |v| <= 2
    E, e = -H, -h
    for _ in range(100):
        G = rng.normal(size=(2, 2))
        P, q = G @ G.T + 0.1 * np.eye(2), rng.normal(scale=5, size=2)
        W = np.linalg.inv(P)
        expected = tuple(int(k) for k in np.flatnonzero(E @ W @ q + e > 1e-9))
        assert minimizer_facets(H, h, P, q) == expected


def test_the_all_facets_positivity_dominates_every_choice_of_h():
    pwa = spring_wall.make_system()
    start = synthesize_pl(pwa, spring_wall.Q, spring_wall.R, method="SDP2*")
    best = synthesize_pwa(pwa, spring_wall.Q, spring_wall.R, start=start, max_iterations=1)
    assert best.success, best.message
    for choice in facet_choices(pwa):
        single = synthesize_pwa(pwa, spring_wall.Q, spring_wall.R, start=start,
                                positivity_facets=choice, max_iterations=0)
        first_v = [e for e in single.iterations if e.step == "V"][0]
        assert best.iterations[1].objective <= first_v.objective * (1 + 1e-7)


def test_known_answer_a_linear_system_cut_into_cells_gives_back_lqr():
    # Zero stiffness: both modes are the free double integrator (c = 0). SDP2 = DARE, and no
    # certificate can bound the cost below the optimal x'P x, so q = 0, b = 0 must remain
    # optimal and the controller's cost equal SDP2's.
    pwa = spring_wall.make_system(spring_wall.SpringWallParameters(stiffness=0.0))
    assert pwa.is_linear and pwa.other_modes == (1,)
    result = synthesize_pwa(pwa, spring_wall.Q, spring_wall.R)
    assert result.success, result.message
    assert result.start.method == "SDP2"
    _, P_lqr = dare_gain(pwa.A[0], pwa.B[0], spring_wall.Q, spring_wall.R)
    states = initial_states_in_box([-1.5, -3.0], [1.5, 3.0], 20, seed=1)
    ours = run_closed_loop(pwa, result.law, states, 400, spring_wall.Q, spring_wall.R)
    sdp2 = run_closed_loop(pwa, result.start.law, states, 400, spring_wall.Q,
                           spring_wall.R)
    assert np.all(np.isfinite(ours.costs)) and np.all(ours.costs <= sdp2.costs * (1 + 1e-6))
    for x0 in result.objective_points:
        assert result.cost_bound(x0) == pytest.approx(x0 @ P_lqr @ x0, rel=1e-6)
    assert np.linalg.norm(result.q[1]) < 1e-6 * np.linalg.norm(result.P[1])
    assert all(not np.any(b) for b in result.b)


def test_contact_systems_certified_and_tighter_than_sdp2_star(solved):
    module, pwa, result = solved
    assert result.success, result.message
    certificate = result.certificate
    assert certificate.decrease.worst_pair_margin <= 1e-6
    assert all(value > 0 for value in certificate.cell_minima.values())
    assert certificate.sampled_minimum > 0 and certificate.origin_value == 0.0
    assert len(certificate.cost_checks) >= 15
    assert all(cost <= bound * (1 + 1e-6) for cost, bound in certificate.cost_checks)
    assert np.any(result.q[1]) and np.any(result.b[1]) and not np.any(result.b[0])
    objectives = [e.objective for e in result.iterations if e.step in ("start", "V")]
    assert all(b <= a * (1 + 1e-7) for a, b in zip(objectives, objectives[1:]))
    assert objectives[-1] < 0.8 * objectives[0]     # measured: -37% (spring), -35% (pendulum)
    for x0 in result.objective_points:
        assert result.cost_bound(x0) <= result.start.cost_bound(x0) * (1 + 1e-6) or \
            pwa.mode_of(x0) == 0


def test_affine_false_is_a_pl_controller_from_the_same_alternation():
    pwa = spring_wall.make_system()
    full = synthesize_pwa(pwa, spring_wall.Q, spring_wall.R)
    plain = synthesize_pwa(pwa, spring_wall.Q, spring_wall.R, affine=False, start=full.start)
    assert plain.success, plain.message
    assert all(not np.any(v) for v in plain.q + plain.b) and not any(plain.r)
    assert full.iterations[-1].objective < plain.iterations[-1].objective


def test_each_certificate_check_fails_on_its_own_defect(solved):
    module, pwa, result = solved
    Q, R = pwa.per_mode_costs(module.Q, module.R)
    args = dict(transitions=result.transitions, sprocedure=result.sprocedure,
                facets=result.facets, check_states=result.objective_points[:5])

    def check(K=None, b=None, P=None, q=None, r=None):
        law = PiecewiseAffineControlLaw(pwa, K or result.K, b or result.b)
        return certify_pwa(pwa, Q, R, law, P or result.P, q or result.q,
                           r if r is not None else result.r, **args)

    assert check().passed
    worse_gain = [k * 1.3 for k in result.K]
    assert any("decrease" in f for f in check(K=worse_gain).failures)
    negative = list(result.r)
    negative[1] = -1e4
    failures = check(r=negative).failures
    assert any("V is negative on cell 1" in f for f in failures)
    assert any("not positive on sampled states" in f for f in failures)
    q = list(result.q)
    q[0] = np.ones(pwa.num_states)
    assert any("contains the origin" in f for f in check(q=q).failures)
    halved = [0.5 * p for p in result.P], [0.5 * v for v in result.q], [0.5 * v for v in result.r]
    assert any("> V(x0)" in f for f in check(P=halved[0], q=halved[1], r=halved[2]).failures)


def test_cell_minimum_is_exact_against_a_grid(solved):
    _, pwa, result = solved
    H, h = result.facets[1]
    # The wall cell is a box: its facets are +-p and +-v rows.
    low, high = -h[H[:, 0] < -0.5][0], h[H[:, 0] > 0.5][0]
    vlow, vhigh = -h[H[:, 1] < -0.5][0], h[H[:, 1] > 0.5][0]
    grid = np.stack(np.meshgrid(np.linspace(low, high, 301), np.linspace(vlow, vhigh, 301)),
                    axis=-1).reshape(-1, 2)
    values = np.einsum("ka,ab,kb->k", grid, result.P[1], grid) + 2 * grid @ result.q[1] + result.r[1]
    assert result.certificate.cell_minima[1] <= values.min() + 1e-9
    assert result.certificate.cell_minima[1] >= values.min() - 1e-2 * abs(values.min())


def test_bad_inputs_raise_our_errors():
    pwa = spring_wall.make_system()
    Q, R = spring_wall.Q, spring_wall.R
    with pytest.raises(ShapeError, match="objective_points"):
        synthesize_pwa(pwa, Q, R, objective_points=np.ones((3, 5)))
    with pytest.raises(ShapeError, match="check_states"):
        synthesize_pwa(pwa, Q, R, check_states=np.ones(3))
    with pytest.raises(ShapeError, match="not in I1"):
        synthesize_pwa(pwa, Q, R, positivity_facets={0: (0,)})
    with pytest.raises(ShapeError, match="nonempty subset"):
        synthesize_pwa(pwa, Q, R, positivity_facets={1: (7,)})
    failed = synthesize_pl(spring_wall.make_system(spring_wall.SpringWallParameters(
        stiffness=1e4)), Q, R, method="SDP2*")
    with pytest.raises(MethodError, match="certified PLSynthesisResult"):
        synthesize_pwa(pwa, Q, R, start=failed)
    # Not a synthesis result at all: named, not guessed at by attribute.
    with pytest.raises(MethodError, match="start must be a PLSynthesisResult; got dict"):
        synthesize_pwa(pwa, Q, R, start={"law": failed.law})
    result = synthesize_pwa(pwa, Q, R, cell_bounds=False)
    with pytest.raises(MethodError, match="no certified controller"):
        result.cost_bound(np.zeros(2))


def one_mode_loop(a_closed, Q, x0=(1.0,)):
    """``x+ = x + u`` with ``u = (a_closed - 1) x`` on R, and its exact ``V = p x^2``."""
    pwa = PiecewiseAffineSystem.from_linear(np.eye(1), np.eye(1))
    k = a_closed - 1.0
    law = PiecewiseAffineControlLaw(pwa, [np.array([[k]])])
    Q, R = (np.array([[Q]]),), (np.eye(1),)
    p = (Q[0][0, 0] + k * k) / (1.0 - a_closed ** 2) if a_closed < 1 else 1.0
    return pwa, law, Q, R, [np.array([[p]])], [np.zeros(1)], [0.0], np.array([x0])


def test_a_slowly_converging_loop_is_not_reported_as_divergent():
    # x+ = 0.999 x: after 400 steps |x| = 0.67 |x0|; |x| <= 1e-6 takes 13809 steps.
    pwa, law, Q, R, P, q, r, states = one_mode_loop(0.999, 1e-3)
    facets = cell_facets(pwa)
    full = certify_pwa(pwa, Q, R, law, P, q, r, ((0, 0),), {}, facets, states)
    assert full.passed and full.unconverged == 0
    (cost, bound), = full.cost_checks
    assert bound == pytest.approx(P[0][0, 0]) and cost == pytest.approx(bound, rel=1e-9)
    short = certify_pwa(pwa, Q, R, law, P, q, r, ((0, 0),), {}, facets, states, max_steps=400)
    assert short.passed and short.unconverged == 1 and not short.cost_checks
    assert "1 runs still decreasing at the step cap" in short.summary()


def test_a_loop_that_does_not_converge_fails_the_cost_check():
    # x+ = x with Q = 0: V = x^2 does not increase and the cost is 0 <= V, but x stays put.
    pwa, law, Q, R, P, q, r, states = one_mode_loop(1.0, 0.0)
    result = certify_pwa(pwa, Q, R, law, P, q, r, ((0, 0),), {}, cell_facets(pwa), states,
                         CertificateOptions(max_steps=50))
    assert ("the run from [1.] is not converging: |x| = 1 after 25 steps and 1 after 50"
            in result.failures)
    # With no stage cost the decrease check itself asks for strict decrease, and x+ = x
    # has none.
    assert any("not strictly negative" in failure for failure in result.failures)


def test_options_take_keyword_overrides_of_their_fields():
    options = pwa_synthesis_options(seed=2, affine=False,
                                    certificate=CertificateOptions(samples_per_cell=7))
    assert (options.affine, options.seed, options.certificate.samples_per_cell) == (False, 2, 7)
    assert pwa_synthesis_options(options) is options
    with pytest.raises(OptionError, match="unknown option.*'no_such_option'"):
        pwa_synthesis_options(no_such_option=1)
    with pytest.raises(OptionError, match="unknown option.*'tolerance'"):
        pwa_synthesis_options(tolerance=1e-7)
    with pytest.raises(OptionError, match="max_iterations must be an integer >= 0"):
        PWASynthesisOptions(max_iterations=-1)
    with pytest.raises(OptionError, match="options must be a PWASynthesisOptions"):
        synthesize_pwa(PiecewiseAffineSystem.from_linear(np.eye(1), np.eye(1)), np.eye(1),
                       np.eye(1), options=CertificateOptions())


def test_result_repr_is_one_line(solved):
    _, _, result = solved
    text = repr(result)
    assert text.startswith("PWASynthesisResult(success=True") and "\n" not in text
    assert repr(result.certificate).startswith("PWACertificate(full-form certificate passed")
    assert result == result
