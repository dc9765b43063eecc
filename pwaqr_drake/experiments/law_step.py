"""The online step of a PWA control law: find the cell of ``x``, then ``u = K_i x + b_i``.

For the box Valkyrie's PWA model (12 states, 4 modes, ``pwaqr_drake.systems.box_valkyrie``)
and the 4-cell system, this times on the same seeded states of the domain

* ``law_step``: one call of :class:`~pwaqr_drake.PiecewiseAffineControlLaw` (the cell lookup
  through :meth:`~pwaqr_drake.PiecewiseAffineSystem.mode_of`, whose cell inequalities are
  stacked once at construction, plus the gain);
* ``mode_of``: the lookup alone;
* ``modes_of_per_state``: the batched lookup of all states at once, per state;
* ``baseline_mode_of``: the former lookup, which read every cell's ``A()``/``b()`` from its
  ``HPolyhedron`` on each call (kept here only as the reference of the ratio).

Each time is the best over many short repeats of a loop over the states, per call: on a
shared machine the best repeat is the one that ran uninterrupted, and the ratio to the
baseline is measured in the same run. The gains are the LQR gain of mode 0 in every mode
(the lookup, not the gain, is what is measured).

:func:`run` writes ``law_step.json`` into its folder; ``benchmarks/law_step.py`` is its
command line (``--quick``: fewer repeats).
"""

import json
import platform
import timeit
from collections.abc import Callable, Mapping, Sequence
from importlib.metadata import version
from pathlib import Path

import numpy as np

from ..analysis.evaluation import initial_states_in_domain
from ..errors import OutsideDomainError
from ..model.control import PiecewiseAffineControlLaw, lqr
from ..model.polyhedra import contains
from ..model.pwa import PiecewiseAffineSystem
from ..systems import four_cell
from ..systems.box_valkyrie import model as box_valkyrie
from .contract import DEFAULT_SIZE, Measurement, Size, experiment_size
from .report import Row

#: (states, repeats) of the two modes.
QUICK = (50, 20)
FULL = (100, 400)
#: The target of issue 12 for one law step on the box Valkyrie, in microseconds.
TARGET_US = 5.0


def baseline_mode_of(pwa: PiecewiseAffineSystem, x: np.ndarray) -> int:
    """The lookup as it was: the domain, then every cell, each ``A()``/``b()`` copied anew.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    x : ndarray
    """
    if not contains(pwa.domain.A(), pwa.domain.b(), x):
        raise OutsideDomainError(f"state {x} lies outside the domain")
    for i, cell in enumerate(pwa.cells):
        if contains(cell.A(), cell.b(), x):
            return i
    raise OutsideDomainError(f"state {x} lies in no cell")


def systems() -> dict[str, tuple[PiecewiseAffineSystem, PiecewiseAffineControlLaw]]:
    """``{name: (pwa, law)}``: the box Valkyrie and the 4-cell system."""
    valkyrie = box_valkyrie.make_system()
    Q, R = box_valkyrie.cost_matrices()
    four = four_cell.make_system()
    found = {}
    for name, pwa, Q, R in (("box_valkyrie", valkyrie, Q, R),
                            ("four_cell", four, four_cell.Q, four_cell.R)):
        K = lqr(pwa.A[0], pwa.B[0], Q, R).K
        found[name] = (pwa, PiecewiseAffineControlLaw(pwa, [K] * pwa.num_modes))
    return found


def sample_states(pwa: PiecewiseAffineSystem, count: int, seed: int = 0) -> np.ndarray:
    """``count`` seeded states inside the domain (the four-cell domain is ``R^2``).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    count : int
    seed : int, default 0
    """
    if pwa.domain.A().shape[0] == 0:
        return np.random.default_rng(seed).uniform(-5.0, 5.0, size=(count, pwa.num_states))
    # About a third of the half-size bounding box of the box Valkyrie's domain is inside it.
    states = initial_states_in_domain(pwa, 0.5, 20 * count, seed)
    inside = states[pwa.modes_of(states) >= 0][:count]
    if len(inside) < count:
        raise RuntimeError(f"only {len(inside)} of {20 * count} samples lie in the domain")
    return inside


