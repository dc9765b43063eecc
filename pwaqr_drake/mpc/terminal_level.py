"""Where a terminal state's successor must not go, and the level that keeps it out.

The level ``c`` of ``Omega_c = {x : V(x) <= c}`` (:func:`~pwaqr_drake.mpc.terminal.
invariant_level`) must keep the successor ``x+ = (A_i + B_i K_i) x + B_i b_i + c_i`` of
every state of a piece's cell out of three kinds of sets (``docs/math.md``, "Terminal
ingredients"):

* the parts of the domain that no cell covers (a successor there has no mode, and the
  decrease of ``V`` says nothing about it);
* with a planning margin, the strips that the tightened cells leave between them and along
  the domain's boundary (a successor there is in no terminal piece, so the shifted plan of
  the recursive-feasibility argument does not exist);
* the cells ``j`` with ``(i, j)`` outside the transitions the certificate covers.

:func:`forbidden_sets` lists them per cell (the first two are one set difference,
:func:`~pwaqr_drake.model.cover.uncovered_pieces` of the domain minus the pieces' cells);
:func:`entering_level` is the least ``V_i`` over the states of a cell whose successor lies in
one of them (one convex QP each). The sets are taken closed, so a level attained on one is
lowered by the relative :data:`OPEN_MARGIN`: the states at the level itself, and those a plan's
acceptance slack lets through, are excluded.
"""

import numpy as np
from pydrake.geometry.optimization import HPolyhedron

from ..errors import MethodError, SolverFailure
from ..model.cells import cell_region, maximize, normalized_rows, polyhedron_scale
from ..model.cover import uncovered_pieces, uncovered_point
from ..model.polyhedra import contains
from ..model.quadratic import least_value
from ..records import SolveStatus
from .qp import FEASIBILITY_TOLERANCE

__all__ = ["OPEN_MARGIN", "check_local_terminal", "entering_level", "forbidden_sets",
           "has_room"]

#: The relative amount by which a level attained on a closed forbidden set is lowered: ten
#: times the slack with which a plan's terminal value is accepted (``qp.feasible``, relative
#: ``1e-7``), so that no accepted terminal state reaches the forbidden set's least ``V``
#: (with a margin equal to that slack, the 4-cell system's pieces at margin ``1e-3`` were
#: single corners, reached only within the slack, and ``contains`` said True for an empty set).
OPEN_MARGIN = 10 * FEASIBILITY_TOLERANCE


def forbidden_sets(pwa, cells, transitions) -> list:
    """Per cell ``i``, the polyhedra ``(H, h)`` that a successor of a state of ``cells[i]``
    must not enter (module docstring).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    cells : sequence of (H, h)
        The pieces' cells (the planning cells; the plant's cells without a margin).
    transitions : sequence of (int, int) or None
        The pairs ``(i, j)`` the certificate covers; None: all.
    """
    own = [cell_region(pwa, i) for i in range(pwa.num_modes)]
    # The plant's own cells, proven at construction to cover the domain (docs/math.md, "The
    # cells of an LCS cover its domain"), leave no gap: no set difference, no LP.
    proven = pwa.partition and len(cells) == len(own) and all(
        np.array_equal(H, G) and np.array_equal(h, g) for (H, h), (G, g) in zip(cells, own))
    polytopes = [] if proven else [HPolyhedron(H, h) for H, h in cells]
    # A piece whose most interior point lies in a cell by the membership rule is no gap: the
    # set difference's LPs can return a piece of zero width in anisotropic units.
    gaps = [piece for piece in (uncovered_pieces(pwa.domain, polytopes) if polytopes else ())
            if not any(contains(H, h, uncovered_point(pwa.domain, piece)) for H, h in cells)]
    allowed = None if transitions is None else {tuple(pair) for pair in transitions}
    return [gaps + [cell_region(pwa, j) for j in range(pwa.num_modes)
                    if allowed is not None and (i, j) not in allowed]
            for i in range(len(cells))]


