"""Robust certified MPC (pwaqr_drake.mpc.tube, tube_terminal, robust): the error tube against a
hand computation and against sampled plants, robust recursive feasibility in closed loop on
random vertex models and disturbances, and the refusals."""

import itertools

import numpy as np
import pytest
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake.errors import MethodError, MismatchError, ShapeError
from pwaqr_drake.model.control import lqr
from pwaqr_drake.model.polyhedra import box
from pwaqr_drake.model.pwa import PiecewiseAffineSystem
from pwaqr_drake.model.uncertainty import DisturbanceSet, UncertainPWA
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.problem import TerminalPiece, input_rows
from pwaqr_drake.mpc.robust import RobustCertifiedMPC
from pwaqr_drake.mpc.tube import ErrorTube, TubeTightening
from pwaqr_drake.mpc.tube_terminal import robust_terminal, terminal_demand
from pwaqr_drake.model.tighten import planning_cells

Q, R = np.diag([1.0, 0.5]), np.array([[0.2]])
U_BOUND = 1.5


def two_mode(spread=0.05, w=0.005):
    """A double integrator with a spring beyond x1 = 1 (mode 1, affine), and its set: the
    coupling terms of A and the gain of B within +-spread, a box disturbance +-w."""
    dt = 0.1
    A0 = np.array([[1.0, dt], [0.0, 1.0]])
    A1 = np.array([[1.0, dt], [-0.5 * dt, 1.0]])
    B = np.array([[0.0], [dt]])
    c1 = np.array([0.0, 0.5 * dt])              # the spring's rest point at x1 = 1
    cells = [HPolyhedron(np.array([[1.0, 0.0]]), np.array([1.0])),
             HPolyhedron(np.array([[-1.0, 0.0]]), np.array([-1.0]))]
    domain = box([-1.5, -2.0], [3.0, 2.0])
    pwa = PiecewiseAffineSystem([A0, A1], [B, B], [np.zeros(2), c1], cells=cells, domain=domain)
    vertices = []
    for A, c in ((A0, np.zeros(2)), (A1, c1)):
        models = []
        for s_a, s_b in itertools.product((-1.0, 1.0), repeat=2):
            Av = A.copy()
            Av[1, 0] += s_a * spread * dt
            models.append((Av, B * (1.0 + s_b * spread), c))
        vertices.append(models)
    W = DisturbanceSet.box([-w, -w], [w, w], np.eye(2))
    return UncertainPWA(pwa, vertices, W)


def robust_two_mode(horizon=3, **kw):
    uncertain = two_mode(**kw)
    law = lqr(uncertain.nominal.A[0], uncertain.nominal.B[0], Q, R)
    bounds = (-U_BOUND * np.ones(1), U_BOUND * np.ones(1))
    return RobustCertifiedMPC(uncertain, law.K, law.P, horizon, Q, R, input_bounds=bounds)


def test_tube_support_against_a_hand_computation():
    # x+ = a x + u + w, a in [0.9, 1.1] (nominal 1), |x| <= 2, |w| <= 0.1: D has support
    # max_v |a_v - 1| * 2 + 0.1 = 0.3 either way; E_2 = A D + D with A = 1: 0.6, E_3: 0.9.
    pwa = PiecewiseAffineSystem([np.eye(1)], [np.eye(1)], [np.zeros(1)],
                                domain=box([-2.0], [2.0]))
    uncertain = UncertainPWA(pwa, [[(0.9 * np.eye(1), np.eye(1), np.zeros(1)),
                                    (1.1 * np.eye(1), np.eye(1), np.zeros(1))]],
                             DisturbanceSet.box([-0.1], [0.1], np.eye(1)))
    tube = ErrorTube(uncertain, input_rows(None, 1))
    H = np.array([[1.0], [-2.0]])
    for k, expected in ((0, 0.0), (1, 0.3), (2, 0.6), (3, 0.9)):
        assert tube.support((0,) * k, H) == pytest.approx([expected, 2 * expected], abs=1e-9)
    # The offsets enter with their sign: a model c = 0.05 shifts the set, it does not grow it.
    shifted = UncertainPWA(pwa, [[(np.eye(1), np.eye(1), 0.05 * np.ones(1))]])
    assert ErrorTube(shifted, input_rows(None, 1)).support((0,), H) == pytest.approx([0.05, -0.1])


