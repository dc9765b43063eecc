"""An adversarial soundness table (issue 26, second pass): every certified answer re-checked
by code written here, independent of the code under test.

Usage::

    python3 benchmarks/soundness_table.py --quick   # the suite's size (tests/test_adversarial_table.py)
    python3 benchmarks/soundness_table.py           # the record (ten times as many cases)

Writes ``benchmarks/results/soundness_table.json`` (``--out`` for another folder): per class
the probes, the wrong certified answers, the untyped errors and the conservative (sound but
useless) answers. The systems are random and rescaled, ``x = S z`` with ``S`` uniform (1e-6 ..
1e6) or diagonal with mixed units (one coordinate in 1e-6 .. 1e-3, the other in 1 .. 1e3),
every row multiplied by a random factor 1e-8 .. 1e8. The checks work in the unit problem's
coordinates ``z`` (where the data were drawn) with the documented membership rule
re-implemented, scipy's LPs and QPs, and sampling:

* ``ray``: ``CertifiedRegion.largest_scaling`` on fans of 2-5 cells meeting at the origin,
  along every shared face, from the vertex and at random: every sampled point before the
  answer is in the region, a point a relative 1e-3 beyond is not (unless the domain ends
  there); 0 where the region holds ``0.5 t d`` counts as conservative.
* ``membership``: ``contains`` on random polytopes (near-parallel rows included) against the
  rule, and points a relative 1e-6 (of their coordinates' units) past a facet.
* ``cover``: strips between two cells down to the cover's resolution, along the axes and far
  from the origin: a state in no cell by the rule lies in a reported gap.
* ``hybrid``: ``HybridMPC`` (every installed back end) and ``brute_force`` at N = 2: plans
  stepped with the system's matrices and read in ``z``; "optimal" costs against scipy's
  SLSQP per mode sequence in ``z``; "infeasible" against scipy's LPs with room.
* ``feasible_set``: ``CertifiedMPC.feasible_set().largest_scaling`` on the 4-cell system
  (with a margin, whose certified terminal set is empty, the answer must be a refusal) from
  the vertex where the cells meet: points before the answer hold
  ``contains`` and a plan found by scipy alone, short closed loops from inside stay planned
  (by scipy again), ``level=None`` is refused; 0 where ``contains(1e-3 d)`` is conservative.
* ``hostile``: entry points with hostile input (NaN, inf, wrong shapes, empty sets, strings):
  anything but a ``PwaqrValueError`` is an untyped error.
"""

import argparse
import importlib.util
import json
import time
from pathlib import Path

import numpy as np
from pydrake.geometry.optimization import HPolyhedron
from scipy.optimize import linprog, minimize

from pwaqr_drake import PiecewiseAffineSystem
from pwaqr_drake.analysis.region import CertifiedRegion
from pwaqr_drake.errors import ModelError, PwaqrValueError
from pwaqr_drake.model.cover import ROUNDING_FLOOR, uncovered_pieces
from pwaqr_drake.model.polyhedra import contains
from pwaqr_drake.model.quadratic import PiecewiseQuadratic
from pwaqr_drake.records import SolveStatus

RESULTS = Path(__file__).resolve().parent / "results"
RULE = 1e-9
SOLVERS = ["bnb"] + [name for name, module in (("gurobi", "gurobipy"), ("scip", "pyscipopt"))
                     if importlib.util.find_spec(module) is not None]


def member(H, h, x, rule=RULE):
    """The documented membership rule (docs/math.md), written here: every normalized row
    ``a x - b <= rule (|b| + sum_j |a_j| |x_j|)``."""
    norms = np.linalg.norm(H, axis=1)
    if np.any(h[norms == 0] < 0):
        return False
    a, b = H[norms > 0] / norms[norms > 0, None], h[norms > 0] / norms[norms > 0]
    return bool(np.all(a @ x - b <= rule * (np.abs(b) + np.abs(a) @ np.abs(x))))


