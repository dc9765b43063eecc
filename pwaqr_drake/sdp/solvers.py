"""Choosing and configuring the SDP solvers.

``"clarabel"`` (the default) is the PyPI ``clarabel`` package with its supernodal,
multithreaded ``faer`` KKT solver, fed by :mod:`pwaqr_drake.sdp.conic` from the same
``MathematicalProgram``; it is 10-15x faster per iteration than the Clarabel built into the
drake wheel (``"drake-clarabel"``, ``qdldl``, one thread) on the SDPs of this package, with
the same iterates. Drake's ``"drake-clarabel"``, ``"scs"``, ``"csdp"`` and ``"mosek"`` (when
licensed) stay selectable by name.

Clarabel's default tolerances (1e-8) leave the SDP2 gain about 2e-4 away from the DARE gain
on the cart-pole; we tighten them (:data:`DEFAULT_OPTIONS`).
"""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.solvers import (ClarabelSolver, CsdpSolver, MosekSolver, ScsSolver, SolverId,
                             SolverOptions)

from ..errors import MethodError


class PypiClarabelSolver:
    """The PyPI Clarabel behind Drake's solver interface (``Solve(prog, guess, options)``).

    The initial guess is ignored (Clarabel starts from its own interior point); options are
    Clarabel's setting names, read from ``SolverOptions`` under :meth:`id`.

    Parameters
    ----------
    progress : optional
    """

    _ID = SolverId("clarabel-pypi")

    @staticmethod
    def id() -> SolverId:
        return PypiClarabelSolver._ID

    @staticmethod
    def available() -> bool:
        try:
            import clarabel  # noqa: F401
        except ImportError:
            return False
        return True

    enabled = available

    def __init__(self, progress=None):
        self.progress = progress

    def Solve(self, prog, initial_guess=None, options=None):
        """Drake's ``SolverInterface.Solve``: ``prog`` in Clarabel's conic form
        (:func:`~pwaqr_drake.sdp.conic.solve_conic`).

        Parameters
        ----------
        prog : MathematicalProgram
        initial_guess : ignored
            Clarabel's interior point method takes no initial guess.
        options : SolverOptions, optional
            Clarabel's settings are read under this solver's id.
        """
        from .conic import solve_conic

        settings = options.options.get(self._ID.name(), {}) if options is not None else {}
        return solve_conic(prog, settings, progress=self.progress)


_SOLVERS = {
    "clarabel": PypiClarabelSolver,
    "drake-clarabel": ClarabelSolver,
    "scs": ScsSolver,
    "csdp": CsdpSolver,
    "mosek": MosekSolver,
}

_CLARABEL_TOLERANCES = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10,
                        "tol_ktratio": 1e-8, "max_iter": 500}

#: Options applied unless the caller overrides them (per solver, that solver's option names).
DEFAULT_OPTIONS = {
    "clarabel": dict(_CLARABEL_TOLERANCES),
    "drake-clarabel": dict(_CLARABEL_TOLERANCES),
    "scs": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 50000},
    "csdp": {},
    "mosek": {},
}


def solver_names():
    """The names accepted by :func:`make_solver`."""
    return tuple(_SOLVERS)


def make_solver(name=None, progress=None):
    """Return ``(name, solver)`` for a solver name (``None`` means ``"clarabel"``).

    ``progress``, a callable taking ``(iteration, seconds)``, is called after every
    iteration by the ``"clarabel"`` back end (Drake's solvers report nothing while they run).

    Parameters
    ----------
    name : str, optional
    progress : optional

    Raises
    ------
    MethodError
        Unknown name, or the solver is not installed, not built into this Drake or not
        licensed.
    """
    key = "clarabel" if name is None else str(name).lower()
    if key not in _SOLVERS:
        raise MethodError(f"unknown solver {name!r}; choose one of {', '.join(_SOLVERS)}")
    solver = PypiClarabelSolver(progress) if key == "clarabel" else _SOLVERS[key]()
    if not solver.available():
        raise MethodError(f"solver {key!r} is not available (for 'clarabel': pip install "
                          "clarabel; for the others: not in this build of Drake)")
    if not solver.enabled():
        raise MethodError(f"solver {key!r} is not enabled (for MOSEK: no license found)")
    return key, solver


def make_options(name, solver, overrides=None):
    """``SolverOptions`` holding :data:`DEFAULT_OPTIONS` for ``name`` updated by ``overrides``.

    Parameters
    ----------
    name : str
    solver : SolverInterface
    overrides : dict, optional
    """
    options = SolverOptions()
    merged = dict(DEFAULT_OPTIONS[name])
    merged.update(overrides or {})
    for key, value in merged.items():
        options.SetOption(solver.id(), key, value)
    return options


@dataclass(frozen=True)
class PassRecord:
    """One solve of a multi-pass synthesis.

    Attributes
    ----------
    kind : str
        ``"first"`` or ``"recentred"`` (:func:`pwaqr_drake.synthesize_pl`).
    scale : float
        The scale ``s`` of ``W' = s W`` tried (first passes only; 1 otherwise).
    solution_result, status : str
        Drake's and the solver's own status.
    iterations : int or None
        Interior-point iterations, when the solver reports them.
    build_time, solve_time : float
        Seconds to build the program and inside ``Solve``.
    """

    kind: str
    scale: float
    solution_result: str
    status: str
    iterations: int | None
    build_time: float
    solve_time: float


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
        Seconds spent building the program and inside ``Solve`` (summed over the passes).
    passes : tuple of PassRecord
        Every solve, in order (empty for a single solve outside the multi-pass pipeline).
    """

    solver: str
    solution_result: str
    status: str
    build_time: float
    solve_time: float
    passes: tuple = ()

    @property
    def solved(self):
        """True when Drake reports ``kSolutionFound`` (which includes Clarabel's
        ``AlmostSolved`` and SCS's "solved inaccurate": see ``status``)."""
        return self.solution_result == "kSolutionFound"


def solver_status(result):
    """The solver-specific status of a ``MathematicalProgramResult`` as text.

    Parameters
    ----------
    result : MathematicalProgramResult
    """
    details = result.get_solver_details()
    for attribute in ("status", "scs_status", "solution_status", "return_code"):
        if hasattr(details, attribute):
            return f"{attribute}={getattr(details, attribute)}"
    return "unknown"
