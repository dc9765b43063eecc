"""The Drake floor: the PWA model and its controllers as Drake Systems, and the tools around them.

:mod:`.systems` wraps a PWA system, a PWA law and an MPC as Drake ``LeafSystem`` objects;
:mod:`.closed_loop` wires a plant and a controller into a closed loop (:class:`ClosedLoop`);
:mod:`.taylor` builds a multi-mode PWA model from a Drake plant by Taylor expansion at
operating points; :mod:`.meshcat` records Meshcat scenes to standalone HTML and draws
segments and arrows.
"""

from .closed_loop import ClosedLoop, build_closed_loop, controller_ports
from .meshcat import (add_arrow, add_segment, draw_arrow, draw_segment, frame_xz_view,
                      record_to_html, segment_pose)
from .systems import (MPCController, OperatingPoint, PiecewiseAffinePlant,
                      PiecewiseLinearController, as_period, as_vector)
from .taylor import Discretization, check_partition, taylor_pwa

__all__ = [
    "ClosedLoop", "Discretization", "MPCController", "OperatingPoint", "PiecewiseAffinePlant",
    "PiecewiseLinearController", "add_arrow", "add_segment", "as_period", "as_vector",
    "build_closed_loop", "check_partition", "controller_ports", "draw_arrow", "draw_segment",
    "frame_xz_view", "record_to_html", "segment_pose", "taylor_pwa",
]
