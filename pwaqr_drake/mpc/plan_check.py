"""The check of a plan before it is called feasible: stepped with the system's own matrices.

A back end's plan (Gurobi's, SCIP's, the branch and bound's) is a candidate only: its
inputs are re-simulated from ``x_0`` with the modes' ``A, B, c`` and every row of its
sequence (:meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows`: the start cell, the stage
cells, the inputs, the terminal polytope and level) is checked by the package's one
membership rule (:func:`~pwaqr_drake.model.polyhedra.contains`) at the solvers' relative
tolerance :data:`PLAN_TOLERANCE`, with the plan's largest state (or input) as the size of
its rounding (at least the problem's own unit, the median facet distance of its state set
and input set, so that a plan converging to the origin is judged in the problem's unit). So a
plan that meets its cells only to a solver's absolute ``1e-6`` in a
system written in micro-units (``x = 1e-6 z``) is refused, as is one in any unit that
misses a row by more than a relative ``1e-7``.
"""

import numpy as np

from ..model.cells import normalized_rows
from ..model.polyhedra import contains, state_norm
from .problem import MPCProblem

__all__ = ["PLAN_TOLERANCE", "input_unit", "plan_violations", "problem_unit"]

#: The relative slack of a plan's rows (the accuracy the back ends are asked for).
PLAN_TOLERANCE = 1e-7


def plan_violations(problem: MPCProblem, x0: np.ndarray, inputs: np.ndarray, modes,
                    piece: int = 0, tolerance: float = PLAN_TOLERANCE) -> list:
    """What the plan ``(inputs, modes)`` from ``x0`` violates, as sentences (empty: none).

    Parameters
    ----------
    problem : MPCProblem
    x0 : (n,) ndarray
    inputs : (N, m) ndarray
    modes : sequence of N int
    piece : int
        The terminal piece of the plan.
    tolerance : float
        The relative slack (:data:`PLAN_TOLERANCE`).
    """
    rows = problem.rows(tuple(int(i) for i in modes) + (int(piece),))
    states = [np.asarray(x0, dtype=float)]
    for (A, B, c), u in zip(rows.dynamics, inputs):
        states.append(A @ states[-1] + B @ u + c)
    # The rounding's size: the plan's largest state, and at least the problem's own unit
    # (the median facet distance of its state set): a plan converging to the origin is
    # judged in the problem's unit, not in its own vanishing one.
    size = max(float(np.max(state_norm(np.array(states)))), problem_unit(problem))
    size_u = float(np.max(state_norm(np.asarray(inputs, dtype=float)), initial=0.0))
    size_u = max(size_u, input_unit(problem))
    problems = []
    if not np.all(np.isfinite(states)):
        return ["the re-simulated plan is not finite"]
    checks = [("x_0", states[0], rows.start, size)]
    checks += [(f"x_{k + 1}", states[k + 1], cell, size) for k, cell in enumerate(rows.stages)]
    checks += [(f"u_{k}", u, rows.inputs, size_u) for k, u in enumerate(inputs)]
    checks.append((f"x_{rows.horizon}", states[-1], rows.terminal, size))
    for name, value, (H, h), scale in checks:
        if len(h) and not contains(H, h, value, tolerance, scale):
            worst = float(np.max((H @ value - h) / np.maximum(np.linalg.norm(H, axis=1), 1e-300)))
            problems.append(f"{name} misses its rows by {worst:.3g} (normalized; the plan's "
                            f"scale is {scale:.3g})")
    level = rows.piece.level
    if level is not None:
        value = rows.piece.value(states[-1])
        if not value <= level + tolerance * abs(level):
            problems.append(f"V(x_N) = {value:.9g} exceeds the terminal level {level:.9g}")
    return problems


def _unit(H, h) -> float:
    """The median nonzero facet distance of ``{H x <= h}`` (0 when every facet passes
    through the origin, or there is none)."""
    rows = normalized_rows(H, h)
    distances = np.abs(rows[1][rows[1] != 0]) if rows is not None else np.zeros(0)
    return float(np.median(distances)) if len(distances) else 0.0


def problem_unit(problem: MPCProblem) -> float:
    """The length unit of a problem's states: that of its state set ``X`` (0 without one).

    Parameters
    ----------
    problem : MPCProblem
    """
    return _unit(*problem.state_set)


def input_unit(problem: MPCProblem) -> float:
    """The unit of its inputs: that of ``U`` (0 without bounds).

    Parameters
    ----------
    problem : MPCProblem
    """
    return _unit(*problem.inputs)
