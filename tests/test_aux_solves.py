"""The auxiliary LPs and QPs (cell maxima, region and terminal levels, cell minima of V):
scale-free answers against closed forms, regions re-checked by sampling with the system's own
matrices, solver failures never read as "safe", and bad levels and options refused."""

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron
from pydrake.solvers import ClarabelSolver, SolutionResult
from test_region import modes_of, step_and_check, values

import pwaqr_drake.model.quadratic as quadratic
from pwaqr_drake import (MethodError, ModelError, OptionError, PiecewiseAffineSystem, ShapeError,
                         certified_region, synthesize_pl)
from pwaqr_drake.analysis.constraints import RegionConstraints, check_gaps
from pwaqr_drake.analysis.region import region_from_parts
from pwaqr_drake.errors import SolverFailure
from pwaqr_drake.model.cells import maximize, reachable_transitions
from pwaqr_drake.model.control import PiecewiseAffineControlLaw
from pwaqr_drake.model.quadratic import PiecewiseQuadratic, least_value
from pwaqr_drake.records import SolveStatus
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.terminal import certified_terminal, invariant_level, lqr_terminal
from pwaqr_drake.systems import bemporad_morari

TINY = 1e-5


def scaled_bemporad_morari(scale, states=(1.0, 1.0)):
    """Bemporad-Morari in other units: ``u' = u / scale`` (``B scale``) and ``x' = T x`` with
    ``T = diag(states)``."""
    T = np.diag(states)
    T_inv = np.linalg.inv(T)

    def in_units(polyhedron):
        return HPolyhedron(polyhedron.A() @ T_inv, polyhedron.b())

    original = bemporad_morari.make_system()
    return PiecewiseAffineSystem(
        [T @ A @ T_inv for A in original.A], [T @ B * scale for B in original.B],
        cells=[in_units(c) for c in original.cells], domain=in_units(original.domain))


def assert_region_holds(result, pwa, steps=30, count=121):
    """Every state of a grid of the box in the certified region keeps its input within the
    bounds, its successor in the domain and in the region (``step_and_check`` steps the
    system's own matrices)."""
    region = result.region
    axes = np.linspace(-10.0, 10.0, count)
    X = np.stack(np.meshgrid(axes, axes), axis=-1).reshape(-1, 2)
    modes = modes_of(pwa, X)
    keep = values(region, X, modes) <= region.rho
    X, modes = X[keep], modes[keep]
    assert len(X) > 0
    for _ in range(steps):
        successors, bad = step_and_check(region, X, modes)
        assert not np.any(bad)
        X, modes = successors, modes_of(pwa, successors)
        assert np.all(values(region, X, modes) <= region.rho * (1 + 1e-9))


def test_a_small_direction_is_not_rounded_to_zero():
    # Drake's CLP returned -0.0 on main (the true maximum is 1e-4).
    H, h = np.vstack([np.eye(2), -np.eye(2)]), np.array([10.0, 10.0, 0.0, 10.0])
    assert maximize(H, h, [TINY, 0.0]) == pytest.approx(1e-4, rel=1e-12)
    # Rows written at any scale, and a polyhedron of any size, give the same answer.
    assert maximize(1e-8 * H, 1e-8 * h, [TINY, 0.0]) == pytest.approx(1e-4, rel=1e-12)
    assert maximize(H, 1e-9 * h, [1.0, 1.0]) == pytest.approx(2e-8, rel=1e-9)
    assert maximize(H, h, [0.0, 0.0]) == 0.0
    assert maximize(H[:2], h[:2], [-1.0, 0.0]) == np.inf
    assert maximize(np.vstack([H, [[1.0, 0.0]]]), np.append(h, -1e-3), [1.0, 1.0]) is None


def test_a_tiny_input_bound_holds_on_the_certified_region():
    # On main: certified with rho 441.6 while states of the region command 8-18x the bound.
    pwa = bemporad_morari.make_system()
    result = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2",
                           input_bounds=([-TINY], [TINY]))
    if result.success:
        assert_region_holds(result, pwa)
        assert result.region.binding.row.kind == "input"


