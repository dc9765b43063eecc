"""The opening of ``report.md``: what a reader who has not read the paper needs first.

:func:`summary` reads the rows of a :func:`~pwaqr_drake.reproduce.reproduce` run and says,
with this run's numbers, what matches the paper, what differs and why, and what is new
beyond it; a sentence whose experiment did not run (``--only``) is left out.
:func:`figures` lists the figures and recordings in the output folder, each with one line on
what it shows (:data:`FIGURES`), the pictures embedded.
"""

from collections.abc import Sequence
from pathlib import Path

from .experiments.report import Row

#: What each figure or recording written by ``reproduce`` shows.
FIGURES = {
    "four_cell_trajectories.png": "the 4-cell system from x0 = [-4, -5] under SDP1-SDP4 (the "
                                  "paper's fig. 5): the runs in the state plane and each "
                                  "state against the step",
    "box_valkyrie_poses.png": "the box Valkyrie on the braced floor pushed to the right under "
                              "SDP2*: its poses at six times (like the paper's fig. 6) and "
                              "the CoM's motion below",
    "push_envelope.png": "the box Valkyrie on the slippery floor: per push direction, the "
                         "certified (bars) and measured (markers) push envelopes of each "
                         "controller beside the feet-only bound and the model limits",
    "robust_price.png": "the price of robustness on the slippery floor: the robust certified "
                        "envelope for horizontal pushes against each part of the uncertainty "
                        "(friction, stiffness, mass, disturbance), the whole stated set "
                        "dashed",
    "box_valkyrie_meshcat.html": "the push of box_valkyrie_poses.png as a Meshcat recording "
                                 "(open it in a browser; the contact moments play 4 times "
                                 "slower, the caption gives the time)",
    "cartpole_meshcat.html": "Drake's cart-pole under SDP2 (= LQR) from 1 m off centre and "
                             "0.25 rad from upright, recorded until it has settled",
    "walled_cartpole.html": "Drake's cart-pole between two compliant walls (a MultibodyPlant "
                            "and its contact simulation) under the SDP2* law of the LCS "
                            "derived from the plant, from the widest recovered pole angle",
}


def _find(rows: Sequence[Row], experiment: str, quantity: str) -> Row | None:
    """The first row whose experiment starts with ``experiment`` and whose quantity starts
    with ``quantity``."""
    return next((r for r in rows if r.experiment.startswith(experiment)
                 and r.quantity.startswith(quantity)), None)


def _first(text) -> str:
    """The first number of a ``"a / b (c / d)"`` cell."""
    return str(text).split(" / ")[0].split(" (")[0]


def _second(text) -> str:
    """The second number of a ``"a / b (c / d)"`` cell."""
    return str(text).split(" / ")[1].split(" (")[0]


def _reproduced(rows):
    lines = []
    costs = [(_find(rows, "four_cell", f"{m} cost from"), m) for m in ("SDP1", "SDP2", "SDP4")]
    bounds = [(_find(rows, "four_cell", f"{m} certified bound"), m) for m in ("SDP1", "SDP4")]
    if all(row for row, _ in costs + bounds):
        listed = ", ".join(f"{m} {r.ours:.4f} (paper {r.paper:.4f})" for r, m in costs)
        certified = ", ".join(f"{m} {r.ours:.4f} (paper {r.paper:.4f})" for r, m in bounds)
        lines.append(f"- **The 4-cell system** (the paper's Section V-B), closed-loop costs from "
                     f"x0 = [-4, -5]: {listed}; the certified bounds {certified}.")
    lqr = _find(rows, "cartpole", "SDP2 vs LQR")
    gain = _find(rows, "cartpole", "SDP2 gain K")
    if lqr and gain:
        lines.append(f"- **The cart-pole** (Section V-A): SDP2's gain is Drake's LQR gain to a "
                     f"relative {lqr.ours:.1e} (the paper's Conjecture 1: on one linear mode "
                     f"SDP2 is the LQR), and the gain the paper prints, "
                     f"[{', '.join(str(gain.paper).strip('[] ').split())}], to its digits.")
    settle = _find(rows, "box_valkyrie (", "steps to settle")
    if settle:
        lines.append(f"- **The box Valkyrie** (Section V-C) on the braced floor: SDP2* stops "
                     f"the shown push in {settle.ours} steps (paper: {settle.paper}), a hand "
                     f"touching the wall.")
    return lines


