"""Certified regions against brute force: polygon-edge enumeration, dense sampling, simulation."""

import dataclasses

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron, VPolytope

from pwaqr_drake import (MethodError, ModelError, PiecewiseAffineSystem, ShapeError, box,
                         synthesize_pl, synthesize_pwa)
from pwaqr_drake.analysis.constraints import ConstraintRow, RegionConstraints
from pwaqr_drake.analysis.region import certified_region
from pwaqr_drake.systems import bemporad_morari, four_cell, spring_wall

#: Slack of the brute-force constraint checks (rounding of ``u = K x`` and ``x+``).
SLACK = 1e-11

#: Edge samples are moved this fraction towards their polygon's centre, into the strictly
#: violating side (a state on the row's own boundary satisfies it, and membership of the
#: successor in the domain has a tolerance of 1e-9).
INWARD = 1e-7


def four_cell_in_box():
    """The 4-cell system of Section V-B within the box |x| <= 5 (its cells are quadrants)."""
    cells = [HPolyhedron(c.A(), c.b()) for c in four_cell.make_system().cells]
    return PiecewiseAffineSystem(four_cell.A, [four_cell.B] * 4, cells=cells,
                                 domain=box([-5.0, -5.0], [5.0, 5.0]))


CASES = {
    "bemporad_morari_input": (bemporad_morari.make_system, bemporad_morari.Q,
                              bemporad_morari.R, "SDP2", bemporad_morari.INPUT_BOUNDS, None),
    "bemporad_morari_state": (bemporad_morari.make_system, bemporad_morari.Q,
                              bemporad_morari.R, "SDP2", None,
                              (np.array([[1.0, 1.0], [0.0, -1.0]]), np.array([6.0, 4.0]))),
    "spring_wall_input": (spring_wall.make_system, spring_wall.Q, spring_wall.R, "SDP2*",
                          (np.array([-4.0]), np.array([4.0])), None),
    "four_cell_domain": (four_cell_in_box, four_cell.Q, four_cell.R, "SDP2", None, None),
    # The full-form V = x'P x + 2 q'x + r and u = K x + b of the PWA controller (29).
    "spring_wall_pwa": (spring_wall.make_system, spring_wall.Q, spring_wall.R, "PWA",
                        (np.array([-4.0]), np.array([4.0])), None),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    make, Q, R, method, inputs, states = CASES[request.param]
    pwa = make()
    result = (synthesize_pwa(pwa, Q, R, max_iterations=3) if method == "PWA"
              else synthesize_pl(pwa, Q, R, method=method))
    assert result.success, result.message
    region = certified_region(result, pwa, input_bounds=inputs, state_constraints=states)
    return request.param, pwa, result, region


def modes_of(pwa, X):
    """Vectorized :meth:`PiecewiseAffineSystem.mode_of`: -1 outside the domain or every cell."""
    def inside(poly):
        H, h = poly.A(), poly.b()
        return np.all(X @ H.T <= h + 1e-9 * (1.0 + np.abs(h)), axis=1)

    modes = np.full(len(X), -1)
    in_domain = inside(pwa.domain)
    for i in reversed(range(pwa.num_modes)):
        modes[in_domain & inside(pwa.cells[i])] = i
    return modes


def values(region, X, modes):
    V = np.full(len(X), np.inf)
    for i in range(region.pwa.num_modes):
        rows = modes == i
        x = X[rows]
        V[rows] = np.einsum("ka,ab,kb->k", x, region.P[i], x) + 2.0 * x @ region.q[i] + region.r[i]
    return V


def step_and_check(region, X, modes):
    """Successors, and whether each state violates a constraint (its own, its input's or its
    successor leaving the domain)."""
    pwa, law, c = region.pwa, region.law, region.constraints
    successors, bad = np.full_like(X, np.nan), modes < 0
    for i in range(pwa.num_modes):
        rows = modes == i
        x = X[rows]
        u = x @ law.K[i].T + law.b[i]
        nxt = x @ pwa.A[i].T + u @ pwa.B[i].T + pwa.c[i]
        violated = np.any(x @ c.G.T > c.g + SLACK, axis=1)
        violated |= np.any(u > c.input_upper + SLACK, axis=1)
        violated |= np.any(u < c.input_lower - SLACK, axis=1)
        violated |= modes_of(pwa, nxt) < 0
        successors[rows], bad[rows] = nxt, bad[rows] | violated
    return successors, bad


def polygon_edges(H, h):
    """The edges of the bounded polygon ``{H x <= h}`` as pairs of vertices (none if empty)."""
    polygon = HPolyhedron(H, h)
    if polygon.IsEmpty():
        return []
    vertices = VPolytope(polygon).vertices().T
    center = vertices.mean(axis=0)
    order = np.argsort(np.arctan2(*(vertices - center).T[::-1]))
    vertices = vertices[order]
    return [(vertices[k], vertices[(k + 1) % len(vertices)]) for k in range(len(vertices))]


def violating_polygons(region):
    """``(mode, row, H, h)`` of every cell within the domain intersected with the violating
    side of one constraint row: the sets whose least ``V`` the region's QPs compute."""
    pwa = region.pwa
    found = []
    for i in range(pwa.num_modes):
        H = np.vstack([pwa.cells[i].A(), pwa.domain.A()])
        h = np.concatenate([pwa.cells[i].b(), pwa.domain.b()])
        for row, a_x, a_u, bound in region.constraints.rows(pwa, i):
            a = a_x + region.law.K[i].T @ a_u
            limit = bound - a_u @ region.law.b[i]
            found.append((i, row, np.vstack([H, -a]), np.append(h, -limit)))
    return found


def enumerated_levels(region):
    """``{(mode, row): least V_i}`` over every violating polygon with an interior, by
    enumerating its edges (``V_i`` is a convex quadratic, so its minimum lies on an edge or at
    the free minimizer)."""
    levels = {}
    for i, row, H, h in violating_polygons(region):
        if HPolyhedron(H, h).IsEmpty() or not np.all(h - H @ HPolyhedron(H, h).ChebyshevCenter()
                                                       > 1e-9):
            continue
        P, q, r = region.P[i], region.q[i], region.r[i]
        free = -np.linalg.solve(P, q)
        best = free @ P @ free + 2 * q @ free + r if np.all(H @ free <= h + SLACK) else np.inf
        for p0, p1 in polygon_edges(H, h):
            e = p1 - p0
            alpha, beta = e @ P @ e, e @ (P @ p0 + q)
            s = np.clip(-beta / alpha, 0.0, 1.0) if alpha > 0 else 0.0
            x = p0 + s * e
            best = min(best, x @ P @ x + 2 * q @ x + r)
        levels[(i, row)] = best
    return levels


def sampled_states(region, per_edge=20000, grid=201):
    """A dense grid of the domain plus dense samples of every violating polygon's edges."""
    lower, upper = -region.pwa.domain.b()[2:], region.pwa.domain.b()[:2]
    axes = [np.linspace(lower[k], upper[k], grid) for k in range(2)]
    samples = [np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2)]
    s = np.linspace(0.0, 1.0, per_edge)[:, None]
    for _, _, H, h in violating_polygons(region):
        edges = polygon_edges(H, h)
        if edges:
            center = np.mean([p0 for p0, _ in edges], axis=0)
            samples += [p0 + s * (p1 - p0) + INWARD * (center - p0 - s * (p1 - p0))
                        for p0, p1 in edges]
    return np.vstack(samples)


