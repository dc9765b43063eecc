"""The box Valkyrie's robust certified MPC with the state-dependent error bound against the
whole-cell tube, on shares of issue 27's set: over
:mod:`pwaqr_drake.experiments.box_valkyrie.robust_mpc` (``docs/math.md``, "State-dependent error
bounds").

Per horizon and share of the whole set (:func:`~pwaqr_drake.experiments.box_valkyrie.robust_mpc.
scaled` toward the nominal body): whether the whole-cell tube certifies it and its envelope; the
largest split bound that certifies it (:func:`~pwaqr_drake.experiments.box_valkyrie.robust_mpc.
largest_bound`) and its envelope in six directions; the step times of closed loops on the PWA
vertex models (wall and CPU, load); and the runs on the 20-state contact plant
(:func:`~pwaqr_drake.experiments.box_valkyrie.robust_mpc.plant_runs`).

Run ``python3 benchmarks/robust_error_bound.py [--quick]``; writes
``benchmarks/results/robust_error_bound[_quick].json`` (``--out``: a folder or a file). The
full run (N = 2 and 3, shares 0.3 and 0.4, 1080 plant runs each) takes about 10 minutes; quick
(N = 2, share 0.3, the corner bodies from 0.99 of the envelope at 0 degrees, 10 steps) about
20 s.
"""

import argparse
import time
from pathlib import Path

from pwaqr_drake.experiments.box_valkyrie import robust_mpc as rm
from pwaqr_drake.experiments.serialize import write_json
from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS
from pwaqr_drake.systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY, UncertaintyIntervals

RESULTS = Path(__file__).resolve().parent / "results"


def measure(horizon, share, quick):
    """One horizon and share: the whole-cell tube, the largest split bound, its step times and
    plant runs."""
    params = LAYOUTS["slippery"]
    nominal = UncertaintyIntervals((params.foot_friction,) * 2, (params.friction,) * 2,
                                   (params.stiffness,) * 2, (params.mass,) * 2)
    part = rm.scaled(nominal, SLIPPERY_UNCERTAINTY, share)
    angles = (0.0,) if quick else rm.PUSH_ANGLES
    whole = rm.part_row(params, part, horizon, angles)
    whole.pop("mpc", None)
    start, clock = time.perf_counter(), time.process_time()
    bound = rm.largest_bound(params, part, horizon, angles, steps=4 if quick else 6)
    row = {"horizon": horizon, "share": share, "whole_cell": whole, "bound": bound,
           "bisection_s": [time.perf_counter() - start, time.process_time() - clock]}
    if bound["envelope"] is None:
        return row
    split = (bound["horizontal"], bound["vertical"])
    mpc = rm.robust_mpc(params, part, horizon, error_split=split)
    row["closed_loop"] = rm.closed_loop_times(mpc, bound["envelope"], angles,
                                              steps=10 if quick else 30)
    row["plant"] = rm.plant_runs(mpc, params, part, bound["envelope"], angles,
                                 fractions=(0.99,) if quick else (0.99, 0.5),
                                 random_bodies=0 if quick else 2, steps=10 if quick else 30)
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 2, one share, one push")
    parser.add_argument("--out", type=Path, default=RESULTS, help="folder or JSON file")
    args = parser.parse_args(argv)
    cases = [(2, 0.3)] if args.quick else [(n, s) for n in (2, 3) for s in (0.3, 0.4)]
    document = {"quick": args.quick, "rows": [measure(n, s, args.quick) for n, s in cases],
                "load": Path("/proc/loadavg").read_text().split()[:3]
                if Path("/proc/loadavg").exists() else []}
    out = args.out if args.out.suffix == ".json" else args.out / (
        f"robust_error_bound{'_quick' if args.quick else ''}.json")
    write_json(out, document)
    for row in document["rows"]:
        bound = row["bound"]
        print(f"N={row['horizon']} share {row['share']}: whole cell "
              f"{'certified' if row['whole_cell']['certified'] else 'none'}; bound "
              f"{bound['horizontal']:.3f}/{bound['vertical']:.3f} envelope {bound['envelope']}; "
              f"plant {row.get('plant')}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
