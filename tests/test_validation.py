"""The shared argument checks: each bad kind of value raises a typed error naming the argument."""

import numpy as np
import pytest

from pwaqr_drake.errors import ModelError, OptionError, ShapeError
from pwaqr_drake.validation import as_array, bound_pair, flag, index_pair, integer, real


def test_as_array_accepts_numbers_of_the_shape():
    np.testing.assert_array_equal(as_array([[1, 2], [3, 4]], (2, 2), "A"), [[1.0, 2.0], [3.0, 4.0]])


@pytest.mark.parametrize("value, error", [
    ([[1, 2], [3]], ShapeError), ([["1", "2"], ["3", "4"]], ShapeError), ([1, 2, 3, 4], ShapeError),
    ([[1, np.nan], [3, 4]], ModelError), ([[1, np.inf], [3, 4]], ModelError)])
def test_as_array_refuses(value, error):
    with pytest.raises(error, match="^A "):
        as_array(value, (2, 2), "A")


def test_as_array_may_allow_infinite_entries():
    assert as_array([np.inf, -1.0], (2,), "bound", finite=False)[0] == np.inf


@pytest.mark.parametrize("value", ["1.0", None, np.nan, np.inf, True, -1.0, 0.0])
def test_real_refuses(value):
    with pytest.raises(OptionError, match="level must be a"):
        real(value, "level", lower=0.0, strict=True)


def test_real_bounds_and_infinity():
    assert real(np.float32(2.5), "t", lower=0.0, upper=3.0) == 2.5
    assert real(np.inf, "t", lower=0.0, allow_inf=True) == np.inf
    with pytest.raises(OptionError, match="<= 3"):
        real(4, "t", upper=3.0)


@pytest.mark.parametrize("value", [1.0, "3", True, -1, None])
def test_integer_refuses(value):
    with pytest.raises(OptionError, match="max_iterations must be an integer >= 0"):
        integer(value, "max_iterations", minimum=0)


def test_integer_accepts_numpy_integers():
    assert integer(np.int64(3), "N", minimum=1, maximum=10) == 3
    with pytest.raises(OptionError, match="<= 10"):
        integer(20000, "N", minimum=1, maximum=10)


@pytest.mark.parametrize("value", ["no", 0, 1, None])
def test_flag_refuses(value):
    with pytest.raises(OptionError, match="verbose must be True or False"):
        flag(value, "verbose")
    assert flag(np.bool_(True), "verbose") is True


@pytest.mark.parametrize("bounds, error, message", [
    ("wide", ShapeError, "must be a pair"), (([0.0], [1.0, 2.0]), ShapeError, "upper must have shape"),
    (([np.nan], [1.0]), ModelError, "lower has NaN"), (([2.0], [1.0]), ModelError, "lower > upper at entries \\[0\\]"),
    (([np.inf], [np.inf]), ModelError, r"lower = \+inf or upper = -inf at entries \[0\]")])
def test_bound_pair_refuses(bounds, error, message):
    with pytest.raises(error, match=message):
        bound_pair(bounds, 1, "u")


def test_bound_pair_reads_infinite_sides_as_unbounded():
    lower, upper = bound_pair(([-np.inf, 0], [1, np.inf]), 2, "u")
    np.testing.assert_array_equal(lower, [-np.inf, 0.0])
    np.testing.assert_array_equal(upper, [1.0, np.inf])


def test_entry_points_refuse_strings_with_a_shape_error():
    # Before, numpy's bare ValueError ("could not convert string to float") escaped.
    from pwaqr_drake import PiecewiseAffineSystem, lqr
    with pytest.raises(ShapeError, match="mode 0: A must be numbers; got entries of type"):
        PiecewiseAffineSystem([[["a"]]], [np.eye(1)])
    with pytest.raises(ShapeError, match="lqr: A must be numbers"):
        lqr("A", np.eye(1), np.eye(1), np.eye(1))
    assert as_array([[1, 2]], None, "M").shape == (1, 2)


def test_entry_points_refuse_what_is_not_their_argument(tmp_path):
    # Before: AttributeError ('str' object has no attribute 'c' / 'CreateDefaultContext'),
    # numpy's ValueError, and FileNotFoundError escaped from these.
    from pwaqr_drake import certified_region, synthesize_pl, taylor_pwa
    from pwaqr_drake.mpc.certified import CertifiedMPC
    from pwaqr_drake.fileio import FileAccessError
    from pwaqr_drake.result_file import save_result
    from pwaqr_drake.systems import bemporad_morari
    pwa = bemporad_morari.make_system()
    for call in (lambda: synthesize_pl("bm", bemporad_morari.Q, bemporad_morari.R),
                 lambda: certified_region(None, "bm"),
                 lambda: CertifiedMPC("bm", None, 1, np.eye(2), np.eye(1))):
        with pytest.raises(ShapeError, match="pwa must be a PiecewiseAffineSystem; got str"):
            call()
    with pytest.raises(ShapeError, match="system must be a Drake System; got str"):
        taylor_pwa("not a system", [], [], None, 0.1)
    result = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R,
                           input_bounds=bemporad_morari.INPUT_BOUNDS)
    with pytest.raises(ShapeError, match="state x must be numbers"):
        result.region.contains("ab")
    with pytest.raises(FileAccessError, match="does not exist"):
        save_result(tmp_path / "missing" / "r.npz", result)


@pytest.mark.parametrize("dims", [(0, 0), (0,), (0, 1, 2), (0, 3), (-1, 1), ("a", 1), 5,
                                  (0.5, 1), (True, 1)])
def test_index_pair_refuses_what_is_not_two_distinct_indices(dims):
    with pytest.raises(OptionError, match="dims"):
        index_pair(dims, 3)


def test_index_pair_returns_the_indices():
    assert index_pair((2, 0), 3) == (2, 0) and index_pair([1, 2], 3) == (1, 2)