def test_sampled_plants_stay_inside_the_tube():
    uncertain = two_mode(spread=0.1, w=0.01)
    pwa, W = uncertain.nominal, uncertain.disturbance
    bounds = (-U_BOUND * np.ones(1), U_BOUND * np.ones(1))
    tube = ErrorTube(uncertain, input_rows(bounds, 1))
    rng = np.random.default_rng(4)
    directions = rng.normal(size=(6, 2))
    reached = np.full((4, len(directions)), -np.inf)
    support = {}
    kept = 0
    for _ in range(600):
        x = np.array([rng.uniform(-1.5, 3.0), rng.uniform(-2.0, 2.0)])
        z = x.copy()
        modes = []
        for k in range(3):
            i = pwa.mode_of(x)
            modes.append(i)
            # Half of the plants at the set's vertices (models, inputs, disturbances), where
            # the supports are reached; the others inside.
            extreme = rng.random() < 0.5
            u = (U_BOUND * rng.choice([-1.0, 1.0], size=1) if extreme
                 else rng.uniform(-U_BOUND, U_BOUND, size=1))
            weights = np.eye(4)[rng.integers(4)] if extreme else rng.dirichlet(np.ones(4))
            A, B, c = (sum(w * part for w, part in zip(weights, parts))
                       for parts in zip(*uncertain.vertices[i]))
            w = W.vertices[rng.integers(4)] if extreme else W.sample(rng, 1)[0]
            x = A @ x + B @ u + c + w
            z = pwa.A[i] @ z + pwa.B[i] @ u + pwa.c[i]
            if not pwa.domain.PointInSet(x, 1e-12):
                break
            key = tuple(modes)
            if key not in support:
                support[key] = tube.support(key, directions)
            slack = support[key] - directions @ (x - z)
            assert np.all(slack >= -1e-9), (key, slack)
            reached[k + 1] = np.maximum(reached[k + 1], directions @ (x - z) / support[key])
            kept += 1
    assert kept > 1000
    # The tube is not vacuous: sampled errors come close to its support.
    assert np.all(reached[1] > 0.9) and np.all(reached[2:] > 0.5)
    # One step: the support is the largest error over the vertices of the cell, the input
    # set, the vertex models and the disturbance (brute force).
    corners = [np.array(p) for p in itertools.product((-1.5, 1.0), (-2.0, 2.0))]
    errors = [(A - pwa.A[0]) @ x + (B - pwa.B[0]) @ u + (c - pwa.c[0]) + w
              for x in corners for u in (-U_BOUND * np.ones(1), U_BOUND * np.ones(1))
              for A, B, c in uncertain.vertices[0] for w in W.vertices]
    assert tube.support((0,), directions) == pytest.approx(
        np.max(directions @ np.array(errors).T, axis=1), rel=1e-7)


@pytest.fixture(scope="module")
def robust():
    return robust_two_mode()