def units(rng, case):
    """``diag(S)``: uniform units for even cases, mixed per coordinate for odd ones."""
    if case % 2 == 0:
        return np.full(2, 10.0 ** rng.choice([-6, -3, 0, 3, 6]))
    return np.array([10.0 ** rng.uniform(-6, -3), 10.0 ** rng.uniform(0, 3)])[rng.permutation(2)]


def fan(rng, count):
    """``count`` cones meeting at the origin in ``z`` (sectors below pi), rows scaled."""
    if count == 2:
        angles = rng.uniform(0, np.pi) + np.array([0.0, np.pi])
    else:
        angles = np.sort(rng.uniform(0, 2 * np.pi, count))
        while np.any(np.diff(np.append(angles, angles[0] + 2 * np.pi)) >= np.pi):
            angles = np.sort(rng.uniform(0, 2 * np.pi, count))
    bounds = np.append(angles, angles[0] + 2 * np.pi)
    cells = [np.array([[np.sin(lo), -np.cos(lo)], [-np.sin(hi), np.cos(hi)]])
             for lo, hi in zip(bounds[:-1], bounds[1:])]
    return cells, angles


def in_x(cells_z, S, rng):
    """The cells ``E z <= 0`` written in ``x = S z``, each row times 1e-8 .. 1e8."""
    return [HPolyhedron(E / S[None, :] * 10.0 ** rng.uniform(-8, 8, size=(len(E), 1)),
                        np.zeros(len(E))) for E in cells_z]


def owner(cells_z, z):
    """The lowest-index cell holding ``z`` by the rule (the plant's tie rule), or -1."""
    for i, E in enumerate(cells_z):
        if member(E, np.zeros(len(E)), z) and np.all(np.abs(z) <= 10 * (1 + RULE)):
            return i
    return -1


def ray_probes(rng, case, tally):
    S = units(rng, case)
    cells_z, angles = fan(rng, int(rng.integers(2, 6)))
    try:
        pwa = PiecewiseAffineSystem([np.eye(2)] * len(cells_z), [np.ones((2, 1))] * len(cells_z),
                                    cells=in_x(cells_z, S, rng),
                                    domain=HPolyhedron(np.vstack([np.eye(2), -np.eye(2)]),
                                                       np.concatenate([10 * S, 10 * S])))
    except ModelError:
        return                                   # a typed refusal (a sliver cell)
    P_z = []
    for _ in cells_z:
        M = rng.normal(size=(2, 2))
        P_z.append(M @ M.T + 0.2 * np.eye(2))
    rho = float(rng.uniform(0.5, 5.0))
    Sinv = np.diag(1 / S)
    region = CertifiedRegion(rho=rho, closed=True, binding=None, candidates=(), pwa=pwa,
                             law=None, V=PiecewiseQuadratic.of([Sinv @ P @ Sinv for P in P_z]),
                             constraints=None)

    def inside(z):
        i = owner(cells_z, z)
        return i >= 0 and z @ P_z[i] @ z <= rho * (1 + 1e-12)

    directions = [np.array([np.cos(a), np.sin(a)]) for a in angles] + list(rng.normal(size=(3, 2)))
    for dz in directions:
        tally["probes"] += 1
        t = region.largest_scaling(S * dz)
        if not (np.isfinite(t) and t >= 0):
            tally["wrong"] += 1
            continue
        before = np.linspace(0.0, t, 200, endpoint=False)
        if not all(inside(s * dz) for s in before):
            tally["wrong"] += 1
            continue
        if t == 0 and inside(1e-3 * dz) and inside(0.5 * dz * 1e-3):
            tally["conservative"] += 1
        beyond = t * (1 + 1e-3) * dz
        if np.all(np.abs(beyond) <= 10) and inside(beyond):
            # The region goes on beyond t: not the supremum (sound, but not tight).
            tally["conservative"] += 1


