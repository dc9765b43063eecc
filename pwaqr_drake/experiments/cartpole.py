"""Section V-A: SDP2 = LQR on the cart-pole, and recovery regions on Drake's nonlinear plant.

SDP2 (23) on the upright linearization is compared with Drake's LQR (Conjecture 1) and the
paper's gain; the controller then runs on the continuous ``MultibodyPlant`` through a
zero-order hold, and :func:`recovery_region` measures the initial pole angles and cart
offsets it recovers from, beside the SDP2* controller of a multi-mode Taylor PWA.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from pydrake.systems.analysis import Simulator

from ..drake.closed_loop import ClosedLoop
from ..errors import MethodError, OutsideDomainError
from ..model import control
from ..model.pwa import PiecewiseAffineSystem
from ..records import CompactRepr
from ..synthesis.pl import synthesize_pl
from ..synthesis.results import PLSynthesisResult
from ..systems.cartpole.model import (PAPER_A, PAPER_B, PAPER_K, Q, R, linearize_upright,
                                      make_system, make_taylor_system)
from ..systems.cartpole.plant import (FALLEN_ANGLE, TIME_STEP, UPRIGHT_STATE,
                                      build_nonlinear_closed_loop, has_fallen,
                                      record_meshcat_html)
from .contract import DEFAULT_SIZE, Size, experiment_size
from .progress import stage
from .report import Row
from .serialize import write_json
from .sweep import run_tasks

#: Recovery test (:func:`recovery_region`): simulate this long (s) from rest ...
RECOVERY_DURATION = 30.0
#: ... and call it recovered when the final state is this close (max-norm) to the upright.
RECOVERY_TOLERANCE = 0.05

#: Initial states (deviations from the upright) from which the LQR's nonlinear closed loop is
#: stated to converge (tests, :func:`run`).
CONVERGENCE_STATES = np.array([[0.0, 0.2, 0.0, 0.0], [1.0, -0.5, 0.0, 0.0],
                               [-0.5, 0.3, 0.5, -1.0], [0.0, 1.0, 0.0, 0.0]])
#: The initial state of the recording (the LQR moves the cart about -7 m per radian of
#: initial tilt, so the tilt is small).
MESHCAT_STATE = UPRIGHT_STATE + np.array([1.0, 0.25, 0.0, 0.0])


def synthesize_lqr(time_step: float = TIME_STEP) -> PLSynthesisResult:
    """SDP2 (23) on the linearized cart-pole (Q = I4, R = 1): the LQR gain (Conjecture 1).

    Parameters
    ----------
    time_step : float, default TIME_STEP

    Raises
    ------
    MethodError
        The synthesis did not produce a certified controller.
    """
    result = synthesize_pl(make_system(time_step), Q, R, method="SDP2")
    if not result.success:
        raise MethodError(f"SDP2 on the cart-pole failed: {result.message}")
    return result


def synthesize_taylor(pwa: PiecewiseAffineSystem | None = None, method: str = "SDP2*"
                      ) -> PLSynthesisResult:
    """A cell-bounded PL controller (e.g. SDP2*, eqs. (19)/(20)) for the multi-mode Taylor
    PWA (:func:`~pwaqr_drake.systems.cartpole.make_taylor_system`); check its ``success``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem, optional
    method : str, default 'SDP2*'
    """
    return synthesize_pl(make_taylor_system() if pwa is None else pwa, Q, R, method=method)


@dataclass(frozen=True, eq=False, repr=False)
class RecoveryRegion(CompactRepr):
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

    def interval(self, row: int) -> tuple[float, float] | None:
        """``(lo, hi)``: the widest grid interval of angles around 0 recovered from at
        ``offsets[row]`` (every grid angle in it recovered); None if 0 is not.

        Parameters
        ----------
        row : int
        """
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

    @property
    def fraction_recovered(self) -> float:
        """The fraction of the grid recovered from."""
        return float(np.mean(self.recovered))

    def summary(self) -> dict:
        """Per offset: the recovered interval of :meth:`interval` (rad), and the fraction of
        the grid recovered, as a JSON-ready dict."""
        rows = []
        for row, offset in enumerate(self.offsets):
            interval = self.interval(row)
            rows.append({"cart_offset": float(offset),
                         "angle_interval": None if interval is None else list(interval)})
        return {"intervals": rows, "fraction_recovered": self.fraction_recovered}


def recovery_region(closed_loop: ClosedLoop, angles: ArrayLike, offsets: ArrayLike,
                    duration: float = RECOVERY_DURATION) -> RecoveryRegion:
    """Simulate ``closed_loop`` from rest at every ``(offset, angle)`` and tell which recover.

    A run stops early once the pole has fallen
    (:func:`~pwaqr_drake.systems.cartpole.has_fallen`); a run whose state leaves the
    controller's PWA domain counts as not recovered.

    Parameters
    ----------
    closed_loop : ClosedLoop
    angles, offsets : array_like
    duration : float, default RECOVERY_DURATION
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


