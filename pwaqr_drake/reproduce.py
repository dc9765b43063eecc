"""Reproduce the paper's experiments: our numbers beside the paper's, figures and JSON.

The experiments live in :mod:`pwaqr_drake.experiments`, one module each with
``run(out_dir, size)`` returning a frozen result and ``rows(result)`` putting its numbers
beside the paper's (:mod:`pwaqr_drake.experiments.contract`); :data:`EXPERIMENTS` lists
them with what each runs at its two sizes (:class:`~pwaqr_drake.experiments.contract.Size`):
``quick``, the default (the whole job in minutes, large enough to show the paper's point),
and ``full`` (the long sweeps).
:func:`reproduce` runs them, each inside a progress heartbeat
(:mod:`pwaqr_drake.experiments.progress`), writes ``report.md`` and ``results.json`` into
the output folder, and returns the rows. The command line's ``pwaqr-drake reproduce`` calls
it.
"""

import difflib
import importlib
import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from .errors import OptionError
from .experiments.contract import Size
from .experiments.progress import Heartbeat, SolverNotes, progress_bar
from .experiments.report import Row
from .report_summary import figures, summary
from .version import __version__


def size_of(full: bool) -> Size:
    """:attr:`Size.FULL` when ``full``, else the default :attr:`Size.QUICK`.

    Parameters
    ----------
    full : bool
    """
    return Size.FULL if full else Size.QUICK


@dataclass(frozen=True)
class Experiment:
    """One experiment of :func:`reproduce`.

    ``experiment(out_dir, full, executor)`` imports ``pwaqr_drake.experiments.<module>``
    (only when run: the modules load Drake) and returns
    ``module.rows(module.run(out_dir, size))``, each row labelled with its size.

    Attributes
    ----------
    module : str
        The module's path in :mod:`pwaqr_drake.experiments` (``"box_valkyrie.recovery"``).
    summary : str
        What it measures, one sentence (``--help`` and the report).
    quick, full : str
        What it runs at each size.
    full_time : str
        The measured wall time of the full size (or "not measured").
    parallel : bool
        Whether ``run`` takes ``executor=`` (its independent parts go to a Dask client or a
        ``concurrent.futures`` executor).
    """

    module: str
    summary: str
    quick: str
    full: str
    full_time: str = "not measured"
    parallel: bool = False

    def __call__(self, out_dir, full: bool = False, executor=None) -> list[Row]:
        """The rows of one run at the size ``full`` names.

        Parameters
        ----------
        out_dir : path-like
        full : bool
            :attr:`Size.FULL` instead of the default :attr:`Size.QUICK`.
        executor : optional
            Passed to ``run`` when the experiment is :attr:`parallel`.
        """
        experiment = importlib.import_module(f"pwaqr_drake.experiments.{self.module}")
        options = {"executor": executor} if self.parallel and executor is not None else {}
        size = size_of(full)
        return [replace(row, size=size.value)
                for row in experiment.rows(experiment.run(out_dir, size, **options))]

    def size(self, full: bool) -> str:
        """``"quick: <what it runs>"`` or ``"full: ..."``.

        Parameters
        ----------
        full : bool
        """
        return f"{size_of(full).value}: {self.full if full else self.quick}"


