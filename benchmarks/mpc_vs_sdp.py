"""Hybrid MPC (MIQP) against the offline SDP controllers: online time and closed-loop cost.

The command line of :mod:`pwaqr_drake.experiments.mpc_vs_sdp` (its docstring lists the
sections). Usage::

    python3 benchmarks/mpc_vs_sdp.py --quick              # ~2 minutes, used by the tests
    python3 benchmarks/mpc_vs_sdp.py                      # the full record
    python3 benchmarks/mpc_vs_sdp.py --executor dask --workers 2 --mpc-solver bnb
    python3 benchmarks/mpc_vs_sdp.py --sections side_by_side backends box_valkyrie

Writes ``mpc_vs_sdp[_quick].json`` and PNG plots to ``--out`` (default benchmarks/results/).
"""

import argparse
from pathlib import Path

from pwaqr_drake.experiments import mpc_vs_sdp
from pwaqr_drake.experiments.contract import Size

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small run (~2 minutes)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--mpc-solver", choices=("bnb", "scip", "gurobi", "mosek"),
                        default=None, help="default: scip if installed (bnb with --quick)")
    parser.add_argument("--executor", choices=("serial", "process", "dask"), default="serial")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sections", nargs="+", choices=mpc_vs_sdp.SECTIONS,
                        default=list(mpc_vs_sdp.SECTIONS))
    args = parser.parse_args(argv)
    result = mpc_vs_sdp.run(args.out, Size.QUICK if args.quick else Size.FULL,
                            solver=args.mpc_solver, executor_name=args.executor,
                            workers=args.workers, sections=tuple(args.sections))
    print("\n".join(mpc_vs_sdp.summary(result.document)))
    print(f"wrote {result.json} and {', '.join(result.document['plots'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
