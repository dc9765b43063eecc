"""SDP2* synthesis time of the box Valkyrie (12 states, 8 inputs, 16 pairs) per solver.

SDP2* on (19)/(20) with the penetration slabs, three ways:

* ``decoupled``: as :func:`~.recovery.synthesize` does it, with the
  exact split into an x and a z problem (:func:`~pwaqr_drake.synthesis.pl.decoupled_groups`);
* ``whole``: the same SDP with one block per pair over all states (``decouple=False``);
* ``hidden``: the model in dense random coordinates ``x = S z``
  (:func:`pwaqr_drake.testing.change_coordinates`), where no structure is visible, as a
  user's model of a robot would be.

Each is run as ``synthesize_pl`` as a user calls it, per solver (``solvers``: Clarabel's PyPI
build; Drake's bundled Clarabel takes minutes), and ``decoupled`` also as one pass
(``refine=False``); the quick size runs the two decoupled cases only.
``benchmarks/box_valkyrie_sdp.py`` is the command line.
"""

import time
from collections.abc import Sequence
from pathlib import Path

from ...synthesis.coordinates import decoupled_groups
from ...synthesis.pl import synthesize_pl
from ...systems.box_valkyrie.layout import BoxValkyrieParameters, state_names
from ...systems.box_valkyrie.model import cost_matrices, make_system, penetration_slabs
from ...testing import change_coordinates, hiding_transform
from ..contract import DEFAULT_SIZE, Measurement, Size, experiment_size
from ..report import Row
from ..serialize import write_json


def case(label: str, problem: tuple, solver: str, refine: bool = True, decouple: bool = True
         ) -> dict:
    """One ``synthesize_pl`` call: its times, passes, status and total wall time.

    Parameters
    ----------
    label : str
        The case's name in the document.
    problem : tuple
        ``(pwa, Q, R, slabs)``.
    solver : str
    refine, decouple : bool
        As for :func:`~pwaqr_drake.synthesis.pl.synthesize_pl`.
    """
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


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE,
        solvers: Sequence[str] = ("clarabel",), progress: bool = True) -> Measurement:
    """Every case per solver; writes ``out_dir/box_valkyrie_sdp[_quick].json`` (or the file
    ``out_dir`` if it ends in ``.json``).

    Parameters
    ----------
    out_dir : path-like
    size : Size or str
        Quick: the two decoupled cases; full: also ``whole`` and ``hidden``.
    solvers : sequence of str
        The back ends (``"drake-clarabel"`` takes minutes).
    progress : bool
        Print one line per case.
    """
    size = experiment_size(size)
    quick = size is Size.QUICK
    params = BoxValkyrieParameters()
    pwa = make_system(params)
    Q, R = pwa.per_mode_costs(*cost_matrices(params))
    slabs = penetration_slabs(pwa)
    names = state_names()
    groups = [[names[i] for i in states] for states, _ in decoupled_groups(pwa, Q, R, None, slabs)]
    original = (pwa, Q, R, slabs)
    rows = []
    for solver in solvers:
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
    return Measurement.of("box_valkyrie.synthesis_time", size, document, path)


def rows(result: Measurement) -> list[Row]:
    """Per case and solver, the wall time of ``synthesize_pl`` and whether it certified.

    Parameters
    ----------
    result : Measurement
    """
    return [Row("box_valkyrie.synthesis_time", f"SDP2* {c['case']} ({c['solver']})",
                f"{c['total_time']:.2f} s", None, "certified" if c["success"] else c["message"])
            for c in result.document["cases"]]
