"""Certified regions under input limits: unconstrained vs constrained synthesis.

For each system, the unconstrained PL controller (SDP2 / SDP2*) and its certified region
under the force limit (``pwaqr_drake.analysis.region.certified_region``), against the constrained
synthesis (SDP4 / SDP4* with ``input_bounds=`` and the state to recover in ``x0``):

* ``bemporad_morari`` (``|u| <= 1``): the input from ``[9, 9]``, ``rho``, the fraction of a grid
  of the box in the region, the largest ``|u|`` on the grid points of the region and along
  the runs from them;
* ``spring_wall``, ``pendulum_wall`` (``|u| <= 4``): the largest certified velocity push from
  rest (``largest_scaling([0, +-1])`` of the unconstrained region, bisection on ``x0 = [0, v]``
  for the constrained one), and the input from the test state of ``tests/test_contact_walls.py``;
* ``cartpole_linear``, ``cartpole_taylor`` (``|u| <= F``, F = 100 N; also 20 N in the full
  run): the largest certified initial pole angle of the unconstrained controller (the LQR on
  the upright linearization, SDP2* on the multi-mode Taylor PWA) under the limit and of the
  constrained SDP4 / SDP4* (a scan of ``x0 = [0, theta, 0, 0]``), vs the largest angle from
  which Drake's nonlinear cart-pole recovers with the saturated controllers (the criterion of
  ``pwaqr_drake.experiments.cartpole.recovery_region``, cart offset 0, within
  ``RECOVERY_DURATION``). A certified region is a
  statement about the PWA model, not about the nonlinear plant.

:func:`run` writes ``certified_regions[_quick].json``; ``benchmarks/certified_regions.py``
is its command line.
"""

import json
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import ModuleType

import numpy as np

from ..analysis.region import CertifiedRegion, certified_region
from ..model.control import PiecewiseAffineControlLaw
from ..model.pwa import PiecewiseAffineSystem
from ..model.simulation import simulate_closed_loop
from ..synthesis.pl import synthesize_pl
from ..systems import bemporad_morari, pendulum_wall, spring_wall
from ..systems.cartpole import model as cartpole
from ..systems.cartpole.plant import build_nonlinear_closed_loop
from . import cartpole as cartpole_experiment
from .contract import DEFAULT_SIZE, Measurement, Size, experiment_size
from .report import Row

WALL_LIMIT = 4.0
#: Seconds a cart-pole run may take to return within the recovery tolerance: the constrained
#: controllers are slow (the cart comes back over about a minute), so the 30 s of
#: ``benchmarks/cartpole_recovery.py`` would count their runs as failures.
RECOVERY_DURATION = 100.0
WALL_STATES = {"spring_wall": np.array([2.0, 0.0]), "pendulum_wall": np.array([0.2, 0.5])}


def box_grid(pwa: PiecewiseAffineSystem, count: int) -> np.ndarray:
    """A ``count`` x ``count`` grid of a 2-D box domain.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    count : int
    """
    upper, lower = pwa.domain.b()[:2], -pwa.domain.b()[2:]
    axes = [np.linspace(lower[k], upper[k], count) for k in range(2)]
    return np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2)


def largest_input_in_region(pwa: PiecewiseAffineSystem, region: CertifiedRegion,
                            law: PiecewiseAffineControlLaw, points: np.ndarray, steps: int
                            ) -> float:
    """``(fraction of points in the region, largest |u| on them and along their runs)``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    region : CertifiedRegion
    law : PiecewiseAffineControlLaw
    points : ndarray
    steps : int
    """
    inside = [x for x in points if region.contains(x)]
    largest = 0.0
    for x in inside:
        trajectory = simulate_closed_loop(pwa, law, x, steps)
        largest = max(largest, float(np.max(np.abs(trajectory.inputs))))
    return len(inside) / len(points), largest


def bisect(feasible: Callable[[float], bool], low: float, high: float, iterations: int
           ) -> float:
    """The largest ``v`` in ``[low, high]`` with ``feasible(v)`` (assumed monotone), and the
    result at that ``v``; ``(low, None)`` when none is feasible.

    Parameters
    ----------
    feasible : Callable[[float], bool]
    low, high : float
    iterations : int
    """
    best = None
    result = feasible(high)
    if result is not None:
        return high, result
    for _ in range(iterations):
        middle = 0.5 * (low + high)
        result = feasible(middle)
        if result is not None:
            low, best = middle, result
        else:
            high = middle
    return low, best


