"""Choosing and configuring Drake's SDP solvers.

Clarabel is the default. Its default tolerances (1e-8) leave the SDP2 gain about 2e-4
away from the DARE gain on the cart-pole (NOTES.md); we tighten them to 1e-10. SCS and
CSDP are selectable, MOSEK when a license is present.
"""

from dataclasses import dataclass

from pydrake.solvers import (ClarabelSolver, CsdpSolver, MosekSolver, ScsSolver,
                             SolverOptions)

from .errors import MethodError

_SOLVERS = {
    "clarabel": ClarabelSolver,
    "scs": ScsSolver,
    "csdp": CsdpSolver,
    "mosek": MosekSolver,
}

#: Options applied unless the caller overrides them (per solver, Drake option names).
DEFAULT_OPTIONS = {
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10,
                 "tol_ktratio": 1e-8, "max_iter": 500},
    "scs": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 50000},
    "csdp": {},
    "mosek": {},
}


def solver_names():
    """The names accepted by :func:`make_solver`."""
    return tuple(_SOLVERS)


def make_solver(name=None):
    """Return ``(name, solver)`` for a solver name (``None`` means ``"clarabel"``).

    Raises
    ------
    MethodError
        Unknown name, or the solver is not built into this Drake or not licensed.
    """
    key = "clarabel" if name is None else str(name).lower()
    if key not in _SOLVERS:
        raise MethodError(f"unknown solver {name!r}; choose one of {', '.join(_SOLVERS)}")
    solver = _SOLVERS[key]()
    if not solver.available():
        raise MethodError(f"solver {key!r} is not available in this build of Drake")
    if not solver.enabled():
        raise MethodError(f"solver {key!r} is not enabled (for MOSEK: no license found)")
    return key, solver


def make_options(name, solver, overrides=None):
    """``SolverOptions`` holding :data:`DEFAULT_OPTIONS` for ``name`` updated by ``overrides``."""
    options = SolverOptions()
    merged = dict(DEFAULT_OPTIONS[name])
    merged.update(overrides or {})
    for key, value in merged.items():
        options.SetOption(solver.id(), key, value)
    return options


@dataclass(frozen=True)
class SolveReport:
    """What the solver said.

    Attributes
    ----------
    solver : str
    solution_result : str
        Drake's ``SolutionResult`` name, e.g. ``"kSolutionFound"``.
    status : str
        The solver's own status (Clarabel's ``Solved``/``AlmostSolved``..., SCS's code, ...).
    build_time, solve_time : float
        Seconds spent building the program and inside ``Solve``.
    """

    solver: str
    solution_result: str
    status: str
    build_time: float
    solve_time: float

    @property
    def solved(self):
        """True when Drake reports ``kSolutionFound`` (which includes Clarabel's
        ``AlmostSolved`` and SCS's "solved inaccurate": see ``status``)."""
        return self.solution_result == "kSolutionFound"


def solver_status(result):
    """The solver-specific status of a ``MathematicalProgramResult`` as text."""
    details = result.get_solver_details()
    for attribute in ("status", "scs_status", "solution_status", "return_code"):
        if hasattr(details, attribute):
            return f"{attribute}={getattr(details, attribute)}"
    return "unknown"