def test_robust_closed_loop_keeps_every_row_on_random_plants(robust):
    uncertain = robust.uncertain
    pwa, W = uncertain.nominal, uncertain.disturbance
    region = robust.feasible_set()
    rng = np.random.default_rng(7)
    direction = np.array([1.0, -1.0])
    # The plans reach into the spring's cell (mode 1) along the ray; the ray's contiguous
    # reach stops at the boundary x1 = 1, where the plant's tie rule reads the face's
    # slack band in mode 0 and mode 0's plans have no room for the error set.
    far = max(iv.high for iv in region.ray_intervals(direction) if iv.sequence[0] == 1)
    assert far > 1.1
    assert region.largest_scaling(direction) == pytest.approx(1.0, abs=1e-6)
    up = np.array([0.0, 1.0])
    starts = [0.99 * far * direction, 0.99 * region.largest_scaling(-direction) * -direction,
              0.99 * region.largest_scaling(up) * up]
    gamma = robust.cost_increment()
    assert 0.0 < gamma < 0.1
    used_contact = False
    for start, vertex_only in itertools.product(starts, (False, True)):
        assert region.contains(start)
        x = start
        robust.reset()
        previous = None
        for _ in range(40):
            solution = robust.solve_receding(x)
            assert solution.success, (start, x)
            if previous is not None:
                # The cost statement that survives (docs/math.md): J_{t+1} <= J_t - l_t +
                # 2 gamma sqrt(J_t) + gamma^2.
                J, stage = previous
                assert solution.cost <= J - stage + 2 * gamma * np.sqrt(J) + gamma ** 2 + 1e-9
            previous = (solution.cost, x @ Q @ x + solution.inputs[0] @ R @ solution.inputs[0])
            assert pwa.domain.PointInSet(x, 1e-12)
            i = pwa.mode_of(x)
            used_contact |= i == 1
            models = uncertain.vertices[i]
            weights = (np.eye(4)[rng.integers(4)] if vertex_only
                       else rng.dirichlet(np.ones(4)))
            A, B, c = (sum(w * part for w, part in zip(weights, parts))
                       for parts in zip(*models))
            w = (W.vertices[rng.integers(len(W.vertices))] if vertex_only
                 else W.sample(rng, 1)[0])
            u = solution.inputs[0]
            assert abs(u[0]) <= U_BOUND + 1e-9
            # The plant's successor lies in the planned mode's cell (the tightened rows).
            x = A @ x + B @ u + c + W.matrix @ w
            assert pwa.mode_of(x) == solution.modes[1]
        assert np.linalg.norm(x) < 0.1
    assert used_contact


def test_nominal_set_gives_the_nominal_rows_and_the_tube_moves_them(robust):
    pwa = robust.pwa
    nominal = UncertainPWA.from_nominal(pwa)
    law = lqr(pwa.A[0], pwa.B[0], Q, R)
    bounds = (-U_BOUND * np.ones(1), U_BOUND * np.ones(1))
    plain = RobustCertifiedMPC(nominal, law.K, law.P, 3, Q, R, input_bounds=bounds)
    assert plain.cost_increment() == 0.0
    reference = CertifiedMPC(pwa, [plain.terminal.piece], 3, Q, R, input_bounds=bounds,
                             margin=1e-4)
    for sequence in reference.problem.sequences(1)[:4]:
        ours, theirs = plain.problem.rows(sequence), reference.problem.rows(sequence)
        for (H, h), (G, g) in zip(ours.stages, theirs.stages):
            assert np.array_equal(H, G) and np.allclose(h, g, atol=1e-12)
        tightened = robust.problem.rows(sequence)
        assert all(np.all(h <= g + 1e-12) and np.any(h < g - 1e-6)
                   for (_, h), (_, g) in zip(tightened.stages, theirs.stages))
    # The error needs room: the robust feasible set reaches less far than the nominal one.
    assert (robust.feasible_set().largest_scaling(np.array([1.0, 0.0]))
            < plain.feasible_set().largest_scaling(np.array([1.0, 0.0])))


