"""The base records: a compact ``repr`` for the frozen result dataclasses, and the one solve status.

Results hold arrays, tuples of per-mode matrices and nested results; the dataclass default
``repr`` prints every matrix and the default ``==`` raises on arrays. Result classes are
declared ``@dataclass(frozen=True, eq=False, repr=False)`` (identity equality) and inherit
:class:`CompactRepr`, whose ``repr`` names each field with its type and shape only.
:class:`SolveStatus` is the status of every solve the package reports.
"""

import dataclasses
import enum

import numpy as np


def _summary(value) -> str:
    if isinstance(value, np.ndarray):
        return f"array{value.shape}"
    if isinstance(value, (tuple, list)):
        if value and all(isinstance(v, np.ndarray) for v in value):
            return f"({len(value)} arrays of shape {value[0].shape})"
        if len(value) <= 4 and all(isinstance(v, (int, float, str, bool)) for v in value):
            return repr(tuple(value))
        return f"({len(value)} items)"
    if isinstance(value, dict):
        return f"{{{len(value)} entries}}"
    if dataclasses.is_dataclass(value) or hasattr(value, "__dict__"):
        return f"{type(value).__name__}(...)"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class CompactRepr:
    """Mixin: ``ClassName(field=<short summary>, ...)`` without array contents."""

    def __repr__(self) -> str:
        fields = ", ".join(f"{f.name}={_summary(getattr(self, f.name))}"
                           for f in dataclasses.fields(self) if f.repr)
        return f"{type(self).__name__}({fields})"



class SolveStatus(enum.Enum):
    """The outcome of a solve, the one status type of the package.

    Every solver's own status (Drake's ``SolutionResult``, Clarabel's ``SolverStatus``,
    SCIP's, Gurobi's, DAQP's flags, HiGHS's codes) is translated into one of these where it is
    read; a solver's own text is kept only as a note for the reader, never compared.

    Members
    -------
    OPTIMAL
        Solved, and the answer passed its re-check (for an MIQP: optimal to its gap).
    SUBOPTIMAL
        A feasible answer that is not proven optimal (a limit hit, a sub-problem undecided).
    INFEASIBLE
        Proven infeasible (the proof re-checked where the caller asks for one).
    UNBOUNDED
        The objective is unbounded below on a nonempty set.
    UNRESOLVED
        No answer and no verdict (a solver limit, a numerical failure, an inaccurate
        solution): never read as infeasible or as safe.
    """

    OPTIMAL = "optimal"
    SUBOPTIMAL = "suboptimal"
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    UNRESOLVED = "unresolved"

    def __str__(self) -> str:
        return self.value