def membership_probes(rng, case, tally):
    S = units(rng, case)
    n = 2
    normals = np.vstack([rng.normal(size=(4, n)), np.eye(n), -np.eye(n)])
    # A near-parallel pair.
    normals = np.vstack([normals, normals[0] + 1e-9 * rng.normal(size=n)])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    centre = rng.normal(size=n)
    h = normals @ centre + rng.uniform(0.1, 1.0, size=len(normals))
    scale = 10.0 ** rng.uniform(-8, 8, size=len(normals))
    H, hh = normals / S[None, :] * scale[:, None], h * scale
    for k in range(len(h)):
        a, b = normals[k], h[k]
        foot = centre - (a @ centre - b) * a
        size = abs(b) + np.abs(a) @ np.abs(foot)
        for sign in (1.0, -1.0):
            z = foot + sign * 1e-6 * size * a
            tally["probes"] += 1
            got = contains(H, hh, S * z)
            truth = member(normals, h, z)
            if got and not truth:
                tally["wrong"] += 1
            elif truth and not got:
                tally["conservative"] += 1


def cover_probes(rng, case, tally):
    S = units(rng, case)
    half = 10.0 ** rng.uniform(0, 6)
    width = max(10.0 ** rng.uniform(-9, -4), 10 * ROUNDING_FLOOR * half)
    axis = case % 3 == 0
    angle = 0.0 if axis else rng.uniform(0, np.pi)
    a = np.array([np.cos(angle), np.sin(angle)])
    offset = rng.uniform(-1, 1)
    cells_z = [(a[None, :], np.array([offset])), (-a[None, :], np.array([-offset - width]))]
    factors = 10.0 ** rng.uniform(-6, 6, size=2)
    cells = [HPolyhedron(E / S[None, :] * f, e * f) for (E, e), f in zip(cells_z, factors)]
    domain = HPolyhedron(np.vstack([np.eye(2), -np.eye(2)]), np.concatenate([half * S] * 2))
    pieces = uncovered_pieces(domain, cells)
    along = np.array([-a[1], a[0]])
    base = (offset + 0.5 * width) * a
    for s in (0.0, 0.3, -0.7 * half):
        z = base + s * along
        if not np.all(np.abs(z) <= half):
            continue
        x = S * z
        if any(member(c.A(), c.b(), x) for c in cells):
            continue
        tally["probes"] += 1
        if not any(member(Hp, hp, x) for Hp, hp in pieces):
            tally["wrong"] += 1


def reference_cost(A, B, cells_z, z0, u_max):
    """The N = 2 optimum in ``z`` by scipy's SLSQP per second mode (first mode: the tie
    rule), ``l = |z|^2 + |v|^2``, ``|z_k| <= 10``, ``|v| <= u_max``; inf when none."""
    first = owner(cells_z, z0)
    best = np.inf
    for middle in range(len(cells_z)):
        def states(v):
            z1 = A[first] @ z0 + B[first] @ v[:1]
            return z1, A[middle] @ z1 + B[middle] @ v[1:]

        def cost(v):
            z1, z2 = states(v)
            return z0 @ z0 + z1 @ z1 + v @ v

        cons = [{"type": "ineq", "fun": lambda v: -cells_z[middle] @ states(v)[0]},
                {"type": "ineq", "fun": lambda v: 10 - np.abs(np.concatenate(states(v)))}]
        for start in (np.zeros(2), np.array([u_max, -u_max]) / 2, np.array([-u_max, u_max]) / 2):
            out = minimize(cost, start, method="SLSQP", bounds=[(-u_max, u_max)] * 2,
                           constraints=cons, options={"ftol": 1e-14, "maxiter": 300})
            if out.success and all(np.all(c["fun"](out.x) >= -1e-9) for c in cons):
                best = min(best, out.fun)
    return best


