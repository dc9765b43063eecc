"""Box Valkyrie push envelopes, the report: the figure and the rows of ``reproduce``."""

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .push_mpc import failure
from ..report import Row

#: How :func:`plot` names the push directions (degrees from +x, counter-clockwise).
DIRECTION_NAMES = {0.0: "right", 30.0: "right, up", -30.0: "right, down", 180.0: "left",
                   150.0: "left, up", 210.0: "left, down"}
#: Marker per controller position (measured envelope), distinct in shape.
MARKERS = ("o", "s", "D", "^", "v", "P", "X")


def direction_label(angle: float) -> str:
    """``"30°\\nright, up"``: the tick label of a push direction."""
    name = DIRECTION_NAMES.get(float(angle))
    return f"{angle:g}°" + ("" if name is None else f"\n{name}")


def plot(layouts: Sequence, path: Path | str) -> Path:
    """Save :func:`draw` of the layouts to ``path``; returns it."""
    path = Path(path)
    draw(layouts).savefig(path, dpi=120)
    return path


def draw(layouts: Sequence) -> Figure:
    """Per layout (one panel each) and direction: every controller's certified envelope
    (bar) and measured envelope (marker of the bar's colour, each controller its own
    shape), the feet-only bound and the model limit with and without contact. The legend
    sits beside the panels."""
    figure = Figure(figsize=(6.5 * len(layouts) + 3.5, 4.6), layout="constrained")
    axes = figure.subplots(1, len(layouts), squeeze=False)[0]
    colors = [f"C{k}" for k in range(10)]
    handles = {}
    for ax, result in zip(axes, layouts):
        x = np.arange(len(result.angles))
        controllers = result.controllers
        width = 0.8 / max(len(controllers), 1)
        for k, (label, controller) in enumerate(controllers.items()):
            offset = (k - (len(controllers) - 1) / 2) * width
            certified = [d.certified for d in controller.directions]
            measured = [d.measured for d in controller.directions]
            handles[f"{label}: certified"] = ax.bar(x + offset, certified, width=width * 0.9,
                                                    color=colors[k], alpha=0.45)
            handles[f"{label}: measured on the plant"] = ax.plot(
                x + offset, measured, linestyle="none", marker=MARKERS[k % len(MARKERS)],
                markersize=7, markerfacecolor=colors[k], markeredgecolor="black")[0]
        span = np.stack([x - 0.45, x + 0.45])
        bound = np.minimum(result.feet_only_bound, result.speed_limit)
        handles["feet-only bound"] = ax.plot(span, np.stack([bound, bound]), "r-",
                                             linewidth=1.5)[0]
        for key, style, label in (("no_contact", "k:", "model limit without contact (LP)"),
                                  ("contact", "k--", "model limit with contact (LP)")):
            values = limit_values(result.model_limit, key)
            handles[label] = ax.plot(span, np.stack([values, values]), style,
                                     linewidth=1.2)[0]
        ax.set_xticks(x, [direction_label(a) for a in result.angles], fontsize=8)
        ax.set_xlabel("push direction (degrees from +x)")
        ax.set_ylabel("push speed (m/s)")
        ax.set_ylim(0, max(result.speed_limit) * 1.05)
        ax.set_title(f"'{result.layout}' (foot friction {result.params.foot_friction}, "
                     f"{result.size} size):\ncertified (bars) and measured (markers) "
                     "push envelopes", fontsize=9)
    figure.legend(list(handles.values()), list(handles), loc="outside right upper",
                  fontsize=7)
    return figure


def limit_values(limits, key: str) -> np.ndarray:
    """The model limit per angle of a :class:`.push_envelope.ModelLimits`, with
    (``"contact"``) or without (``"no_contact"``) contact; NaN where no LP was optimal."""
    return np.array([np.nan if m.value is None else m.value for m in getattr(limits, key)])


def rows(result) -> list[Row]:
    """The report rows of :mod:`pwaqr_drake.reproduce`, per layout: the feet-only bound,
    the model limit, every controller's least certified and measured envelope (and the
    horizontal ones), the certified MPC's time per step, the margin regression and the
    MIQP baseline; each names the size that produced it."""
    out = []
    for layout in result.layouts:
        name = f"push_envelope ({layout.layout}, {layout.size})"
        horizontal = layout.angles.index(0.0) if 0.0 in layout.angles else 0
        out.append(Row(name, "feet-only bound, horizontal push [m/s]",
                       layout.feet_only_bound[horizontal], None, "any controller off the walls"))
        for key, label in (("no_contact", "without"), ("contact", "with")):
            values = limit_values(layout.model_limit, key)
            limit = getattr(layout.model_limit, key)[horizontal]
            out.append(Row(name, f"model limit {label} contact (LP, margin "
                                 f"{layout.model_limit.margin:g}), horizontal / least over "
                                 "directions [m/s]",
                           f"{values[horizontal]:.4f} / {np.min(values):.4f}", None,
                           binding_note(limit)))
        for label, controller in layout.controllers.items():
            d = controller.directions[horizontal]
            out.append(Row(name, f"{label}: certified / measured envelope [m/s], horizontal "
                                 "(least over directions)",
                           f"{d.certified:.4f} / {d.measured:.3f} ({controller.certified:.4f}"
                           f" / {controller.measured:.3f})", None,
                           "every certified push recovered: "
                           f"{controller.all_certified_recovered}"))
        for mpc in layout.mpc:
            t = mpc.step_times
            if t is not None:
                out.append(Row(name, f"{mpc.name}: ms per control step, median / p95 (first "
                                     "step median / max)",
                               f"{t.median:.2f} / {t.p95:.2f} ({t.first_median:.1f} / "
                               f"{t.first_max:.1f})", None,
                               f"{t.steps} steps of {t.runs} plant runs; margin {mpc.margin:g}"))
        for text in layout.failures:
            out.append(Row(name, "not built (no confirmed solver answer)", text[:200]))
        if layout.regression is not None:
            r = layout.regression
            out.append(Row(name, f"certified MPC N={r.horizon} planned without the margin: "
                                 "certified pushes recovered",
                           f"{r.recovered}/{r.runs}", None,
                           "; ".join(f"{a:g}° {s:.3f} m/s: {why}"
                                     for a, s, why in r.failures[:3])))
        for m in layout.miqp:
            t = m.step_times
            out.append(Row(name, f"MIQP MPC N={m.horizon} (branch and bound, cap {m.time_cap:g}"
                                 " s per step): pushes recovered",
                           f"{sum(r.recovered for r in m.runs)}/{len(m.runs)}", None,
                           f"pushes {', '.join(f'{s:g}' for _, s in m.pushes)} m/s, "
                           f"{m.steps} steps; s per step median {t.median / 1e3:.3g}, max "
                           f"{np.nanmax([t.worst, t.first_max]) / 1e3:.3g}; proven optimal "
                           f"{m.proven:.0%} of steps; "
                           + "; ".join(failure(r) for r in m.runs if not r.recovered)))
        out.append(Row(name, "seconds; Drake solver notes counted (not printed)",
                       f"{layout.seconds:.0f}; {layout.solver_notes}"))
    out.append(Row("push_envelope", "figure", result.figure.name))
    return out


def binding_note(limit) -> str:
    """What binds a :class:`~.model_limit.ModelLimit` (its best LP's largest duals)."""
    if limit.best is None:
        return f"no LP optimal ({limit.num_lps} solved)"
    rows = "; ".join(str(row) for row in limit.best.binding[:2])
    return (f"{'exact' if limit.exact else 'lower bound'}, {limit.num_lps} LPs; binds: "
            f"{rows or 'nothing'}")