#: The experiments run by :func:`reproduce`, in order. The full times were measured on a
#: 2-core machine shared with other jobs (wall clock; a quiet machine is faster).
EXPERIMENTS = {
    "cartpole": Experiment(
        "cartpole", "Section V-A: SDP2 = LQR on Drake's cart-pole, recovery regions on the "
        "nonlinear plant, a Meshcat recording.",
        quick="recovery grid of 0.1 rad x 3 cart offsets (93 runs per controller)",
        full="recovery grid of 0.02 rad x 13 cart offsets (1963 runs per controller)",
        full_time="13 min 16 s measured with --dask local, 2 workers", parallel=True),
    "four_cell": Experiment(
        "four_cell", "Section V-B: SDP1-SDP4 on the 4-cell system from x0 = [-4, -5] "
        "(costs, bounds, fig. 5).", quick="the same at both sizes",
        full="the same at both sizes", full_time="5 s measured"),
    "contact_walls": Experiment(
        "contact_walls", "Affine contact modes (not in the paper): SDP2* and the other "
        "cell-bounded methods on the spring wall and the pendulum and wall.",
        quick="20 sampled initial states per system", full="100 sampled initial states",
        full_time="53 s measured", parallel=True),
    "box_valkyrie": Experiment(
        "box_valkyrie.recovery", "Section V-C: SDP2* push recovery of the box Valkyrie on its "
        "contact plant against the no-contact LQR, a Meshcat recording and stills.",
        quick="pushes 0.2 to 2.0 m/s by 0.2", full="pushes 0.1 to 2.0 m/s by 0.05",
        full_time="20 s measured", parallel=True),
    "push_envelope": Experiment(
        "box_valkyrie.push_envelope", "The box Valkyrie on a slippery floor: certified "
        "against measured push envelopes of the PL laws and of the contact-aware certified "
        "MPC, beside the model limit with and without the walls and the MIQP baseline.",
        quick="the slippery floor, six directions, certified MPC N = 3 with its 24 certified "
        "pushes, the no-contact SDP4 with one cost and coarse rungs (a lower bound of the full "
        "one), no contact SDP4*, a 0.25 m/s grid, MIQP N = 2 on one push",
        full="four layouts (slippery, braced, slippery_limbs, slippery_fast), both costs, the "
        "contact SDP4*, certified MPC N = 2 and 3, a 0.1 m/s grid, MIQP N = 2 and 4",
        full_time="about 78 min measured (four layouts, one process each, under load)"),
    "robust_runs": Experiment(
        "box_valkyrie.robust_runs", "The box Valkyrie under model error: robustly certified "
        "pushes (the robust certified MPC with the plant-side terminal set and the robust "
        "no-contact law, both certified on the whole stated set) on perturbed contact plants (bodies at the "
        "corners of the set and drawn from it, random and adversarial disturbances), the "
        "nominal certified MPC on the same runs.", quick="three directions, pushes at 50 and "
        "100 % of the robust envelope, 3 bodies (the distinct corners of the least and largest "
        "k / m at the least friction, then drawn ones), random and adversarial disturbances "
        "(36 runs per controller and robust controller)", full="six directions, 25/50/75/100 % of the "
        "envelope, 42 bodies (the distinct corners of the set, then drawn ones), random and "
        "adversarial disturbances (2016 runs per controller and robust controller)",
        full_time="13 min measured for the robust MPC's block alone in one process (load average "
        "about 3.5); both blocks took 26 min on one Dask worker before the plant-side terminal "
        "set (load 5 to 10)", parallel=True),
    "robust_price": Experiment(
        "box_valkyrie.robust_price", "The price of robustness: the robust certified envelopes "
        "(the robust MPC with the nominal and with the plant-side terminal set, the robust "
        "no-contact law) against each part of the uncertainty (friction, stiffness, mass, "
        "disturbance) and the whole stated set.", quick="the nominal model, 10 % friction error and the whole "
        "set, two directions, a coarse search (3 bisection steps)", full="friction 0/5/10/20 "
        "%, stiffness +-10/20 %, mass +-5/10 %, disturbance 0/0.01/0.02 m/s per step and the "
        "whole set, six directions, 7 bisection steps", parallel=True),
    "pwa_controller": Experiment(
        "pwa_controller", "Section IV: the PWA controller of the BMIs (29) against SDP2* on "
        "the wall systems.", quick="50 sampled initial states per system",
        full="400 sampled initial states", full_time="1 min 52 s measured", parallel=True),
    "mpc_baseline": Experiment(
        "mpc_baseline", "The PL and PWA laws, certified MPC and MIQP MPC side by side "
        "(closed-loop cost, online time), also on the box Valkyrie's pushes.",
        quick="the 4-cell and pendulum systems, 2 initial states each, MIQP N = 10, "
        "certified MPC N = 1-3; one box Valkyrie push", full="the 4-cell, pendulum and spring "
        "systems (8, 6, 6 initial states), MIQP N = 5 and 10, certified MPC N = 1-5; ten pushes",
        full_time="19 min 12 s measured", parallel=True),
    "lcs_benchmarks": Experiment(
        "lcs_benchmarks", "Linear complementarity systems (not in the paper): the published "
        "cdesign benchmarks as PWA models, our SDP2* or cone alternation (and certified MPC "
        "with its terminal) beside the peer's contact-aware law certified with the cone "
        "S-procedure; SDP2* on Drake's walled cart-pole, certified against measured recovery, "
        "with a Meshcat recording.",
        quick="the cart-pole with soft walls and the partial-feedback example; the "
        "walled cart-pole on Drake's plant from 63 states",
        full="also the high-dimensional example (576 modes, one common V) and a "
        "finer plant grid", full_time="4 min 23 s measured with the cone laws and the MPC (load "
        "average 6 to 11; 3 min 0 s to 6 min 44 s before them at 8 to 14)"),
}


