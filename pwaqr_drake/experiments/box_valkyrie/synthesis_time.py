"""SDP2* synthesis time of the box Valkyrie (12 states, 8 inputs, 16 pairs) per solver.

SDP2* on (19)/(20) with the penetration slabs, three ways:

* ``decoupled``: as :func:`~.recovery.synthesize` does it, with the
  exact split into an x and a z problem (:func:`~pwaqr_drake.synthesis.pl.decoupled_groups`);
* ``whole``: the same SDP with one block per pair over all states (``decouple=False``);
* ``hidden``: the model in dense random coordinates ``x = S z``
  (:func:`pwaqr_drake.testing.change_coordinates`), where no structure is visible, as a
  user's model of a robot would be.

Each is run as ``synthesize_pl`` as a user calls it, per solver (Clarabel's PyPI build;
``full`` adds Drake's bundled Clarabel, minutes), and ``decoupled`` also as one pass
(``refine=False``); ``quick`` runs the two decoupled cases only. ``benchmarks/box_valkyrie_sdp.py``
is the command line.
"""

import time
from pathlib import Path

from ...synthesis.coordinates import decoupled_groups
from ...synthesis.pl import synthesize_pl
from ...systems import box_valkyrie as bv
from ...testing import change_coordinates, hiding_transform
from ..serialize import write_json


def case(label: str, problem: tuple, solver: str, refine: bool = True, decouple: bool = True
         ) -> dict:
    """One ``synthesize_pl`` call: its times, passes, status and total wall time."""
    pwa, Q, R, slabs = problem
    start = time.perf_counter()
    result = synthesize_pl(pwa, Q, R, method="SDP2*", slabs=slabs, solver=solver,
                           refine=refine, decouple=decouple)
    return {"case": label, "solver": solver, "refine": refine, "success": result.success,
            "total_time": time.perf_counter() - start,
            "build_time": result.report.build_time, "solve_time": result.report.solve_time,
            "passes": [{"kind": p.kind, "status": p.status, "iterations": p.iterations,
                        "solve_time": p.solve_time} for p in result.report.passes],
            "message": result.message}


def run(out_dir: Path | str, quick: bool = False, full: bool = False, progress: bool = True
        ) -> dict:
    """Every case per solver; writes ``out_dir/box_valkyrie_sdp[_quick].json`` (or the file
    ``out_dir`` if it ends in ``.json``) and returns the document with ``"json"``."""
    params = bv.BoxValkyrieParameters()
    pwa = bv.make_system(params)
    Q, R = pwa.per_mode_costs(*bv.cost_matrices(params))
    slabs = bv.penetration_slabs(pwa)
    names = bv.state_names()
    groups = [[names[i] for i in states] for states, _ in decoupled_groups(pwa, Q, R, None, slabs)]
    original = (pwa, Q, R, slabs)
    rows = []
    for solver in (["clarabel", "drake-clarabel"] if full else ["clarabel"]):
        cases = [case("decoupled", original, solver),
                 case("decoupled, one pass", original, solver, refine=False)]
        if not quick:
            hidden = change_coordinates(pwa, hiding_transform(pwa.num_states), Q, R, slabs)
            cases += [case("whole", original, solver, decouple=False),
                      case("hidden", hidden, solver)]
        rows += cases
        for row in cases if progress else ():
            print(f"{row['solver']:14s} {row['case']:20s} {row['total_time']:7.2f} s "
                  f"passes {[(p['kind'], p['iterations']) for p in row['passes']]} "
                  f"certified={row['success']}", flush=True)
    out = Path(out_dir)
    path = out if out.suffix == ".json" else out / (
        f"box_valkyrie_sdp{'_quick' if quick else ''}.json")
    document = {"quick": quick, "groups": groups, "cases": rows}
    write_json(path, document)
    return {**document, "json": str(path)}