def test_level_equals_edge_enumeration(case):
    name, _, _, region = case
    exact = enumerated_levels(region)
    assert np.isfinite(region.rho), name
    assert abs(region.rho - min(exact.values())) <= 1e-9 * max(1.0, region.rho), name
    # Every cell and row: the QP's level is the enumerated one; rows without one never bind.
    found = {(c.mode, c.row): c.level for c in region.candidates}
    assert set(found) == set(exact), name
    for key, level in found.items():
        assert abs(level - exact[key]) <= 1e-9 * max(1.0, abs(level)), (name, key)


def test_level_is_the_largest_invariant_level_by_sampling_and_simulation(case):
    name, pwa, _, region = case
    X0 = sampled_states(region)
    modes = modes_of(pwa, X0)
    X0, modes = X0[modes >= 0], modes[modes >= 0]
    V0 = values(region, X0, modes)
    inside = V0 <= region.rho * (1 + 1e-12)
    failed, left = np.zeros(len(X0), bool), np.zeros(len(X0), bool)
    running = np.arange(len(X0))
    X, current = X0, modes
    for _ in range(50):
        successors, bad = step_and_check(region, X, current)
        failed[running[bad]] = True
        running, X = running[~bad], successors[~bad]
        current = modes_of(pwa, X)
        left[running] |= inside[running] & (values(region, X, current) > region.rho * (1 + 1e-9))
    # Forward invariance: no state of L ever violates a constraint or leaves L.
    assert not np.any(failed & inside), name
    assert not np.any(left), name
    # The largest level below which no sampled run violates: never below rho*, within 1e-6.
    brute = np.min(V0[failed])
    assert region.rho <= brute, (name, region.rho, brute)
    assert brute - region.rho <= 1e-6 * max(1.0, region.rho), (name, region.rho, brute)


