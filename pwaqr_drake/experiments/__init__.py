"""The experiments of the paper and beyond, one module each; each returns a frozen result.

* :mod:`.cartpole` — Section V-A: SDP2 = LQR on Drake's cart-pole, recovery regions on the
  nonlinear plant, a multi-mode Taylor PWA, Meshcat recording.
* :mod:`.four_cell` — Section V-B: SDP1-SDP4 on the 4-cell system from x0 = [-4, -5].
* :mod:`.contact_walls` — SDP2* and the other cell-bounded methods on the spring wall and
  the pendulum and wall, against the no-contact LQR.
* :mod:`.box_valkyrie` — Section V-C: push recovery on the contact plant.
* :mod:`.push_envelope` — the box Valkyrie's certified vs measured push envelopes: the
  feet-only bound, the best no-contact controller, the contact controller, per layout.
* :mod:`.pwa_controller` — Section IV: the PWA controller of the BMIs (29) against SDP2*.
* :mod:`.synthesis_scaling` — offline SDP2 time against modes, states and inputs, per
  solver back end, on a certifiable family.
* :mod:`.comparison` — the PL and PWA laws, certified MPC and MIQP MPC side by side
  (:mod:`pwaqr_drake.mpc`), also through the box Valkyrie's push experiment.
* :mod:`.sweep` — the fig. 4 sweep: the SDP controller of least closed-loop cost from each
  initial state of a grid, on any executor.

The modules but :mod:`.comparison` and :mod:`.sweep` have ``run(...) -> <Result>``;
:mod:`pwaqr_drake.reproduce` turns the results into its report table and the scripts of
``benchmarks/`` write them as JSON (:func:`to_json`).
"""

from .baselines import free_mode_lqr
from .serialize import to_json, write_json

__all__ = ["free_mode_lqr", "to_json", "write_json"]