def _format(value):
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e-3 or abs(value) >= 1e4 else f"{value:.4f}"
    return str(value)


def markdown_table(rows):
    """The rows as a Markdown table (``size``: which size of the experiment produced them).

    Parameters
    ----------
    rows : sequence of Row
    """
    lines = ["| experiment | size | quantity | ours | paper | note |", "|---|---|---|---|---|---|"]
    lines += [f"| {r.experiment} | {r.size or '—'} | {r.quantity} | {_format(r.ours)} | "
              f"{_format(r.paper)} | {r.note} |" for r in rows]
    return "\n".join(lines)


def experiment_name(name) -> str:
    """``name`` once it is a key of :data:`EXPERIMENTS`.

    Parameters
    ----------
    name : str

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

    Parameters
    ----------
    experiment
    finished
    out_dir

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


def reproduce(out_dir, full=False, experiments=None, executor=None, heartbeat=None):
    """Run the experiments, write ``report.md`` and ``results.json``, return the rows.

    Parameters
    ----------
    out_dir : path-like
        Created if missing; figures and recordings go there too.
    full : bool
        The long sweeps (:attr:`Experiment.full`) instead of the default size.
    experiments : sequence of str, optional
        Names from :data:`EXPERIMENTS`; all when omitted.
    executor : optional
        A ``dask.distributed.Client`` or ``concurrent.futures`` executor for the independent
        parts of the experiments that have any (:attr:`Experiment.parallel`); serial when
        omitted.
    heartbeat : float, optional
        Seconds between progress lines while an experiment runs (default
        :data:`~pwaqr_drake.experiments.progress.HEARTBEAT_SECONDS`).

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
    beat = {} if heartbeat is None else {"interval": heartbeat}
    rows, timings = [], {}
    # The bar is closed before an interruption leaves, so that nothing prints after it.
    with SolverNotes() as messages, progress_bar(names, desc="experiments", unit="exp") as bar:
        for name in bar:
            bar.set_postfix_str(name)
            start = time.perf_counter()
            try:
                with Heartbeat(name, **beat):
                    rows += EXPERIMENTS[name](out_dir, full, executor)
            except KeyboardInterrupt:
                _write_report(out_dir, full, names, rows, timings, messages, interrupted=name)
                raise ReproductionInterrupted(name, timings, out_dir) from None
            timings[name] = time.perf_counter() - start
    _write_report(out_dir, full, names, rows, timings, messages)
    return rows


def _write_report(out_dir, full, names, rows, timings, messages, interrupted=None):
    """``report.md`` and ``results.json``; with ``interrupted`` (the experiment stopped by
    Ctrl-C) both say that they hold only the experiments in ``timings``."""
    partial = (None if interrupted is None else
               f"Partial report: interrupted during {interrupted}; finished: "
               f"{', '.join(timings) or 'none'}.")
    sizes = {name: EXPERIMENTS[name].size(full) for name in names}
    lines = [f"- **{name}** ({_seconds(timings, name)}): {sizes[name]}" for name in names]
    dropped = messages.summary()
    command = "pwaqr-drake reproduce --full" if full else "pwaqr-drake reproduce"
    (out_dir / "report.md").write_text(
        f"# pwaqr-drake {__version__}: reproduction report\n\n"
        + ("" if partial is None else f"**{partial}**\n\n")
        + f"Written by `{command}` at the {size_of(full).value} size. Han & Tedrake (Humanoids "
        "2017) certify piecewise-linear controllers of piecewise-affine (contact) systems by "
        "semidefinite programming; this report puts our numbers beside theirs and says what "
        "goes beyond them.\n\n"
        + summary(rows) + "\n"
        + figures(out_dir) + "\n"
        + "## What ran\n\n" + "\n".join(lines) + "\n\n"
        + (f"Drake's log lines left out: {dropped}.\n\n" if dropped else "")
        + "## All numbers\n\n"
        "The size column says which size produced a row; a dash in the paper column: the "
        "paper gives no number for it (most rows measure what the paper does not).\n\n"
        + markdown_table(rows) + "\n")
    (out_dir / "results.json").write_text(json.dumps(
        {"version": __version__, "size": size_of(full).value, "sizes": sizes,
         "partial": interrupted is not None, "interrupted": interrupted, "note": partial,
         "seconds": timings, "solver_messages_left_out": dict(messages.counts),
         "rows": [{k: (v if isinstance(v, (int, float, str)) or v is None else str(v))
                   for k, v in asdict(row).items()} for row in rows]}, indent=2))


def _seconds(timings, name):
    return f"{timings[name]:.0f} s" if name in timings else "not finished"