def test_binding_state_attains_the_level_on_its_row(case):
    name, pwa, _, region = case
    binding = region.binding
    x = binding.state
    assert pwa.cells[binding.mode].PointInSet(x, 1e-9)
    i = binding.mode
    V = x @ region.P[i] @ x + 2 * region.q[i] @ x + region.r[i]
    assert V == pytest.approx(region.rho, rel=1e-12)
    assert region.closed and not binding.attained_inside
    assert region.contains(x) and not region.contains(1.001 * x)


def test_largest_scaling_agrees_with_bisection(case):
    name, _, _, region = case
    for direction in ([1.0, 0.0], [0.3, 1.0], [-1.0, 0.5], [-0.2, -1.0]):
        d = np.array(direction)
        t = region.largest_scaling(d)
        grid = np.linspace(0.0, t, 2001)[:-1]
        assert all(region.contains(s * d) for s in grid), (name, direction)
        assert not all(region.contains(s * d) for s in np.linspace(t, t * 1.001, 20)), name


def test_bemporad_morari_pl_controller_exceeds_the_limit_outside_its_region():
    pwa = bemporad_morari.make_system()
    result = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2")
    assert abs(result.law(np.array([9.0, 9.0]))[0]) == pytest.approx(7.224, abs=1e-3)
    region = certified_region(result, pwa, input_bounds=bemporad_morari.INPUT_BOUNDS)
    assert region.binding.row == ConstraintRow("input", 0, "lower")
    assert not region.contains(np.array([9.0, 9.0]))
    # Without input limits only the domain binds: the successor of a corner state leaves it.
    free = certified_region(result, pwa)
    assert free.binding.row.kind == "successor" and free.rho > 70 * region.rho


def test_unconstrained_linear_system_has_infinite_level():
    pwa = PiecewiseAffineSystem.from_linear(np.array([[1.0, 0.1], [0.0, 1.0]]),
                                            np.array([[0.0], [0.1]]))
    result = synthesize_pl(pwa, np.eye(2), np.eye(1))
    region = certified_region(result, pwa)
    assert region.rho == np.inf and region.binding is None and region.candidates == ()
    assert region.contains(np.array([1e6, -1e6]))
    assert region.largest_scaling(np.array([1.0, 2.0])) == np.inf
    # One input limit: rho* = u_max^2 / (K P^-1 K'), the ellipsoid's support in the gain row.
    limited = certified_region(result, pwa, input_bounds=(np.array([-np.inf]), np.array([2.0])))
    K, P = result.K[0], result.P[0]
    assert limited.rho == pytest.approx(4.0 / float((K @ np.linalg.solve(P, K.T))[0, 0]), rel=1e-9)
    assert limited.binding.row == ConstraintRow("input", 0, "upper")


