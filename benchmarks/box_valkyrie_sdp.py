"""SDP2* synthesis time of the box Valkyrie per solver: the command line of
:mod:`pwaqr_drake.experiments.box_valkyrie.synthesis_time` (its docstring lists the cases).

Run ``python3 benchmarks/box_valkyrie_sdp.py [--quick | --full]``; writes
``benchmarks/results/box_valkyrie_sdp[_quick].json`` (``--out``: a folder or a file).
"""

import argparse
from pathlib import Path

from pwaqr_drake.experiments.box_valkyrie import synthesis_time

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the decoupled cases only")
    parser.add_argument("--full", action="store_true", help="also Drake's Clarabel (minutes)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="folder or JSON file")
    args = parser.parse_args(argv)
    document = synthesis_time.run(args.out, quick=args.quick, full=args.full)
    print("state groups:", document["groups"])
    print(f"wrote {document['json']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