def test_the_region_does_not_depend_on_the_units_of_the_model():
    # B x 1e5 with |u'| <= 1e-5 and R x 1e10 is the same problem as |u| <= 1 (rho 4.26);
    # main certified rho 332 for it.
    pwa = bemporad_morari.make_system()
    original = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2",
                             input_bounds=bemporad_morari.INPUT_BOUNDS)
    scaled_pwa = scaled_bemporad_morari(1e5)
    scaled = synthesize_pl(scaled_pwa, bemporad_morari.Q, 1e10 * bemporad_morari.R,
                           method="SDP2", input_bounds=([-TINY], [TINY]))
    assert original.success and scaled.success, scaled.message
    assert scaled.region.rho == pytest.approx(original.region.rho, rel=1e-4)
    assert_region_holds(scaled, scaled_pwa, steps=10)
    # The same controller written in other units, of the input and of each state, has the
    # same region and the same terminal level.
    zero_q, zero_r = [np.zeros(2)] * 2, [0.0] * 2
    for states in ((1.0, 1.0), (1e-4, 1e3), (1e6, 1e6)):
        T_inv = np.diag(1.0 / np.array(states))
        other = scaled_bemporad_morari(1e5, states)
        law = PiecewiseAffineControlLaw(other, [k @ T_inv / 1e5 for k in original.K])
        P = [T_inv @ p @ T_inv for p in original.P]
        same = region_from_parts(other, law, PiecewiseQuadratic.lyapunov(P, zero_q, zero_r),
                                 original.transitions,
                                 RegionConstraints.from_arguments(other, ([-TINY], [TINY])))
        assert same.rho == pytest.approx(original.region.rho, rel=1e-9), states
        level = invariant_level(other, P, zero_q, zero_r, law.K, [np.zeros(1)] * 2,
                                ([-TINY], [TINY]))
        assert level == pytest.approx(original.region.rho, rel=1e-9), states


def test_a_huge_lyapunov_matrix_gives_its_true_least_value():
    # P ~ 5e12: Clarabel called this feasible QP PrimalInfeasible on main, which the region
    # read as "no state violates the row" and mpc.certified as an infinite level.
    P = 5e12 * np.array([[2.0, 0.3], [0.3, 1.0]])
    H = np.vstack([np.eye(2), -np.eye(2), [[-1.0, -1.0]]])
    h = np.array([10.0, 10.0, 10.0, 10.0, -0.5])
    a = np.array([1.0, 1.0])
    exact = 0.5 ** 2 / (a @ np.linalg.solve(P, a))   # min x'P x over a'x >= 0.5
    for scale in (1e-12, 1.0):
        found = least_value(scale * P, np.zeros(2), 0.0, 1e-7 * H, 1e-7 * h)
        assert found.status is SolveStatus.OPTIMAL
        assert found.value == pytest.approx(scale * exact, rel=1e-12)
    empty = least_value(P, np.zeros(2), 0.0, H, np.append(h[:4], -30.0))
    assert empty.status is SolveStatus.INFEASIBLE


def test_a_huge_region_level_is_certified_only_where_it_holds():
    # region_level = 1e12 makes P ~ 1e11: main certified rho = inf (the whole box), where
    # the law leaves the domain.
    pwa = bemporad_morari.make_system()
    result = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2",
                           input_bounds=bemporad_morari.INPUT_BOUNDS, region_level=1e12)
    if result.success:
        assert np.isfinite(result.region.rho)
        assert_region_holds(result, pwa, steps=10)


@pytest.mark.parametrize("level", [np.inf, np.nan, -1.0, 0.0, "1", True])
def test_bad_region_levels_are_refused(level):
    with pytest.raises(OptionError, match="region_level"):
        synthesize_pl(bemporad_morari.make_system(), bemporad_morari.Q, bemporad_morari.R,
                      method="SDP2", input_bounds=bemporad_morari.INPUT_BOUNDS,
                      region_level=level)


class _ClaimsInfeasible:
    """A Clarabel that calls every QP PrimalInfeasible (what it did for P ~ 5e12)."""

    def id(self):
        return ClarabelSolver().id()

    def Solve(self, *args):
        class Result:
            def is_success(self):
                return False

            def get_solution_result(self):
                return SolutionResult.kInfeasibleConstraints
        return Result()


@pytest.fixture(scope="module")
def bemporad_morari_sdp2():
    pwa = bemporad_morari.make_system()
    return pwa, synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2")


def test_a_qp_claimed_infeasible_on_a_nonempty_set_fails_every_check(monkeypatch,
                                                                     bemporad_morari_sdp2):
    pwa, result = bemporad_morari_sdp2
    monkeypatch.setattr(quadratic, "ClarabelSolver", _ClaimsInfeasible)
    constrained = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2",
                                input_bounds=bemporad_morari.INPUT_BOUNDS)
    assert not constrained.success and constrained.law is None
    assert "could not be completed" in constrained.message
    assert "LP finds the polyhedron nonempty" in constrained.message
    assert constrained.region.rho == 0 and not constrained.region.contains(np.zeros(2))
    with pytest.raises(SolverFailure, match="PrimalInfeasible|InfeasibleConstraints"):
        certified_region(result, pwa, input_bounds=bemporad_morari.INPUT_BOUNDS)
    with pytest.raises(SolverFailure, match="sublevel-set QP of cell 0"):
        invariant_level(pwa, result.P, [np.zeros(2)] * 2, [0.0] * 2, result.K,
                        [np.zeros(1)] * 2, bemporad_morari.INPUT_BOUNDS)


def test_gaps_none_means_no_gaps(bemporad_morari_sdp2):
    pwa, result = bemporad_morari_sdp2
    assert check_gaps(pwa, None) == ()
    limits = bemporad_morari.INPUT_BOUNDS
    assert (certified_region(result, pwa, input_bounds=limits, gaps=None).rho
            == certified_region(result, pwa, input_bounds=limits).rho)
    with pytest.raises(ShapeError, match="gaps"):
        check_gaps(pwa, "gap")


