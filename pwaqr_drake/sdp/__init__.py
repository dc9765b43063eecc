"""The SDP floor: block LMIs over Drake's ``MathematicalProgram`` and the solvers that take them.

:mod:`.lmi` builds affine block matrices of matrix variables (the LMIs of Sections III-IV);
:mod:`.conic` hands a program to Clarabel's conic interface directly; :mod:`.solvers` names
the back ends, their default options and the report of each solve. Nothing here knows what a
PWA system is.
"""

from .conic import (ConicProblem, ConicResult, ConicSolverDetails, UnsupportedProgramError,
                    clarabel_settings, default_threads, solve_conic, to_conic)
from .lmi import AffineBlockMatrix, MatrixVariable, dual_matrix
from .solvers import (PassRecord, PypiClarabelSolver, SolveReport, make_options, make_solver,
                      solver_names, solver_status)

__all__ = [
    "AffineBlockMatrix", "ConicProblem", "ConicResult", "ConicSolverDetails", "MatrixVariable",
    "PassRecord", "PypiClarabelSolver", "SolveReport", "UnsupportedProgramError",
    "clarabel_settings", "default_threads", "dual_matrix", "make_options", "make_solver",
    "solve_conic", "solver_names", "solver_status", "to_conic",
]
