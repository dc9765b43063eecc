"""The online step of a PWA control law: the command line of
:mod:`pwaqr_drake.experiments.law_step` (its docstring says what is timed and how).

Usage::

    python3 benchmarks/law_step.py --quick      # CI form: fewer repeats
    python3 benchmarks/law_step.py              # the record

Writes ``benchmarks/results/law_step.json`` (``--out`` for another folder) and prints a table.
"""

import argparse
from pathlib import Path

from pwaqr_drake.experiments import law_step
from pwaqr_drake.experiments.contract import Size

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer states and repeats")
    parser.add_argument("--out", type=Path, default=RESULTS, help="output folder")
    args = parser.parse_args(argv)
    result = law_step.run(args.out, Size.QUICK if args.quick else Size.FULL)
    print(law_step.summary(result.document))
    print(f"wrote {result.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
