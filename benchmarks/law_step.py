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

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer states and repeats")
    parser.add_argument("--out", type=Path, default=RESULTS, help="output folder")
    args = parser.parse_args(argv)
    document = law_step.run(args.out, quick=args.quick)
    print(law_step.summary(document))
    print(f"wrote {document['json']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
