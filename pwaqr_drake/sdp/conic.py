"""A Drake ``MathematicalProgram`` in conic standard form, solved by the PyPI Clarabel.

The Clarabel inside the drake wheel factors its KKT systems with ``qdldl`` (one thread, not
supernodal) and does not accept ``direct_solve_method``. The PyPI ``clarabel`` package has
the supernodal, multithreaded ``faer`` back end: on the SDP2 of a 4-mode, 12-state family
(the same problem after chordal decomposition, the same iterates) an iteration takes
about 0.75 s instead of 9.6 s on a 2-core machine. So the LMIs stay built as Drake
programs (:mod:`pwaqr_drake.sdp.lmi`) and this module hands them to that package:

    minimize    1/2 x' P x + q' x
    subject to  A x + s = b,   s in K,

with ``K`` a product of Clarabel's zero, nonnegative, second-order and PSD-triangle
cones. Every binding of the program becomes a run of rows, so the primal values and the
dual values of each binding can be read back in Drake's conventions: a
:class:`ConicResult` answers ``GetSolution``, ``GetDualSolution``,
``get_solution_result``, ``is_success``, ``get_optimal_cost`` and
``get_solver_details`` as a ``MathematicalProgramResult`` does.

Supported: linear and (convex) quadratic costs; linear, linear-equality and bounding-box
constraints; linear matrix inequalities; PSD constraints on variable matrices; Lorentz
and rotated Lorentz cones. Anything else (integer variables, generic nonlinear
constraints or costs) raises :class:`UnsupportedProgramError` naming it, never a silent
drop.

PSD cones use Clarabel's ``svec``: the upper triangle column by column (equivalently the
lower triangle row by row) with the off-diagonal entries scaled by ``sqrt(2)``, so that
``<X, Y> = svec(X)' svec(Y)``. Dual matrices come back as Drake returns them for an LMI:
the lower triangle stacked column by column (see :func:`pwaqr_drake.sdp.lmi.dual_matrix`).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram, SolutionResult, SolverId

from ..errors import MethodError, OptionError
from ..validation import integer, real


class UnsupportedProgramError(MethodError):
    """The program holds a cost, constraint or variable type the conic form cannot hold."""


def _svec_indices(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row and column of each ``svec`` entry (the upper triangle column by column) and its
    scaling (``sqrt(2)`` off the diagonal)."""
    lower_rows, lower_cols = np.tril_indices(n)   # row by row, so transposed: by columns
    rows, cols = lower_cols, lower_rows
    return rows, cols, np.where(rows == cols, 1.0, np.sqrt(2.0))


@dataclass(frozen=True, eq=False)
class _Rows:
    """Where one binding sits in the stacked rows, and how to map its dual back."""

    start: int
    stop: int
    kind: str                 # "lmi", "psd", "linear", "lorentz", "rotated"
    signs: np.ndarray | None = None   # linear: +1 lower-bound row, -1 upper, 0 equality
    targets: np.ndarray | None = None  # linear: the constraint row each stacked row bounds
    size: int = 0             # lmi/psd: matrix size; linear: number of constraint rows


@dataclass(eq=False)
class ConicProblem:
    """``min 1/2 x'Px + q'x + constant  s.t.  A x + s = b, s in cones`` for a program.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix
        Upper triangle of the quadratic cost (Clarabel's convention).
    q, b : ndarray
    A : scipy.sparse.csc_matrix
    cones : list
        Clarabel cone objects, in row order.
    constant : float
        Constant term of the costs.
    rows : dict
        ``{binding: [_Rows, ...]}`` for every constraint binding.
    index : dict
        ``{variable id: column}`` of the program's decision variables.
    """

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    cones: list
    constant: float
    rows: dict = field(default_factory=dict)
    index: dict = field(default_factory=dict)

    @property
    def num_variables(self) -> int:
        return self.q.shape[0]


