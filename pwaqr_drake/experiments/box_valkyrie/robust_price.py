"""Box Valkyrie: the price of robustness, the robust envelope against the size of the set.

Each part of the uncertainty alone around the slippery floor's nominal parameters, at the
levels of :data:`LEVELS` (friction error 0/5/10/20 %: both frictions' intervals reach that far
below the nominal; stiffness +-10/20 %; mass +-5/10 %; a disturbance of 0/0.01/0.02 m/s per
step), and the whole stated set (:data:`~pwaqr_drake.systems.box_valkyrie.uncertainty.
SLIPPERY_UNCERTAINTY`): per set, the robust certified envelope per push direction and the
horizontal one (the least over the 0 and 180 degree pushes), as rows and a figure.

The envelope of a set is a function ``(params, intervals, angles, size) -> envelope per
angle``, one per controller of :data:`ENVELOPES`: the robust certified MPC's with the nominal
state's terminal set (:func:`mpc_envelope`, 0 where it is not certified), with the plant-side
terminal set (the same with ``terminal="plant"``, :mod:`.robust_dual`) and the robust
no-contact PL certificate's (:func:`baseline_envelope`, the baseline of the comparison); a
caller gives others through :func:`run`'s ``envelopes``.
"""

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure

from ...errors import MethodError, OptionError
from ...records import CompactRepr
from ...systems.box_valkyrie.layout import LAYOUTS, BoxValkyrieParameters
from ...systems.box_valkyrie.uncertainty import (SLIPPERY_UNCERTAINTY,
                                                 UncertaintyIntervals)
from ..contract import DEFAULT_SIZE, Size, experiment_size
from ..report import Row
from ..serialize import write_json
from ..sweep import run_tasks
from .push_search import PUSH_ANGLES
from .robust_baseline import RATES, SPEED_STEPS, robust_envelope
from .robust_contenders import robust_certified_mpc
from .robust_dual import PLANT_HORIZON
from .robust_runs import load_average

__all__ = ["ENVELOPES", "LEVELS", "SIZES", "PriceCurve", "PricePoint", "PriceSize",
           "baseline_envelope", "mpc_envelope", "price_sets", "rows", "run"]

#: Per part of the set, the levels of the curve (relative for friction, stiffness and
#: mass, m/s per step for the disturbance); level 0 is the nominal model of every part.
LEVELS = {"friction": (0.05, 0.10, 0.20), "stiffness": (0.10, 0.20), "mass": (0.05, 0.10),
          "disturbance": (0.01, 0.02)}


@dataclass(frozen=True)
class PriceSize:
    """How much :func:`run` does at one size.

    Attributes
    ----------
    name : str
    levels : dict
        Per part, the levels computed (a subset of :data:`LEVELS`).
    whole : bool
        Compute the whole stated set too.
    angles : tuple of float
    steps : int
        Bisection steps of each envelope.
    rates : tuple
        Robust invariance rates tried.
    """

    name: str
    levels: dict
    whole: bool
    angles: tuple
    steps: int
    rates: tuple


#: ``quick``: the nominal model, 10 % friction error and the whole set, two directions, 3
#: bisection steps at one rate; ``full``: every level of :data:`LEVELS`, six directions.
SIZES = {
    Size.QUICK: PriceSize("quick", {"friction": (0.10,)}, True, (0.0, 180.0), 3, (0.9,)),
    Size.FULL: PriceSize("full", LEVELS, True, PUSH_ANGLES, SPEED_STEPS, RATES),
}


