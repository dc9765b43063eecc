"""Drake's cart-pole between soft walls as the judge: certified region against recovery.

The LCS is read off the ``MultibodyPlant``
(:func:`~pwaqr_drake.systems.cartpole.walls.lcs_from_plant`),
turned into a PWA model (zero-order hold, :data:`TIME_STEP`), and SDP2* is synthesized on it
with its certified region. The law then runs on the plant itself (Drake's compliant point
contact, a zero-order hold of the same period) from rest at a grid of pole angles and cart
offsets (:func:`~.cartpole.recovery_region`: recovered when the state is within 1e-2 of the
upright after :data:`DURATION` s). Reported: the certified half-width along the angle axis
against the recovered angle interval at zero offset, and whether every grid state of the
certified region recovered.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis.region import certified_region
from ..model.polyhedra import box
from ..model.pwa import PiecewiseAffineSystem
from ..synthesis.pl import synthesize_pl
from ..systems.cartpole.walls import build_walled_closed_loop, lcs_from_plant, record_walled_html
from .cartpole import recovery_region

__all__ = ["JudgeRecord", "judge", "judge_summary"]

#: The model's time step, domain half-widths ``[x, theta, xdot, thetadot]`` and costs: the one
#: setting of those tried where SDP2* returns a certificate with a region wider than 5 mm
#: (docs/lcs.md; most end in a Clarabel NumericalError).
TIME_STEP = 0.01
DOMAIN = np.array([0.4, 0.4, 1.5, 1.5])
Q, R = np.eye(4), np.eye(1)
#: Seconds simulated per initial state.
DURATION = 4.0


@dataclass(frozen=True, eq=False)
class JudgeRecord:
    """The certified region of SDP2* on the plant's LCS and the recovery measured on Drake."""

    success: bool
    message: str
    gains: tuple
    certified_half_widths: tuple | None
    angles: tuple
    offsets: tuple
    recovered: tuple
    certified: tuple
    recovered_interval: tuple | None
    #: The Meshcat recording (HTML) of the run from the widest recovered angle at zero offset.
    recording: str | None = None


def judge(quick: bool = True, out_dir: Path | str | None = None) -> JudgeRecord:
    """The comparison of the module docstring; a grid of 0.01 rad in ``|theta| <= 0.1`` x 3
    cart offsets (quick) or 0.005 rad in ``|theta| <= 0.2`` x 5 offsets.

    Parameters
    ----------
    quick : bool, default True
        The small grid.
    out_dir : path-like, optional
        Where to write ``walled_cartpole.html``, the Meshcat recording of the certified law on
        the plant from the widest recovered angle at zero offset; none when omitted.
    """
    lcs = lcs_from_plant()
    pwa = PiecewiseAffineSystem.from_lcs(**lcs, domain=box(-DOMAIN, DOMAIN), time_step=TIME_STEP)
    result = synthesize_pl(pwa, Q, R, method="SDP2*")
    reach, step = (0.1, 0.01) if quick else (0.2, 0.005)
    angles = np.round(np.arange(-reach, reach + step / 2, step), 10)
    offsets = np.array([-0.005, 0.0, 0.005]) if quick else np.linspace(-0.01, 0.01, 5)
    if not result.success:
        return JudgeRecord(False, result.message, (), None, tuple(angles), tuple(offsets), (),
                           (), None)
    region = certified_region(result, pwa)
    widths = tuple(min(region.largest_scaling(e), region.largest_scaling(-e)) for e in np.eye(4))
    measured = recovery_region(build_walled_closed_loop(result.law, TIME_STEP), angles, offsets,
                               DURATION)
    certified = np.array([[region.contains(np.array([o, a, 0.0, 0.0])) for a in angles]
                          for o in offsets])
    centre = int(np.argmin(np.abs(offsets)))
    interval = measured.interval(centre)
    recording = None
    if out_dir is not None and interval is not None:
        angle = max(interval, key=abs)
        recording = str(record_walled_html(result.law, TIME_STEP, angle,
                                           Path(out_dir) / "walled_cartpole.html", DURATION))
    return JudgeRecord(True, result.message, tuple(np.asarray(K) for K in result.K), widths,
                       tuple(angles), tuple(offsets), tuple(map(tuple, measured.recovered)),
                       tuple(map(tuple, certified)), interval, recording)


def judge_summary(record: JudgeRecord) -> tuple:
    """``(certified states, of which recovered, recovered states, grid size)``.

    Parameters
    ----------
    record : JudgeRecord
    """
    recovered, certified = np.array(record.recovered), np.array(record.certified)
    return (int(certified.sum()), int((certified & recovered).sum()), int(recovered.sum()),
            recovered.size)
