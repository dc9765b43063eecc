"""Reproduce the paper's experiments: our numbers beside the paper's, figures and JSON.

The experiments live in :mod:`pwaqr_drake.experiments`, one module each returning a frozen
result; here each is a function ``(out_dir, quick) -> list of Row`` registered in
:data:`EXPERIMENTS` that runs one and puts its numbers beside the paper's.
:func:`reproduce` runs them all, writes ``report.md`` and ``results.json`` into the output
folder, and returns the rows. The command line's ``pwaqr-drake reproduce`` calls it.
"""

import difflib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from . import __version__
from .errors import OptionError
from .synthesis.methods import get_method


@dataclass(frozen=True)
class Row:
    """One reported quantity.

    Attributes
    ----------
    experiment : str
    quantity : str
    ours : float or str
    paper : float, str or None
        The paper's value, None where the paper gives none.
    note : str
    """

    experiment: str
    quantity: str
    ours: object
    paper: object = None
    note: str = ""


def four_cell(out_dir, quick):
    """Section V-B: costs from x0 = [-4, -5] of SDP1-SDP4, gamma, and fig. 5."""
    from .experiments import four_cell as experiment
    from .systems import four_cell as system

    rows = []
    for run in experiment.run(out_dir, quick).runs:
        if not run.success:
            rows.append(Row("four_cell", f"{run.method} cost from [-4, -5]", "FAILED",
                            system.PAPER_COSTS[run.method], run.message))
            continue
        note = ("feasibility SDP: solver dependent" if get_method(run.method).feasibility_only
                else "")
        rows.append(Row("four_cell", f"{run.method} cost from [-4, -5]", round(run.cost, 4),
                        system.PAPER_COSTS[run.method], note))
        rows.append(Row("four_cell", f"{run.method} certified bound from [-4, -5]",
                        round(run.bound, 4),
                        system.PAPER_GAMMA if get_method(run.method).needs_x0 else None))
    return rows


def _region(region):
    """A recovery region as one report cell: the grid fraction and the centre row's interval."""
    centre = int(np.argmin(np.abs(region.offsets)))
    interval = region.interval(centre)
    angles = "none" if interval is None else np.round(interval, 2).tolist()
    return (f"{region.fraction_recovered:.1%} of the grid; angles {angles} rad at offset "
            f"{region.offsets[centre]:g} m")


def cartpole(out_dir, quick):
    """Section V-A: SDP2 = LQR on the cart-pole linearized from Drake's plant, its recovery
    region on the nonlinear plant beside a multi-mode Taylor PWA's, and a Meshcat recording."""
    from .experiments import cartpole as experiment

    result = experiment.run(out_dir, quick)
    multimode = (_region(result.multimode_recovery) if result.multimode_recovery is not None
                 else f"not certified: {result.multimode_message}")
    return [
        Row("cartpole", "max abs(Taylor A - printed A)", result.taylor_vs_paper_A_max_abs,
            None, "the paper prints A to 4 digits"),
        Row("cartpole", "SDP2 gain K", np.array2string(result.sdp2_gain.ravel(), precision=4),
            np.array2string(result.paper_gain.ravel(), precision=4)),
        Row("cartpole", "SDP2 vs LQR (Drake): relative error of K",
            result.sdp2_vs_lqr_relative_error, "exact", "Conjecture 1"),
        Row("cartpole", "LQR recovery on the nonlinear plant", _region(result.lqr_recovery)),
        Row("cartpole", "multi-mode PWA SDP2* recovery", multimode),
        Row("cartpole", "Meshcat recording", result.meshcat_html.name),
    ]


def contact_walls(out_dir, quick):
    """Affine contact modes (not in the paper): SDP2* on the spring wall and the pendulum."""
    from .experiments import contact_walls as experiment

    rows = []
    for result in experiment.run(out_dir, quick):
        name, sdp2 = result.system, result.method("SDP2*")
        rows.append(Row(name, "SDP2* certificate", "passed" if sdp2.success else "FAILED",
                        None, sdp2.message))
        if result.samples is None:
            continue
        samples = result.samples
        F, f = result.slab
        rows += [
            Row(name, "slab of the wall cell (F, f)", f"{np.round(F, 4)}, {f:.4f}"),
            Row(name, "worst normalized pair margin", sdp2.worst_pair_margin),
            Row(name, f"runs converged / hit the wall (of {samples.count})",
                f"{samples.converged} / {samples.hits_wall}"),
            Row(name, "max cost / certified bound", samples.cost_over_bound.max),
        ]
        for comparison in result.lqr:
            if comparison.success:
                rows.append(Row(name, f"SDP2* / no-contact LQR median cost ratio on wall hits "
                                      f"({comparison.cost})", comparison.ratio_on_hits.median,
                                None, f"SDP2* cheaper in {comparison.sdp2_wins} of "
                                      f"{comparison.hits_either}"))
    return rows