def test_refusals(robust):
    with pytest.raises(ShapeError, match="UncertainPWA"):
        ErrorTube(robust.pwa, input_rows(None, 1))
    with pytest.raises(ShapeError, match="TubeTightening|ErrorTube"):
        TubeTightening("tube")
    with pytest.raises(MismatchError, match="uncertainty sets differ"):
        robust.check_uncertainty(two_mode(spread=0.06))
    robust.check_uncertainty(two_mode())
    other = two_mode()
    shifted = PiecewiseAffineSystem([2 * a for a in other.nominal.A], other.nominal.B,
                                    other.nominal.c, cells=other.nominal.cells,
                                    domain=other.nominal.domain)
    with pytest.raises(MismatchError, match="A differs"):
        robust.check_uncertainty(UncertainPWA(shifted, other.vertices, other.disturbance))
    with pytest.raises(ShapeError, match="UncertainPWA"):
        robust.check_uncertainty(robust.pwa)
    uncertain = two_mode()
    law = lqr(uncertain.nominal.A[0], uncertain.nominal.B[0], Q, R)
    # B differs between the vertex models: the error depends on u, which must be bounded.
    with pytest.raises(MethodError, match="input_bounds"):
        RobustCertifiedMPC(uncertain, law.K, law.P, 3, Q, R)
    bounds = (-U_BOUND * np.ones(1), U_BOUND * np.ones(1))
    with pytest.raises(ShapeError, match="K"):
        RobustCertifiedMPC(uncertain, law.K.T, law.P, 3, Q, R, input_bounds=bounds)
    # The terminal law's mode must fix the origin; a cost that does not decrease is refused.
    tube = ErrorTube(uncertain, input_rows(bounds, 1))
    cell = planning_cells(uncertain.nominal, 1e-4)
    with pytest.raises(MethodError, match="c != 0"):
        robust_terminal(tube, law.K, law.P, 1, 3, cell[1], input_rows(bounds, 1), Q, R)
    with pytest.raises(MethodError, match="does not decrease"):
        robust_terminal(tube, law.K, 0.5 * law.P, 0, 3, cell[0], input_rows(bounds, 1), Q, R)
    # A disturbance the law cannot absorb: no robust terminal set, and what binds is named.
    large = two_mode(w=0.3)
    with pytest.raises(MethodError, match="robust_terminal"):
        RobustCertifiedMPC(large, law.K, law.P, 3, Q, R, input_bounds=bounds)
    demand = terminal_demand(ErrorTube(large, input_rows(bounds, 1)), law.K, 0, 3, cell[0],
                             input_rows(bounds, 1))
    row, bound, moved, need = demand[0]
    assert need > bound or bound < 0
    assert isinstance(robust.terminal.piece, TerminalPiece) and robust.terminal.rows > 0


def test_box_valkyrie_friction_and_disturbance_and_what_binds_beyond():
    import dataclasses

    from pwaqr_drake.experiments.box_valkyrie import robust_mpc as rm
    from pwaqr_drake.systems.box_valkyrie.layout import (FEET, HANDS, LAYOUTS, push_state)
    from pwaqr_drake.systems.box_valkyrie.model import robust_cone_rows
    from pwaqr_drake.systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY

    params = LAYOUTS["slippery"]
    nominal_body = dict(stiffness=(params.stiffness,) * 2, mass=(params.mass,) * 2)
    intervals = dataclasses.replace(SLIPPERY_UNCERTAINTY, **nominal_body)
    mpc = rm.robust_mpc(params, intervals)
    # The error never reaches the limbs' rows: the cones at the least friction (and the
    # penetrations) keep their bounds after every prefix; the speed rows lose the disturbance.
    cones = robust_cone_rows(params, intervals)
    for limb in FEET + HANDS:
        H, _ = cones[limb]
        for prefix in ((0,), (2, 0), (3, 1)):
            assert np.allclose(mpc.tube.support(prefix, H), 0.0, atol=1e-12)
    speed = np.zeros((1, 12))
    speed[0, 2] = 1.0                                   # com_vx
    assert mpc.tube.support((0, 0), speed)[0] == pytest.approx(0.02, rel=1e-9)
    region = mpc.feasible_set()
    d = push_state(0.0, 1.0)
    envelope = region.largest_scaling(d)
    assert 1.98 < envelope < 2.0
    mpc.reset()
    assert mpc.solve(0.99 * envelope * d).success
    # With the stiffness interval no robust terminal polytope exists: the foot reach rows
    # (com_z - foot_dz) lose most of their 0.1 m to the vertical error.
    stiff = dataclasses.replace(intervals, stiffness=SLIPPERY_UNCERTAINTY.stiffness)
    row = rm.part_row(params, stiff, rm.HORIZON, (0.0,))
    assert not row["certified"] and "robust_terminal" in row["message"]
    worst = row["binding"][0]
    assert set(worst["row"]) <= {"com_z", "lfoot_dz", "rfoot_dz"}
    assert worst["tube"] > 0.05 and worst["invariant"] > worst["bound"]