def _recovered_row(law, angles, offset, duration):
    """One task of :func:`law_recovery_region`: the recovered flags at ``offset``."""
    return recovery_region(build_nonlinear_closed_loop(law), angles, [offset],
                           duration).recovered[0]


def law_recovery_region(law, angles: ArrayLike, offsets: ArrayLike,
                        duration: float = RECOVERY_DURATION, executor=None,
                        description: str = "recovery region") -> RecoveryRegion:
    """:func:`recovery_region` of ``law``'s nonlinear closed loop
    (:func:`~pwaqr_drake.systems.cartpole.build_nonlinear_closed_loop`), one task per cart
    offset on ``executor`` (:func:`.sweep.run_tasks`: serial when omitted), with a bar.

    Parameters
    ----------
    law : PiecewiseAffineControlLaw
    angles, offsets : array_like
    duration : float, default RECOVERY_DURATION
    executor : Executor or dask Client, optional
    description : str, default 'recovery region'
    """
    angles, offsets = np.asarray(angles, float), np.asarray(offsets, float)
    rows = run_tasks(_recovered_row, [(law, angles, offset, duration) for offset in offsets],
                     executor, description=description)
    return RecoveryRegion(angles=angles, offsets=offsets,
                          recovered=np.array(rows, dtype=bool).reshape(offsets.size, angles.size))


def recovery_grid(quick: bool) -> tuple[np.ndarray, np.ndarray]:
    """``(angles, offsets)`` of the recovery sweep: 0.1 rad / 1 m steps, or 0.02 rad / 0.5 m.

    Parameters
    ----------
    quick : bool
    """
    if quick:
        return np.round(np.arange(-1.5, 1.5001, 0.1), 10), np.array([-1.0, 0.0, 1.0])
    return np.round(np.arange(-1.5, 1.5001, 0.02), 10), np.arange(-3.0, 3.0001, 0.5)


@dataclass(frozen=True, eq=False, repr=False)
class Convergence(CompactRepr):
    """The LQR's nonlinear closed loop from one of :data:`CONVERGENCE_STATES`."""

    x0_deviation: np.ndarray
    final_deviation: np.ndarray


@dataclass(frozen=True, eq=False, repr=False)
class CartpoleResult(CompactRepr):
    """What :func:`run` measured.

    Attributes
    ----------
    quick : bool
    sdp2_gain, lqr_gain, paper_gain : ndarray, shape (1, 4)
        SDP2's gain, Drake's LQR gain and the printed one (``u = K x``).
    sdp2_vs_lqr_relative_error : float
        ``|K_SDP2 - K_LQR| / |K_LQR|`` (Conjecture 1).
    taylor_vs_paper_A_max_abs, taylor_vs_paper_B_max_abs : float
        The upright Taylor model against the printed ``A``, ``B``.
    convergence : tuple of Convergence
    recovery_duration, recovery_tolerance, fallen_angle : float
        The recovery criterion.
    lqr_recovery : RecoveryRegion
    multimode_recovery : RecoveryRegion or None
        SDP2* on the multi-mode Taylor PWA; None when it was not certified.
    multimode_message : str
        SDP2*'s message (why there is no region when it failed).
    meshcat_html, json : Path
    """

    quick: bool
    sdp2_gain: np.ndarray = field(repr=False, compare=False)
    lqr_gain: np.ndarray = field(repr=False, compare=False)
    paper_gain: np.ndarray = field(repr=False, compare=False)
    sdp2_vs_lqr_relative_error: float
    taylor_vs_paper_A_max_abs: float
    taylor_vs_paper_B_max_abs: float
    convergence: tuple[Convergence, ...] = field(repr=False, compare=False)
    recovery_duration: float
    recovery_tolerance: float
    fallen_angle: float
    lqr_recovery: RecoveryRegion = field(repr=False, compare=False)
    multimode_recovery: RecoveryRegion | None = field(repr=False, compare=False)
    multimode_message: str
    meshcat_html: Path
    json: Path


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE, executor=None) -> CartpoleResult:
    """The cart-pole numbers of Section V-A and of the nonlinear-plant study, and the Meshcat
    recording; writes ``out_dir/cartpole_meshcat.html`` and ``out_dir/cartpole.json``.
    ``executor`` runs the recovery regions' rows (:func:`law_recovery_region`).

    Parameters
    ----------
    out_dir : Path or str
    size : Size or str, default DEFAULT_SIZE
    executor : Executor or dask Client, optional
    """
    quick = experiment_size(size) is Size.QUICK
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stage("SDP2 on the upright model, LQR, convergence runs")
    A, B = linearize_upright()
    lqr = synthesize_lqr()
    K_lqr = control.lqr(A, B, Q, R).K
    upright = make_taylor_system(modes_per_side=0)
    closed_loop = build_nonlinear_closed_loop(lqr.law)
    steps = int(round(RECOVERY_DURATION / TIME_STEP))
    convergence = tuple(
        Convergence(x0, closed_loop.simulate(UPRIGHT_STATE + x0, steps).states[-1]
                    - UPRIGHT_STATE) for x0 in CONVERGENCE_STATES)
    angles, offsets = recovery_grid(quick)
    stage("SDP2* on the multi-mode Taylor PWA")
    multi = synthesize_taylor()
    stage("Meshcat recording")
    html = record_meshcat_html(lqr.law, MESHCAT_STATE, out_dir / "cartpole_meshcat.html",
                               name="SDP2 (= LQR)")
    result = CartpoleResult(
        quick=bool(quick), sdp2_gain=lqr.K[0], lqr_gain=K_lqr, paper_gain=PAPER_K,
        sdp2_vs_lqr_relative_error=float(np.linalg.norm(lqr.K[0] - K_lqr)
                                         / np.linalg.norm(K_lqr)),
        taylor_vs_paper_A_max_abs=float(np.max(np.abs(upright.A[0] - PAPER_A))),
        taylor_vs_paper_B_max_abs=float(np.max(np.abs(upright.B[0] - PAPER_B))),
        convergence=convergence, recovery_duration=RECOVERY_DURATION,
        recovery_tolerance=RECOVERY_TOLERANCE, fallen_angle=FALLEN_ANGLE,
        lqr_recovery=law_recovery_region(lqr.law, angles, offsets, executor=executor,
                                         description="LQR recovery region"),
        multimode_recovery=(law_recovery_region(multi.law, angles, offsets, executor=executor,
                                                description="SDP2* recovery region")
                            if multi.success else None),
        multimode_message=multi.message, meshcat_html=Path(html),
        json=out_dir / "cartpole.json")
    write_json(result.json, result)
    return result


