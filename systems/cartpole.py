"""The cart-pole of Section V-A, linearized from Drake's bundled MultibodyPlant.

``drake/examples/multibody/cart_pole/cart_pole.sdf`` has exactly the parameters of Table I
(cart mass 10, pole point mass 1 at length 0.5, g = 9.81). The state is
``[x, theta, xdot, thetadot]`` with ``theta = pi`` upright; the input is the horizontal force
on the cart. Linearizing at the upright with Drake's ``Linearize`` and discretizing by forward
Euler at ``dt = 0.05`` gives the paper's printed ``A``, ``B`` (to their 4 digits).

The second part of the module runs the SDP2 (= LQR) controller on the nonlinear plant itself
(continuous ``MultibodyPlant``, zero-order hold at ``dt``), measures the set of initial pole
angles and cart offsets it recovers from, builds a multi-mode PWA model by Taylor expansion
at several pole angles, records a Meshcat animation, and :func:`reproduce` gathers the numbers.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg
from pydrake.common import FindResourceOrThrow
from pydrake.geometry import Meshcat
from pydrake.geometry.optimization import HPolyhedron
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Linearize

from pwaqr_drake import MethodError, OutsideDomainError, PiecewiseAffineSystem, synthesize_pl
from pwaqr_drake.drake_systems import OperatingPoint, PiecewiseLinearController, build_closed_loop
from pwaqr_drake.meshcat_tools import record_to_html
from pwaqr_drake.taylor import taylor_pwa

#: Table I of the paper.
CART_MASS = 10.0
POLE_MASS = 1.0
POLE_LENGTH = 0.5
GRAVITY = 9.81
TIME_STEP = 0.05

SDF_URL = "drake/examples/multibody/cart_pole/cart_pole.sdf"

#: The upright equilibrium (state, input).
UPRIGHT_STATE = np.array([0.0, np.pi, 0.0, 0.0])
UPRIGHT_INPUT = np.zeros(1)

#: The matrices printed in Section V-A (4 digits).
PAPER_A = np.array([[1, 0, 0.05, 0], [0, 1, 0, 0.05], [0, 0.0491, 1, 0], [0, 1.0791, 0, 1]])
PAPER_B = np.array([[0.0], [0.0], [0.005], [0.01]])
#: The SDP2 (= LQR) gain printed in Section V-A, for Q = I4, R = 1.
PAPER_K = np.array([[0.8027, -214.6740, 4.2763, -46.4030]])
Q = np.eye(4)
R = np.eye(1)


def make_plant():
    """Drake's continuous-time cart-pole ``MultibodyPlant`` (finalized), from the bundled SDF."""
    plant = MultibodyPlant(time_step=0.0)
    Parser(plant).AddModels(FindResourceOrThrow(SDF_URL))
    plant.Finalize()
    return plant


def linearize_upright(plant=None, time_step=TIME_STEP):
    """``(A, B)`` of ``x+ = A x + B u`` about the upright: ``Linearize`` then forward Euler.

    The coordinates are relative to :data:`UPRIGHT_STATE` and :data:`UPRIGHT_INPUT`.
    """
    plant = make_plant() if plant is None else plant
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, UPRIGHT_STATE)
    plant.get_actuation_input_port().FixValue(context, UPRIGHT_INPUT)
    linear = Linearize(plant, context,
                       input_port_index=plant.get_actuation_input_port().get_index(),
                       output_port_index=plant.get_state_output_port().get_index())
    n = linear.A().shape[0]
    return np.eye(n) + time_step * linear.A(), time_step * linear.B()


def make_system(time_step=TIME_STEP):
    """The linearized cart-pole as a one-mode :class:`~pwaqr_drake.PiecewiseAffineSystem`."""
    return PiecewiseAffineSystem.from_linear(*linearize_upright(time_step=time_step))


# --- The controller on Drake's nonlinear plant, recovery regions, multi-mode PWA, Meshcat ---

#: Recovery test (:func:`recovery_region`): simulate this long (s) from rest ...
RECOVERY_DURATION = 30.0
#: ... and call it recovered when the final state is this close (max-norm) to the upright;
RECOVERY_TOLERANCE = 0.05
#: a pole beyond this angle from the upright has fallen (the simulation stops there).
FALLEN_ANGLE = np.pi / 2