def test_branch_and_bound_and_exact_first_step_give_the_enumerations_plans(robust):
    uncertain = robust.uncertain
    law = lqr(uncertain.nominal.A[0], uncertain.nominal.B[0], Q, R)
    bounds = (-U_BOUND * np.ones(1), U_BOUND * np.ones(1))
    searched = RobustCertifiedMPC(uncertain, law.K, law.P, 3, Q, R, input_bounds=bounds,
                                  search="branch-and-bound", first_step="exact")
    region = robust.feasible_set()
    for direction in (np.array([1.0, -1.0]), np.array([-1.0, 0.4]), np.array([0.2, 1.0])):
        x = 0.95 * region.largest_scaling(direction) * direction
        ours, theirs = searched.solve(x), robust.solve(x)
        assert ours.success and theirs.success
        assert ours.cost == pytest.approx(theirs.cost, rel=1e-6, abs=1e-9)
        assert tuple(ours.modes) == tuple(theirs.modes)


def test_robust_feasible_set_slice_reaches_its_largest_scalings(robust):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    region = robust.feasible_set()
    figure, ax = plt.subplots()
    region.plot_slice(ax=ax, directions=16)
    corners = np.vstack([patch.get_xy() for patch in ax.patches])
    plt.close(figure)
    # The slice holds each ray's segment up to its largest scaling (16 directions include
    # +-x1 and +-x2), and it is drawn in both modes' cells.
    for axis in range(2):
        for sign in (1.0, -1.0):
            d = sign * np.eye(2)[axis]
            assert np.max(corners @ d) >= region.largest_scaling(d) * (1.0 - 1e-6)
    assert np.min(corners[:, 0]) < 0.0 and np.max(corners[:, 0]) > 1.0


def bounded(frac=0.6):
    uncertain = two_mode(spread=0.1, w=0.01)
    law = lqr(uncertain.nominal.A[0], uncertain.nominal.B[0], Q, R)
    bounds = (-U_BOUND * np.ones(1), U_BOUND * np.ones(1))
    return RobustCertifiedMPC(uncertain, law.K, law.P, 3, Q, R, input_bounds=bounds,
                              error_bound=frac)


def model_error(uncertain, i, A, B, c, x, u):
    pwa = uncertain.nominal
    return (A - pwa.A[i]) @ x + (B - pwa.B[i]) @ u + (c - pwa.c[i])


