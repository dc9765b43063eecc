"""Box Valkyrie: certified vs measured push envelopes, PL controllers and certified MPC.

Run ``python3 benchmarks/push_envelope.py [--quick] [--out DIR] [--layouts ...]``:
``pwaqr_drake.experiments.box_valkyrie.push_envelope.run`` per layout of
``pwaqr_drake.systems.box_valkyrie.LAYOUTS`` (full size: ``slippery``, ``braced``,
``slippery_fast``, ``slippery_limbs``; ``--quick``: ``slippery``): the feet-only bound and
the model limit per push direction, the certified and measured envelopes of the PL
controllers (best no-contact SDP4, contact SDP4* (full only), SDP2*) and of the contact-aware
certified MPC, its time per step, the margin regression and (full) the MIQP baseline.
Writes ``DIR/push_envelope.json`` and ``DIR/push_envelope.png`` (``DIR`` =
``benchmarks/results/push_envelope[_quick]``), and prints the summary.
"""

import argparse
import time
from pathlib import Path

from pwaqr_drake.experiments.box_valkyrie import push_envelope
from pwaqr_drake.experiments.contract import Size


def summary(result) -> list[str]:
    """One line per layout and controller: certified/measured envelope per direction."""
    lines = []
    for layout in result.layouts:
        lines.append(f"{layout.layout} ({layout.size}, {layout.seconds:.0f} s): feet-only bound "
                     + ", ".join(f"{b:.3f}" for b in layout.feet_only_bound) + " m/s")
        for name, c in layout.controllers.items():
            per = ", ".join(f"{d.angle:g}: {d.certified:.4f}/{d.measured:.2f}"
                            for d in c.directions)
            lines.append(f"  {name}: certified/measured [m/s] {per}; every certified push "
                         f"recovered: {c.all_certified_recovered}")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="the slippery floor, one cost, no contact SDP4*, MPC N = 3")
    parser.add_argument("--out", type=Path, default=None, help="output directory")
    parser.add_argument("--layouts", nargs="+", default=None,
                        help="keys of LAYOUTS (default: those of the size)")
    args = parser.parse_args(argv)
    out = args.out or (Path(__file__).parent / "results"
                       / ("push_envelope_quick" if args.quick else "push_envelope"))
    start = time.perf_counter()
    result = push_envelope.run(out, Size.QUICK if args.quick else Size.FULL,
                               layouts=args.layouts)
    print("\n".join(summary(result)))
    print(f"{time.perf_counter() - start:.0f} s; wrote {result.json} and {result.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
