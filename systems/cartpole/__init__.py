"""The cart-pole of Section V-A, from Drake's bundled ``MultibodyPlant``.

* :mod:`.plant` — the nonlinear plant (``cart_pole.sdf``), its closed loop with a PWA law
  through a zero-order hold, and the Meshcat recording;
* :mod:`.meshcat` — the recording's scene: the rail, its posts, the ground and the camera;
* :mod:`.model` — the paper's constants (Table I, the printed ``A``, ``B``, ``K``), the
  upright linearization (:func:`make_system`) and the multi-mode Taylor PWA
  (:func:`make_taylor_system`).

The recovery-region experiment is :mod:`pwaqr_drake.experiments.cartpole`.
"""

from .model import (CART_MASS, GRAVITY, PAPER_A, PAPER_B, PAPER_K, POLE_LENGTH, POLE_MASS, Q, R,
                    TAYLOR_MODES_PER_SIDE, TAYLOR_SPACING, angle_cell, linearize_upright,
                    make_system, make_taylor_system)
from .meshcat import VIEW_BOX, add_track_scene
from .plant import (FALLEN_ANGLE, SDF_URL, SETTLE_TOLERANCE, SETTLED_HOLD, TIME_STEP,
                    UPRIGHT_INPUT, UPRIGHT_STATE, add_plant, build_nonlinear_closed_loop,
                    has_fallen, make_plant, record_meshcat_html, settling_time,
                    upright_operating_point)

__all__ = [
    "CART_MASS", "FALLEN_ANGLE", "GRAVITY", "PAPER_A", "PAPER_B", "PAPER_K", "POLE_LENGTH",
    "POLE_MASS", "Q", "R", "SDF_URL", "SETTLED_HOLD", "SETTLE_TOLERANCE", "TAYLOR_MODES_PER_SIDE", "TAYLOR_SPACING", "TIME_STEP",
    "UPRIGHT_INPUT", "UPRIGHT_STATE", "VIEW_BOX", "add_plant", "add_track_scene", "angle_cell",
    "build_nonlinear_closed_loop", "has_fallen", "linearize_upright", "make_plant",
    "make_system", "make_taylor_system", "record_meshcat_html", "settling_time",
    "upright_operating_point",
]
