"""The check of a plan before it is called feasible: stepped with the system's own matrices.

A back end's plan (Gurobi's, SCIP's, the branch and bound's) is a candidate only: its
inputs are re-simulated from ``x_0`` with the modes' ``A, B, c`` and every row of its
sequence (:meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows`: the start cell, the stage
cells, the inputs, the terminal polytope and level) is checked by the package's one
membership rule (:func:`~pwaqr_drake.model.polyhedra.contains`) at the solvers' relative
tolerance :data:`PLAN_TOLERANCE`, on the rows in the problem's normalized units
(:mod:`pwaqr_drake.mpc.units`: one power of ten per coordinate), with the plan's largest
normalized state (or input) as the size of its rounding, and at least the normalized state
set's (input set's) median facet distance, so that a plan converging to the origin is judged
in the problem's unit. The re-simulation and the cost stay in the original units; only the
rows are read per coordinate, so that in a state vector mixing micro-units and units of
``1e3`` a row of the small coordinate is judged in that coordinate's unit, not the large
one's. So a plan that meets its cells only to a solver's absolute ``1e-6`` in a system written
in micro-units (``x = 1e-6 z``) is refused, as is one in any unit that misses a row by more
than a relative ``1e-7``.
"""

import numpy as np

from ..model.polyhedra import contains, state_norm
from .problem import MPCProblem
from .units import median_facet_distance, problem_units

__all__ = ["PLAN_TOLERANCE", "plan_violations"]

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
    if not np.all(np.isfinite(states)):
        return ["the re-simulated plan is not finite"]
    # The rows in normalized units (mpc/units.py); the rounding's size is the plan's largest
    # normalized state, and at least the normalized state set's unit: a plan converging to
    # the origin is judged in the problem's unit, not in its own vanishing one.
    units = problem_units(problem)
    z = np.array(states) / units.state
    v = np.asarray(inputs, dtype=float).reshape(len(rows.modes), -1) / units.input
    size = max(float(np.max(state_norm(z))),
               median_facet_distance(*units.state_rows(*problem.state_set)))
    size_v = max(float(np.max(state_norm(v), initial=0.0)),
                 median_facet_distance(*units.input_rows(*problem.inputs)))
    problems = []
    checks = [("x_0", z[0], rows.start, units.state_rows, size)]
    checks += [(f"x_{k + 1}", z[k + 1], cell, units.state_rows, size)
               for k, cell in enumerate(rows.stages)]
    checks += [(f"u_{k}", value, rows.inputs, units.input_rows, size_v)
               for k, value in enumerate(v)]
    checks.append((f"x_{rows.horizon}", z[-1], rows.terminal, units.state_rows, size))
    for name, value, (H, h), normalize, scale in checks:
        H, h = normalize(H, h)
        if len(h) and not contains(H, h, value, tolerance, scale):
            worst = float(np.max((H @ value - h) / np.maximum(np.linalg.norm(H, axis=1), 1e-300)))
            problems.append(f"{name} misses its rows by {worst:.3g} (normalized units; the "
                            f"plan's scale is {scale:.3g})")
    level = rows.piece.level
    if level is not None:
        value = rows.piece.value(states[-1])
        if not value <= level + tolerance * abs(level):
            problems.append(f"V(x_N) = {value:.9g} exceeds the terminal level {level:.9g}")
    return problems