def bemporad_morari_record(quick: bool) -> dict:
    """The Bemporad-Morari system under its input limit: unconstrained and constrained
    syntheses, their certified regions on a grid of the state box and their closed loops.

    Parameters
    ----------
    quick : bool
        A 21 x 21 grid and 30 steps (61 x 61 and 60 otherwise).
    """
    pwa = bemporad_morari.make_system()
    points = box_grid(pwa, 21 if quick else 61)
    steps = 30 if quick else 60
    start = time.perf_counter()
    free = bemporad_morari.synthesize(method="SDP2", input_bounds=None)
    free_region = certified_region(free, pwa, input_bounds=bemporad_morari.INPUT_BOUNDS)
    constrained = bemporad_morari.synthesize(method="SDP4", x0=np.array([9.0, 9.0]))
    record = {"system": "bemporad_morari", "input_limit": bemporad_morari.INPUT_LIMIT}
    for name, result, region in (("SDP2", free, free_region),
                                 ("SDP4_constrained", constrained, constrained.region)):
        fraction, largest = largest_input_in_region(pwa, region, result.law, points, steps)
        record[name] = {
            "success": result.success, "gamma": result.gamma, "rho": region.rho,
            "binding": str(region.binding.row), "binding_mode": region.binding.mode,
            "u_at_9_9": float(result.law(np.array([9.0, 9.0]))[0]),
            "contains_9_9": region.contains(np.array([9.0, 9.0])),
            "largest_input_over_box": float(max(abs(result.law(x)[0]) for x in points)),
            "fraction_of_box_grid_in_region": fraction,
            "largest_input_in_region_and_runs": largest,
            "scaling_along_1_1": region.largest_scaling(np.array([1.0, 1.0]))}
    record["seconds"] = time.perf_counter() - start
    return record


def wall_record(name: str, module: ModuleType, quick: bool) -> dict:
    """A wall system under the input limit :data:`WALL_LIMIT`: SDP2*'s certified region, the
    constrained SDP4* at a test state and the largest certified push each way (bisection).

    Parameters
    ----------
    name : str
        The record's ``"system"``.
    module : module
        The system's module (:mod:`pwaqr_drake.systems.spring_wall` or ``pendulum_wall``).
    quick : bool
        Five bisection steps (ten otherwise).
    """
    pwa = module.make_system()
    limits = (np.array([-WALL_LIMIT]), np.array([WALL_LIMIT]))
    rate_limit = pwa.domain.b()[1]
    start = time.perf_counter()
    free = synthesize_pl(pwa, module.Q, module.R, method="SDP2*")
    region = certified_region(free, pwa, input_bounds=limits)
    record = {"system": name, "input_limit": WALL_LIMIT,
              "SDP2*": {"success": free.success, "rho": region.rho,
                        "binding": str(region.binding.row), "binding_mode": region.binding.mode,
                        "u_at_test_state": float(free.law(WALL_STATES[name])[0]),
                        "push_towards_wall": region.largest_scaling(np.array([0.0, 1.0])),
                        "push_away_from_wall": region.largest_scaling(np.array([0.0, -1.0]))}}
    x0 = WALL_STATES[name]
    at_state = synthesize_pl(pwa, module.Q, module.R, method="SDP4*", x0=x0, input_bounds=limits)
    record["SDP4*_constrained_at_test_state"] = {"success": at_state.success,
                                                 "message": at_state.message}

    def certified_push(sign):
        def feasible(speed):
            result = synthesize_pl(pwa, module.Q, module.R, method="SDP4*",
                                   x0=np.array([0.0, sign * speed]), input_bounds=limits)
            return result if result.success else None
        return bisect(feasible, 0.0, rate_limit, 5 if quick else 10)

    for key, sign in (("towards_wall", 1.0), ("away_from_wall", -1.0)):
        speed, result = certified_push(sign)
        record[f"SDP4*_constrained_push_{key}"] = {
            "speed": speed, "rho": None if result is None else result.region.rho,
            "gamma": None if result is None else result.gamma}
    record["seconds"] = time.perf_counter() - start
    return record


