"""The ``pwaqr-drake`` command line."""

import argparse
import sys


def _reproduce(args):
    from .reproduce import markdown_table, reproduce

    rows = reproduce(args.out, quick=args.quick, experiments=args.only)
    print(markdown_table(rows))
    print(f"\nwrote {args.out}/report.md, {args.out}/results.json and the figures")
    return 0


def build_parser():
    """The argument parser (exposed for the documentation and the tests)."""
    parser = argparse.ArgumentParser(
        prog="pwaqr-drake",
        description="Certified piecewise-linear controllers for piecewise-affine systems "
                    "(Han & Tedrake, Humanoids 2017), on Drake.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    reproduce = commands.add_parser(
        "reproduce", help="run every experiment of the paper and print our numbers beside its",
        description="Run every experiment the package has; write report.md, results.json, "
                    "figures and Meshcat recordings to --out; print the table.")
    reproduce.add_argument("--out", default="results", help="output folder (default: results)")
    reproduce.add_argument("--quick", action="store_true",
                           help="shorter sweeps (minutes instead of tens of minutes)")
    reproduce.add_argument("--only", nargs="+", metavar="NAME",
                           help="run only these experiments")
    reproduce.set_defaults(run=_reproduce)
    return parser


def main(argv=None):
    """Entry point of the console script."""
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
