"""Reproduce the paper's experiments: our numbers beside the paper's, figures and JSON.

Each experiment is a function ``(out_dir, quick) -> list of Row`` registered in
:data:`EXPERIMENTS`; :func:`reproduce` runs them all, writes ``report.md`` and
``results.json`` into the output folder, and returns the rows. The command line's
``pwaqr-drake reproduce`` calls it.
"""

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from tqdm.auto import tqdm

from . import __version__
from .cells import automatic_slabs
from .evaluation import initial_states_in_domain, run_closed_loop
from .synthesis import synthesize_pl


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
    from .systems import four_cell as system

    pwa = system.make_system()
    rows, figure = [], Figure(figsize=(6, 5))
    axes = figure.add_subplot()
    for method in ("SDP1", "SDP2", "SDP3", "SDP4"):
        x0 = system.PAPER_X0 if method in ("SDP1", "SDP4") else None
        result = synthesize_pl(pwa, system.Q, system.R, method=method, x0=x0)
        if not result.success:
            rows.append(Row("four_cell", f"{method} cost from [-4, -5]", "FAILED",
                            system.PAPER_COSTS[method], result.message))
            continue
        trajectory = pwa.simulate(system.PAPER_X0, result.controller, 300, system.Q, system.R)
        note = "feasibility SDP: solver dependent" if method == "SDP3" else ""
        rows.append(Row("four_cell", f"{method} cost from [-4, -5]", round(trajectory.cost, 4),
                        system.PAPER_COSTS[method], note))
        rows.append(Row("four_cell", f"{method} certified bound from [-4, -5]",
                        round(result.cost_bound(system.PAPER_X0), 4),
                        system.PAPER_GAMMA if method in ("SDP1", "SDP4") else None))
        axes.plot(*trajectory.states.T, marker=".", label=method)
    axes.axhline(0, color="gray", lw=0.5)
    axes.axvline(0, color="gray", lw=0.5)
    axes.set(xlabel="x1", ylabel="x2", title="4-cell system from x0 = [-4, -5] (fig. 5)")
    axes.legend()
    figure.savefig(Path(out_dir) / "four_cell_trajectories.png", dpi=120)
    return rows


def cartpole(out_dir, quick):
    """Section V-A: SDP2 = LQR on the cart-pole linearized from Drake's plant, its recovery
    region on the nonlinear plant beside a multi-mode Taylor PWA's, and a Meshcat recording."""
    from .systems import cartpole as system

    numbers = system.reproduce(out_dir, quick)

    def region(summary):
        if "unavailable" in summary:
            return "unavailable: " + summary["unavailable"]
        centre = min(summary["intervals"], key=lambda row: abs(row["cart_offset"]))
        return (f"{summary['fraction_recovered']:.1%} of the grid; angles "
                f"{np.round(centre['angle_interval'], 2).tolist()} rad at offset "
                f"{centre['cart_offset']:g} m")

    return [
        Row("cartpole", "max abs(Taylor A - printed A)", numbers["taylor_vs_paper_A_max_abs"],
            None, "the paper prints A to 4 digits"),
        Row("cartpole", "SDP2 gain K", np.array2string(np.array(numbers["sdp2_gain"]), precision=4),
            np.array2string(np.array(numbers["paper_gain"]), precision=4)),
        Row("cartpole", "SDP2 vs DARE: relative error of K", numbers["sdp2_vs_dare_relative_error"],
            "exact", "Conjecture 1"),
        Row("cartpole", "LQR recovery on the nonlinear plant", region(numbers["lqr_recovery"])),
        Row("cartpole", "multi-mode PWA SDP2* recovery", region(numbers["multimode_recovery"])),
        Row("cartpole", "Meshcat recording", Path(numbers["meshcat_html"]).name),
    ]


def contact_walls(out_dir, quick):
    """Affine contact modes (not in the paper): SDP2* on the spring wall and the pendulum."""
    from .systems import pendulum_wall, spring_wall

    rows = []
    for name, module in (("spring_wall", spring_wall), ("pendulum_wall", pendulum_wall)):
        pwa = module.make_system()
        result = synthesize_pl(pwa, module.Q, module.R, method="SDP2*")
        slab = automatic_slabs(pwa)[1][0]
        rows.append(Row(name, "SDP2* certificate", "passed" if result.success else "FAILED",
                        None, result.message))
        if not result.success:
            continue
        states = initial_states_in_domain(pwa, 0.6, 20 if quick else 100, seed=7)
        runs = run_closed_loop(pwa, result.controller, states, 400, module.Q, module.R)
        bounds = np.array([result.cost_bound(x) for x in states])
        rows += [
            Row(name, "slab of the wall cell (F, f)", f"{np.round(slab.F, 4)}, {slab.f:.4f}"),
            Row(name, "worst normalized pair margin", result.certificate.worst_pair_margin),
            Row(name, f"runs converged / hit the wall (of {len(states)})",
                f"{int(runs.converged().sum())} / {int(runs.visiting(1).sum())}"),
            Row(name, "max cost / certified bound", float(np.max(runs.costs / bounds))),
        ]
    return rows