def price_sets(params: BoxValkyrieParameters, levels: Mapping[str, Sequence[float]] = LEVELS,
               whole: UncertaintyIntervals | None = SLIPPERY_UNCERTAINTY
               ) -> list[tuple[str, float, UncertaintyIntervals]]:
    """The sets of the curve: ``("none", 0, nominal)``, each part at each of its levels
    alone, and ``("all", 1, whole)`` unless ``whole`` is None.

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters.
    levels : Mapping[str, Sequence[float]], default LEVELS
        Keys among those of :data:`LEVELS`.
    whole : UncertaintyIntervals or None, default SLIPPERY_UNCERTAINTY

    Raises
    ------
    OptionError
        An unknown part, or a level outside ``[0, 1)`` (relative parts) or negative.
    """
    nominal = UncertaintyIntervals.relative(params)
    sets = [("none", 0.0, nominal)]
    for part, values in levels.items():
        if part not in LEVELS:
            raise OptionError(f"levels: unknown part {part!r}; choose from {', '.join(LEVELS)}")
        for level in values:
            level = float(level)
            if not (0.0 <= level < 1.0):
                raise OptionError(f"levels[{part!r}] must lie in [0, 1); got {level}")
            if part == "friction":
                chosen = UncertaintyIntervals.relative(params, (1 - level, 1.0),
                                                       (1 - level, 1.0))
            elif part == "disturbance":
                chosen = dataclasses.replace(nominal, disturbance=level)
            else:
                chosen = UncertaintyIntervals.relative(params, **{part: (1 - level, 1 + level)})
            sets.append((part, level, chosen))
    if whole is not None:
        sets.append(("all", 1.0, whole))
    return sets


def baseline_envelope(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
                      angles: Sequence[float], size: PriceSize) -> tuple[float, ...]:
    """The robust no-contact envelope per angle (:func:`~.robust_baseline.robust_envelope`).

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    angles : Sequence[float]
    size : PriceSize
    """
    return robust_envelope(params, intervals, angles, size.rates, size.steps).envelope


def mpc_envelope(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
                 angles: Sequence[float], size: PriceSize,
                 terminal: str = "nominal") -> tuple[float, ...]:
    """The robust certified MPC's envelope per angle
    (:func:`~.robust_contenders.robust_certified_mpc`); 0 in every direction where it is not
    certified on ``intervals`` (``MethodError``: no robust terminal set, or an empty cell once
    the error sets are taken off).

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    angles : Sequence[float]
    size : PriceSize
        Unused: the MPC's envelope is exact, not searched.
    terminal : {"nominal", "plant", "auto"}, default "nominal"
        Its terminal set (:func:`~.robust_dual.robust_controller`).
    """
    try:
        return robust_certified_mpc(params, intervals, angles, terminal).envelope
    except MethodError:
        return (0.0,) * len(angles)


#: The envelope function of each controller the curve shows by default: the robust MPC with
#: each terminal set (:data:`~.robust_dual.PLANT_HORIZON` for the plant one), the law.
ENVELOPES = {"robust certified MPC N=3": mpc_envelope,
             f"robust certified MPC N={PLANT_HORIZON}, plant terminal":
                 functools.partial(mpc_envelope, terminal="plant"),
             "robust no-contact PL": baseline_envelope}


@dataclass(frozen=True, eq=False, repr=False)
class PricePoint(CompactRepr):
    """One set of the curve for one controller.

    Attributes
    ----------
    controller, part : str
    level : float
    intervals : UncertaintyIntervals
    envelope : tuple of float
        Per angle (m/s).
    horizontal : float
        The least over the 0 and 180 degree pushes (NaN when neither is an angle).
    seconds : float
    """

    controller: str
    part: str
    level: float
    intervals: UncertaintyIntervals
    envelope: tuple
    horizontal: float
    seconds: float


def _point(controller, envelope_of, params, part, level, intervals, angles, size):
    """One task: the envelope of one set (module level, so that Dask can pickle it)."""
    start = time.perf_counter()
    envelope = tuple(float(v) for v in envelope_of(params, intervals, angles, size))
    horizontal = [v for a, v in zip(angles, envelope) if a % 180.0 == 0.0]
    return PricePoint(controller, part, float(level), intervals, envelope,
                      min(horizontal) if horizontal else float("nan"),
                      time.perf_counter() - start)


@dataclass(frozen=True, eq=False, repr=False)
class PriceCurve(CompactRepr):
    """What :func:`run` measured.

    Attributes
    ----------
    size : str
    angles : tuple of float
    points : tuple of PricePoint
    figure, json : Path
    seconds : float
    load : str
    """

    size: str
    angles: tuple
    points: tuple
    figure: Path
    json: Path
    seconds: float
    load: str