class _Builder:
    """Stacks constraint rows as COO triplets; rows of one cone kind are grouped."""

    def __init__(self, prog: MathematicalProgram):
        self.index = {v.get_id(): k for k, v in enumerate(prog.decision_variables())}
        self.num_variables = prog.num_vars()
        # (entries, rhs, binding, rows-info, cone size) per cone kind, stacked in that order.
        self.blocks = {"zero": [], "nonneg": [], "soc": [], "psd": []}

    def columns(self, variables) -> np.ndarray:
        return np.array([self.index[v.get_id()] for v in np.ravel(variables)], dtype=int)

    def add(self, kind, A_rows: sp.coo_matrix, rhs: np.ndarray, binding=None, info=None,
            cone_size=None):
        self.blocks[kind].append((A_rows, np.asarray(rhs, dtype=float), binding, info,
                                  cone_size))


def _linear_rows(builder, binding, A_dense_or_sparse, lower, upper, columns):
    """``lower <= A x <= upper`` as zero-cone rows (equal bounds) and nonnegative rows."""
    A = sp.csr_matrix(A_dense_or_sparse)
    num = A.shape[0]
    equal = np.isfinite(lower) & np.isfinite(upper) & (lower == upper)
    pieces = []
    if np.any(equal):
        rows = np.flatnonzero(equal)
        pieces.append(("zero", rows, A[rows], upper[rows], np.zeros(len(rows))))
    up = np.flatnonzero(~equal & np.isfinite(upper))
    if len(up):
        pieces.append(("nonneg", up, A[up], upper[up], -np.ones(len(up))))
    lo = np.flatnonzero(~equal & np.isfinite(lower))
    if len(lo):
        pieces.append(("nonneg", lo, -A[lo], -lower[lo], np.ones(len(lo))))
    for kind, targets, rows, rhs, signs in pieces:
        rows = rows.tocoo()
        mapped = sp.coo_matrix((rows.data, (rows.row, columns[rows.col])),
                               shape=(rows.shape[0], builder.num_variables))
        builder.add(kind, mapped, rhs, binding,
                    dict(kind="linear", signs=signs, targets=targets, size=num))


def _matrix_rows(builder, columns, coefficients, constant, n):
    """Rows ``b - A x = svec(constant + sum_k x_k coefficients[k])`` of a PSD cone."""
    rows, cols, scale = _svec_indices(n)
    values = coefficients[:, rows, cols] * scale       # (k, numel)
    rhs = constant[rows, cols] * scale
    entry, variable = np.nonzero(values.T)
    entries = sp.coo_matrix((-values.T[entry, variable], (entry, columns[variable])),
                            shape=(len(rows), builder.num_variables))
    return entries, rhs


def _refuse_others(every, supported, what):
    """Raise :class:`UnsupportedProgramError` naming the types of ``every`` binding that is
    not in ``supported``."""
    if len(every) != len(supported):
        known = set(supported)
        kinds = sorted({type(b.evaluator()).__name__ for b in every if b not in known})
        raise UnsupportedProgramError(f"the conic back end cannot hold {what} of type "
                                      + ", ".join(kinds))


