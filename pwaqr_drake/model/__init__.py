"""The model floor: PWA systems (1) on polyhedral cells and what is computed on them alone.

:mod:`.pwa` holds :class:`PiecewiseAffineSystem`; :mod:`.polyhedra` the cells' membership and
constructors; :mod:`.cover` the exact cover and overlap checks of a partition; :mod:`.cells`
the LPs on cells (bounding boxes, slabs (9), one-step reachability); :mod:`.quadratic` the
least value of a quadratic on a cell; :mod:`.control` the PWA control laws and the DARE LQR;
:mod:`.invariant` constraint sets as polytopes and the maximal invariant set of a linear loop;
:mod:`.tighten` the planning margins; :mod:`.fingerprint` the digest that ties a result to its problem data; :mod:`.simulation`
the closed-loop simulator. Nothing here solves an SDP.
"""

from .cells import (Slab, automatic_slabs, bounding_box, cell_region, column_scale, maximize,
                    normalized_rows, polyhedron_scale, reachable_transitions, support,
                    validate_slabs)
from .control import LinearQuadraticRegulator, PiecewiseAffineControlLaw, lqr
from .cover import cover_scale, overlaps, uncovered_pieces, uncovered_point
from .fingerprint import Fingerprint, check_result, digest
from .invariant import bounds_polyhedron, checked_polyhedron, maximal_invariant_set
from .polyhedra import (PolyhedronStack, box, cell_from_geq, contains, halfspaces, inscribed_ball,
                        membership_slack, violated_rows, whole_space)
from .pwa import OUTSIDE, PiecewiseAffineSystem
from .quadratic import QuadraticMinimum, least_value
from .simulation import Trajectory, check_steps, simulate_closed_loop
from .tighten import implicit_equalities, planning_cells, tighten

__all__ = [
    "OUTSIDE", "Fingerprint", "LinearQuadraticRegulator", "PiecewiseAffineControlLaw",
    "PiecewiseAffineSystem", "PolyhedronStack", "QuadraticMinimum", "Slab", "Trajectory",
    "automatic_slabs", "bounding_box", "bounds_polyhedron", "box", "cell_from_geq", "cell_region",
    "check_result", "check_steps", "checked_polyhedron", "column_scale", "contains", "cover_scale",
    "digest", "halfspaces", "implicit_equalities", "inscribed_ball", "least_value", "lqr", "maximal_invariant_set",
    "maximize", "membership_slack", "normalized_rows", "overlaps", "planning_cells",
    "polyhedron_scale",
    "reachable_transitions", "simulate_closed_loop", "support", "tighten", "uncovered_pieces",
    "uncovered_point", "validate_slabs", "violated_rows", "whole_space",
]