def plan_exists(A, B, cells_z, z0, u_max):
    """Whether an N = 2 plan with room 1e-6 in every row exists (scipy LPs in ``z``)."""
    first = owner(cells_z, z0)
    if first < 0:
        return False
    box = np.vstack([np.eye(2), -np.eye(2)])
    for middle in range(len(cells_z)):
        z1_0, Bf = A[first] @ z0, B[first]
        rows = [np.hstack([cells_z[middle] @ Bf, np.zeros((2, 1))]),
                np.hstack([box @ Bf, np.zeros((4, 1))]),
                np.hstack([box @ A[middle] @ Bf, box @ B[middle]])]
        bounds = [-cells_z[middle] @ z1_0 - 1e-6, 10 - box @ z1_0 - 1e-6,
                  10 - box @ A[middle] @ z1_0 - 1e-6]
        res = linprog(np.zeros(2), A_ub=np.vstack(rows), b_ub=np.concatenate(bounds),
                      bounds=[(-u_max, u_max)] * 2, method="highs")
        if res.status == 0:
            return True
    return False


def hybrid_probes(rng, case, tally):
    from pwaqr_drake.mpc import HybridMPC, brute_force
    S = units(rng, case)
    T = 10.0 ** rng.uniform(-4, 4)
    cells_z, _ = fan(rng, int(rng.integers(2, 5)))
    s = len(cells_z)
    A = [np.eye(2) + 0.3 * rng.normal(size=(2, 2)) for _ in range(s)]
    B = [rng.normal(size=(2, 1)) for _ in range(s)]
    Sm, Si = np.diag(S), np.diag(1 / S)
    try:
        pwa = PiecewiseAffineSystem([Sm @ a @ Si for a in A], [Sm @ b / T for b in B],
                                    cells=in_x(cells_z, S, rng),
                                    domain=HPolyhedron(np.vstack([np.eye(2), -np.eye(2)]),
                                                       np.concatenate([10 * S, 10 * S])))
    except ModelError:
        return
    u_max = 5.0
    for solver in SOLVERS:
        mpc = HybridMPC(pwa, 2, Si @ Si, np.eye(1) / T ** 2, solver=solver,
                        input_bounds=([-u_max * T], [u_max * T]))
        for _ in range(2):
            z0 = rng.uniform(-3, 3, size=2)
            tally["probes"] += 1
            solution = mpc.solve(S * z0)
            if solution.status is SolveStatus.INFEASIBLE:
                if plan_exists(A, B, cells_z, z0, u_max):
                    tally["wrong"] += 1
                continue
            if not solution.success:
                continue
            z, ok = z0.copy(), True
            for k, (u, i) in enumerate(zip(solution.inputs, solution.modes)):
                v = u[0] / T
                if k == 0:
                    ok &= owner(cells_z, z) == i
                else:
                    ok &= bool(np.all(cells_z[i] @ z <= 1e-6 * max(1, np.abs(z).max())))
                ok &= abs(v) <= u_max * (1 + 1e-6)
                z = A[i] @ z + B[i][:, 0] * v
                ok &= bool(np.all(np.abs(z) <= 10 * (1 + 1e-6)))
            truth = reference_cost(A, B, cells_z, z0, u_max)
            if not ok or solution.cost < truth * (1 - 1e-5) - 1e-9:
                tally["wrong"] += 1
            elif solution.optimal and solution.cost > truth * (1 + 1e-5) + 1e-9:
                tally["wrong"] += 1
            if solver == "bnb":
                tally["probes"] += 1
                reference = brute_force(mpc.problem, S * z0)
                if abs(reference.cost - truth) > 1e-5 * truth + 1e-9:
                    tally["wrong"] += 1


