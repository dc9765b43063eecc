"""Recovery regions of the cart-pole controllers on Drake's nonlinear MultibodyPlant.

For each controller, :func:`pwaqr_drake.experiments.cartpole.recovery_region` simulates the
continuous cart-pole (zero-order hold at dt = 0.05) from rest at every initial pole angle
and cart offset of a grid and records which runs end within ``RECOVERY_TOLERANCE`` of the
upright after ``RECOVERY_DURATION`` seconds without the pole falling. Controllers:

* ``lqr``: SDP2 (23) on the upright linearization (= LQR, Conjecture 1);
* ``lqr_saturated_<F>``: the same with the force clipped to ``|u| <= F`` (``--limits``);
* ``multimode_SDP2*``: the cell-bounded SDP2* on the multi-mode Taylor PWA
  (``make_taylor_system``), when it is certified.

Usage::

    python3 benchmarks/cartpole_recovery.py --quick     # 0.1 rad x 1 m grid
    python3 benchmarks/cartpole_recovery.py             # 0.02 rad x 0.5 m grid

Writes ``benchmarks/results/cartpole_recovery[_quick].json`` (``--out``) and prints the
recovered angle interval per cart offset.
"""

import argparse
import time
from pathlib import Path

from pwaqr_drake.experiments import cartpole as experiment
from pwaqr_drake.experiments import write_json
from pwaqr_drake.systems import cartpole


def measure(name, law, angles, offsets, input_limits=None):
    """The recovery region of one control law, its wall time, and a printed summary."""
    start = time.perf_counter()
    closed_loop = cartpole.build_nonlinear_closed_loop(law, input_limits=input_limits)
    region = experiment.recovery_region(closed_loop, angles, offsets)
    seconds = time.perf_counter() - start
    print(f"{name}: {seconds:.1f} s, {100 * region.fraction_recovered:.1f}% of grid")
    for row, offset in enumerate(region.offsets):
        print(f"  cart offset {offset:+.1f} m: angles {region.interval(row)} rad")
    return {"controller": name, "input_limits": input_limits, **region.summary(),
            "recovered": region.recovered.astype(int), "seconds": seconds}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="coarse grid")
    parser.add_argument("--limits", type=float, nargs="*", default=[100.0],
                        help="force limits (N) of the saturated LQR runs")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    angles, offsets = experiment.recovery_grid(args.quick)
    lqr = experiment.synthesize_lqr()
    records = [measure("lqr", lqr.law, angles, offsets)]
    for limit in args.limits:
        records.append(measure(f"lqr_saturated_{limit:g}", lqr.law, angles, offsets,
                               input_limits=(-limit, limit)))
    multi = experiment.synthesize_taylor(method="SDP2*")
    if multi.success:
        records.append(measure("multimode_SDP2*", multi.law, angles, offsets))
    else:
        records.append({"controller": "multimode_SDP2*", "success": False,
                        "message": multi.message})
        print(f"multimode_SDP2*: not certified ({multi.message})")
    out = args.out or Path(__file__).parent / "results" / (
        "cartpole_recovery_quick.json" if args.quick else "cartpole_recovery.json")
    write_json(out, {
        "grid": {"angles": angles, "offsets": offsets},
        "criterion": {"duration": experiment.RECOVERY_DURATION,
                      "tolerance": experiment.RECOVERY_TOLERANCE,
                      "fallen_angle": cartpole.FALLEN_ANGLE},
        "taylor_modes": {"spacing": cartpole.TAYLOR_SPACING,
                         "modes_per_side": cartpole.TAYLOR_MODES_PER_SIDE},
        "records": records})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