def test_model_error_bound_holds_on_vertex_plants_and_in_closed_loop():
    mpc = bounded()
    uncertain, bound = mpc.uncertain, mpc.tube.bound
    pwa, W = uncertain.nominal, uncertain.disturbance
    assert np.all(bound.upper[:, 0] < 0.7 * mpc.tube.fraction_bound(1.0, 0).upper[:, 0])
    region = mpc.feasible_set()
    rng = np.random.default_rng(11)

    def inside(i, d):
        y = bound.basis.T @ d
        assert np.allclose(bound.basis @ y, d, atol=1e-12)         # d in the error subspace
        return np.all(y >= bound.lower[i] - 1e-9) and np.all(y <= bound.upper[i] + 1e-9)

    plans = 0
    for direction in (np.array([1.0, -1.0]), np.array([-1.0, 0.4]), np.array([0.0, 1.0])):
        x0 = 0.98 * region.largest_scaling(direction) * direction
        solution = mpc.solve(x0)
        assert solution.success
        # Brute force: each vertex model stepped with its own matrices along the whole plan
        # (the plan's inputs, disturbances at the vertices) keeps the planned modes and
        # the plan's model error bound at every step.
        for v, corner in itertools.product(range(4), range(4)):
            x = x0
            for k, i in enumerate(solution.modes):
                assert pwa.mode_of(x) == i
                A, B, c = uncertain.vertices[i][v]
                u = solution.inputs[k]
                assert inside(i, model_error(uncertain, i, A, B, c, x, u))
                x = A @ x + B @ u + c + W.matrix @ W.vertices[corner]
            assert contains_terminal(mpc, x, solution)
            plans += 1
    assert plans == 48
    # Branch and bound and the exact first step read the error rows too: the same plans.
    searched = RobustCertifiedMPC(uncertain, mpc.terminal.piece.K, mpc.terminal.piece.P, 3, Q,
                                  R, input_bounds=(-U_BOUND * np.ones(1), U_BOUND * np.ones(1)),
                                  search="branch-and-bound", first_step="exact",
                                  error_bound=0.6)
    for direction in (np.array([1.0, -1.0]), np.array([-1.0, 0.4])):
        x0 = 0.95 * region.largest_scaling(direction) * direction
        ours, theirs = searched.solve(x0), mpc.solve(x0)
        assert ours.success and theirs.success
        assert ours.cost == pytest.approx(theirs.cost, rel=1e-6, abs=1e-9)
    # Closed loops on time-varying random and vertex plants: a plan at every step, the
    # planned mode, the model error inside the bound.
    for direction, vertex_only in itertools.product(
            (np.array([1.0, -1.0]), np.array([0.0, 1.0])), (False, True)):
        x = 0.99 * region.largest_scaling(direction) * direction
        mpc.reset()
        for _ in range(30):
            solution = mpc.solve_receding(x)
            assert solution.success, x
            i = pwa.mode_of(x)
            weights = (np.eye(4)[rng.integers(4)] if vertex_only else rng.dirichlet(np.ones(4)))
            A, B, c = (sum(w * part for w, part in zip(weights, parts))
                       for parts in zip(*uncertain.vertices[i]))
            u = solution.inputs[0]
            assert inside(i, model_error(uncertain, i, A, B, c, x, u))
            w = W.vertices[rng.integers(4)] if vertex_only else W.sample(rng, 1)[0]
            x = A @ x + B @ u + c + W.matrix @ w
            assert pwa.mode_of(x) == solution.modes[1]
        assert np.linalg.norm(x) < 0.1


def contains_terminal(mpc, x, solution):
    """The plant's x_N in the terminal cell moved in by nothing more than the tube's last
    step: the terminal polytope plus the support of E_N (rows of O_0 hold for x_N)."""
    piece = mpc.problem.pieces[solution.terminal_piece]
    H, h = piece.H, piece.h
    reach = mpc.tube.support(tuple(solution.modes), H)
    return np.all(H @ x <= h + reach + 1e-9)


