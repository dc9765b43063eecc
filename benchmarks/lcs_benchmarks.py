"""The cdesign complementarity benchmarks side by side, the 576-mode example included.

A thin script over :mod:`pwaqr_drake.experiments.lcs_benchmarks` (see its docstring for what
is measured): the PWA model of each LCS, our SDP2/SDP2* or cone law (the cone alternation
from our seed; the seed alone with one common V above 64 modes), the published contact-aware
law certified with the cone S-procedure (one common V above 64 modes), certified MPC with our
terminal, with the load average.

Usage::

    python3 benchmarks/lcs_benchmarks.py --quick    # the cart-pole and partial feedback
    python3 benchmarks/lcs_benchmarks.py            # and the high-dimensional example

Writes ``benchmarks/results/lcs_benchmarks[_quick].json`` (``--out``) and prints the rows.
"""

import argparse
import platform
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from pwaqr_drake.experiments import lcs_benchmarks as experiment
from pwaqr_drake.experiments import write_json
from pwaqr_drake.experiments.contract import Size

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="the two 2-contact benchmarks only")
    parser.add_argument("--out", type=Path, default=None, help="JSON file to write")
    args = parser.parse_args(argv)
    out = args.out or RESULTS / ("lcs_benchmarks_quick.json" if args.quick
                                 else "lcs_benchmarks.json")
    start = time.perf_counter()
    results = experiment.run(out.parent, Size.QUICK if args.quick else Size.FULL)
    wall_time = time.perf_counter() - start
    environment = {"python": platform.python_version(), "platform": platform.platform(),
                   "drake": version("drake"), "numpy": np.__version__}
    write_json(out, {"config": {"quick": args.quick, "wall_time": wall_time},
                     "environment": environment, "systems": results.benchmarks,
                     "judge": results.judge})
    for row in experiment.rows(results):
        print(f"| {row.quantity} | {row.ours} | {row.note} |")
    print(f"\n{wall_time:.1f} s; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
