"""An adversarial table (issue 26): many random systems in rescaled units ``x = S z``
(``S`` from 1e-6 to 1e6), faces, slivers, degenerate cells and rays from the vertex where
cells meet. Every certified answer (``contains`` True, a ray's reach, a gap-free cover) is
re-checked by code written here, independent of the code under test: the membership rule
re-implemented from its documented formula on normalized rows, scipy's LPs, and sampling.

The table's size is small in the suite; ``PWAQR_FULL=1`` runs ten times as many cases.
"""

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron
from scipy.optimize import linprog

from pwaqr_drake import PiecewiseAffineSystem
from pwaqr_drake.analysis.region import CertifiedRegion
from pwaqr_drake.errors import ModelError
from pwaqr_drake.model.cover import ROUNDING_FLOOR, uncovered_pieces
from pwaqr_drake.model.quadratic import PiecewiseQuadratic
from pwaqr_drake.model.polyhedra import contains
from pwaqr_drake.model.rays import ray_interval
from pwaqr_drake.records import SolveStatus

_SPEC = importlib.util.spec_from_file_location(
    "soundness_table", Path(__file__).resolve().parents[1] / "benchmarks" / "soundness_table.py")
TABLE = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(TABLE)

FULL = os.environ.get("PWAQR_FULL") == "1"
CASES = 200 if FULL else 20
SCALES = (1e-6, 1e-3, 1.0, 1e3, 1e6)
#: The rule of docs/math.md, "Membership", re-implemented: slack 1e-9 (|b| + sum_j |a_j| |x_j|)
#: per normalized row.
RULE = 1e-9


def member(H, h, x, rule=RULE):
    """The documented membership rule, written independently of pwaqr_drake: for each
    state (a row of ``x``, or ``x`` itself) whether every normalized row passes."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    norms = np.linalg.norm(H, axis=1)
    if np.any(h[norms == 0] < 0):
        return np.zeros(len(x), dtype=bool) if x.shape[0] > 1 else False
    a, b = H[norms > 0] / norms[norms > 0, None], h[norms > 0] / norms[norms > 0]
    ok = np.all(x @ a.T - b <= rule * (np.abs(b)[None, :] + np.abs(x) @ np.abs(a).T), axis=1)
    return ok if len(ok) > 1 else bool(ok[0])


def owner(cells, domain, x):
    """Per state (rows of ``x``): the lowest-index cell that holds it (the plant's tie
    rule), or -1."""
    x = np.atleast_2d(x)
    found = np.full(len(x), -1)
    inside = np.atleast_1d(member(*domain, x))
    for i in reversed(range(len(cells))):
        found[np.atleast_1d(member(*cells[i], x)) & inside] = i
    return found


def fan(rng, n_cells, unit):
    """``n_cells`` planar cones meeting at the origin (random angles: the sectors of
    ``benchmarks/soundness_table.py``), each row scaled by a random factor in 1e-8..1e8 (the
    rule must not care), in the unit ``x = unit * z``."""
    rows_z, angles = TABLE.fan(rng, n_cells)
    cells = [(rows * 10.0 ** rng.uniform(-8, 8, size=(2, 1)) / unit, np.zeros(2))
             for rows in rows_z]
    side = 10.0 * unit
    domain = (np.vstack([np.eye(2), -np.eye(2)]), np.full(4, side))
    return cells, domain, angles


def system(cells, domain):
    return PiecewiseAffineSystem([np.eye(2)] * len(cells), [np.ones((2, 1))] * len(cells),
                                 cells=[HPolyhedron(H, h) for H, h in cells],
                                 domain=HPolyhedron(*domain))


def region(pwa, P, rho):
    return CertifiedRegion(rho=rho, closed=True, binding=None, candidates=(), pwa=pwa, law=None,
                           V=PiecewiseQuadratic.of(list(P)), constraints=None)


def in_region(cells, domain, P, rho, states):
    """Per state (rows): in the region by the independent rule."""
    states = np.atleast_2d(states)
    cell = owner(cells, domain, states)
    values = np.array([x @ P[i] @ x if i >= 0 else np.inf for i, x in zip(cell, states)])
    return (cell >= 0) & (values <= rho)


@pytest.mark.parametrize("seed", range(CASES))
def test_rays_from_the_vertex_where_cells_meet(seed):
    rng = np.random.default_rng(seed)
    unit = SCALES[seed % len(SCALES)]
    cells, domain, angles = fan(rng, int(rng.integers(2, 6)), unit)
    try:
        pwa = system(cells, domain)
    except ModelError as error:
        # A typed refusal of a sliver cell (its inscribed radius below the interior
        # tolerance, which is absolute: docs/limitations.md) is an answer, not a wrong one.
        assert "no interior" in str(error)
        return
    P = []
    for _ in cells:
        M = rng.normal(size=(2, 2))
        P.append((M @ M.T + 0.2 * np.eye(2)) / unit ** 2)
    rho = float(rng.uniform(0.5, 5.0))
    L = region(pwa, P, rho)
    # Rays along every shared face, and random ones.
    directions = [np.array([np.cos(a), np.sin(a)]) for a in angles]
    directions += list(rng.normal(size=(3, 2)))
    for d in directions:
        t = L.largest_scaling(d)
        assert np.isfinite(t) and t > 0, (seed, d, t)
        # Certified: every sampled point before t is in L by the independent rule ...
        before = np.linspace(0.0, t, 400, endpoint=False)
        good = in_region(cells, domain, P, rho, before[:, None] * d)
        assert np.all(good), (seed, d, t, before[~good][:3])
        # ... and the envelope is tight: a point just beyond it is not.
        beyond = t * (1 + np.array([1e-7, 1e-5, 1e-3]))
        assert not np.all(in_region(cells, domain, P, rho, beyond[:, None] * d)), (seed, d, t)


def chebyshev(H, h):
    """scipy's LP for the largest ball in ``{H x <= h}``: ``(radius, centre)``."""
    norms = np.linalg.norm(H, axis=1)
    A = np.hstack([H, norms[:, None]])
    n = H.shape[1]
    res = linprog(np.append(np.zeros(n), -1.0), A_ub=A, b_ub=h,
                  bounds=[(None, None)] * n + [(None, None)], method="highs")
    return res.x[-1], res.x[:n]


