"""The experiments of the paper and beyond, one module each; each returns a frozen result.

* :mod:`.cartpole` — Section V-A: SDP2 = LQR on Drake's cart-pole, recovery regions on the
  nonlinear plant, a multi-mode Taylor PWA, Meshcat recording.
* :mod:`.four_cell` — Section V-B: SDP1-SDP4 on the 4-cell system from x0 = [-4, -5].
* :mod:`.contact_walls` — SDP2* and the other cell-bounded methods on the spring wall and
  the pendulum and wall, against the no-contact LQR.
* :mod:`.box_valkyrie` — the box Valkyrie's experiments: Section V-C push recovery on the
  contact plant (:mod:`.box_valkyrie.recovery`), its SDP2* time per solver, and the
  certified vs measured push envelopes (:mod:`.box_valkyrie.push_envelope`, with the model
  limit of :mod:`.model_limit`).
* :mod:`.progress` — the heartbeat and progress bars of the long runs, Drake's log lines
  counted.
* :mod:`.pwa_controller` — Section IV: the PWA controller of the BMIs (29) against SDP2*.
* :mod:`.synthesis_scaling` — offline SDP2 time against modes, states and inputs, per
  solver back end, on a certifiable family.
* :mod:`.mpc_baseline` — the PL and PWA laws, certified MPC and MIQP MPC side by side
  (:mod:`.comparison`, :mod:`pwaqr_drake.mpc`), also through the box Valkyrie's push
  experiment; :mod:`.mpc_vs_sdp` — the same and the online time, closed-loop cost and
  fig. 4 sections in full (:mod:`.mpc_sections`; ``benchmarks/mpc_vs_sdp.py``).
* :mod:`.lcs_benchmarks` — the complementarity benchmarks of the ``cdesign`` repository:
  our PL laws beside the published contact-aware laws, certified side by side.
* :mod:`.sweep` — the fig. 4 sweep: the SDP controller of least closed-loop cost from each
  initial state of a grid, on any executor.

:mod:`.registry` holds the one table of benchmark systems (systems, costs, bounds, initial
states). Every experiment (:data:`.contract.MODULES`) has ``run(out_dir, size) -> <frozen
result>`` and ``rows(result) -> list of`` :class:`~.report.Row` (:mod:`.contract`);
:mod:`pwaqr_drake.reproduce` iterates some of them, and the scripts of ``benchmarks/`` are
command lines over these modules that write the results as JSON (:func:`to_json`).
"""

from .baselines import free_mode_lqr
from .registry import BenchmarkSystem, benchmark_systems
from .report import Row
from .serialize import to_json, write_json

__all__ = ["BenchmarkSystem", "Row", "benchmark_systems", "free_mode_lqr", "to_json",
           "write_json"]