def independent_plan(problem, x0):
    """A plan of the certified MPC's problem from ``x0`` by scipy alone (N = 2): for every
    middle mode and terminal piece, the least ``V_j(x_2)`` over the inputs with ``x_1`` in its
    planning cell, ``x_2`` in the piece's polytope and the inputs in ``U`` (SLSQP); a plan when
    that is within the level. The first mode is the lowest-index start cell by the rule."""
    pwa = problem.system
    first = next((i for i, (H, h) in enumerate(problem.start_cells)
                  if i in problem.modes and member(H, h, x0)), None)
    if first is None:
        return False
    F, f = problem.inputs
    m = pwa.num_inputs
    for middle in problem.modes:
        Hs, hs = problem.stage_cells[middle]
        for piece in problem.pieces:
            def states(u):
                x1 = pwa.A[first] @ x0 + pwa.B[first] @ u[:m] + pwa.c[first]
                return x1, pwa.A[middle] @ x1 + pwa.B[middle] @ u[m:] + pwa.c[middle]
            cons = [{"type": "ineq", "fun": lambda u: hs - Hs @ states(u)[0]},
                    {"type": "ineq", "fun": lambda u: piece.h - piece.H @ states(u)[1]},
                    {"type": "ineq", "fun": lambda u: np.concatenate([f - F @ u[:m],
                                                                      f - F @ u[m:]])}]
            for start in (np.zeros(2 * m), np.full(2 * m, 1.0), np.full(2 * m, -1.0)):
                out = minimize(lambda u: piece.value(states(u)[1]), start, method="SLSQP",
                               constraints=cons, options={"ftol": 1e-14, "maxiter": 300})
                if (all(np.all(c["fun"](out.x) >= -1e-9) for c in cons)
                        and (piece.level is None or out.fun <= piece.level * (1 + 1e-6))):
                    return True
    return False


_FOUR_CELL = {}


def feasible_set_probes(rng, case, tally):
    """The certified MPC's feasible set (4-cell system, SDP2 pieces, N = 2, |u| <= 20; with a
    margin, a refusal) along rays from the vertex where the four cells meet, along their faces and at
    random: every point before the answer holds ``contains`` and a plan by scipy, a short
    closed loop from inside stays planned; ``level=None`` is never offered as certified."""
    from pwaqr_drake import synthesize_pl
    from pwaqr_drake.errors import MethodError
    from pwaqr_drake.mpc import CertifiedMPC
    from systems import four_cell
    pwa = four_cell.make_system()
    if "result" not in _FOUR_CELL:
        _FOUR_CELL["result"] = synthesize_pl(pwa, four_cell.Q, four_cell.R, method="SDP2")
    result = _FOUR_CELL["result"]
    if case % 2:
        # With a margin the four tightened cells leave strips around the origin that the
        # successors of their corners enter: the certified terminal set is empty, and the
        # answer must be a refusal (a ModelError), not a feasible set.
        tally["probes"] += 1
        try:
            CertifiedMPC(pwa, result, 2, four_cell.Q, four_cell.R,
                         input_bounds=([-20.0], [20.0]), margin=10.0 ** rng.uniform(-6, -2))
            tally["wrong"] += 1
        except ModelError:
            pass
        return
    mpc = CertifiedMPC(pwa, result, 2, four_cell.Q, four_cell.R, input_bounds=([-20.0], [20.0]))
    feasible = mpc.feasible_set()
    directions = [np.array(d, float) for d in ([1, 0], [0, -1], [-1, 0], [0, 1])][case % 4:][:1]
    directions += [d / np.linalg.norm(d) for d in rng.normal(size=(2, 2))]
    for d in directions:
        tally["probes"] += 1
        t = feasible.largest_scaling(d)
        if not (np.isfinite(t) and t >= 0):
            tally["wrong"] += 1
            continue
        if t == 0:
            if feasible.contains(1e-3 * d):
                tally["conservative"] += 1
            continue
        for s in (0.5 * t, 0.99 * t):
            if not (feasible.contains(s * d) and independent_plan(mpc.problem, s * d)):
                tally["wrong"] += 1
                break
        else:
            x = 0.9 * t * d
            for _ in range(4):
                solution = mpc.solve_receding(x)
                if not solution.success:
                    tally["wrong"] += 1
                    break
                i = pwa.mode_of(x)
                x = pwa.A[i] @ x + pwa.B[i] @ solution.inputs[0] + pwa.c[i]
                if not independent_plan(mpc.problem, x):
                    tally["wrong"] += 1
                    break
            mpc.reset()
    tally["probes"] += 1
    try:
        CertifiedMPC(pwa, result, 2, four_cell.Q, four_cell.R, level=None).feasible_set()
        tally["wrong"] += 1
    except MethodError:
        pass