def test_a_row_violated_at_the_minimum_of_v_gives_an_open_region():
    pwa = PiecewiseAffineSystem.from_linear(0.5 * np.eye(2), np.eye(2))
    result = synthesize_pl(pwa, np.eye(2), np.eye(2))
    region = certified_region(result, pwa, state_constraints=(np.array([[1.0, 0.0]]),
                                                              np.array([-1.0])))
    assert region.rho == pytest.approx(0.0, abs=1e-12) and not region.closed
    assert not region.contains(np.zeros(2))
    assert region.largest_scaling(np.array([1.0, 0.0])) == 0.0


def test_a_state_constraint_on_a_facet_is_never_violated():
    pwa = bemporad_morari.make_system()
    result = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2")
    # x_1 <= 10 is a domain facet: no state of the domain violates it.
    facet = certified_region(result, pwa, state_constraints=(np.array([[1.0, 0.0]]),
                                                             np.array([10.0])))
    assert all(c.row.kind != "state" for c in facet.candidates)


def test_bad_constraints_are_refused():
    pwa = bemporad_morari.make_system()
    result = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2")
    with pytest.raises(ShapeError, match=r"u_max must have shape \(1,\)"):
        certified_region(result, pwa, input_bounds=(np.array([-1.0]), np.array([1.0, 2.0])))
    with pytest.raises(ShapeError, match="must be a pair"):
        certified_region(result, pwa, input_bounds=np.array([1.0]))
    with pytest.raises(ModelError, match="u_min has NaN entries"):
        certified_region(result, pwa, input_bounds=(np.array([np.nan]), np.array([1.0])))
    with pytest.raises(ModelError, match="u_min > u_max at entries"):
        certified_region(result, pwa, input_bounds=(np.array([1.0]), np.array([-1.0])))
    with pytest.raises(ShapeError, match=r"G must have shape \(k, 2\)"):
        certified_region(result, pwa, state_constraints=(np.ones((1, 3)), np.ones(1)))
    with pytest.raises(ModelError, match="must be finite"):
        certified_region(result, pwa, state_constraints=(np.ones((1, 2)), np.array([np.nan])))
    with pytest.raises(ShapeError, match=r"must_contain must have shape \(p, 2\)"):
        RegionConstraints.from_arguments(pwa, must_contain=np.ones(2))
    with pytest.raises(ModelError, match="state 0 .* lies outside the domain"):
        RegionConstraints.from_arguments(pwa, must_contain=[[20.0, 0.0]])
    failed = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP4",
                           x0=np.array([10.0, 10.0]), input_bounds=(np.array([-0.5]),
                                                                    np.array([0.5])))
    with pytest.raises(MethodError, match="no certified controller"):
        certified_region(failed, pwa)
    region = certified_region(result, pwa)
    with pytest.raises(ShapeError, match=r"direction must have shape \(2,\)"):
        region.largest_scaling(np.ones(3))
    with pytest.raises(ShapeError, match="direction must be nonzero"):
        region.largest_scaling(np.zeros(2))


