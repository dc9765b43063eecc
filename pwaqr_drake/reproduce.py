"""Reproduce the paper's experiments: our numbers beside the paper's, figures and JSON.

The experiments live in :mod:`pwaqr_drake.experiments`, one module each with
``run(out_dir, quick)`` returning a frozen result and ``rows(result)`` putting its numbers
beside the paper's (:class:`~pwaqr_drake.experiments.report.Row`); :data:`EXPERIMENTS` lists
them.
:func:`reproduce` runs them all, writes ``report.md`` and ``results.json`` into the output
folder, and returns the rows. The command line's ``pwaqr-drake reproduce`` calls it.
"""

import difflib
import importlib
import json
import time
from dataclasses import asdict
from pathlib import Path

from tqdm.auto import tqdm

from . import __version__
from .errors import OptionError
from .experiments.report import Row


class Experiment:
    """One experiment of :func:`reproduce`: ``experiment(out_dir, quick)`` imports
    ``pwaqr_drake.experiments.<module>`` (only when run: the modules load Drake) and returns
    ``module.rows(module.run(out_dir, quick))``.

    Parameters
    ----------
    module : str
        The module's name in :mod:`pwaqr_drake.experiments`.
    """

    def __init__(self, module: str):
        self.module = module

    def __call__(self, out_dir, quick: bool) -> list[Row]:
        experiment = importlib.import_module(f"pwaqr_drake.experiments.{self.module}")
        return experiment.rows(experiment.run(out_dir, quick))


#: The experiments run by :func:`reproduce`, in order: name -> ``(out_dir, quick) -> rows``.
EXPERIMENTS = {
    "cartpole": Experiment("cartpole"),
    "four_cell": Experiment("four_cell"),
    "contact_walls": Experiment("contact_walls"),
    "box_valkyrie": Experiment("box_valkyrie"),
    "push_envelope": Experiment("push_envelope"),
    "pwa_controller": Experiment("pwa_controller"),
    "mpc_baseline": Experiment("mpc_baseline"),
}


def _format(value):
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e-3 or abs(value) >= 1e4 else f"{value:.4f}"
    return str(value)


def markdown_table(rows):
    """The rows as a Markdown table."""
    lines = ["| experiment | quantity | ours | paper | note |", "|---|---|---|---|---|"]
    lines += [f"| {r.experiment} | {r.quantity} | {_format(r.ours)} | {_format(r.paper)} | "
              f"{r.note} |" for r in rows]
    return "\n".join(lines)


def experiment_name(name) -> str:
    """``name`` once it is a key of :data:`EXPERIMENTS`.

    Raises
    ------
    OptionError
        Unknown name; the message suggests the closest one and lists them all.
    """
    if name in EXPERIMENTS:
        return name
    guess = difflib.get_close_matches(str(name), EXPERIMENTS, n=1)
    hint = f"did you mean {guess[0]}? " if guess else ""
    raise OptionError(f"unknown experiment {name!r}; {hint}choose from {', '.join(EXPERIMENTS)}")


class ReproductionInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`reproduce`, after the report of the finished experiments was
    written (a :class:`KeyboardInterrupt`, so that it still stops a script).

    Attributes
    ----------
    experiment : str
        The experiment that was running.
    finished : tuple of str
        The experiments in the partial report.
    out_dir : Path
    """

    def __init__(self, experiment, finished, out_dir):
        super().__init__(experiment)
        self.experiment, self.finished, self.out_dir = experiment, tuple(finished), out_dir


def reproduce(out_dir, quick=False, experiments=None):
    """Run the experiments, write ``report.md`` and ``results.json``, return the rows.

    Parameters
    ----------
    out_dir : path-like
        Created if missing; figures and recordings go there too.
    quick : bool
        Shorter sweeps (for tests and CI).
    experiments : sequence of str, optional
        Names from :data:`EXPERIMENTS`; all when omitted.

    Raises
    ------
    OptionError
        An unknown experiment name.
    ReproductionInterrupted
        On Ctrl-C, once the report of the experiments that finished is written; it says
        that it is partial and which experiment was interrupted.
    """
    names = list(EXPERIMENTS) if experiments is None else [experiment_name(name)
                                                            for name in experiments]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, timings = [], {}
    # The bar is closed before an interruption leaves, so that nothing prints after it.
    with tqdm(names, desc="experiments", unit="exp") as bar:
        for name in bar:
            start = time.perf_counter()
            try:
                rows += EXPERIMENTS[name](out_dir, quick)
            except KeyboardInterrupt:
                _write_report(out_dir, quick, rows, timings, interrupted=name)
                raise ReproductionInterrupted(name, timings, out_dir) from None
            timings[name] = time.perf_counter() - start
    _write_report(out_dir, quick, rows, timings)
    return rows


def _write_report(out_dir, quick, rows, timings, interrupted=None):
    """``report.md`` and ``results.json``; with ``interrupted`` (the experiment stopped by
    Ctrl-C) both say that they hold only the experiments in ``timings``."""
    partial = (None if interrupted is None else
               f"Partial report: interrupted during {interrupted}; finished: "
               f"{', '.join(timings) or 'none'}.")
    table = markdown_table(rows)
    (out_dir / "report.md").write_text(
        f"# pwaqr-drake {__version__}: reproduction report\n\n"
        + ("" if partial is None else f"**{partial}**\n\n")
        + f"Mode: {'quick' if quick else 'full'}. Seconds per experiment: "
        + ", ".join(f"{k} {v:.1f}" for k, v in timings.items()) + "\n\n" + table + "\n")
    (out_dir / "results.json").write_text(json.dumps(
        {"version": __version__, "quick": quick, "partial": interrupted is not None,
         "interrupted": interrupted, "note": partial, "seconds": timings,
         "rows": [{k: (v if isinstance(v, (int, float, str)) or v is None else str(v))
                   for k, v in asdict(row).items()} for row in rows]}, indent=2))