def box_valkyrie(out_dir, quick):
    """Section V-C: SDP2* on the box Valkyrie, push recovery on the contact plant against the
    no-contact LQR, the Meshcat recording and the fig. 6-like stills."""
    from .experiments import box_valkyrie as experiment

    result = experiment.run(out_dir, quick)
    return [
        Row("box_valkyrie", "states / inputs / modes of the plant and the PWA model",
            f"plant {result.num_plant_states}/{result.num_inputs}, PWA {result.num_states}/"
            f"{result.num_inputs}/{result.num_modes}", "20/8/4", "see docs/box_valkyrie.md"),
        Row("box_valkyrie", "SDP2* (16 pairs) build / solve seconds",
            f"{result.build_time:.2f} / {result.solve_time:.1f}", None, result.solver),
        Row("box_valkyrie", "largest push recovered [m/s]: SDP2* / no-contact LQR",
            f"{result.largest_recovered_sdp2_star:g} / {result.largest_recovered_lqr:g}"),
        Row("box_valkyrie", "steps to settle (1 cm, 1 cm/s) at the shown push",
            result.shown_settle_steps, "about 30"),
        Row("box_valkyrie", "most steps with the right hand on the wall (SDP2* sweep)",
            result.most_right_hand_contact_steps, "hand contacts the wall",
            "a brief push (1-2 steps); see docs/box_valkyrie.md"),
        Row("box_valkyrie", "Meshcat recording", result.meshcat_html.name),
    ]


def push_envelope(out_dir, quick):
    """Box Valkyrie push envelopes: the feet-only bound, the best certified no-contact
    controller, the certified contact controller and SDP2*, certified and on the plant, in
    the slippery layout and today's (quick: the slippery one, horizontal pushes)."""
    from .experiments import push_envelope as experiment

    result = experiment.run(out_dir, quick,
                            layouts=("slippery",) if quick else ("slippery", "braced"))
    rows = []
    for layout in result.layouts:
        name = f"push_envelope ({layout.layout})"
        rows.append(Row(name, "feet-only bound, horizontal push [m/s]",
                        layout.feet_only_bound[0], None, "any controller off the walls"))
        for label, controller in layout.controllers.items():
            rows.append(Row(name, f"{label}: least certified / measured envelope [m/s]",
                            f"{controller.certified:.3f} / {controller.measured:.2f}", None,
                            "every certified push recovered: "
                            f"{controller.all_certified_recovered}"))
    rows.append(Row("push_envelope", "figure", result.figure.name))
    return rows


def pwa_controller(out_dir, quick):
    """Section IV (not evaluated in the paper): the PWA controller of the BMIs (29) against
    SDP2* on the contact-wall systems: certified bound and cost summed over seeded runs."""
    from .experiments import pwa_controller as experiment

    rows = []
    for result in experiment.run(out_dir, quick):
        name, ours, start = result.system, result.pwa, result.sdp2_star
        rows.append(Row(name, "PWA (29) certificate", "passed" if ours.success else "FAILED",
                        None, ours.message))
        if not (ours.success and start.success):
            continue
        count = ours.evaluation.runs
        rows += [
            Row(name, f"sum of bounds over {count} runs: PWA / SDP2*",
                ours.evaluation.bound / start.evaluation.bound),
            Row(name, f"sum of costs over {count} runs: PWA / SDP2*",
                ours.evaluation.cost / start.evaluation.cost),
            Row(name, "alternation steps, seconds", f"{len(ours.iterations)}, {ours.seconds:.2f}"),
        ]
    return rows


def mpc_baseline(out_dir, quick):
    """The paper's argument against hybrid MPC, measured: closed-loop cost and online seconds
    per step of the PL and PWA laws, certified short-horizon MPC and MIQP MPC, the MIQP back
    ends' times, and the box Valkyrie's push recovery
    (:mod:`pwaqr_drake.experiments.comparison`)."""
    from .experiments.comparison import reproduce_rows

    return [Row("mpc", f"{system}: {quantity}", ours, None, note)
            for system, quantity, ours, note in reproduce_rows(quick)]


#: The experiments run by :func:`reproduce`, in order.
EXPERIMENTS = {
    "cartpole": cartpole,
    "four_cell": four_cell,
    "contact_walls": contact_walls,
    "box_valkyrie": box_valkyrie,
    "push_envelope": push_envelope,
    "pwa_controller": pwa_controller,
    "mpc_baseline": mpc_baseline,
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
