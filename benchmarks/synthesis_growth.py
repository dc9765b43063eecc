"""SDP2 synthesis time and peak memory against modes and states, in the pair, shared and hub forms.

A thin script over :mod:`pwaqr_drake.experiments.synthesis_growth` (the family, the cases, what
is measured and the ratios are described there)::

    python3 benchmarks/synthesis_growth.py --quick                 # 4 small cases (a minute)
    python3 benchmarks/synthesis_growth.py                         # the growth and issue 28
    python3 benchmarks/synthesis_growth.py --cases 4,20,8 16,20,8 64,12,4 --forms shared hub

Writes ``synthesis_growth[_quick].json`` to ``--out``.
"""

import argparse
from pathlib import Path

from pwaqr_drake.experiments import synthesis_growth
from pwaqr_drake.experiments.contract import Size

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--cases", nargs="+", default=None, metavar="S,N,M",
                        help="(modes, states, inputs) cases instead of the default ones")
    parser.add_argument("--forms", nargs="+", default=list(synthesis_growth.FORMS),
                        choices=synthesis_growth.FORMS)
    parser.add_argument("--memory-limit", type=float, default=None,
                        help="GB above which a case is refused (default: 75%% of the memory)")
    args = parser.parse_args(argv)
    cases = (None if args.cases is None
             else [tuple(int(v) for v in case.split(",")) for case in args.cases])
    result = synthesis_growth.run(args.out, Size.QUICK if args.quick else Size.FULL,
                                  cases=cases, forms=args.forms,
                                  memory_limit=args.memory_limit)
    print(f"wrote {result.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
