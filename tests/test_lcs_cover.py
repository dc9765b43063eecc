"""The cover of an LCS model (docs/math.md, "The cells of an LCS cover its domain"): where
``from_lcs`` records it as proven, the LP cover and overlap checks agree; where a degenerate
cell defeats the adjacency argument it is either completed by brute force or not claimed, and
then the LP check finds the gap; the terminal level uses it without the set difference."""

import numpy as np
import pytest
from scipy.optimize import linprog
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import PiecewiseAffineSystem, box
from pwaqr_drake.model import cover, lcs
from pwaqr_drake.model.cells import cell_region
from pwaqr_drake.mpc import terminal_level
from pwaqr_drake.mpc.terminal_level import forbidden_sets

from test_lcs import random_lcs

#: Two contacts that switch together at x = 0 (E's rows equal): cell {} is x >= 0, cells {0}
#: and {1} are the point x = 0, cell {0, 1} is x <= 0; a search by single switches from {}
#: never reaches {0, 1}.
DEGENERATE = dict(A=[[0.5]], B=[[1.0]], D=[[1.0, 1.0]], E=[[1.0], [1.0]], F=np.eye(2))
SMALL = box([-0.3] * 3, [0.3] * 3)
LINE = HPolyhedron(np.array([[1.0], [-1.0]]), np.array([1.0, 1.0]))


@pytest.mark.parametrize("seed", [1, 2, 4])
def test_a_proven_cover_agrees_with_the_lp_checks(seed, monkeypatch):
    pwa = PiecewiseAffineSystem.from_lcs(**random_lcs(seed), domain=SMALL)
    assert pwa.partition and pwa.lcs.partition
    assert 1 < pwa.num_modes and pwa.lcs.lps < 2 ** 5     # grown by adjacency, not brute force
    assert pwa.uncovered_pieces() == ()
    # The LP set difference meets faces the cells share, written twice up to rounding, where
    # the ball LP's tolerance claims radii of 1e-12 to 3e-11 (above the cover's floor) at
    # centres outside the part by as much; each is dropped by its zero-width certificate (it
    # reported 1, 7 and 1 such pieces before). HiGHS (scipy, not the code under test) agrees
    # that those parts have no interior: here every part the splitting drops as of zero
    # width is checked.
    scale = cover.cover_scale(pwa.domain, pwa.cells)
    dropped = []
    proven = cover._Splitter.zero_width

    def recorded(self, H, h):
        verdict = proven(self, H, h)
        if verdict:
            dropped.append((H, h))
        return verdict

    monkeypatch.setattr(cover._Splitter, "zero_width", recorded)
    assert cover.uncovered_pieces(pwa.domain, pwa.cells) == ()
    assert dropped
    for H, h in dropped:
        assert inscribed_radius(H, h) < 1e-13 * scale
    assert cover.overlaps(pwa.domain, pwa.cells) == ()


def inscribed_radius(H, h):
    """The largest ball in ``{H x <= h}`` (scipy's HiGHS, not the code under test)."""
    norms = np.linalg.norm(H, axis=1)
    n = H.shape[1]
    result = linprog(np.r_[np.zeros(n), -1.0], A_ub=np.c_[H, norms], b_ub=h,
                     bounds=[(None, None)] * n + [(0, None)], method="highs")
    assert result.status == 0
    return result.x[-1]


def test_a_degenerate_cell_is_completed_by_brute_force():
    pwa = PiecewiseAffineSystem.from_lcs(**DEGENERATE, domain=LINE)
    assert lcs.degeneracy(pwa.cells[0].A(), pwa.cells[0].b()) == "same half-space"
    assert pwa.lcs.active_sets == ((), (0, 1)) and pwa.lcs.lps == 4 and pwa.partition
    assert len(cover.uncovered_pieces(pwa.domain, pwa.cells)) == 0
    assert pwa.mode_of(np.array([-0.5])) == 1
    # lam = -x on both contacts for x < 0: x+ = 0.5 x - 2 x.
    np.testing.assert_allclose(pwa.A[1], [[-1.5]])


def test_an_unproven_cover_is_left_to_the_lp_check(monkeypatch):
    monkeypatch.setattr(lcs, "EXHAUSTIVE_LIMIT", 0)
    pwa = PiecewiseAffineSystem.from_lcs(**DEGENERATE, domain=LINE)
    assert pwa.lcs.active_sets == ((),) and not pwa.partition
    (H, h), = pwa.uncovered_pieces()            # x <= 0: the cell {0, 1} that was not found
    np.testing.assert_allclose(np.hstack([H, h[:, None]]).ravel(), [1.0, 0.0], atol=1e-12)
    assert len(forbidden_sets(pwa, [cell_region(pwa, 0)], None)[0]) == 1


def test_the_terminal_skips_the_set_difference_only_on_the_proven_own_cells(monkeypatch):
    pwa = PiecewiseAffineSystem.from_lcs(**random_lcs(4), domain=SMALL)
    own = [cell_region(pwa, i) for i in range(pwa.num_modes)]
    calls = []

    def counted(domain, cells, *args, **kwargs):
        calls.append(len(cells))
        return cover.uncovered_pieces(domain, cells, *args, **kwargs)

    monkeypatch.setattr(terminal_level, "uncovered_pieces", counted)
    assert forbidden_sets(pwa, own, None) == [[]] * pwa.num_modes and calls == []
    # Tightened cells leave strips between them: those are still found by LPs.
    shrunk = [(H, h - 0.05 * np.linalg.norm(H, axis=1)) for H, h in own]
    strips = forbidden_sets(pwa, shrunk, None)
    assert calls == [pwa.num_modes] and all(strips)
    # The same cells in a model that does not claim the cover: the LPs run and find no gap.
    plain = PiecewiseAffineSystem(pwa.A, pwa.B, pwa.c, cells=pwa.cells, domain=pwa.domain)
    assert forbidden_sets(plain, own, None) == [[]] * pwa.num_modes
    assert calls == [pwa.num_modes] * 2
