"""The Drake floor: the PWA model and its controllers as Drake Systems, and the tools around them.

:mod:`.systems` wraps a PWA system, a PWA law and an MPC as Drake ``LeafSystem`` objects and
wires closed loops (:class:`ClosedLoop`); :mod:`.taylor` builds a multi-mode PWA model from a
Drake plant by Taylor expansion at operating points; :mod:`.meshcat` records Meshcat scenes
to standalone HTML and draws segments and arrows.
"""

from .meshcat import (add_arrow, add_segment, draw_arrow, draw_segment, frame_xz_view,
                      record_to_html, segment_pose)
from .systems import (ClosedLoop, MPCController, OperatingPoint, PiecewiseAffinePlant,
                      PiecewiseLinearController, build_closed_loop)
from .taylor import check_partition, taylor_pwa

__all__ = [
    "ClosedLoop", "MPCController", "OperatingPoint", "PiecewiseAffinePlant",
    "PiecewiseLinearController", "add_arrow", "add_segment", "build_closed_loop",
    "check_partition", "draw_arrow", "draw_segment", "frame_xz_view", "record_to_html",
    "segment_pose", "taylor_pwa",
]
