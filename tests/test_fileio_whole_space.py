"""System files of a system whose domain (or cell) is the whole space: written as ``H: []``,
``h: []`` and read back as the whole space."""

import textwrap

import numpy as np
import pytest

from pwaqr_drake import PiecewiseAffineSystem
from pwaqr_drake.fileio import SystemFileError, load_system, save_system
from pwaqr_drake.systems import four_cell


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_the_four_cell_system_round_trips(tmp_path, suffix):
    pwa = four_cell.make_system()
    assert pwa.domain.A().shape == (0, 2)     # the whole plane: no inequalities
    path = tmp_path / f"four_cell{suffix}"
    save_system(path, pwa, four_cell.Q, four_cell.R)
    system = load_system(path)
    assert system.pwa.domain.A().shape == (0, 2) and system.pwa.domain.b().shape == (0,)
    for i in range(pwa.num_modes):
        np.testing.assert_array_equal(system.pwa.A[i], pwa.A[i])
        np.testing.assert_array_equal(system.pwa.cells[i].A(), pwa.cells[i].A())
        np.testing.assert_array_equal(system.pwa.cells[i].b(), pwa.cells[i].b())
    # Far points are in the domain and in the same cell as before.
    for x in ([1e6, -3e5], [-2e7, -1e7]):
        assert system.pwa.mode_of(np.array(x)) == pwa.mode_of(np.array(x))


def test_a_single_mode_on_the_whole_space_round_trips(tmp_path):
    pwa = PiecewiseAffineSystem([np.array([[1.0, 0.1], [0.0, 1.0]])], [np.array([[0.0], [0.1]])])
    path = tmp_path / "line.yaml"
    save_system(path, pwa, np.eye(2), np.eye(1))
    system = load_system(path)
    assert system.pwa.cells[0].A().shape == (0, 2)
    assert system.pwa.mode_of(np.array([1e9, -1e9])) == 0


def test_an_empty_matrix_with_a_right_hand_side_is_refused(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(textwrap.dedent("""\
        modes:
          - A: [[1.0]]
            B: [[1.0]]
        domain:
          H: []
          h: [1.0]
        costs: {Q: [[1.0]], R: [[1.0]]}
        """))
    with pytest.raises(SystemFileError, match=r":5: domain.H: expected a non-empty list of rows "
                       r"of length 1 \(or an empty list with an empty right-hand side"):
        load_system(path)
