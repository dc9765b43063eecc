"""Uncertainty sets: their validation, their file form and the fingerprint that records them."""

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import (DisturbanceSet, MismatchError, ModelError, PiecewiseAffineSystem,
                         ShapeError, UncertainPWA, box, load_system, save_system)
from pwaqr_drake.fileio import SystemFileError
from pwaqr_drake.model.fingerprint import Fingerprint

DT = 0.1
A = np.array([[1.0, DT], [0.0, 1.0]])
B = np.array([[0.5 * DT * DT], [DT]])


@pytest.fixture
def pwa(two_cell_pwa):
    return two_cell_pwa


def uncertain(pwa):
    slow = A.copy()
    slow[0, 1] = 1.2 * DT
    W = DisturbanceSet.box([-0.01], [0.01], np.array([[0.0], [1.0]]))
    return UncertainPWA(pwa, (((A, B, np.zeros(2)), (slow, 0.8 * B, np.array([0.0, 0.02]))),
                              ((A, B, pwa.c[1]),)), W)


def test_disturbance_box_vertices_support_and_samples():
    W = DisturbanceSet.box([-1.0, -2.0], [1.0, 2.0], np.eye(3)[:, :2])
    assert sorted(map(tuple, W.vertices)) == [(-1, -2), (-1, 2), (1, -2), (1, 2)]
    # Support of a box along (1, 1, 5): |1| + |2|; the third state gets no disturbance.
    assert W.support(np.array([[1.0, 1.0, 5.0]]))[0] == pytest.approx(3.0)
    samples = W.sample(np.random.default_rng(0), 500)
    assert np.all(np.abs(samples[:, 0]) <= 1.0) and np.all(np.abs(samples[:, 1]) <= 2.0)
    assert np.ptp(samples[:, 1]) > 2.0          # they spread over the box
    polytope = DisturbanceSet.from_polyhedron(box([-1.0, -2.0], [1.0, 2.0]), np.eye(2))
    assert sorted(map(tuple, np.round(polytope.vertices, 9))) == sorted(map(tuple, W.vertices))


@pytest.mark.parametrize("call, error, words", [
    (lambda: DisturbanceSet(np.zeros((0, 2)), np.eye(2)), ShapeError, "vertices"),
    (lambda: DisturbanceSet(np.zeros((2, 2)), np.eye(3)), ShapeError, "disturbance matrix E"),
    (lambda: DisturbanceSet([[np.nan]], [[1.0]]), ModelError, "vertices"),
    (lambda: DisturbanceSet.box([1.0], [0.0], [[1.0]]), ModelError, "lower <= upper"),
    (lambda: DisturbanceSet.box(1.0, 2.0, [[1.0]]), ShapeError, "disturbance lower"),
    (lambda: DisturbanceSet.from_polyhedron(HPolyhedron(np.array([[1.0]]), np.array([1.0])),
                                            [[1.0]]), ModelError, "bounded"),
])
def test_disturbance_errors_name_the_argument(call, error, words):
    with pytest.raises(error, match=words):
        call()


def test_uncertain_system_validates_its_models(pwa):
    good = (A, B, np.zeros(2))
    with pytest.raises(ShapeError, match="each of the 2 modes"):
        UncertainPWA(pwa, ((good,),))
    with pytest.raises(ShapeError, match="each of the 2 modes"):
        UncertainPWA(pwa, 3)
    with pytest.raises(ShapeError, match=r"vertices\[mode 0\]\[0\] must be a triple"):
        UncertainPWA(pwa, ((A,), (good,)))
    with pytest.raises(ShapeError, match="nominal must be a PiecewiseAffineSystem"):
        UncertainPWA("system.yaml", ((good,), (good,)))
    with pytest.raises(ShapeError, match="mode 1.*no model"):
        UncertainPWA(pwa, ((good,), ()))
    with pytest.raises(ShapeError, match=r"vertices\[mode 1\]\[0\]\.B"):
        UncertainPWA(pwa, ((good,), ((A, np.ones((2, 2)), np.zeros(2)),)))
    with pytest.raises(ModelError, match=r"vertices\[mode 0\]\[0\]\.A"):
        UncertainPWA(pwa, (((A + np.diag([np.inf, 0.0]), B, np.zeros(2)),), (good,)))
    with pytest.raises(ModelError, match="3 rows; the system has 2"):
        UncertainPWA(pwa, ((good,), (good,)), DisturbanceSet([[0.0]], np.ones((3, 1))))