def to_conic(prog: MathematicalProgram) -> ConicProblem:
    """The conic standard form of ``prog`` (module docstring).

    Parameters
    ----------
    prog : MathematicalProgram

    Raises
    ------
    UnsupportedProgramError
        For integer or binary variables and for any cost or constraint type outside the
        supported list, naming it.
    """
    import clarabel

    from pydrake.symbolic import Variable

    for v in prog.decision_variables():
        if v.get_type() != Variable.Type.CONTINUOUS:
            raise UnsupportedProgramError(
                f"variable {v.get_name()} is {v.get_type().name}: the conic back end solves "
                "continuous programs only (use a mixed-integer solver)")
    _refuse_others(prog.GetAllConstraints(), (
        *prog.linear_equality_constraints(), *prog.linear_constraints(),
        *prog.bounding_box_constraints(), *prog.linear_matrix_inequality_constraints(),
        *prog.positive_semidefinite_constraints(), *prog.lorentz_cone_constraints(),
        *prog.rotated_lorentz_cone_constraints()), "constraints")
    _refuse_others(prog.GetAllCosts(), (*prog.linear_costs(), *prog.quadratic_costs()), "costs")

    builder = _Builder(prog)
    num = builder.num_variables
    q = np.zeros(num)
    P = sp.coo_matrix((num, num))
    constant = 0.0
    for binding in prog.linear_costs():
        columns = builder.columns(binding.variables())
        np.add.at(q, columns, binding.evaluator().a())
        constant += binding.evaluator().b()
    for binding in prog.quadratic_costs():
        cost = binding.evaluator()
        if not cost.is_convex():
            raise UnsupportedProgramError("a quadratic cost is not convex")
        columns = builder.columns(binding.variables())
        Q = sp.coo_matrix(cost.Q())
        P = P + sp.coo_matrix((Q.data, (columns[Q.row], columns[Q.col])), shape=(num, num))
        np.add.at(q, columns, cost.b())
        constant += cost.c()

    for binding in (list(prog.linear_equality_constraints()) + list(prog.linear_constraints())):
        evaluator = binding.evaluator()
        _linear_rows(builder, binding, evaluator.get_sparse_A(), evaluator.lower_bound(),
                     evaluator.upper_bound(), builder.columns(binding.variables()))
    for binding in prog.bounding_box_constraints():
        evaluator = binding.evaluator()
        columns = builder.columns(binding.variables())
        _linear_rows(builder, binding, sp.identity(len(columns)), evaluator.lower_bound(),
                     evaluator.upper_bound(), columns)
    for binding in prog.linear_matrix_inequality_constraints():
        F = np.asarray(binding.evaluator().F())
        n = F.shape[1]
        entries, rhs = _matrix_rows(builder, builder.columns(binding.variables()), F[1:], F[0], n)
        builder.add("psd", entries, rhs, binding, dict(kind="lmi", size=n), cone_size=n)
    for binding in prog.positive_semidefinite_constraints():
        n = binding.evaluator().matrix_rows()
        columns = builder.columns(binding.variables())   # the matrix, column by column
        # s = svec(X): b = 0, A = -(selection scaled by svec)
        rows, cols, scale = _svec_indices(n)
        entries = sp.coo_matrix((-scale, (np.arange(len(rows)), columns[rows + n * cols])),
                                shape=(len(rows), num))
        builder.add("psd", entries, np.zeros(len(rows)), binding, dict(kind="psd", size=n),
                    cone_size=n)
    for kind, bindings in (("lorentz", prog.lorentz_cone_constraints()),
                           ("rotated", prog.rotated_lorentz_cone_constraints())):
        for binding in bindings:
            evaluator = binding.evaluator()
            A = sp.coo_matrix(evaluator.A())
            z_const = np.asarray(evaluator.b(), dtype=float)
            if kind == "rotated":
                # z0 z1 >= |z2:|^2, z0, z1 >= 0  <=>  (z0 + z1, z0 - z1, 2 z2:) in the SOC
                T = np.zeros((len(z_const), len(z_const)))
                T[0, :2], T[1, :2] = (1.0, 1.0), (1.0, -1.0)
                T[2:, 2:] = 2.0 * np.eye(len(z_const) - 2)
                A, z_const = sp.coo_matrix(T @ A.toarray()), T @ z_const
            columns = builder.columns(binding.variables())
            # s = A x + b in the cone: rows -A, rhs b
            entries = sp.coo_matrix((-A.data, (A.row, columns[A.col])), shape=(A.shape[0], num))
            builder.add("soc", entries, z_const, binding, dict(kind=kind, size=A.shape[0]),
                        cone_size=A.shape[0])

    cones, blocks, rhs, rows = [], [], [], {}
    offset = 0
    for kind in ("zero", "nonneg", "soc", "psd"):
        for entries, b, binding, info, cone_size in builder.blocks[kind]:
            count = entries.shape[0]
            blocks.append(entries)
            rhs.append(b)
            if kind == "zero":
                cones.append(clarabel.ZeroConeT(count))
            elif kind == "nonneg":
                cones.append(clarabel.NonnegativeConeT(count))
            elif kind == "soc":
                cones.append(clarabel.SecondOrderConeT(cone_size))
            else:
                cones.append(clarabel.PSDTriangleConeT(cone_size))
            if binding is not None:
                entry = _Rows(start=offset, stop=offset + count, **info)
                rows.setdefault(binding, []).append(entry)
            offset += count
    A = (sp.vstack(blocks, format="csc") if blocks else sp.csc_matrix((0, num)))
    P = sp.triu(P + P.T, format="csc") * 0.5 if P.nnz else sp.csc_matrix((num, num))
    return ConicProblem(P=P, q=q, A=A, b=np.concatenate(rhs) if rhs else np.zeros(0),
                        cones=cones, constant=constant, rows=rows, index=builder.index)