def per_call(function: Callable, states: Sequence[np.ndarray], repeats: int) -> float:
    """Best over ``repeats`` of the mean time of ``function(x)`` over ``states``, in us.

    Parameters
    ----------
    function : Callable
    states : Sequence[ndarray]
    repeats : int
    """
    def loop():
        for x in states:
            function(x)
    return min(timeit.repeat(loop, number=1, repeat=repeats)) / len(states) * 1e6


def measure(name: str, pwa: PiecewiseAffineSystem, law: PiecewiseAffineControlLaw, count: int,
            repeats: int) -> dict:
    """The record of one system: the times of the law step and of each lookup (us).

    Parameters
    ----------
    name : str
    pwa : PiecewiseAffineSystem
    law : PiecewiseAffineControlLaw
    count, repeats : int
    """
    states = list(sample_states(pwa, count))
    modes = [pwa.mode_of(x) for x in states]
    # The three lookups timed must agree, or the ratio compares different work.
    if (modes != [baseline_mode_of(pwa, x) for x in states]
            or not np.array_equal(pwa.modes_of(np.array(states)), modes)):
        raise RuntimeError(f"{name}: the lookups disagree on the sampled states")
    batch = np.array(states)
    record = {
        "system": name, "num_states": pwa.num_states, "num_modes": pwa.num_modes,
        "inequalities": [int(cell.A().shape[0]) for cell in pwa.cells],
        "states_timed": len(states), "modes_seen": sorted(set(modes)),
        "law_step_us": per_call(law, states, repeats),
        "mode_of_us": per_call(pwa.mode_of, states, repeats),
        "baseline_mode_of_us": per_call(lambda x: baseline_mode_of(pwa, x), states, repeats),
        "modes_of_per_state_us": min(timeit.repeat(lambda: pwa.modes_of(batch), number=1,
                                                   repeat=repeats)) / len(states) * 1e6,
    }
    record["baseline_over_mode_of"] = record["baseline_mode_of_us"] / record["mode_of_us"]
    return record


def run(out_dir: Path | str, size: Size | str = DEFAULT_SIZE) -> Measurement:
    """Time every system's law step; write ``out_dir/law_step.json``.

    Parameters
    ----------
    out_dir : path-like
    size : Size or str
        :data:`QUICK` or :data:`FULL` states and repeats.
    """
    size = experiment_size(size)
    quick = size is Size.QUICK
    count, repeats = QUICK if quick else FULL
    records = [measure(name, pwa, law, count, repeats)
               for name, (pwa, law) in systems().items()]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    document = {
        "quick": quick, "target_us": TARGET_US,
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "drake": version("drake"), "processor": platform.processor()},
        "records": records,
    }
    path = out / "law_step.json"
    path.write_text(json.dumps(document, indent=2))
    return Measurement.of("law_step", size, document, path)


def rows(result: Measurement) -> list[Row]:
    """Per system, the law's step and the mode lookup against the baseline (microseconds).

    Parameters
    ----------
    result : Measurement
    """
    return [Row("law_step", f"{r['system']}: law step / mode_of / baseline mode_of [us]",
                f"{r['law_step_us']:.2f} / {r['mode_of_us']:.2f} / "
                f"{r['baseline_mode_of_us']:.2f}", None,
                f"{r['states_timed']} states, target {result.document['target_us']} us")
            for r in result.document["records"]]


def summary(document: Mapping) -> str:
    """The records as a Markdown table.

    Parameters
    ----------
    document : mapping
        :attr:`Measurement.document` of :func:`run`.
    """
    lines = ["| system | law step (us) | mode_of (us) | baseline mode_of (us) | ratio | "
             "batched per state (us) |", "|---|---|---|---|---|---|"]
    for r in document["records"]:
        lines.append(f"| {r['system']} | {r['law_step_us']:.2f} | {r['mode_of_us']:.2f} | "
                     f"{r['baseline_mode_of_us']:.2f} | {r['baseline_over_mode_of']:.1f} | "
                     f"{r['modes_of_per_state_us']:.3f} |")
    return "\n".join(lines)