def test_offsets_vertex_and_interior_systems(pwa):
    u = uncertain(pwa)
    # Mode 0 contains the origin: its vertex affine terms are offsets, removed from the model.
    assert np.allclose(u.offsets(0), [[0, 0], [0, 0.02]])
    assert np.allclose(u.offsets(1), 0.0)
    systems = u.vertex_systems()
    assert len(systems) == 2
    assert np.allclose(systems[1].A[0][0, 1], 1.2 * DT) and not np.any(systems[1].c[0])
    assert np.allclose(systems[1].c[1], [0.0, -0.01])      # mode 1's only model, kept
    # Additive vertices of mode 0: offsets (2) times disturbance vertices (2).
    assert len(u.additive_vertices(0)) == 4
    assert u.additive_support(0, np.array([[0.0, 1.0]]))[0] == pytest.approx(0.03)
    for system in u.interior_systems(np.random.default_rng(1), 5):
        entry = system.A[0][0, 1]
        assert DT < entry < 1.2 * DT
        # The interior model is the same combination in A and B.
        weight = (entry - DT) / (0.2 * DT)
        assert np.allclose(system.B[0], (1 - 0.2 * weight) * B)


def test_fingerprint_records_the_set(pwa):
    u = uncertain(pwa)
    robust = Fingerprint.of(u)
    robust.check(u)
    with pytest.raises(MismatchError, match="nominal-only"):
        robust.check(u.nominal)
    with pytest.raises(MismatchError, match="the result is nominal-only"):
        Fingerprint.of(u.nominal).check(u)
    other = UncertainPWA(u.nominal, u.vertices, DisturbanceSet.box([-0.02], [0.02],
                                                                   np.array([[0.0], [1.0]])))
    with pytest.raises(MismatchError, match="uncertainty sets differ"):
        robust.check(other)
    assert Fingerprint.from_json(robust.to_json()).uncertainty == robust.uncertainty
    old = robust.to_json()
    del old["uncertainty"]                   # written before robust results existed
    assert Fingerprint.from_json(old).uncertainty is None


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_file_round_trip(tmp_path, suffix, pwa):
    u = uncertain(pwa)
    path = tmp_path / f"system{suffix}"
    save_system(path, u.nominal, np.eye(2), np.eye(1), uncertain=u)
    read = load_system(path).uncertain
    assert read.digest() == u.digest()
    assert load_system(path).pwa.num_modes == 2


def test_file_errors_name_file_line_and_key(tmp_path, pwa, two_cell_pwa):
    u = uncertain(pwa)
    path = tmp_path / "system.yaml"
    save_system(path, u.nominal, np.eye(2), np.eye(1), uncertain=u)
    text = path.read_text()
    broken = tmp_path / "broken.yaml"
    broken.write_text(text.replace("uncertainty:\n  modes:", "uncertainty:\n  mode:"))
    with pytest.raises(SystemFileError, match=r"broken.yaml:\d+: uncertainty.mode: unknown "
                                              r"key; did you mean 'modes'"):
        load_system(broken)
    lines = text.splitlines()
    start = lines.index("uncertainty:")
    lines = lines[:start] + ["uncertainty:", "  modes:", "  - - A: [[1, 0], [0, 1]]",
                             "      B: [[0], [1], [2]]", "  - - A: [[1, 0], [0, 1]]",
                             "      B: [[0], [1]]"]
    broken.write_text("\n".join(lines) + "\n")
    with pytest.raises(SystemFileError, match=r"uncertainty.modes\[0\]\[0\].B: expected shape"):
        load_system(broken)
    with pytest.raises(MismatchError, match="nominal system"):
        save_system(path, PiecewiseAffineSystem(two_cell_pwa.A, two_cell_pwa.B, two_cell_pwa.c,
                                                two_cell_pwa.cells, two_cell_pwa.domain),
                    np.eye(2), np.eye(1), uncertain=u)