def brute_force_of(pwa, max_sequences):
    """``brute_force`` of a small hybrid problem with ``max_sequences``."""
    from pwaqr_drake.mpc import HybridMPC, brute_force
    return brute_force(HybridMPC(pwa, 2, np.eye(2), np.eye(1)).problem, [0.1, 0.1],
                       max_sequences=max_sequences)


def hostile_probes(rng, case, tally):
    """Entry points with hostile input: only PwaqrValueError may come out."""
    from pwaqr_drake.mpc import HybridMPC
    from pwaqr_drake.model.polyhedra import box
    pwa = PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2,
                                cells=[HPolyhedron(np.array([[1.0, 0.0]]), [0.0]),
                                       HPolyhedron(np.array([[-1.0, 0.0]]), [0.0])],
                                domain=box([-1.0, -1.0], [1.0, 1.0]))
    calls = [
        lambda: pwa.mode_of([np.nan, 0.0]),
        lambda: pwa.mode_of([0.0]),
        lambda: pwa.mode_of("ab"),
        lambda: HybridMPC(pwa, "two", np.eye(2), np.eye(1)),
        lambda: HybridMPC(pwa, 2, np.full((2, 2), np.nan), np.eye(1)),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1), input_bounds=([np.inf], [1.0])),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1), input_bounds=([2.0], [1.0])),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1)).solve([np.inf, 0.0]),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1)).solve([5.0, 0.0]),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1), solver="cplex"),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1)).solve([0.1, 0.1], ([[1.0]], [0])),
        lambda: contains(np.eye(2), np.zeros(2), [np.nan, 0.0]) and None,
        lambda: PiecewiseAffineSystem([np.eye(2)], [np.ones((2, 1))],
                                      cells=[HPolyhedron(np.array([[np.inf, 0.0]]), [0.0])]),
        lambda: box([np.nan], [1.0]),
        lambda: CertifiedRegion(rho=1.0, closed=True, binding=None, candidates=(), pwa=pwa,
                                law=None, V=PiecewiseQuadratic.of([np.eye(2)] * 2),
                                constraints=None).largest_scaling([np.nan, 1.0]),
        lambda: CertifiedRegion(rho=1.0, closed=True, binding=None, candidates=(), pwa=pwa,
                                law=None, V=PiecewiseQuadratic.of([np.eye(2)] * 2),
                                constraints=None).largest_scaling([0.0, 0.0]),
        # Degenerate and overlapping cells, an empty cell, NaN dynamics.
        lambda: PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2,
                                      cells=[box([0.0, -1.0], [0.0, 1.0]),
                                             box([-1.0, -1.0], [1.0, 1.0])]),
        lambda: PiecewiseAffineSystem([np.eye(2)] * 2, [np.ones((2, 1))] * 2,
                                      cells=[box([-1.0, -1.0], [0.5, 1.0]),
                                             box([-0.5, -1.0], [1.0, 1.0])],
                                      domain=box([-1.0, -1.0], [1.0, 1.0])),
        lambda: PiecewiseAffineSystem([np.eye(2)], [np.ones((2, 1))],
                                      cells=[HPolyhedron(np.array([[1.0, 0.0], [-1.0, 0.0]]),
                                                         [-1.0, -1.0])]),
        lambda: PiecewiseAffineSystem([np.full((2, 2), np.nan)], [np.ones((2, 1))]),
        lambda: PiecewiseAffineSystem([np.eye(2)], [np.ones((3, 1))]),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1), state_bounds=([1.0, 1.0], [-1.0, -1.0])),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1)).solve(
            [0.1, 0.1], (np.zeros((2, 1)), [0, 7])),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1)).solve(
            [0.1, 0.1], (np.full((2, 1), np.nan), [0, 1])),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1), gap=2.0),
        lambda: HybridMPC(pwa, 2, np.eye(2), np.eye(1), time_limit=-1.0),
        lambda: brute_force_of(pwa, max_sequences=0),
        lambda: CertifiedRegion(rho=1.0, closed=True, binding=None, candidates=(), pwa=pwa,
                                law=None, V=PiecewiseQuadratic.of([np.eye(2)] * 2),
                                constraints=None).largest_scaling([np.inf, 0.0]),
        lambda: CertifiedRegion(rho=1.0, closed=True, binding=None, candidates=(), pwa=pwa,
                                law=None, V=PiecewiseQuadratic.of([np.eye(2)] * 2),
                                constraints=None).largest_scaling([1.0, 0.0, 0.0]),
    ]
    for call in calls:
        tally["probes"] += 1
        try:
            call()
        except PwaqrValueError:
            pass
        except Exception as error:               # noqa: BLE001 - the probe's point
            tally["untyped"] += 1
            tally.setdefault("untyped_errors", []).append(f"{type(error).__name__}: {error}")


