"""The robust no-contact certified envelope of the box Valkyrie on the slippery floor, measured.

For the uncertainty set of issue 27 (foot friction 0.18-0.20, hand friction 0.63-0.70,
contact stiffness +-10 %, body mass +-5 %, up to 0.01 m/s per step on each CoM velocity
component; :data:`~pwaqr_drake.systems.box_valkyrie.uncertainty.SLIPPERY_UNCERTAINTY`), and for
each part of it alone (:func:`~pwaqr_drake.experiments.box_valkyrie.robust_baseline.parts`):

* ``envelopes``: the robust no-contact envelope per push direction
  (:func:`~pwaqr_drake.experiments.box_valkyrie.robust_baseline.robust_envelope`), its region's level,
  least invariant level, contraction, binding row and the size of the set it converges to,
  with the time;
* ``runs``: the certified law of the whole set on perturbed 20-state plants (16 corner bodies
  and random ones, a random and each constant vertex disturbance) from pushes at fractions
  of its envelope (:func:`~pwaqr_drake.experiments.box_valkyrie.robust_baseline.measure`): runs, failures,
  events, the largest ``V / rho`` and the settled ``V / rho_min``;
* ``nominal``: today's nominal no-contact envelope
  (:func:`~pwaqr_drake.experiments.box_valkyrie.push_search.certified_envelope`) and its law run on the
  same perturbed plants at its own envelope.

Usage::

    python3 benchmarks/robust_baseline.py --quick   # the whole set only, coarse search (~2 min)
    python3 benchmarks/robust_baseline.py           # every part, finer search (~15 min)
    python3 benchmarks/robust_baseline.py --quick --angles 0 --steps 3   # a smaller problem (~25 s)

``--angles`` replaces the push directions (degrees; default
:data:`~pwaqr_drake.experiments.box_valkyrie.push_search.PUSH_ANGLES`) of every envelope and
run, ``--steps`` the bisection steps of the size (the test of the script runs one direction
and three steps: two try only 1.0 and 0.5 m/s, where the whole set certifies no push).
"""

import argparse
import json
import platform
import time
from pathlib import Path

from pwaqr_drake.experiments.box_valkyrie import robust_baseline as rb
from pwaqr_drake.experiments.box_valkyrie.push_search import PUSH_ANGLES, certified_envelope
from pwaqr_drake.experiments.serialize import to_json
from pwaqr_drake.systems.box_valkyrie.layout import LAYOUTS
from pwaqr_drake.systems.box_valkyrie.model import push_costs
from pwaqr_drake.systems.box_valkyrie.uncertainty import SLIPPERY_UNCERTAINTY

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
#: Per size: the invariance rates, the bisection steps, the parts, the push fractions and
#: the random bodies of the runs.
SIZES = {True: dict(rates=(0.9,), steps=4, parts=("all",), fractions=(1.0,), bodies=2),
         False: dict(rates=rb.RATES, steps=rb.SPEED_STEPS,
                     parts=("friction", "stiffness", "mass", "disturbance", "all"),
                     fractions=(1.0, 0.5), bodies=8)}


def run(quick=False, out=RESULTS, angles=PUSH_ANGLES, steps=None):
    """Compute every section over the pushes of ``angles`` (degrees), with ``steps``
    bisection steps (None: the size's), write the JSON and return it as a dict."""
    size = SIZES[quick] | ({} if steps is None else {"steps": steps})
    params = LAYOUTS["slippery"]
    split = rb.parts(params, SLIPPERY_UNCERTAINTY)
    document = {"quick": quick, "machine": platform.platform(), "layout": "slippery",
                "uncertainty": to_json(SLIPPERY_UNCERTAINTY), "envelopes": {}}
    for name in size["parts"]:
        start = time.process_time()
        envelope = rb.robust_envelope(params, split[name], angles, rates=size["rates"],
                                      steps=size["steps"])
        document["envelopes"][name] = to_json(envelope) | {
            "cpu_seconds": time.process_time() - start}
        print(f"{name}: robust envelope {envelope.speed:.3f} m/s ({envelope.solves} solves)")
        if name == "all" and envelope.result is not None:
            start = time.process_time()
            runs = rb.measure(params, SLIPPERY_UNCERTAINTY, envelope.result,
                              envelope.result.region, envelope.envelope, angles,
                              fractions=size["fractions"], random_bodies=size["bodies"])
            document["runs"] = to_json(runs) | {"cpu_seconds": time.process_time() - start}
            print(f"  runs: {runs.runs}, failures {runs.failures}")
    start = time.process_time()
    nominal = certified_envelope(params, "no contact", next(iter(push_costs(params))),
                                 angles, steps=size["steps"])
    runs = rb.measure(params, SLIPPERY_UNCERTAINTY, nominal.result, nominal.result.region,
                      nominal.envelope, angles, fractions=size["fractions"],
                      random_bodies=size["bodies"])
    document["nominal"] = {"envelope": to_json(nominal), "runs": to_json(runs),
                           "cpu_seconds": time.process_time() - start}
    print(f"nominal: envelope {nominal.speed:.3f} m/s, runs {runs.runs}, failures "
          f"{runs.failures}")
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"robust_baseline{'_quick' if quick else ''}.json"
    path.write_text(json.dumps(document, indent=1))
    document["json"] = str(path)
    return document


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the whole set only, coarse")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--angles", nargs="+", type=float, default=list(PUSH_ANGLES),
                        help="push directions in degrees (default push_search.PUSH_ANGLES)")
    parser.add_argument("--steps", type=int, default=None,
                        help="bisection steps of the envelopes (default: the size's)")
    args = parser.parse_args(argv)
    document = run(quick=args.quick, out=args.out, angles=tuple(args.angles), steps=args.steps)
    print(f"wrote {document['json']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
