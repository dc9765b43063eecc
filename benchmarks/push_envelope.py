"""Box Valkyrie: certified vs measured push envelopes, best no-contact vs contact controller.

Run ``python3 benchmarks/push_envelope.py [--quick] [--out DIR]``. For each layout of
``pwaqr_drake.systems.box_valkyrie.LAYOUTS`` (``slippery`` first, then today's ``braced``),
``pwaqr_drake.experiments.push_envelope.run``: the feet-only bound per push direction, the
push-maximizing constrained SDP4 on the no-contact cell (each cost; the best kept) and SDP4*
on the 4-mode model, today's SDP2*, their certified envelopes, every certified push and
a grid of pushes on the contact plant. ``--quick``: horizontal pushes, one cost, a coarse grid.
Writes ``DIR/push_envelope.json`` and ``DIR/push_envelope.png`` (``DIR`` =
``benchmarks/results/push_envelope[_quick]``), and prints the summary.
"""

import argparse
import time
from pathlib import Path

from pwaqr_drake.experiments import push_envelope


def summary(result) -> list[str]:
    """One line per layout and controller: least certified and measured envelopes."""
    lines = []
    for layout in result.layouts:
        lines.append(f"{layout.layout}: feet-only bound "
                     + ", ".join(f"{b:.3f}" for b in layout.feet_only_bound) + " m/s")
        for name, c in layout.controllers.items():
            per = ", ".join(f"{d.angle:g}: {d.certified:.3f}/{d.measured:.2f}"
                            for d in c.directions)
            lines.append(f"  {name} ({c.synthesis.cost}): certified/measured [m/s] {per}; "
                         f"every certified push recovered: {c.all_certified_recovered}")
        lines.append(f"  ratios contact/no contact: certified {layout.certified_ratio:.2f}, "
                     f"measured {layout.measured_ratio:.2f}")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="horizontal pushes, one cost")
    parser.add_argument("--out", type=Path, default=None, help="output directory")
    parser.add_argument("--layouts", nargs="+", default=["slippery", "braced"],
                        help="keys of LAYOUTS (default: slippery braced)")
    args = parser.parse_args(argv)
    out = args.out or (Path(__file__).parent / "results"
                       / ("push_envelope_quick" if args.quick else "push_envelope"))
    start = time.perf_counter()
    result = push_envelope.run(out, quick=args.quick, layouts=tuple(args.layouts))
    print("\n".join(summary(result)))
    print(f"{time.perf_counter() - start:.0f} s; wrote {result.json} and {result.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