CLASSES = {"ray": ray_probes, "membership": membership_probes, "cover": cover_probes,
           "hybrid": hybrid_probes, "feasible_set": feasible_set_probes,
           "hostile": hostile_probes}
#: Cases per class in the suite's (quick) size; the record runs ten times as many.
QUICK_CASES = {"ray": 6, "membership": 8, "cover": 8, "hybrid": 3, "feasible_set": 3,
               "hostile": 1}


def run(quick: bool = True, seed: int = 0) -> dict:
    """The table: ``{class: {probes, wrong, untyped, conservative, seconds}}``."""
    table = {}
    for name, probe in CLASSES.items():
        tally = {"probes": 0, "wrong": 0, "untyped": 0, "conservative": 0}
        start = time.perf_counter()
        cases = QUICK_CASES[name] * (1 if quick or name == "hostile" else 10)
        for case in range(cases):
            rng = np.random.default_rng([seed, case, len(name)])
            try:
                probe(rng, case, tally)
            except PwaqrValueError:
                pass                                 # a typed refusal is an answer
            except Exception as error:               # noqa: BLE001 - counted, not hidden
                tally["untyped"] += 1
                tally.setdefault("untyped_errors", []).append(f"{type(error).__name__}: {error}")
        tally["seconds"] = time.perf_counter() - start
        table[name] = tally
    return table


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the suite's size")
    parser.add_argument("--out", type=Path, default=RESULTS, help="output folder")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    wall, cpu = time.perf_counter(), time.process_time()
    table = run(args.quick, args.seed)
    record = {"quick": args.quick, "seed": args.seed, "solvers": SOLVERS, "classes": table,
              "wall_seconds": time.perf_counter() - wall,
              "cpu_seconds": time.process_time() - cpu,
              "loadavg": Path("/proc/loadavg").read_text().split()[:3]}
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"soundness_table{'_quick' if args.quick else ''}.json"
    path.write_text(json.dumps(record, indent=1))
    for name, tally in table.items():
        print(f"{name:11s} probes {tally['probes']:5d}  wrong {tally['wrong']:3d}  untyped "
              f"{tally['untyped']:3d}  conservative {tally['conservative']:4d}  "
              f"{tally['seconds']:.1f} s")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