def test_plot_slice_draws_the_region(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pwa = bemporad_morari.make_system()
    result = synthesize_pl(pwa, bemporad_morari.Q, bemporad_morari.R, method="SDP2")
    region = certified_region(result, pwa, input_bounds=bemporad_morari.INPUT_BOUNDS)
    figure, ax = plt.subplots()
    assert region.plot_slice(ax, resolution=40) is ax
    assert len(ax.collections) >= 1 and ax.get_xlabel() == "x[0]"
    figure.savefig(tmp_path / "slice.png")
    plt.close(figure)
    assert (tmp_path / "slice.png").stat().st_size > 0
    with pytest.raises(ShapeError, match=r"point must have shape \(2,\)"):
        region.plot_slice(ax, point=np.zeros(3))
    line = PiecewiseAffineSystem.from_linear(0.5 * np.eye(2), np.eye(2))
    unbounded = certified_region(synthesize_pl(line, np.eye(2), np.eye(2)), line)
    with pytest.raises(ShapeError, match="unbounded in the slice: give limits"):
        unbounded.plot_slice(ax)


def test_transition_outside_s_bounds_the_region():
    # The spring wall with (1, 0) removed from S: a successor back in the free cell is not
    # covered by the decrease, so the region stops below the least V that makes one.
    pwa = spring_wall.make_system()
    result = synthesize_pl(pwa, spring_wall.Q, spring_wall.R, method="SDP2*")
    reduced = dataclasses.replace(result, transitions=((0, 0), (0, 1), (1, 1)))
    region = certified_region(reduced, pwa)
    assert region.binding.row == ConstraintRow("transition", 0) and not region.closed
    x = region.binding.state
    successor = (pwa.A[1] + pwa.B[1] @ result.K[1]) @ x + pwa.c[1]
    assert pwa.cells[0].PointInSet(successor, 1e-7) and pwa.cells[1].PointInSet(x, 1e-9)
    assert 0 < region.rho < certified_region(result, pwa).rho


def test_readme_region_example_runs():
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    code = next(block for block in re.findall(r"```python\n(.*?)```", readme, re.S)
                if "certified_region" in block)
    exec(compile(code, "README.md", "exec"), {})


def gapped_line(a):
    """``x+ = a x + u`` on the cells [-1, 0.2] and [0.4, 1] of the domain [-1, 1], and the gap
    (0.2, 0.4) that no cell covers, as ``(pwa, (H, h))``."""
    def interval(lo, hi):
        return HPolyhedron(np.array([[1.0], [-1.0]]), np.array([hi, -lo]))

    pwa = PiecewiseAffineSystem([np.array([[a]])] * 2, [np.array([[1.0]])] * 2,
                                cells=[interval(-1.0, 0.2), interval(0.4, 1.0)],
                                domain=interval(-1.0, 1.0))
    return pwa, (np.array([[1.0], [-1.0]]), np.array([0.4, -0.2]))


def test_gaps_of_the_domain_bound_the_region():
    # x+ = x / 2 on gapped_line: from [0.4, 0.8] the successor lands in the gap, so with it
    # rho = V(0.4) = 0.16.
    from pwaqr_drake.model.control import PiecewiseAffineControlLaw
    from pwaqr_drake.analysis.region import region_from_parts
    from pwaqr_drake.model.quadratic import PiecewiseQuadratic

    pwa, gap = gapped_line(0.5)
    law = PiecewiseAffineControlLaw(pwa, [np.zeros((1, 1))] * 2)
    parts = (pwa, law, PiecewiseQuadratic.of([np.eye(1)] * 2), pwa.all_transitions(),
             RegionConstraints.from_arguments(pwa))
    assert region_from_parts(*parts).rho == np.inf
    region = region_from_parts(*parts, gaps=[gap])
    assert region.rho == pytest.approx(0.16, abs=1e-9)
    assert region.binding.mode == 1 and str(region.binding.row) == "successor in gap 0 (in no cell)"
    assert not region.closed and not region.contains(np.array([0.4]))
    assert region.contains(np.array([-0.39]))


def test_bad_gaps_are_refused():
    from pwaqr_drake import ModelError, ShapeError
    from pwaqr_drake.analysis.constraints import check_gaps
    from pwaqr_drake.systems import bemporad_morari

    pwa = bemporad_morari.make_system()
    assert check_gaps(pwa, [([[1.0, 0.0]], [2.0])])[0][0].shape == (1, 2)
    with pytest.raises(ShapeError, match=r"gaps\[1\]: H must have shape \(k, 2\) and h \(k,\); "
                                         r"got H \(1, 3\) and h \(1,\)"):
        check_gaps(pwa, [([[1.0, 0.0]], [2.0]), ([[1.0, 0.0, 0.0]], [2.0])])
    with pytest.raises(ShapeError, match=r"gaps\[0\] must be a pair \(H, h\)"):
        check_gaps(pwa, [np.ones(3)])
    with pytest.raises(ModelError, match=r"gaps\[0\]: H and h must be finite"):
        check_gaps(pwa, [([[np.inf, 0.0]], [2.0])])