def describe_region(region: RecoveryRegion) -> str:
    """A recovery region as one report cell: the grid fraction and the centre row's interval.

    Parameters
    ----------
    region : RecoveryRegion
    """
    centre = int(np.argmin(np.abs(region.offsets)))
    interval = region.interval(centre)
    angles = "none" if interval is None else np.round(interval, 2).tolist()
    return (f"{region.fraction_recovered:.1%} of the grid; angles {angles} rad at offset "
            f"{region.offsets[centre]:g} m")


def describe_grid(region: RecoveryRegion) -> str:
    """The grid of a recovery region (the fraction recovered depends on it; the interval at
    offset 0 only on its angle step).

    Parameters
    ----------
    region : RecoveryRegion
    """
    step = float(np.round(np.min(np.diff(region.angles)), 6)) if region.angles.size > 1 else 0
    return (f"grid: angles {region.angles.min():g} to {region.angles.max():g} rad by {step:g}, "
            f"{region.offsets.size} cart offsets {region.offsets.min():g} to "
            f"{region.offsets.max():g} m")


def rows(result: CartpoleResult) -> list[Row]:
    """The report rows of :mod:`pwaqr_drake.reproduce`: SDP2 = LQR on the cart-pole
    linearized from Drake's plant, its recovery region on the nonlinear plant beside a
    multi-mode Taylor PWA's, and the Meshcat recording.

    Parameters
    ----------
    result : CartpoleResult
    """
    multimode = (describe_region(result.multimode_recovery)
                 if result.multimode_recovery is not None
                 else f"not certified: {result.multimode_message}")
    return [
        Row("cartpole", "max abs(Taylor A - printed A)", result.taylor_vs_paper_A_max_abs,
            None, "the paper prints A to 4 digits"),
        Row("cartpole", "SDP2 gain K", np.array2string(result.sdp2_gain.ravel(), precision=4),
            np.array2string(result.paper_gain.ravel(), precision=4)),
        Row("cartpole", "SDP2 vs LQR (Drake): relative error of K",
            result.sdp2_vs_lqr_relative_error, "exact", "Conjecture 1"),
        Row("cartpole", "LQR recovery on the nonlinear plant",
            describe_region(result.lqr_recovery), note=describe_grid(result.lqr_recovery)),
        Row("cartpole", "multi-mode PWA SDP2* recovery", multimode,
            note=describe_grid(result.lqr_recovery)),
        Row("cartpole", "Meshcat recording", result.meshcat_html.name),
    ]
