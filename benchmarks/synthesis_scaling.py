"""Offline SDP2 synthesis time against modes, states and inputs, per solver back end.

A thin script over :mod:`pwaqr_drake.experiments.synthesis_scaling` (the family, the cases
and what is timed are described there)::

    python3 benchmarks/synthesis_scaling.py --quick      # 3 small cases (seconds)
    python3 benchmarks/synthesis_scaling.py              # the cases of issue 11 (tens of minutes)
    python3 benchmarks/synthesis_scaling.py --solvers clarabel --max-seconds 600

Writes ``synthesis_scaling[_quick].json`` and a PNG to ``--out``.
"""

import argparse
from pathlib import Path

from pwaqr_drake.experiments import synthesis_scaling
from pwaqr_drake.experiments.contract import Size

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--solvers", nargs="+", default=["clarabel", "drake-clarabel"])
    parser.add_argument("--max-seconds", type=float, default=300.0,
                        help="a series skips its remaining cases after one this slow")
    args = parser.parse_args(argv)
    result = synthesis_scaling.run(args.out, Size.QUICK if args.quick else Size.FULL,
                                   solvers=args.solvers, max_seconds=args.max_seconds)
    print(f"wrote {result.json} and {result.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