_STATUS = {
    "Solved": SolutionResult.kSolutionFound,
    # Drake's own Clarabel maps AlmostSolved to kSolutionFound too; callers judge such a
    # point by its certificate and can read the status from the solver details.
    "AlmostSolved": SolutionResult.kSolutionFound,
    "PrimalInfeasible": SolutionResult.kInfeasibleConstraints,
    "AlmostPrimalInfeasible": SolutionResult.kInfeasibleConstraints,
    "DualInfeasible": SolutionResult.kDualInfeasible,
    "AlmostDualInfeasible": SolutionResult.kDualInfeasible,
    "MaxIterations": SolutionResult.kIterationLimit,
    "MaxTime": SolutionResult.kIterationLimit,
}


@dataclass(frozen=True)
class ConicSolverDetails:
    """What Clarabel said: ``status`` as its own name (``"Solved"``, ``"AlmostSolved"``...)."""

    status: str
    iterations: int
    solve_time: float
    primal_objective: float
    dual_objective: float
    primal_residual: float
    dual_residual: float


class ConicResult:
    """A solve of :func:`solve_conic`, read as a Drake ``MathematicalProgramResult``.

    Parameters
    ----------
    problem : ConicProblem
    solution : clarabel.DefaultSolution
    solver_id : SolverId
    """

    def __init__(self, problem, solution, solver_id):
        self._index = problem.index
        self._problem = problem
        self._x = np.asarray(solution.x, dtype=float)
        self._z = np.asarray(solution.z, dtype=float)
        status = str(solution.status)
        self._details = ConicSolverDetails(
            status=status, iterations=int(solution.iterations),
            solve_time=float(solution.solve_time), primal_objective=float(solution.obj_val),
            dual_objective=float(solution.obj_val_dual), primal_residual=float(solution.r_prim),
            dual_residual=float(solution.r_dual))
        self._result = _STATUS.get(status, SolutionResult.kSolverSpecificError)
        self._cost = float(solution.obj_val) + problem.constant
        self._solver_id = solver_id

    def get_solution_result(self) -> SolutionResult:
        return self._result

    def is_success(self) -> bool:
        return self._result == SolutionResult.kSolutionFound

    def get_optimal_cost(self) -> float:
        return self._cost

    def get_solver_details(self) -> ConicSolverDetails:
        return self._details

    def get_solver_id(self) -> SolverId:
        return self._solver_id

    def get_x_val(self) -> np.ndarray:
        return self._x.copy()

    def GetSolution(self, variables=None):
        """Values of a variable or an array of variables (all of them when omitted).

        Parameters
        ----------
        variables : Variable or array of Variable, optional
        """
        if variables is None:
            return self._x.copy()
        if hasattr(variables, "get_id"):
            return float(self._x[self._index[variables.get_id()]])
        variables = np.asarray(variables, dtype=object)
        flat = np.array([self._x[self._index[v.get_id()]] for v in variables.ravel()])
        return flat.reshape(variables.shape)

    def GetDualSolution(self, binding) -> np.ndarray:
        """The dual of a constraint binding in Drake's conventions: for an LMI or a PSD
        constraint the lower triangle of the (PSD) dual matrix column by column; for
        ``lower <= A x <= upper`` one value per row, positive when the lower bound binds
        and negative when the upper bound does (the derivative of the optimal cost with
        respect to the bound).

        Parameters
        ----------
        binding : Binding
        """
        if binding not in self._problem.rows:
            raise ValueError("the binding is not a constraint of this program")
        parts = self._problem.rows[binding]
        first = parts[0]
        if first.kind in ("lmi", "psd"):
            n = first.size
            rows, cols, scale = _svec_indices(n)
            Z = np.zeros((n, n))
            Z[rows, cols] = self._z[first.start:first.stop] / scale
            Z = Z + np.triu(Z, 1).T
            lower_rows, lower_cols = np.tril_indices(n)
            order = np.lexsort((lower_rows, lower_cols))
            return Z[lower_rows[order], lower_cols[order]]
        if first.kind == "linear":
            dual = np.zeros(first.size)
            for part in parts:
                z = self._z[part.start:part.stop]
                # equality rows: the derivative of the cost with respect to the bound is -z
                signs = np.where(part.signs == 0, -1.0, part.signs)
                np.add.at(dual, part.targets, signs * z)
            return dual
        return self._z[first.start:first.stop].copy()


