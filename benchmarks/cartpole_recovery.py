"""Recovery regions of the cart-pole controllers on Drake's nonlinear MultibodyPlant.

For each controller, simulate the continuous cart-pole (zero-order hold at dt = 0.05) from
rest at every initial pole angle and cart offset of a grid, and record which runs end within
``RECOVERY_TOLERANCE`` of the upright after ``RECOVERY_DURATION`` seconds without the pole
falling (``pwaqr_drake.systems.cartpole.recovery_region``). Controllers:

* ``lqr``: SDP2 (23) on the upright linearization (= LQR, Conjecture 1);
* ``lqr_saturated_<F>``: the same with the force clipped to ``|u| <= F`` (``--limits``);
* ``multimode_SDP2*``: the cell-bounded SDP2* on the multi-mode Taylor PWA
  (``make_taylor_system``), when ``synthesize_pl`` offers it.

Usage::

    python3 benchmarks/cartpole_recovery.py --quick     # 0.1 rad x 1 m grid
    python3 benchmarks/cartpole_recovery.py             # 0.02 rad x 0.5 m grid

Writes ``benchmarks/results/cartpole_recovery[_quick].json`` (``--out``) and prints the
recovered angle interval per cart offset.
"""

import argparse
import json
import time
from pathlib import Path

from pwaqr_drake import MethodError
from pwaqr_drake.systems import cartpole


def measure(name, controller, angles, offsets, input_limits=None):
    """The recovery region of one controller as a JSON-ready dict, with its wall time."""
    start = time.perf_counter()
    closed_loop = cartpole.build_nonlinear_closed_loop(controller, input_limits=input_limits)
    region = cartpole.recovery_region(closed_loop, angles, offsets)
    record = {"controller": name, "input_limits": input_limits, **region.summary(),
              "recovered": region.recovered.astype(int).tolist(),
              "seconds": time.perf_counter() - start}
    print(f"{name}: {record['seconds']:.1f} s, {100 * record['fraction_recovered']:.1f}% of grid")
    for row in record["intervals"]:
        print(f"  cart offset {row['cart_offset']:+.1f} m: angles {row['angle_interval']} rad")
    return record


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="coarse grid")
    parser.add_argument("--limits", type=float, nargs="*", default=[100.0],
                        help="force limits (N) of the saturated LQR runs")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    angles, offsets = cartpole.recovery_grid(args.quick)
    lqr = cartpole.synthesize_lqr()
    records = [measure("lqr", lqr.controller, angles, offsets)]
    for limit in args.limits:
        records.append(measure(f"lqr_saturated_{limit:g}", lqr.controller, angles, offsets,
                               input_limits=(-limit, limit)))
    try:
        multi = cartpole.synthesize_taylor(method="SDP2*")
    except MethodError as error:
        records.append({"controller": "multimode_SDP2*", "unavailable": str(error)})
        print(f"multimode_SDP2*: unavailable ({error})")
    else:
        records.append(measure("multimode_SDP2*", multi.controller, angles, offsets)
                       if multi.success else
                       {"controller": "multimode_SDP2*", "unavailable": multi.message})
    out = args.out or Path(__file__).parent / "results" / (
        "cartpole_recovery_quick.json" if args.quick else "cartpole_recovery.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "grid": {"angles": angles.tolist(), "offsets": offsets.tolist()},
        "criterion": {"duration": cartpole.RECOVERY_DURATION,
                      "tolerance": cartpole.RECOVERY_TOLERANCE,
                      "fallen_angle": cartpole.FALLEN_ANGLE},
        "taylor_modes": {"spacing": cartpole.TAYLOR_SPACING,
                         "modes_per_side": cartpole.TAYLOR_MODES_PER_SIDE},
        "records": records}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
