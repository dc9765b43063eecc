"""The "box Valkyrie" of Section V-C (figs. 6-8): multi-contact push recovery.

A point-mass body (the centre of mass, CoM) and four massless, velocity-controlled limbs
(left foot, right foot, left hand, right hand) move in the x-z plane. The floor is z = 0, the
walls are x = -wall_x and x = +wall_x. Each limb touches one surface: the feet the floor, the
left hand the left wall, the right hand the right wall. The contact model is fig. 8: a limb
out of contact is one point p; in contact it splits into a non-penetrating point p1 on the
surface and a penetrating point p2, and the surface pushes the body with ``k (p1 - p2)``.

The package (derivation in ``docs/box_valkyrie.md``):

* :mod:`.layout` — :class:`BoxValkyrieParameters`, the state names, the named views
  :data:`PlantState`, :data:`PwaState`, :data:`LimbVelocities`, the equilibrium and the maps
  between the plant's 20 absolute states and the PWA model's 12 relative ones;
* :mod:`.model` — :func:`make_system`, the 4-mode PWA model (1) for synthesis, its cost,
  its slabs and the limb speed limit as input bounds (:func:`input_bounds`), and what it
  says of a push (:func:`feet_only_bound`, :func:`speed_limit`, :func:`no_contact_system`,
  the costs the push envelopes try: :func:`push_costs`);
* :mod:`.plant` — :class:`BoxValkyriePlant`, the contact rules as a Drake ``LeafSystem``
  (:func:`plant_step`), and :func:`build_push_recovery`, the closed-loop Diagram;
* :mod:`.meshcat` — :class:`BoxValkyrieVisualizer` and the fig. 6-like stills.

Its experiments are :mod:`pwaqr_drake.experiments.box_valkyrie`.

Why 12 PWA states and not 20 (``docs/box_valkyrie.md``, "Why 12 PWA states, not 20"). A sticking
contact point p1 is conserved: as a state it is a unit row of ``A`` with a zero row of ``B``,
an uncontrollable eigenvalue 1. The feet's p1 are therefore parameters (the paper keeps the
feet at their equilibrium points) and only the foot displacement ``d = p2 - p1`` is a state.
The same holds for the height of a hand's contact point on its wall: any state that
determines it makes each hand-contact mode unstabilizable, and with both hands on the walls
there are two such directions, which no single-slab S-procedure condition (20) can cover
(its ``F' F`` has rank 1). The hand heights are thus not PWA states: the wall sees the hand
only through its penetration (x) and its tangential displacement ``dz`` (the friction force).
"""

from .layout import (EVENT_NAMES, FEET, HANDS, LAYOUTS, LIMBS, MODE_NAMES, NUM_INPUTS,
                     NUM_PLANT_STATES,
                     NUM_STATES, UNCOVERED_EVENTS, BoxValkyrieParameters, LimbVelocities,
                     PlantState, PwaState, equilibrium, from_pwa_state, input_names,
                     limb_points, plant_state, plant_state_names, push_direction, push_state,
                     state_map, state_names, to_pwa_state)
from .meshcat import BoxValkyrieVisualizer, add_static_scene, save_pose_sequence
from .model import (FOOT_SHEAR_WEIGHT, cell_inequalities, cone_gaps, cost_matrices,
                    domain_inequalities, feet_only_bound, input_bounds, make_system,
                    mode_dynamics, no_contact_system, penetration_slabs, push_costs, speed_limit)
from .plant import (LIMB_SPEED_TOLERANCE, BoxValkyriePlant, build_push_recovery,
                    implied_inputs, plant_step)

__all__ = [
    "BoxValkyrieParameters", "BoxValkyriePlant", "BoxValkyrieVisualizer", "EVENT_NAMES",
    "FEET", "FOOT_SHEAR_WEIGHT", "HANDS", "LAYOUTS", "LIMBS", "LIMB_SPEED_TOLERANCE",
    "LimbVelocities", "MODE_NAMES",
    "NUM_INPUTS", "NUM_PLANT_STATES", "NUM_STATES", "PlantState", "PwaState",
    "UNCOVERED_EVENTS", "add_static_scene", "build_push_recovery", "cell_inequalities",
    "cone_gaps",
    "cost_matrices", "domain_inequalities", "equilibrium", "feet_only_bound", "from_pwa_state",
    "implied_inputs", "input_bounds", "input_names", "limb_points", "make_system",
    "mode_dynamics", "no_contact_system", "penetration_slabs", "plant_state",
    "plant_state_names", "plant_step", "push_costs", "push_direction", "push_state",
    "save_pose_sequence", "speed_limit", "state_map", "state_names", "to_pwa_state",
]