def default_threads() -> int:
    """The cores this process may run on (Clarabel's ``max_threads``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


#: Settings applied unless overridden: ``faer`` and all cores (module docstring).
BASE_SETTINGS = {"direct_solve_method": "faer", "verbose": False}


def clarabel_settings(settings: dict):
    """``clarabel.DefaultSettings`` with ``settings`` applied, each checked first.

    A boolean setting takes a bool or 0/1 (Drake's ``SolverOptions`` stores booleans as
    integers), an integer one a non-negative integer, a real one a non-negative real (``inf``
    allowed, as for ``time_limit``), a string one a string; Clarabel itself checks the
    values of its string settings when the solver is built.

    Parameters
    ----------
    settings : dict

    Raises
    ------
    OptionError
        An unknown setting name (the message lists the valid ones) or a value of the wrong
        type or sign.
    """
    import clarabel

    options = clarabel.DefaultSettings()
    valid = sorted(name for name in dir(options) if not name.startswith("_") and
                   not callable(getattr(options, name)))
    for key, value in settings.items():
        what = f"Clarabel setting {key!r}"
        if key not in valid:
            raise OptionError(f"unknown Clarabel setting {key!r}; valid settings: "
                              f"{', '.join(valid)}")
        current = getattr(options, key)
        if isinstance(current, bool):
            value = (bool(value) if isinstance(value, (bool, np.bool_))
                     else bool(integer(value, what, minimum=0, maximum=1)))
        elif isinstance(current, int):
            value = integer(value, what, minimum=0)
        elif isinstance(current, float):
            value = real(value, what, lower=0.0, allow_inf=True)
        elif isinstance(current, str) and not isinstance(value, str):
            raise OptionError(f"{what} must be a string; got {value!r}")
        try:
            setattr(options, key, value)
        except (TypeError, ValueError, OverflowError) as error:
            raise OptionError(f"{what}: {error}") from None
    return options


def solve_conic(prog: MathematicalProgram, settings: dict | None = None,
                progress=None) -> ConicResult:
    """Solve ``prog`` with the PyPI Clarabel.

    Parameters
    ----------
    prog : MathematicalProgram
    settings : dict, optional
        Clarabel setting names and values (``tol_gap_abs``, ``max_iter``,
        ``direct_solve_method``, ``max_threads``, ...) over :data:`BASE_SETTINGS`.
    progress : callable, optional
        Called with ``(iteration, seconds)`` after every interior-point iteration.

    Raises
    ------
    UnsupportedProgramError
        See :func:`to_conic`.
    OptionError
        A bad setting (:func:`clarabel_settings`).
    """
    import clarabel

    problem = to_conic(prog)
    options = clarabel_settings(dict(BASE_SETTINGS, max_threads=default_threads(),
                                     **(settings or {})))
    try:
        solver = clarabel.DefaultSolver(problem.P, problem.q, problem.A, problem.b,
                                        problem.cones, options)
    except Exception as error:  # Clarabel's own check of its string settings
        if "settings" not in str(error).lower():
            raise
        raise OptionError(f"Clarabel refused its settings: {error}") from None
    if progress is not None:
        start = time.perf_counter()
        count = [0]

        def callback(_info):
            count[0] += 1
            progress(count[0], time.perf_counter() - start)
            return False

        solver.set_termination_callback(callback)
    solution = solver.solve()
    return ConicResult(problem, solution, SolverId("clarabel"))