def box_valkyrie(out_dir, quick):
    """Section V-C: SDP2* on the box Valkyrie, push recovery on the contact plant against the
    no-contact LQR, the Meshcat recording and the fig. 6-like stills."""
    from .systems import box_valkyrie as system

    numbers = system.reproduce(out_dir, quick)
    layout, sdp = numbers["layout"], numbers["sdp2_star"]
    contact = max(run["right_hand_contact_steps"] for run in numbers["sdp2_star_runs"])
    return [
        Row("box_valkyrie", "states / inputs / modes of the plant and the PWA model",
            f"plant {layout['plant_states']}/{layout['inputs']}, PWA {layout['pwa_states']}/"
            f"{layout['inputs']}/{layout['modes']}", "20/8/4", "see docs/box_valkyrie.md"),
        Row("box_valkyrie", "SDP2* (16 pairs) build / solve seconds",
            f"{sdp['build_time']:.2f} / {sdp['solve_time']:.1f}", None, sdp["solver"]),
        Row("box_valkyrie", "largest push recovered [m/s]: SDP2* / no-contact LQR",
            f"{numbers['largest_recovered']['sdp2_star']:g} / "
            f"{numbers['largest_recovered']['lqr']:g}"),
        Row("box_valkyrie", "steps to settle (1 cm, 1 cm/s) at the shown push",
            numbers["shown_settle_steps"], "about 30"),
        Row("box_valkyrie", "most steps with the right hand on the wall (SDP2* sweep)", contact,
            "hand contacts the wall", "a brief push (1-2 steps); see docs/box_valkyrie.md"),
        Row("box_valkyrie", "Meshcat recording", "box_valkyrie_meshcat.html"),
    ]


def pwa_controller(out_dir, quick):
    """Section IV (not evaluated in the paper): the PWA controller of the BMIs (29) against
    SDP2* on the contact-wall systems: certified bound and cost summed over seeded runs."""
    from .bmi import synthesize_pwa
    from .systems import pendulum_wall, spring_wall

    rows = []
    for name, module in (("spring_wall", spring_wall), ("pendulum_wall", pendulum_wall)):
        pwa = module.make_system()
        pwa_result = synthesize_pwa(pwa, module.Q, module.R)
        pl_result = pwa_result.start
        rows.append(Row(name, "PWA (29) certificate", "passed" if pwa_result.success else "FAILED",
                        None, pwa_result.message))
        if not pwa_result.success:
            continue
        states = initial_states_in_domain(pwa, 0.6, 20 if quick else 100, seed=3)
        totals = {}
        for label, result in (("SDP2*", pl_result), ("PWA", pwa_result)):
            runs = run_closed_loop(pwa, result.controller, states, 400, module.Q, module.R)
            totals[label] = (float(np.sum(runs.costs)),
                             float(sum(result.cost_bound(x) for x in states)))
        rows += [
            Row(name, f"sum of bounds over {len(states)} runs: PWA / SDP2*",
                totals["PWA"][1] / totals["SDP2*"][1]),
            Row(name, f"sum of costs over {len(states)} runs: PWA / SDP2*",
                totals["PWA"][0] / totals["SDP2*"][0]),
            Row(name, "alternation steps, seconds",
                f"{len(pwa_result.iterations)}, {pwa_result.solve_time:.2f}"),
        ]
    return rows


def mpc_baseline(out_dir, quick):
    """The paper's argument against hybrid MPC, measured: closed-loop cost and online seconds
    per step of the PL and PWA laws, certified short-horizon MPC and MIQP MPC, the MIQP back
    ends' times, and the box Valkyrie's push recovery (:mod:`pwaqr_drake.mpc_comparison`)."""
    from .mpc_comparison import reproduce_rows

    return [Row("mpc", f"{system}: {quantity}", ours, None, note)
            for system, quantity, ours, note in reproduce_rows(quick)]


#: The experiments run by :func:`reproduce`, in order.
EXPERIMENTS = {
    "cartpole": cartpole,
    "four_cell": four_cell,
    "contact_walls": contact_walls,
    "box_valkyrie": box_valkyrie,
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
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = list(EXPERIMENTS) if experiments is None else list(experiments)
    unknown = [name for name in names if name not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown experiments {unknown}; choose from {list(EXPERIMENTS)}")
    rows, timings = [], {}
    for name in tqdm(names, desc="experiments", unit="exp"):
        start = time.perf_counter()
        rows += EXPERIMENTS[name](out_dir, quick)
        timings[name] = time.perf_counter() - start
    table = markdown_table(rows)
    (out_dir / "report.md").write_text(
        f"# pwaqr-drake {__version__}: reproduction report\n\n"
        f"Mode: {'quick' if quick else 'full'}. Seconds per experiment: "
        + ", ".join(f"{k} {v:.1f}" for k, v in timings.items()) + "\n\n" + table + "\n")
    (out_dir / "results.json").write_text(json.dumps(
        {"version": __version__, "quick": quick, "seconds": timings,
         "rows": [{k: (v if isinstance(v, (int, float, str)) or v is None else str(v))
                   for k, v in asdict(row).items()} for row in rows]}, indent=2))
    return rows
