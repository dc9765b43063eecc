"""The records of the region split: row kinds, the region's identity and repr, local options."""

import numpy as np
import pytest

from pwaqr_drake import (CertificateOptions, OptionError, PiecewiseAffineSystem, certified_region,
                         synthesize_local, synthesize_pl)
from pwaqr_drake.analysis.constraints import ConstraintRow, RowKind
from pwaqr_drake.synthesis.options import LocalSynthesisOptions
from pwaqr_drake.synthesis.pwa_bmi import AlternationStep
from pwaqr_drake.systems import bemporad_morari


def test_row_kinds_are_an_enum_and_unknown_kinds_are_refused():
    row = ConstraintRow("input", 0, "upper")
    assert row.kind is RowKind.INPUT and row == ConstraintRow(RowKind.INPUT, 0, "upper")
    assert str(row) == "input 0 <= u_max"
    assert str(ConstraintRow(RowKind.SUCCESSOR, 2)) == "successor row 2"
    assert f"{AlternationStep.K}" == "K"
    with pytest.raises(OptionError, match="kind"):
        ConstraintRow("friction", 0)


def test_certified_region_has_identity_equality_and_a_short_repr():
    pwa = bemporad_morari.make_system()
    result = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2")
    region = certified_region(result, pwa, input_bounds=bemporad_morari.INPUT_BOUNDS)
    again = certified_region(result, pwa, input_bounds=bemporad_morari.INPUT_BOUNDS)
    # The default == compared arrays (ValueError); the region is compared by identity.
    assert region.rho == again.rho and region != again and region == region
    assert region.binding.row.kind is RowKind.INPUT
    assert "[[" not in repr(region) and "V=PiecewiseQuadratic(...)" in repr(region)
    assert "[[" not in repr(region.V) and "P=(2 arrays of shape (2, 2))" in repr(region.V)


def test_local_synthesis_takes_an_options_object():
    pwa = PiecewiseAffineSystem.from_linear(np.array([[1.2]]), np.array([[1.0]]))
    options = LocalSynthesisOptions(max_iterations=3,
                                    certificate=CertificateOptions(samples_per_cell=20))
    result = synthesize_local(pwa, np.eye(1), np.eye(1), options=options, rtol=1e-12)
    assert result.success and result.iterations <= 3
    # The DARE of x+ = 1.2 x + u with Q = R = 1: p = 1 + 1.44 p / (1 + p), p^2 - 1.44 p = 1.
    p = (1.44 + np.sqrt(1.44 ** 2 + 4.0)) / 2.0
    assert result.P[0][0, 0] == pytest.approx(p, rel=1e-5)
    with pytest.raises(OptionError, match="LocalSynthesisOptions"):
        synthesize_local(pwa, np.eye(1), np.eye(1), options={"max_iterations": 3})
    with pytest.raises(OptionError, match="unknown option\\(s\\) 'tolerance'"):
        synthesize_local(pwa, np.eye(1), np.eye(1), tolerance=1e-6)