@pytest.mark.parametrize("kwargs", [{"dims": (0, 0)}, {"dims": (0, 2)}, {"dims": 1},
                                    {"dims": (0, 1.0)}, {"resolution": 1},
                                    {"resolution": 2.5}, {"resolution": "fine"},
                                    {"limits": ((1.0, -1.0), (0.0, 1.0))}])
def test_bad_plot_slice_options_are_refused(kwargs, bemporad_morari_sdp2):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pwa, result = bemporad_morari_sdp2
    region = certified_region(result, pwa, input_bounds=bemporad_morari.INPUT_BOUNDS)
    _, ax = plt.subplots()
    with pytest.raises(OptionError):
        region.plot_slice(ax, **kwargs)
    plt.close("all")


@pytest.mark.parametrize("bounds, error", [
    (([np.inf], [np.inf]), ModelError), (([-np.inf], [-np.inf]), ModelError),
    (([np.nan], [1.0]), ModelError), (([1.0], [0.5]), ModelError),
    ((["-1"], [1.0]), ShapeError), (([-1.0, 0.0], [1.0]), ShapeError)])
def test_bad_input_bounds_are_refused(bounds, error, bemporad_morari_sdp2):
    # On main ([inf], [inf]) was read as "no bound".
    pwa, result = bemporad_morari_sdp2
    with pytest.raises(error, match="input"):
        RegionConstraints.from_arguments(pwa, bounds)
    with pytest.raises(error):
        reachable_transitions(pwa, *bounds)
    with pytest.raises(error):
        CertifiedMPC(pwa, result, 1, bemporad_morari.Q, bemporad_morari.R,
                     input_bounds=bounds)


def test_an_infinite_bound_is_no_bound_only_on_its_own_side(bemporad_morari_sdp2):
    pwa, _ = bemporad_morari_sdp2
    constraints = RegionConstraints.from_arguments(pwa, ([-np.inf], [1.0]))
    assert [str(row) for row, *_ in constraints.rows(pwa, 0)][0] == "input 0 <= u_max"
    assert len(reachable_transitions(pwa, [-np.inf], [1.0])) == 4
    with pytest.raises(ModelError, match=r"u_min = \+inf or u_max = -inf at entries \[0\]"):
        RegionConstraints.from_arguments(pwa, ([np.inf], [np.inf]))


@pytest.mark.parametrize("direction", [[np.nan, 1.0], [np.inf, 0.0]])
def test_non_finite_directions_are_refused(direction, bemporad_morari_sdp2):
    # On main largest_scaling([nan, 1]) returned inf.
    pwa, result = bemporad_morari_sdp2
    region = certified_region(result, pwa, input_bounds=bemporad_morari.INPUT_BOUNDS)
    with pytest.raises(ModelError, match="direction"):
        region.largest_scaling(direction)


@pytest.mark.parametrize("horizon", [0, -1, 2.0, True, "2"])
def test_bad_horizons_are_refused(horizon, bemporad_morari_sdp2):
    pwa, result = bemporad_morari_sdp2
    with pytest.raises(OptionError, match="horizon"):
        CertifiedMPC(pwa, result, horizon, bemporad_morari.Q, bemporad_morari.R)


def test_a_very_long_horizon_is_refused_cleanly(bemporad_morari_sdp2):
    # On main the refusal itself raised ValueError (an integer of 6000 digits to format).
    pwa, result = bemporad_morari_sdp2
    with pytest.raises(MethodError, match=r"2\^19999 x 2 mode sequences"):
        CertifiedMPC(pwa, result, 20000, bemporad_morari.Q, bemporad_morari.R)


@pytest.mark.parametrize("level", [-1.0, 0.0, np.inf, np.nan, "high", True])
def test_bad_terminal_levels_are_refused(level, bemporad_morari_sdp2):
    pwa, result = bemporad_morari_sdp2
    with pytest.raises(OptionError, match="level"):
        certified_terminal(pwa, result, bemporad_morari.INPUT_BOUNDS, level=level)
    with pytest.raises(OptionError, match="level"):
        CertifiedMPC(pwa, result, 1, bemporad_morari.Q, bemporad_morari.R,
                     input_bounds=bemporad_morari.INPUT_BOUNDS, level=level)


@pytest.mark.parametrize("mode", [2, -1, "0", 1.0])
def test_bad_lqr_terminal_modes_are_refused(mode):
    # On main: IndexError, ValueError, or a float taken as a mode.
    with pytest.raises(OptionError, match="mode"):
        lqr_terminal(bemporad_morari.make_system(), bemporad_morari.Q, bemporad_morari.R,
                     mode=mode)


def test_non_finite_states_to_contain_are_refused():
    with pytest.raises(ModelError, match="must_contain has non-finite entries"):
        RegionConstraints.from_arguments(bemporad_morari.make_system(),
                                         must_contain=[[np.nan, 0.0]])