def plot(points: Sequence[PricePoint], path: Path) -> Path:
    """One panel per part: the horizontal robust envelope against the level, one line per
    controller, the whole set dashed.

    Parameters
    ----------
    points : Sequence[PricePoint]
    path : Path
    """
    fig = Figure(figsize=(13, 3.6), layout="constrained")
    axes = fig.subplots(1, len(LEVELS), sharey=True)
    controllers = list(dict.fromkeys(p.controller for p in points))
    for ax, part in zip(axes, LEVELS):
        for index, name in enumerate(controllers):
            mine = [p for p in points if p.controller == name]
            line = sorted((p.level, p.horizontal) for p in mine if p.part in ("none", part))
            color = f"C{index}"
            ax.plot([x for x, _ in line], [y for _, y in line], "o-", color=color, label=name)
            for p in mine:
                if p.part == "all":
                    ax.axhline(p.horizontal, color=color, ls="--", lw=1,
                               label=f"{name}, the whole set")
        unit = "m/s per step" if part == "disturbance" else "relative"
        ax.set_xlabel(f"{part} ({unit})")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("robust envelope, horizontal (m/s)")
    axes[0].set_ylim(bottom=0.0)   # 0: not certified
    axes[0].legend(fontsize=7)
    fig.suptitle("Box Valkyrie, slippery floor: the price of robustness")
    fig.savefig(path, dpi=110)
    return path


def run(out_dir: Path | str, size: Size | str | PriceSize = DEFAULT_SIZE, executor=None,
        envelopes: Mapping[str, Callable] | None = None) -> PriceCurve:
    """The curve on the slippery floor; writes ``out_dir/robust_price.png`` and
    ``out_dir/robust_price.json``.

    Parameters
    ----------
    out_dir : path-like
    size : Size or str or PriceSize
        A size of :data:`SIZES`, or one of the caller's.
    executor : Executor or dask Client, optional
        One task per set and controller.
    envelopes : Mapping[str, Callable], optional
        Controller name -> ``envelope_of(params, intervals, angles, size)``;
        :data:`ENVELOPES` when omitted.
    """
    spec = size if isinstance(size, PriceSize) else SIZES[experiment_size(size)]
    envelopes = ENVELOPES if envelopes is None else envelopes
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    params = LAYOUTS["slippery"]
    sets = price_sets(params, spec.levels, SLIPPERY_UNCERTAINTY if spec.whole else None)
    tasks = [(name, function, params, part, level, intervals, spec.angles, spec)
             for name, function in envelopes.items() for part, level, intervals in sets]
    points = tuple(run_tasks(_point, tasks, executor, description="robust_price envelopes"))
    result = PriceCurve(spec.name, spec.angles, points, plot(points, out_dir / "robust_price.png"),
                        out_dir / "robust_price.json", time.perf_counter() - start,
                        load_average())
    write_json(result.json, result)
    return result


def rows(result: PriceCurve) -> list[Row]:
    """One row per controller and set: the horizontal envelope, the envelope per direction
    in the note; the figure and the time.

    Parameters
    ----------
    result : PriceCurve
    """
    name = f"robust_price (slippery, {result.size})"
    out = []
    for p in result.points:
        what = ("nominal model" if p.part == "none" else "the whole stated set"
                if p.part == "all" else f"{p.part} {p.level:g}"
                + (" m/s per step" if p.part == "disturbance" else f" ({p.level:.0%})"))
        out.append(Row(name, f"{p.controller}, {what}: robust envelope, horizontal (m/s)",
                       round(p.horizontal, 3), None,
                       "per direction " + ", ".join(f"{a:g}° {v:.3f}" for a, v in
                                                    zip(result.angles, p.envelope))
                       + f"; {p.seconds:.0f} s"))
    out.append(Row(name, "figure; seconds; load", f"{result.figure.name}; "
                   f"{result.seconds:.0f}; {result.load}"))
    return out
