"""The synthesis pipeline: exact reformulations leave the optimum where it is."""

import numpy as np
import pytest

from pwaqr_drake.model.cells import automatic_slabs
from pwaqr_drake import synthesize_pl
from pwaqr_drake.errors import MethodError
from pwaqr_drake.synthesis.methods import METHODS, get_method
from pwaqr_drake.systems import four_cell, spring_wall
from pwaqr_drake.testing import certifiable_family, change_coordinates


@pytest.mark.parametrize("method", ["SDP1", "SDP2", "SDP4"])
def test_moving_the_cost_rows_to_z_is_exact(monkeypatch, method):
    pwa = four_cell.make_system()
    x0 = four_cell.PAPER_X0 if get_method(method).needs_x0 else None
    split = synthesize_pl(pwa, four_cell.Q, four_cell.R, method=method, x0=x0)
    monkeypatch.setattr("pwaqr_drake.synthesis.formulation.SPLIT_FROM", 10 ** 6)   # the paper's blocks throughout
    inline = synthesize_pl(pwa, four_cell.Q, four_cell.R, method=method, x0=x0)
    assert split.success and inline.success
    # SDP2's trace objective is nearly flat along some directions of P, so solves agree
    # to ~3e-7 there; an inexact reformulation would move the optimum by far more.
    assert split.cost_bound(four_cell.PAPER_X0) == pytest.approx(
        inline.cost_bound(four_cell.PAPER_X0), rel=1e-6)
    if method == "SDP2":
        for a, b in zip(split.P, inline.P):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)


def test_preconditioning_changes_the_pass_count_not_the_answer():
    # badly scaled coordinates, so that the unpreconditioned first pass needs recentring
    pwa, Q, R = change_coordinates(certifiable_family(3, 6, 2), np.diag(np.logspace(0, 2, 6)),
                                   np.eye(6), np.eye(2))
    pre = synthesize_pl(pwa, Q, R)
    plain = synthesize_pl(pwa, Q, R, precondition=False)
    assert pre.success and plain.success
    assert [p.kind for p in pre.report.passes] == ["first"]          # already well scaled
    assert [p.kind for p in plain.report.passes] == ["first", "recentred"]
    assert pre.report.solve_time == pytest.approx(sum(p.solve_time for p in pre.report.passes))
    # the SDP2 objective (23); the gains of a PWA optimum need not be unique
    assert sum(np.trace(W) for W in pre.W) == pytest.approx(sum(np.trace(W) for W in plain.W),
                                                            rel=1e-8)


@pytest.mark.parametrize("system", ["four_cell", "spring_wall"])
def test_a_hidden_change_of_coordinates_gives_the_same_certified_bound(system):
    # SDP1's optimum, the least certified bound from x0, does not depend on coordinates
    # (SDP2's trace objective does), so both must find it.
    module = {"four_cell": four_cell, "spring_wall": spring_wall}[system]
    pwa = module.make_system()
    method, x0 = ("SDP1", four_cell.PAPER_X0) if system == "four_cell" else ("SDP1*", [2.0, 0.0])
    S = np.random.default_rng(3).standard_normal((2, 2)) + 2 * np.eye(2)
    slabs = automatic_slabs(pwa) if system == "spring_wall" else None
    hidden, Q, R, *moved = change_coordinates(pwa, S, module.Q, module.R, slabs)
    slabs = moved[0] if moved else None
    ours = synthesize_pl(pwa, module.Q, module.R, method=method, x0=x0)
    theirs = synthesize_pl(hidden, Q, R, method=method, x0=np.linalg.solve(S, x0), slabs=slabs)
    assert ours.success and theirs.success
    assert theirs.gamma == pytest.approx(ours.gamma, rel=1e-6)


def test_method_records_answer_what_the_code_asks():
    assert [m for m in METHODS if METHODS[m].needs_x0] == ["SDP1", "SDP1*", "SDP4", "SDP4*"]
    assert [m for m in METHODS if METHODS[m].feasibility_only] == ["SDP3", "SDP3*", "stabilize"]
    assert [m for m in METHODS if METHODS[m].gamma_scaling] == ["SDP4", "SDP4*"]
    assert [m for m in METHODS if not METHODS[m].certifies_cost] == ["stabilize"]
    assert get_method("SDP2*").unstarred == "SDP2" and get_method("SDP2*").cell_bounded
    assert get_method(METHODS["SDP1"]) is METHODS["SDP1"]
    with pytest.raises(MethodError, match="unknown method 'SDP5'"):
        get_method("SDP5")


def test_result_repr_names_fields_without_matrices():
    result = synthesize_pl(four_cell.make_system(), four_cell.Q, four_cell.R)
    assert "PLSynthesisResult(method='SDP2', success=True" in repr(result)
    assert "[[" not in repr(result)