@pytest.mark.parametrize("seed", range(CASES))
def test_contains_in_any_unit_and_row_scaling(seed):
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(2, 5))
    unit = SCALES[seed % len(SCALES)]
    # A random polytope around a random centre, rows scaled by 1e-8..1e8.
    normals = np.vstack([rng.normal(size=(n + 2, n)), np.eye(n), -np.eye(n)])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    centre = rng.normal(size=n)
    h = normals @ centre + rng.uniform(0.1, 1.0, size=len(normals))
    scale = 10.0 ** rng.uniform(-8, 8, size=len(normals))
    H, hh = normals * scale[:, None] / unit, h * scale
    radius, inside = chebyshev(normals, h)
    assert radius > 0
    assert contains(H, hh, unit * inside)
    for k in range(len(hh)):
        # The closest point of facet k to the centre, then beyond it by 1e-6 of the size.
        a, b = normals[k], h[k]
        foot = inside - (a @ inside - b) * a
        size = np.linalg.norm(foot) + abs(b)
        out = unit * (foot + 1e-6 * size * a)
        assert not contains(H, hh, out), (seed, k)
        assert contains(H, hh, out) == member(H, hh, out)
        back = unit * (foot - 1e-6 * size * a)
        assert contains(H, hh, back) == member(H, hh, back)