def test_model_error_bound_refusals():
    mpc = bounded()
    basis = mpc.tube.bound.basis
    from pwaqr_drake.errors import OptionError
    from pwaqr_drake.mpc.tube import ErrorBound
    with pytest.raises(ShapeError, match="lower <= upper"):
        ErrorBound(basis, np.ones((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ShapeError, match="ErrorBound or None"):
        ErrorTube(mpc.uncertain, mpc.tube.inputs, bound=(0.0, 1.0))
    with pytest.raises(ShapeError, match="a box per mode"):
        ErrorTube(mpc.uncertain, mpc.tube.inputs, ErrorBound(basis, np.zeros((1, 2)),
                                                             np.ones((1, 2))))
    with pytest.raises(OptionError, match="fraction"):
        mpc.tube.fraction_bound(0.0, 0)
    with pytest.raises(ShapeError, match="one per coordinate"):
        mpc.tube.fraction_bound([0.5, 0.5, 0.5], 0)
    # Per coordinate: the velocity coordinate's box is interpolated by its own fraction.
    per = mpc.tube.fraction_bound([0.3, 1.0], 0)
    assert per.upper[:, 0] == pytest.approx(mpc.tube.fraction_bound(0.3, 0).upper[:, 0])
    # A bound too small for the terminal law's own steps: no robust terminal polytope.
    with pytest.raises(MethodError, match="robust_terminal"):
        bounded(frac=1e-3)


def test_box_valkyrie_mass_interval_certified_with_the_error_bound_and_kept_on_the_plant():
    from pwaqr_drake.experiments.box_valkyrie import robust_mpc as rm
    from pwaqr_drake.experiments.box_valkyrie.robust_baseline import parts
    from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS, push_state
    from pwaqr_drake.systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY

    params = LAYOUTS["slippery"]
    mass = parts(params, SLIPPERY_UNCERTAINTY)["mass"]
    # The whole-cell tube has no robust terminal polytope for the mass interval at N = 2.
    assert not rm.part_row(params, mass, 2, (0.0,))["certified"]
    mpc = rm.robust_mpc(params, mass, 2, error_bound=0.2)
    uncertain = mpc.uncertain
    # The vertex models differ only where the error subspace is not: no second-order term.
    basis = mpc.tube.error_subspace()
    for i, models in enumerate(uncertain.vertices):
        for A, _, _ in models:
            assert np.allclose((A - uncertain.nominal.A[i]) @ basis, 0.0, atol=1e-9)
    speed = rm.envelope(mpc, (0.0,))[0]
    assert 0.4 < speed < 2.0
    # Brute force: each vertex body's PWA model along the plan keeps the bound and the modes.
    solution = mpc.solve(0.99 * speed * push_state(0.0, 1.0))
    assert solution.success
    bound = mpc.tube.bound
    for v in range(2):
        x = solution.x0
        for k, i in enumerate(solution.modes):
            assert uncertain.nominal.mode_of(x) == i
            A, B, c = uncertain.vertices[i][v]
            y = bound.basis.T @ ((A - uncertain.nominal.A[i]) @ x + c - uncertain.nominal.c[i])
            assert np.all(y <= bound.upper[i] + 1e-9) and np.all(y >= bound.lower[i] - 1e-9)
            x = A @ x + B @ solution.inputs[k] + c
    # On the 20-state contact plant, the 16 corner bodies: a plan at every step, the planned
    # mode, no uncovered event.
    runs = rm.plant_runs(mpc, params, mass, (speed,), (0.0,), fractions=(0.99,),
                         random_bodies=0, steps=10)
    assert runs["runs"] == 16 and runs["failed"] == 0, runs


def test_box_valkyrie_split_bound_certifies_a_third_of_the_whole_set_at_push_speeds():
    from pwaqr_drake.experiments.box_valkyrie import robust_mpc as rm
    from pwaqr_drake.systems.box_valkyrie.layout import COM, LAYOUTS, VEL
    from pwaqr_drake.systems.box_valkyrie.uncertainty import (SLIPPERY_UNCERTAINTY,
                                                              UncertaintyIntervals)

    params = LAYOUTS["slippery"]
    nominal = UncertaintyIntervals((params.foot_friction,) * 2, (params.friction,) * 2,
                                   (params.stiffness,) * 2, (params.mass,) * 2)
    part = rm.scaled(nominal, SLIPPERY_UNCERTAINTY, 0.3)
    # 30 % of the whole set is beyond the whole-cell tube at N = 2 (its share: 17.2 %).
    assert not rm.part_row(params, part, 2, (0.0,))["certified"]
    fractions = rm.split_fraction(params, part, 0.7, 0.23)
    mpc = rm.robust_mpc(params, part, 2, error_bound=fractions)
    basis = mpc.tube.bound.basis
    for column, fraction in zip(basis.T, fractions):
        vertical = int(np.argmax(np.abs(column))) in (COM[1], VEL[1])
        assert fraction == (0.23 if vertical else 0.7)
    assert sorted(set(fractions)) == [0.23, 0.7]
    speed = rm.envelope(mpc, (0.0,))[0]
    assert speed > 1.2                        # measured 1.273 m/s