CARTPOLE_MODELS = {
    "linear": (cartpole.make_system, cartpole_experiment.synthesize_lqr, "SDP4"),
    "taylor": (cartpole.make_taylor_system, lambda: cartpole_experiment.synthesize_taylor(),
               "SDP4*"),
}


def cartpole_record(quick: bool, limit: float, model: str) -> dict:
    """The cart-pole on its upright linearization or on the multi-mode Taylor PWA.

    Parameters
    ----------
    quick : bool
    limit : float
    model : str
    """
    make, synthesize_free, method = CARTPOLE_MODELS[model]
    pwa = make()
    limits = (np.array([-limit]), np.array([limit]))
    tilt = np.array([0.0, 1.0, 0.0, 0.0])
    start = time.perf_counter()
    free = synthesize_free()
    region = certified_region(free, pwa, input_bounds=limits)

    # A scan, not a bisection: near the edge the solver fails numerically before the
    # problem becomes infeasible, so feasibility in the angle is not reliably monotone.
    scan, constrained, attempts = 0.0, None, []
    for angle in np.round(np.arange(0.1, 1.0001, 0.3 if quick else 0.1), 10):
        result = synthesize_pl(pwa, cartpole.Q, cartpole.R, method=method, x0=angle * tilt,
                               input_bounds=limits)
        attempts.append({"angle": float(angle), "success": result.success,
                         "status": result.report.status})
        if not result.success:
            break
        scan, constrained = float(angle), result
    angles = np.round(np.arange(0.0, 1.5001, 0.1 if quick else 0.02), 10)
    record = {"system": f"cartpole_{model}", "input_limit": limit,
              "recovery_duration": RECOVERY_DURATION,
              "free": {"method": free.method, "rho": region.rho,
                       "binding": str(region.binding.row),
                       "certified_angle": region.largest_scaling(tilt)},
              "constrained": {"method": method, "certified_angle": scan, "attempts": attempts,
                              "gamma": None if constrained is None else constrained.gamma}}
    for key, result in (("free", free), ("constrained", constrained)):
        if result is None:
            continue
        loop = build_nonlinear_closed_loop(result.law, input_limits=limits)
        recovery = cartpole_experiment.recovery_region(loop, angles, np.zeros(1),
                                            duration=RECOVERY_DURATION)
        interval = recovery.interval(0)
        record[key]["measured_recovery_angle"] = None if interval is None else interval[1]
    record["seconds"] = time.perf_counter() - start
    return record


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE) -> Measurement:
    """All records, written as JSON to ``out_dir`` (a directory or a file).

    Parameters
    ----------
    out_dir : path-like
    size : Size or str
        Quick: coarser grids and bisections, one cart-pole input limit.
    """
    size = experiment_size(size)
    quick = size is Size.QUICK
    records = [bemporad_morari_record(quick)]
    records += [wall_record(name, module, quick)
                for name, module in (("spring_wall", spring_wall),
                                     ("pendulum_wall", pendulum_wall))]
    records += [cartpole_record(quick, limit, model)
                for limit in ((100.0,) if quick else (100.0, 20.0)) for model in CARTPOLE_MODELS]
    document = {"quick": quick, "records": records}
    name = "certified_regions_quick.json" if quick else "certified_regions.json"
    out = Path(out_dir)
    path = out / name if out.suffix != ".json" else out
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1, default=float))
    return Measurement.of("certified_regions", size, document, path)


def rows(result: Measurement) -> list[Row]:
    """Per system and controller: certified or not, with the region's level where it has one.

    Parameters
    ----------
    result : Measurement
    """
    found = []
    for record in result.document["records"]:
        for key, entry in record.items():
            if isinstance(entry, Mapping) and "success" in entry:
                found.append(Row("certified_regions", f"{record['system']}: {key}",
                                 "certified" if entry["success"] else "not certified", None,
                                 f"rho {entry['rho']:.4g}" if entry.get("rho") else ""))
    return found