@pytest.mark.parametrize("seed", range(CASES))
def test_slivers_between_cells_are_gaps_or_covered(seed):
    rng = np.random.default_rng(2000 + seed)
    unit = SCALES[seed % len(SCALES)]
    half_width = 10.0 ** rng.uniform(0, 6) * unit
    # Down to the cover's stated resolution, ROUNDING_FLOOR times the data's scale (the
    # LPs' own accuracy: docs/limitations.md); thinner strips are a stated limit.
    width = max(10.0 ** rng.uniform(-9, -4) * unit, 10 * ROUNDING_FLOOR * half_width)
    angle = rng.uniform(0, np.pi)
    a = np.array([np.cos(angle), np.sin(angle)])
    offset = rng.uniform(-1, 1) * unit
    row_scale = 10.0 ** rng.uniform(-6, 6)
    cells = [(row_scale * a[None, :], np.array([row_scale * offset])),
             (-a[None, :], np.array([-offset - width]))]
    domain = (np.vstack([np.eye(2), -np.eye(2)]), np.full(4, half_width))
    pieces = uncovered_pieces(HPolyhedron(*domain), [HPolyhedron(H, h) for H, h in cells])
    # States across the strip near its point closest to the origin, and along it.
    base = (offset + 0.5 * width) * a
    along = np.array([-a[1], a[0]])
    for x in [base + s * along for s in (0.0, 0.1 * unit, -0.3 * unit)]:
        if not member(*domain, x):
            continue
        if owner(cells, domain, x)[0] < 0:
            # In no cell by the rule: the cover must report a piece that holds it.
            assert any(member(H, h, x) for H, h in pieces), (seed, x, width, half_width)


@pytest.mark.parametrize("seed", range(CASES))
def test_ray_interval_is_the_rule_along_the_ray(seed):
    rng = np.random.default_rng(3000 + seed)
    unit = SCALES[seed % len(SCALES)]
    n = 3
    H = rng.normal(size=(6, n)) * 10.0 ** rng.uniform(-6, 6, size=(6, 1))
    h = np.abs(rng.normal(size=6)) * np.linalg.norm(H, axis=1) * unit
    d = rng.normal(size=n) * unit
    o = rng.normal(size=n) * 0.1 * unit
    if seed % 3 == 0:
        # A ray along a facet: the origin on row 0, the direction in its plane.
        o = o - (H[0] @ o - h[0]) / (H[0] @ H[0]) * H[0]
        d = d - (H[0] @ d) / (H[0] @ H[0]) * H[0]
    for lo, hi in ray_interval(H, h, d, o, start=0.0, stop=10.0):
        samples = np.linspace(lo, min(hi, 10.0), 50)
        assert np.all(member(H, h, o + samples[1:-1, None] * d)), (seed, lo, hi)
        # At the ends the two ways of rounding the same rule may differ in the last bits.
        assert np.all(member(H, h, o + samples[[0, -1], None] * d, 1.001 * RULE)), (seed, lo, hi)
    # And the points outside every interval are outside by the rule.
    intervals = ray_interval(H, h, d, o, start=0.0, stop=10.0)
    for s in np.linspace(0.0, 10.0, 101):
        covered = any(lo - 1e-9 * max(1, abs(lo)) <= s <= hi + 1e-9 * max(1, abs(hi))
                      for lo, hi in intervals)
        if not covered:
            assert not member(H, h, o + s * d), (seed, s)


def scipy_plan_exists(cells, domain, A, B, x0, u_max):
    """Whether some N = 2 plan from ``x0`` (first mode by the tie rule, any second mode)
    keeps ``x_1`` in its cell and the domain, ``x_2`` in the domain and ``|u| <= u_max``, with
    room ``1e-6`` of the data's scale in every row (scipy's HiGHS, one LP per second mode)."""
    first = owner(cells, domain, x0)[0]
    if first < 0:
        return False
    scale = max(np.abs(x0).max(), u_max)
    Hd = domain[0] / np.linalg.norm(domain[0], axis=1, keepdims=True)
    hd = domain[1] / np.linalg.norm(domain[0], axis=1)
    for middle in range(len(cells)):
        Hc = cells[middle][0] / np.linalg.norm(cells[middle][0], axis=1, keepdims=True)
        hc = cells[middle][1] / np.linalg.norm(cells[middle][0], axis=1)
        x1_0, Bf = A[first] @ x0, B[first]
        # x_1 = x1_0 + Bf u0; x_2 = A_m x_1 + B_m u1.
        rows, bounds = [], []
        for H, h in ((Hc, hc), (Hd, hd)):
            rows.append(np.hstack([H @ Bf, np.zeros((len(h), 1))]))
            bounds.append(h - H @ x1_0 - 1e-6 * scale)
        Am, Bm = A[middle], B[middle]
        rows.append(np.hstack([Hd @ Am @ Bf, Hd @ Bm]))
        bounds.append(hd - Hd @ Am @ x1_0 - 1e-6 * scale)
        res = linprog(np.zeros(2), A_ub=np.vstack(rows), b_ub=np.concatenate(bounds),
                      bounds=[(-u_max, u_max)] * 2, method="highs")
        if res.status == 0:
            return True
    return False