def _different(rows):
    lines = []
    sdp3 = _find(rows, "four_cell", "SDP3 cost")
    if sdp3:
        lines.append(f"- SDP3's cost is {sdp3.ours:.2f} against the paper's {sdp3.paper:.2f}: "
                     "SDP3 asks for any certified controller (a feasibility problem), so "
                     "which one comes back depends on the solver.")
    layout = _find(rows, "box_valkyrie (", "states / inputs / modes")
    if layout:
        plant, model = str(layout.ours).split(", ")
        lines.append(f"- The box Valkyrie's PWA model has fewer states (states / inputs / "
                     f"modes: {model.replace('PWA ', '')}; the paper's {layout.paper}; the "
                     f"contact plant {plant.replace('plant ', '')}): it leaves out the "
                     "contact points that do not move, which as states "
                     "make the model impossible to stabilize; the 20-state contact plant runs "
                     "every controller (docs/box_valkyrie.md, \"Why 12 PWA states\"). The "
                     "plant is the model's own family (it matches the model to 1e-12 inside "
                     "the model's assumptions), so \"measured on the plant\" checks the slips, "
                     "lifts and overloads the model does not see, not independent physics.")
    braced = _find(rows, "box_valkyrie (", "largest push recovered")
    slippery = _find(rows, "push_envelope (slippery", "SDP2*: certified / measured")
    feet = _find(rows, "push_envelope (slippery", "feet-only bound")
    if braced and slippery and feet:
        lines.append(f"- The paper's SDP2* on two floors: on the braced floor (foot friction "
                     f"0.7, rows \"box_valkyrie (braced floor)\") it recovers pushes up to "
                     f"{_first(braced.ours)} m/s on the plant (the no-contact LQR "
                     f"{_second(braced.ours)}); on the slippery floor (foot friction 0.2, "
                     f"rows \"push_envelope (slippery floor)\") it is certified only up to "
                     f"{_first(slippery.ours)} m/s (measured {_second(slippery.ours)}): "
                     "synthesized without the friction cones and force limits, its certified "
                     "region (where those hold all along) is tiny, and there the feet alone "
                     f"cannot stop a push above {feet.ours:.3f} m/s. The two rows do not "
                     "contradict each other: they are different floors.")
    return lines