#: Multi-mode PWA (:func:`make_taylor_system`): Taylor expansion at pole angles
#: ``k * TAYLOR_SPACING`` from the upright, ``|k| <= TAYLOR_MODES_PER_SIDE``.
TAYLOR_SPACING = 0.3
TAYLOR_MODES_PER_SIDE = 3

#: 2-D Meshcat view box ``(xmin, xmax, ymin, ymax)`` in metres, and the initial state of the
#: recording (the LQR moves the cart about -7 m per radian of initial tilt, so the tilt is small).
VIEW_BOX = (-2.5, 2.5, -1.0, 1.0)
MESHCAT_STATE = UPRIGHT_STATE + np.array([1.0, 0.25, 0.0, 0.0])


def upright_operating_point():
    """The upright equilibrium as an :class:`~pwaqr_drake.drake_systems.OperatingPoint`."""
    return OperatingPoint(UPRIGHT_STATE, UPRIGHT_INPUT)


def add_plant(builder):
    """Add the continuous cart-pole ``MultibodyPlant`` and its ``SceneGraph`` to ``builder``."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    Parser(plant).AddModels(FindResourceOrThrow(SDF_URL))
    plant.Finalize()
    return plant, scene_graph


def synthesize_lqr(time_step=TIME_STEP):
    """SDP2 (23) on the linearized cart-pole (Q = I4, R = 1): the LQR gain (Conjecture 1).

    Raises
    ------
    MethodError
        The synthesis did not produce a certified controller.
    """
    result = synthesize_pl(make_system(time_step), Q, R, method="SDP2")
    if not result.success:
        raise MethodError(f"SDP2 on the cart-pole failed: {result.message}")
    return result


def build_nonlinear_closed_loop(controller, time_step=TIME_STEP, input_limits=None,
                                meshcat=None):
    """Drake's continuous cart-pole driven by ``u = u* + K_i (x - x*)`` through a ZOH.

    Parameters
    ----------
    controller : PiecewiseAffineControlLaw
        A law on a PWA model in deviations from :data:`UPRIGHT_STATE`, :data:`UPRIGHT_INPUT`.
    time_step : float
        Zero-order-hold period.
    input_limits : (lower, upper), optional
        Force saturation (see :class:`~pwaqr_drake.drake_systems.PiecewiseLinearController`).
    meshcat : Meshcat, optional
        Add a ``MeshcatVisualizer`` on it.

    Returns
    -------
    ClosedLoop
    """
    builder = DiagramBuilder()
    plant, scene_graph = add_plant(builder)
    system = PiecewiseLinearController(controller, upright_operating_point(), input_limits)
    return build_closed_loop(plant, system, time_step, builder=builder,
                             scene_graph=scene_graph, meshcat=meshcat)


def has_fallen(x):
    """True when the pole is more than :data:`FALLEN_ANGLE` from the upright."""
    return abs(x[1] - UPRIGHT_STATE[1]) > FALLEN_ANGLE


@dataclass(frozen=True)
class RecoveryRegion:
    """Which initial states ``x* + [offset, angle, 0, 0]`` a closed loop recovers from.

    Attributes
    ----------
    angles : ndarray, shape (k,)
        Initial pole angles from the upright (rad).
    offsets : ndarray, shape (l,)
        Initial cart offsets (m).
    recovered : ndarray of bool, shape (l, k)
        Within :data:`RECOVERY_TOLERANCE` of the upright after :data:`RECOVERY_DURATION`,
        without falling or leaving the controller's domain.
    """

    angles: np.ndarray
    offsets: np.ndarray
    recovered: np.ndarray

    def interval(self, row):
        """``(lo, hi)``: the widest grid interval of angles around 0 recovered from at
        ``offsets[row]`` (every grid angle in it recovered); None if 0 is not."""
        zero = int(np.argmin(np.abs(self.angles)))
        ok = self.recovered[row]
        if not ok[zero]:
            return None
        lo = hi = zero
        while lo > 0 and ok[lo - 1]:
            lo -= 1
        while hi + 1 < ok.size and ok[hi + 1]:
            hi += 1
        return float(self.angles[lo]), float(self.angles[hi])

    def summary(self):
        """Per offset: the recovered interval of :meth:`interval` (rad), and the fraction of
        the grid recovered, as a JSON-ready dict."""
        rows = []
        for row, offset in enumerate(self.offsets):
            interval = self.interval(row)
            rows.append({"cart_offset": float(offset),
                         "angle_interval": None if interval is None else list(interval)})
        return {"intervals": rows, "fraction_recovered": float(np.mean(self.recovered))}


def recovery_region(closed_loop, angles, offsets, duration=RECOVERY_DURATION):
    """Simulate ``closed_loop`` from rest at every ``(offset, angle)`` and tell which recover.

    A run stops early once the pole has fallen (:func:`has_fallen`); a run whose state leaves
    the controller's PWA domain counts as not recovered.

    Returns
    -------
    RecoveryRegion
    """
    angles, offsets = np.asarray(angles, float), np.asarray(offsets, float)
    simulator = Simulator(closed_loop.diagram)
    steps = int(round(duration / closed_loop.time_step))
    recovered = np.zeros((offsets.size, angles.size), dtype=bool)
    for row, offset in enumerate(offsets):
        for column, angle in enumerate(angles):
            x0 = UPRIGHT_STATE + np.array([offset, angle, 0.0, 0.0])
            try:
                trajectory = closed_loop.simulate(x0, steps, simulator=simulator,
                                                  stop_when=has_fallen)
            except OutsideDomainError:
                continue
            final = trajectory.states[-1] - UPRIGHT_STATE
            recovered[row, column] = (trajectory.states.shape[0] == steps + 1
                                      and np.max(np.abs(final)) <= RECOVERY_TOLERANCE)
    return RecoveryRegion(angles=angles, offsets=offsets, recovered=recovered)


def angle_cell(lower, upper):
    """The cell ``{lower <= theta - pi <= upper}`` (other coordinates free) as an HPolyhedron."""
    row = np.array([[0.0, 1.0, 0.0, 0.0]])
    return HPolyhedron(np.vstack([row, -row]), np.array([upper, -lower]))


def make_taylor_system(spacing=TAYLOR_SPACING, modes_per_side=TAYLOR_MODES_PER_SIDE,
                       time_step=TIME_STEP, discretization="euler"):
    """A multi-mode PWA of the cart-pole: Taylor expansions of Drake's plant at several angles.

    Mode ``k`` (``-modes_per_side <= k <= modes_per_side``, listed in increasing ``k``) is the
    expansion at rest with the pole at ``k * spacing`` from the upright and zero force, on the
    cell ``|theta - pi - k * spacing| <= spacing / 2``; the domain is the union of the cells.
    Off the upright the modes have affine terms ``c_k != 0``. Coordinates are deviations from
    :func:`upright_operating_point`.

    Returns
    -------
    PiecewiseAffineSystem
    """
    plant = make_plant()
    centers = spacing * np.arange(-modes_per_side, modes_per_side + 1)
    points = [OperatingPoint(UPRIGHT_STATE + np.array([0.0, angle, 0.0, 0.0]), UPRIGHT_INPUT)
              for angle in centers]
    cells = [angle_cell(angle - spacing / 2, angle + spacing / 2) for angle in centers]
    half_width = (modes_per_side + 0.5) * spacing
    return taylor_pwa(plant, points, cells, upright_operating_point(), time_step,
                      discretization=discretization, domain=angle_cell(-half_width, half_width),
                      input_port=plant.get_actuation_input_port())


def synthesize_taylor(pwa=None, method="SDP2*"):
    """A cell-bounded PL controller (e.g. SDP2*, eqs. (19)/(20)) for :func:`make_taylor_system`.

    Returns the :class:`~pwaqr_drake.PLSynthesisResult` (check its ``success``).
    """
    return synthesize_pl(make_taylor_system() if pwa is None else pwa, Q, R, method=method)


def record_meshcat_html(controller, x0, path, duration=5.0, meshcat=None):
    """Simulate the nonlinear closed loop from ``x0`` in Meshcat (2-D) and save it as HTML.

    Parameters
    ----------
    controller : PiecewiseAffineControlLaw
    x0 : array_like, shape (4,)
        Initial plant state (``theta = pi`` upright).
    path : str or Path
        The standalone HTML file to write (:func:`~pwaqr_drake.meshcat_tools.record_to_html`).
    duration : float
        Simulated seconds.
    meshcat : Meshcat, optional
        A new one (a local server) when omitted.

    Returns
    -------
    Path
    """
    meshcat = Meshcat() if meshcat is None else meshcat
    xmin, xmax, ymin, ymax = VIEW_BOX
    meshcat.Set2dRenderMode(xmin=xmin, xmax=xmax, ymin=ymin, ymax=ymax)
    closed_loop = build_nonlinear_closed_loop(controller, meshcat=meshcat)
    simulator = Simulator(closed_loop.diagram)
    closed_loop.set_initial_state(simulator.get_mutable_context(), x0)

    def run():
        simulator.Initialize()
        simulator.AdvanceTo(duration)

    return record_to_html(meshcat, run, path)


#: Initial states (deviations from the upright) from which the LQR's nonlinear closed loop is
#: stated to converge (tests, :func:`reproduce`).
CONVERGENCE_STATES = np.array([[0.0, 0.2, 0.0, 0.0], [1.0, -0.5, 0.0, 0.0],
                               [-0.5, 0.3, 0.5, -1.0], [0.0, 1.0, 0.0, 0.0]])


def recovery_grid(quick):
    """``(angles, offsets)`` of the recovery sweep: 0.1 rad / 1 m steps, or 0.02 rad / 0.5 m."""
    if quick:
        return np.round(np.arange(-1.5, 1.5001, 0.1), 10), np.array([-1.0, 0.0, 1.0])
    return np.round(np.arange(-1.5, 1.5001, 0.02), 10), np.arange(-3.0, 3.0001, 0.5)


def reproduce(out_dir, quick=True):
    """The cart-pole numbers of Section V-A and of the nonlinear-plant study, and the Meshcat file.

    Computes SDP2 vs. the DARE gain (Conjecture 1) and the paper's gain; the Taylor model at
    the upright vs. the paper's ``A``, ``B``; the final deviations of the LQR's nonlinear closed
    loop from :data:`CONVERGENCE_STATES`; the recovery regions (:func:`recovery_region` on
    :func:`recovery_grid`) of the LQR and of the SDP2* controller of the multi-mode PWA (or
    why the latter is unavailable); and writes ``out_dir/cartpole_meshcat.html`` and
    ``out_dir/cartpole.json``.

    Returns
    -------
    dict
        JSON-ready numbers (also written to ``cartpole.json``).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    A, B = linearize_upright()
    lqr = synthesize_lqr()
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K_dare = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    upright = make_taylor_system(modes_per_side=0)
    closed_loop = build_nonlinear_closed_loop(lqr.controller)
    steps = int(round(RECOVERY_DURATION / TIME_STEP))
    finals = [closed_loop.simulate(UPRIGHT_STATE + x0, steps).states[-1] - UPRIGHT_STATE
              for x0 in CONVERGENCE_STATES]
    angles, offsets = recovery_grid(quick)
    numbers = {
        "quick": bool(quick),
        "sdp2_gain": lqr.K[0].ravel().tolist(),
        "dare_gain": K_dare.ravel().tolist(),
        "paper_gain": PAPER_K.ravel().tolist(),
        "sdp2_vs_dare_relative_error": float(np.linalg.norm(lqr.K[0] - K_dare)
                                             / np.linalg.norm(K_dare)),
        "taylor_vs_paper_A_max_abs": float(np.max(np.abs(upright.A[0] - PAPER_A))),
        "taylor_vs_paper_B_max_abs": float(np.max(np.abs(upright.B[0] - PAPER_B))),
        "convergence": [{"x0_deviation": x0.tolist(), "final_deviation": final.tolist()}
                        for x0, final in zip(CONVERGENCE_STATES, finals)],
        "recovery_criterion": {"duration": RECOVERY_DURATION, "tolerance": RECOVERY_TOLERANCE,
                               "fallen_angle": FALLEN_ANGLE},
        "lqr_recovery": recovery_region(closed_loop, angles, offsets).summary(),
    }
    try:
        multi = synthesize_taylor()
    except MethodError as error:
        numbers["multimode_recovery"] = {"unavailable": str(error)}
    else:
        numbers["multimode_recovery"] = (
            recovery_region(build_nonlinear_closed_loop(multi.controller), angles,
                            offsets).summary()
            if multi.success else {"unavailable": multi.message})
    record_meshcat_html(lqr.controller, MESHCAT_STATE, out_dir / "cartpole_meshcat.html",
                        duration=10.0)
    numbers["meshcat_html"] = str(out_dir / "cartpole_meshcat.html")
    (out_dir / "cartpole.json").write_text(json.dumps(numbers, indent=2))
    return numbers
