"""Certified regions under input limits: the command line of
:mod:`pwaqr_drake.experiments.certified_regions` (its docstring lists the records).

Usage::

    python3 benchmarks/certified_regions.py --quick
    python3 benchmarks/certified_regions.py

Writes ``benchmarks/results/certified_regions[_quick].json`` (``--out``: a folder or a file).
"""

import argparse
import json
from pathlib import Path

from pwaqr_drake.experiments import certified_regions
from pwaqr_drake.experiments.contract import Size
from pwaqr_drake.experiments.serialize import to_json

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="coarse grids, short bisections")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    result = certified_regions.run(args.out, Size.QUICK if args.quick else Size.FULL)
    for record in result.document["records"]:
        print(json.dumps(to_json(record), default=float))
    print(f"wrote {result.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