@pytest.mark.parametrize("seed", range(CASES // 2))
def test_hybrid_mpc_plans_in_rescaled_units(seed):
    """Random 2- to 4-cell fans in units 1e-6..1e6 (rows scaled 1e-8..1e8), random stable
    and unstable modes, HybridMPC (branch and bound) N = 2: every plan called feasible is
    stepped here with the system's own matrices and each state checked against its mode's
    cell by the independent rule (at the plans' relative 1e-7) and the bounds."""
    from pwaqr_drake.mpc import HybridMPC
    rng = np.random.default_rng(4000 + seed)
    unit = SCALES[seed % len(SCALES)]
    cells, domain, _ = fan(rng, int(rng.integers(2, 5)), unit)
    s = len(cells)
    A = [np.eye(2) + 0.3 * rng.normal(size=(2, 2)) for _ in range(s)]
    B = [rng.normal(size=(2, 1)) for _ in range(s)]
    pwa = PiecewiseAffineSystem(A, B, cells=[HPolyhedron(H, h) for H, h in cells],
                                domain=HPolyhedron(*domain))
    mpc = HybridMPC(pwa, 2, np.eye(2), np.eye(1), solver="bnb",
                    input_bounds=([-5.0 * unit], [5.0 * unit]))
    for _ in range(3):
        x0 = rng.uniform(-3, 3, size=2) * unit
        solution = mpc.solve(x0)
        if solution.status is SolveStatus.INFEASIBLE:
            # A verdict too: scipy's LPs find no plan with 1e-6 (relative) room either.
            assert not scipy_plan_exists(cells, domain, A, B, x0, 5.0 * unit), (seed, x0)
        if not solution.success:
            continue
        x = x0.copy()
        scale = np.max(np.abs(np.vstack([x0, solution.states])))
        for k, (u, i) in enumerate(zip(solution.inputs, solution.modes)):
            if k == 0:
                assert owner(cells, domain, x)[0] == i or member(*cells[i], x, 1e-7)
            else:
                # The independent rule at the plans' tolerance, with the plan's scale.
                a = cells[i][0] / np.linalg.norm(cells[i][0], axis=1, keepdims=True)
                assert np.all(a @ x <= 1e-7 * scale), (seed, k, x, i)
            assert np.all(np.abs(u) <= 5.0 * unit * (1 + 1e-7))
            x = A[i] @ x + B[i] @ u
        assert np.all(np.abs(x) <= 10.0 * unit * (1 + 1e-7))
        # The reported cost is the cost of the plan stepped here.
        cost, y = 0.0, x0.copy()
        for u, i in zip(solution.inputs, solution.modes):
            cost += y @ y + u @ u
            y = A[i] @ y + B[i] @ u
        assert solution.cost == pytest.approx(cost, rel=1e-9, abs=1e-300)


def test_infeasible_verdicts_in_large_units():
    from pwaqr_drake.mpc import HybridMPC
    rng = np.random.default_rng(4004)
    unit = 1e6
    cells, domain, _ = fan(rng, int(rng.integers(2, 5)), unit)
    s = len(cells)
    A = [np.eye(2) + 0.3 * rng.normal(size=(2, 2)) for _ in range(s)]
    B = [rng.normal(size=(2, 1)) for _ in range(s)]
    pwa = PiecewiseAffineSystem(A, B, cells=[HPolyhedron(H, h) for H, h in cells],
                                domain=HPolyhedron(*domain))
    mpc = HybridMPC(pwa, 2, np.eye(2), np.eye(1), solver="bnb",
                    input_bounds=([-5.0 * unit], [5.0 * unit]))
    for _ in range(3):
        x0 = rng.uniform(-3, 3, size=2) * unit
        if mpc.solve(x0).status is SolveStatus.INFEASIBLE:
            assert not scipy_plan_exists(cells, domain, A, B, x0, 5.0 * unit), x0
