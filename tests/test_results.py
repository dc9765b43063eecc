"""Every result class of ``synthesis.results``: one base, identity equality, a short repr, and
a ``cost_bound`` that is ``V(x0)`` of (27) computed independently."""

import copy

import numpy as np
import pytest

from pwaqr_drake import (CertificateOptions, OptionError, PiecewiseAffineSystem,
                         PLSynthesisOptions, certify_gains, synthesize_local, synthesize_pl,
                         synthesize_pwa)
from pwaqr_drake.synthesis.methods import METHODS, Objective
from pwaqr_drake.synthesis.results import (CertifiedController, GainCertificateResult,
                                           LocalSynthesisResult, PLSynthesisResult,
                                           PWASynthesisResult)
from pwaqr_drake.systems import four_cell, spring_wall

DOUBLE_INTEGRATOR = (np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]]))


@pytest.fixture(scope="module")
def results():
    four = four_cell.make_system()
    pl = synthesize_pl(four, four_cell.Q, four_cell.R, method="SDP2")
    gains = certify_gains(four, pl.K, four_cell.Q, four_cell.R)
    line = PiecewiseAffineSystem.from_linear(*DOUBLE_INTEGRATOR)
    local = synthesize_local(line, np.eye(2), np.eye(1))
    wall = spring_wall.make_system()
    pwa = synthesize_pwa(wall, spring_wall.Q, spring_wall.R, max_iterations=1)
    return {PLSynthesisResult: (four, pl), GainCertificateResult: (four, gains),
            LocalSynthesisResult: (line, local), PWASynthesisResult: (wall, pwa)}


def _independent_bound(system, result, x0):
    """``x0'P_i x0 + 2 q_i'x0 + r_i`` on the one cell that contains ``x0`` (Drake's
    membership test, not the law's tie rule)."""
    cells = [i for i, cell in enumerate(system.cells) if cell.PointInSet(x0, 1e-12)]
    assert len(cells) == 1, cells
    i = cells[0]
    return float(x0 @ result.P[i] @ x0 + 2.0 * np.asarray(result.q[i]) @ x0 + result.r[i])


def _states(system, generator, count):
    """Uniform states in a box around the domain (which they may leave)."""
    b = system.domain.b()
    reach = float(np.max(np.abs(b))) if len(b) else 1.0
    return reach * generator.uniform(-1.0, 1.0, size=(count, system.num_states))


def test_every_result_class_is_a_certified_controller(results):
    assert set(results) == set(CertifiedController.__subclasses__()) | {LocalSynthesisResult}
    methods = set()
    for kind, (system, result) in results.items():
        assert type(result) is kind and isinstance(result, CertifiedController)
        assert result.success and result.law is not None, result.message
        # Identity equality: the fields hold arrays.
        twin = copy.copy(result)
        assert result == result and result != twin
        text = repr(result)
        assert text.startswith(kind.__name__ + "(") and len(text) < 300 and "\n" not in text
        assert "[[" not in text and "array(" not in text
        assert (len(result.K) == len(result.b) == len(result.P) == len(result.q)
                == len(result.r) == system.num_modes)
        assert all(np.array_equal(k, law_k) for k, law_k in zip(result.K, result.law.K))
        assert result.transitions and result.fingerprint is not None
        methods.add(result.method)
    assert methods == {"SDP2", "certify_gains", "local P/K alternation", "PWA (29)"}
    # The PL routes store u = K_i x and V = x'P_i x as b = 0, q = 0, r = 0.
    for kind in (PLSynthesisResult, GainCertificateResult, LocalSynthesisResult):
        _, result = results[kind]
        assert all(not np.any(q) for q in result.q) and all(r == 0.0 for r in result.r)
        assert all(v.shape == (1,) and not np.any(v) for v in result.b)
    # The PWA law's V has a nonzero affine part on the wall's cell: the base reads it.
    _, pwa = results[PWASynthesisResult]
    assert any(np.any(q) for q in pwa.q) and any(r != 0.0 for r in pwa.r)


def test_cost_bound_is_v_of_x0_in_every_class(results):
    generator = np.random.default_rng(3)
    for kind, (system, result) in results.items():
        checked = 0
        for x0 in _states(system, generator, 40):
            cells = [c for c in system.cells if c.PointInSet(x0, 1e-12)]
            if len(cells) != 1 or not system.domain.PointInSet(x0):
                continue
            assert result.cost_bound(x0) == pytest.approx(
                _independent_bound(system, result, x0), rel=1e-12, abs=1e-12), kind
            checked += 1
        assert checked >= 10, kind
    # Where q, r are nonzero: a state in the spring wall's contact cell.
    wall, pwa = results[PWASynthesisResult]
    x0 = next(x for x in _states(wall, generator, 2000)
              if wall.cells[wall.other_modes[0]].PointInSet(x, 1e-12)
              and wall.domain.PointInSet(x)
              and sum(c.PointInSet(x, 1e-12) for c in wall.cells) == 1)
    i = wall.other_modes[0]
    assert pwa.cost_bound(x0) == pytest.approx(
        x0 @ pwa.P[i] @ x0 + 2 * pwa.q[i] @ x0 + pwa.r[i], rel=1e-12)
    assert pwa.cost_bound(x0) != pytest.approx(x0 @ pwa.P[i] @ x0, rel=1e-6)


def test_objectives_are_an_enum():
    assert METHODS["SDP2"].objective is Objective.TRACE
    assert METHODS["stabilize"].objective is Objective.MARGIN
    assert {m.objective for m in METHODS.values()} == set(Objective)


def test_pl_options_object_and_keyword_overrides():
    pwa = PiecewiseAffineSystem.from_linear(*DOUBLE_INTEGRATOR)
    options = PLSynthesisOptions(refine=False, certificate=CertificateOptions(tolerance=1e-6))
    by_object = synthesize_pl(pwa, np.eye(2), np.eye(1), options=options)
    by_keyword = synthesize_pl(pwa, np.eye(2), np.eye(1), refine=False,
                               certificate=CertificateOptions(tolerance=1e-6))
    for result in (by_object, by_keyword):
        assert result.success and result.certificate.tolerance == 1e-6
        assert [p.kind for p in result.report.passes] == ["first"]
        assert not result.recentred and not result.gains_refined
    # An override replaces the field of the object it is given with.
    both = synthesize_pl(pwa, np.eye(2), np.eye(1), options=options, refine=True)
    assert both.certificate.tolerance == 1e-6 and both.gains_refined
    with pytest.raises(OptionError, match="unknown option.*'tolerance'"):
        synthesize_pl(pwa, np.eye(2), np.eye(1), tolerance=1e-6)
    with pytest.raises(OptionError, match="options must be a PLSynthesisOptions"):
        synthesize_pl(pwa, np.eye(2), np.eye(1), options=CertificateOptions())
    for bad in (dict(refine="no"), dict(verbose=-1.0), dict(certificate=1e-6),
                dict(solver_options=[("max_iter", 5)])):
        with pytest.raises(OptionError):
            PLSynthesisOptions(**bad)
