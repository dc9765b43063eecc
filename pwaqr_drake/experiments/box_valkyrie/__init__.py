"""The box Valkyrie's experiments (Section V-C and beyond), one module each.

* :mod:`.recovery` — Section V-C: SDP2* push recovery on the contact plant against the
  no-contact LQR, a Meshcat recording and stills.
* :mod:`.synthesis_time` — the SDP2* synthesis time per solver and formulation.
* :mod:`.push_envelope` — certified against measured push envelopes per layout: the
  feet-only bound, the model limit (:mod:`pwaqr_drake.experiments.model_limit`), the best
  no-contact controller, the contact controller and the contact-aware certified MPC
  (:mod:`.push_mpc`); the searches: :mod:`.push_search`; the plant runs: :mod:`.push_runs`;
  rows and figure: :mod:`.push_report`.

The robot's model facts (push states, the no-contact system, the costs) live with the
system, in :mod:`pwaqr_drake.systems.box_valkyrie`.
"""