def _new(rows):
    lines = []
    mpc = _find(rows, "push_envelope (slippery", "certified MPC N=3: certified / measured")
    free = _find(rows, "push_envelope (slippery", "no contact: certified / measured")
    limit = _find(rows, "push_envelope (slippery", "model limit with contact")
    step = _find(rows, "push_envelope (slippery", "certified MPC N=3: ms per control step")
    if mpc and free and limit:
        timing = f"; {_first(step.ours)} ms per control step (median)" if step else ""
        recovered = ("every certified push recovered on the plant"
                     if mpc.note.endswith("True") else "not every certified push recovered")
        lines.append(f"- **Contact-aware certified MPC** (horizon 3) on the slippery floor "
                     f"certifies pushes up to {_first(mpc.ours)} m/s to the right (measured on "
                     f"the plant: {_second(mpc.ours)}), all the model allows with the walls "
                     f"({_first(limit.ours)}: the model's 2 m/s speed range less a 1e-4 "
                     f"planning margin), against {_first(free.ours)} for the best controller "
                     f"without the walls; {recovered}{timing}. The paper's method has no "
                     "online part; this one plans over the contact modes and keeps a "
                     "certificate. What caps it is the model's 2 m/s speed range: with the "
                     "range raised to 4 m/s (reproduce --full) the horizon-3 MPC certifies "
                     "2.54 m/s against a model limit of 2.94 (README, \"What caps the "
                     "headline\").")
    runs = [r for r in rows if r.experiment.startswith("robust_runs (")
            and r.quantity.endswith("runs recovered on perturbed plants")]
    # Rows come in pairs per block: the robust controller, then the nominal MPC on its runs.
    for robust, nominal in zip(runs[::2], runs[1::2]):
        plants = robust.note.split(";")[0]
        lines.append(f"- **Certified under model error**: on {plants} (bodies at the corners "
                     f"of that set and drawn from it, random and adversarial disturbances), "
                     f"the {robust.quantity.split(':')[0]}, certified on that set, recovers "
                     f"{robust.ours} of its certified pushes; the "
                     f"{nominal.quantity.split(':')[0]}, certified on the nominal model only, "
                     f"{nominal.ours} of the same runs (rows \"robust_runs\"; the price of "
                     "robustness in rows \"robust_price\").")
    pwa = [_find(rows, name, "sum of bounds over") for name in ("spring_wall", "pendulum_wall")]
    if all(pwa):
        lines.append(f"- **The PWA controller** (u = K_i x + b_i, proposed in the paper's "
                     f"Section IV without numbers): its certified cost bounds are "
                     f"{pwa[0].ours:.2f} (spring wall) and {pwa[1].ours:.2f} (pendulum and "
                     "wall) times SDP2*'s, summed over the sampled initial states.")
    ratio = _find(rows, "mpc", "four_cell: certified MPC N=3: closed-loop cost")
    if ratio:
        lines.append(f"- **Certified MPC against MIQP hybrid MPC** (the baseline the paper "
                     f"argues against): on the 4-cell system the closed-loop cost of certified "
                     f"MPC with horizon 3 is {ratio.ours:.4f} times that of MIQP MPC with "
                     "horizon 10, with a certificate and no integer program (rows \"mpc\").")
    recovery = _find(rows, "cartpole", "LQR recovery on the nonlinear plant")
    if recovery:
        lines.append(f"- **Recovery on Drake's nonlinear cart-pole** (where nothing is "
                     f"certified): the LQR recovers from {recovery.ours} ({recovery.note}).")
    walls = [_find(rows, name, "SDP2* certificate") for name in ("spring_wall",
                                                                "pendulum_wall")]
    if all(walls) and all(w.ours == "passed" for w in walls):
        lines.append("- **Contact modes with offsets** (a spring wall, a pendulum leaning on "
                     "a wall): SDP2* certified on both, each certificate re-checked after the "
                     "solve (rows \"spring_wall\", \"pendulum_wall\").")
    return lines


#: What the summary's names mean, said before them.
GLOSSARY = ("SDP1-SDP4 are the paper's four synthesis programs (SDP2: one controller for "
            "every initial state; SDP1 and SDP4: the best bound from one initial state; SDP3: "
            "any certified controller); a star (SDP2*) marks the version for contact modes "
            "with offsets. A certified bound is an upper bound on the closed-loop cost, "
            "checked after the solve.")


def summary(rows: Sequence[Row]) -> str:
    """The report's opening, in Markdown, from ``rows`` (:func:`reproduce`'s).

    Parameters
    ----------
    rows : Sequence[Row]
    """
    parts = [("What matches the paper", _reproduced(rows)),
             ("What differs, and why", _different(rows)),
             ("What is new beyond the paper", _new(rows))]
    text = ["## Summary", ""]
    if any(lines for _, lines in parts):
        text += [GLOSSARY, ""]
    for title, lines in parts:
        if lines:
            text += [f"**{title}.**", "", *lines, ""]
    return "\n".join(text)


def figures(out_dir: Path | str) -> str:
    """The figures and recordings in ``out_dir``, in Markdown: each a link with one line on
    what it shows; the PNGs embedded.

    Parameters
    ----------
    out_dir : Path or str
    """
    out_dir = Path(out_dir)
    present = sorted(p.name for p in out_dir.iterdir() if p.suffix in (".png", ".html"))
    if not present:
        return ""
    lines = ["## Figures and recordings", ""]
    for name in present:
        what = FIGURES.get(name, "written by an experiment (not described here)")
        lines.append(f"- [{name}]({name}): {what}.")
    lines.append("")
    lines += [f"![{FIGURES.get(name, name)}]({name})\n" for name in present
              if name.endswith(".png")]
    return "\n".join(lines)