def entering_level(quadratic, region, dynamics, law, targets, what: str) -> float:
    """The least ``V`` over the states of ``region`` whose successor under the law lies in
    one of ``targets`` (``inf`` when none does), lowered by :data:`OPEN_MARGIN` when finite.

    Parameters
    ----------
    quadratic : (P, q, r)
    region : (H, h)
    dynamics : (A, B, c)
    law : (K, b)
    targets : sequence of (G, g)
    what : str
        Names the region in a failure.

    Raises
    ------
    SolverFailure
        A QP has no confirmed answer.
    """
    P, q, r = quadratic
    H, h = region
    A, B, c = dynamics
    K, b = law
    closed, offset = A + B @ K, B @ b + c
    level = np.inf
    for k, (G, g) in enumerate(targets):
        minimum = least_value(P, q, r, np.vstack([H, G @ closed]),
                              np.concatenate([h, g - G @ offset]))
        if minimum.status is SolveStatus.INFEASIBLE:
            continue
        if minimum.status is not SolveStatus.OPTIMAL:
            raise SolverFailure(f"the QP of {what}, forbidden set {k}, is {minimum.status}")
        level = min(level, minimum.value - OPEN_MARGIN * abs(minimum.value))
    return float(level)


def has_room(piece) -> bool:
    """Whether a terminal piece holds a state below its level by more than a plan's
    acceptance slack: the least ``V`` over its polytope (a confirmed QP) at most
    ``level (1 - OPEN_MARGIN)``; a piece without a level, whether its polytope is nonempty.

    A piece without room is empty or a point at the slack's scale (the 4-cell system with any
    margin: the least ``V`` of each tightened cell is at its corner nearest the origin, whose
    successor enters the strips around the origin, so the level is below it): plans accepted
    within the slack would end near it and certify states from which no plan exists. A QP
    without a confirmed answer counts as no room (the piece is dropped, which only removes
    plans).

    Parameters
    ----------
    piece : TerminalPiece
    """
    if piece.level is None:
        return maximize(piece.H, piece.h, np.zeros(piece.H.shape[1])) is not None
    minimum = least_value(piece.P, piece.q, piece.r, piece.H, piece.h)
    return (minimum.status is SolveStatus.OPTIMAL
            and minimum.value <= piece.level - OPEN_MARGIN * abs(piece.level))


#: Relative slack of the containment LPs of :func:`check_local_terminal` (the LPs' accuracy,
#: in the region's own unit).
CONTAINMENT_SLACK = 1e-7


def check_local_terminal(local, cells) -> None:
    """Refuse a :class:`~pwaqr_drake.mpc.terminal.LocalTerminal` whose invariant region is not
    inside the piece's planning cell ``cells[local.mode]`` (one LP per row): with a margin, a
    region invariant in the plant's cell has terminal states outside the tightened cell.

    Parameters
    ----------
    local : LocalTerminal
    cells : sequence of (H, h)
        The planning cells, per mode.

    Raises
    ------
    MethodError
        A row of the planning cell is exceeded on the region (build the terminal with
        ``lqr_terminal(..., margin=margin)``).
    """
    H, h = local.region.A(), local.region.b()
    rows = normalized_rows(H, h)
    unit = polyhedron_scale(rows[1]) if rows is not None else 1.0
    for k, (row, bound) in enumerate(zip(*cells[local.mode])):
        top = maximize(H, h, row)
        norm = float(np.linalg.norm(row))
        if top is not None and top > bound + CONTAINMENT_SLACK * (abs(bound) + norm * unit):
            raise MethodError(f"the local terminal's region leaves the planning cell of mode "
                              f"{local.mode} (row {k} reaches {top:.6g} > {bound:.6g}): its "
                              "invariance does not hold in the tightened cells; build it with "
                              "lqr_terminal(..., margin=margin)")
