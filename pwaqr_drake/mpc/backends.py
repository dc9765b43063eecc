"""The mixed-integer back ends of :class:`~pwaqr_drake.mpc.hybrid.HybridMPC` and the order in
which ``solver="auto"`` tries them.

The back ends (:class:`~pwaqr_drake.mpc.options.MIQPSolver`): the branch and bound of
:mod:`pwaqr_drake.mpc.branch_and_bound` (always available; one Drake QP per node with Clarabel
or OSQP), SCIP through ``pyscipopt`` (the optional ``mpc`` extra), Gurobi through ``gurobipy``
(the pip wheel carries a size-limited licence; a full licence is picked up as usual), and MOSEK
through Drake when licensed. ``"auto"`` takes the first of :data:`AUTO_ORDER` that is
installed and licensed for the model (:func:`start_backend`), and the MPC says which ran.
Every back end gets the time limit and relative gap of the MPC's
:class:`~pwaqr_drake.mpc.options.MPCOptions`; a solve stopped by a limit with a plan in hand
returns it as ``SUBOPTIMAL`` with the proven gap.

Each back end is built as ``Backend(miqp, settings)`` from the
:class:`~pwaqr_drake.mpc.miqp.ModeMIQP` and the :class:`~pwaqr_drake.mpc.options.MPCOptions`
and has ``solve(miqp, x0, guess) -> (status, note, gap, values)``: the
:class:`~pwaqr_drake.records.SolveStatus` (``OPTIMAL`` when the solver proved the plan
optimal, ``SUBOPTIMAL`` for a plan stopped by a limit, ``INFEASIBLE`` only when the solver
proved it, else ``UNRESOLVED``), the solver's own status text (a note for the reader), the
proven relative gap of the plan's objective in the program
(:meth:`~pwaqr_drake.mpc.miqp.ModeMIQP.objective`, NaN when no bound is known; SCIP's and
Gurobi's from their proven dual bounds), and ``values``, a function from an array of the MIQP's decision
variables to their values in the plan (None without a plan). ``guess`` (None, or the warm start that
:meth:`~pwaqr_drake.mpc.hybrid.HybridMPC.solve` builds from ``initial_plan``: a value for every
decision variable by its id, and the plan's ``"cost"``) is used by SCIP and Gurobi.
"""

import itertools
from typing import Protocol

import numpy as np
from pydrake.solvers import MosekSolver, SolutionResult, SolverOptions
from pydrake.symbolic import Variable

from ..errors import MethodError
from ..records import SolveStatus
from .branch_and_bound import ModeBranchAndBound
from .miqp import ModeMIQP
from .options import Formulation, MIQPSolver, MPCOptions

__all__ = ["AUTO_ORDER", "Backend", "make_backend", "proven_gap", "start_backend"]

#: The order in which ``solver="auto"`` tries the back ends.
AUTO_ORDER = (MIQPSolver.GUROBI, MIQPSolver.SCIP, MIQPSolver.BNB)
#: SCIP's status names (``Model.getStatus``) that are a verdict; "gaplimit" is the requested
#: proof (optimal to within limits/gap). Any other name is a limit or a failure.
_SCIP_STATUS = {"optimal": SolveStatus.OPTIMAL, "gaplimit": SolveStatus.OPTIMAL,
                "infeasible": SolveStatus.INFEASIBLE}
#: Gurobi's error code for a model beyond its size-limited (pip wheel) licence.
_GUROBI_SIZE_LIMIT = 10010


class Backend(Protocol):
    """What every back end provides (module docstring)."""

    def solve(self, miqp: ModeMIQP, x0: np.ndarray, guess: dict | None) -> tuple:
        """``(status, note, gap, values)`` of one solve from ``x0``.

        Parameters
        ----------
        miqp : ModeMIQP
        x0 : (n,) ndarray
            The initial state.
        guess : dict or None
            The warm start (module docstring); None: none.
        """


class _Mosek:
    """MOSEK through Drake's ``Solve``."""

    def __init__(self, miqp: ModeMIQP, settings: MPCOptions) -> None:
        self.instance = MosekSolver()
        if not (self.instance.available() and self.instance.enabled()):
            raise MethodError("MPC solver 'mosek' is not available or not licensed here")
        self.solver_options = SolverOptions()
        defaults = {"MSK_DPAR_OPTIMIZER_MAX_TIME": settings.time_limit,
                    "MSK_DPAR_MIO_TOL_REL_GAP": settings.gap}
        for key, value in {**defaults, **(settings.solver_options or {})}.items():
            self.solver_options.SetOption(self.instance.id(), key, value)

    def solve(self, miqp, x0, guess):
        result = self.instance.Solve(miqp.program, None, self.solver_options)
        outcome = result.get_solution_result()
        if not result.is_success():
            return (SolveStatus.INFEASIBLE if outcome == SolutionResult.kInfeasibleConstraints
                    else SolveStatus.UNRESOLVED), outcome.name, np.nan, None
        return SolveStatus.OPTIMAL, outcome.name, 0.0, result.GetSolution


def _flat_rows(prog):
    """The linear constraints of ``prog`` as ``(coefficients, variables, lower, upper)`` rows."""
    for binding in prog.linear_constraints() + prog.linear_equality_constraints():
        A = binding.evaluator().GetDenseA()
        lower, upper = binding.evaluator().lower_bound(), binding.evaluator().upper_bound()
        for row, lo, hi in zip(A, lower, upper):
            if np.any(row):
                yield row, binding.variables(), lo, hi


class _CopiedModel:
    """Shared bookkeeping of the back ends that copy the Drake program into their own model."""

    def __init__(self, miqp):
        self.variables = miqp.program.decision_variables()
        self.index = {v.get_id(): k for k, v in enumerate(self.variables)}
        self.binary = [v.get_type() == Variable.Type.BINARY for v in self.variables]

    def columns_of(self, variables):
        return [self.columns[self.index[v.get_id()]] for v in variables]

    def values(self, flat):
        def values(variables):
            return flat[[self.index[v.get_id()] for v in np.ravel(variables)]]
        return values

    def start_values(self, guess):
        """``(column index, value)`` of a full start built by :meth:`HybridMPC.solve`."""
        return [(k, guess[v.get_id()]) for k, v in enumerate(self.variables)
                if v.get_id() in guess]


class _Scip(_CopiedModel):
    """SCIP through ``pyscipopt``: the Drake program is copied into a SCIP model once.

    SCIP's objective is linear, so the quadratic costs become one epigraph variable
    ``t >= sum 0.5 v' H v + b' v``; ``x_0`` is changed through its variable bounds. SCIP has
    no time limit of its own and reports a gap stop as ``"gaplimit"``: both are set here
    and a stopped solve with a plan is returned as usable.
    """

    def __init__(self, miqp: ModeMIQP, settings: MPCOptions) -> None:
        try:
            import pyscipopt
        except ImportError as error:
            raise MethodError("MPC solver 'scip' needs pyscipopt: pip install "
                              "'pwaqr-drake[mpc]'") from error
        super().__init__(miqp)
        prog = miqp.program
        model = pyscipopt.Model()
        model.hideOutput()
        defaults = {"limits/time": settings.time_limit, "limits/gap": settings.gap}
        for key, value in {**defaults, **(settings.solver_options or {})}.items():
            try:
                model.setParam(key, value)
            except KeyError as error:
                raise MethodError(f"unknown SCIP parameter {key!r}") from error
        self.columns = [model.addVar(name=f"v{k}", lb=None, ub=None,
                                     vtype="B" if binary else "C")
                        for k, binary in enumerate(self.binary)]
        for row, variables, lo, hi in _flat_rows(prog):
            expression = pyscipopt.quicksum(a * c for a, c in zip(row, self.columns_of(variables))
                                            if a != 0.0)
            if lo == hi:
                model.addCons(expression == lo)
                continue
            if np.isfinite(lo):
                model.addCons(expression >= lo)
            if np.isfinite(hi):
                model.addCons(expression <= hi)
        epigraph = model.addVar(name="t", lb=None, ub=None)
        quadratic = pyscipopt.Expr()
        for binding in prog.quadratic_costs():
            H, b = binding.evaluator().Q(), binding.evaluator().b()
            cols = self.columns_of(binding.variables())
            for r, c in itertools.product(range(len(cols)), repeat=2):
                if H[r, c] != 0.0:
                    quadratic += 0.5 * H[r, c] * cols[r] * cols[c]
            quadratic += pyscipopt.quicksum(bi * c for bi, c in zip(b, cols) if bi != 0.0)
            quadratic += binding.evaluator().c()
        model.addCons(quadratic <= epigraph)
        model.setObjective(epigraph, "minimize")
        self.model, self.epigraph = model, epigraph
        self.initial = self.columns_of(miqp.x[0])
        self.first = self.columns_of(miqp.delta[0])

    def solve(self, miqp, x0, guess):
        model = self.model
        model.freeTransform()
        # x_0 as fixed in the program: in its normalized units (mpc/miqp.py).
        fixed = [b.evaluator().lower_bound() for b in (miqp.initial, miqp.first_mode)]
        for column, value in zip(self.initial + self.first, np.concatenate(fixed)):
            model.chgVarLb(column, value)
            model.chgVarUb(column, value)
        if guess is not None:
            # A complete solution (SCIP keeps only feasible ones, and partial ones pile up in
            # a bounded storage across solves). The epigraph takes the plan's cost.
            start = model.createSol()
            for k, value in self.start_values(guess):
                model.setSolVal(start, self.columns[k], value)
            model.setSolVal(start, self.epigraph, guess["cost"] * (1 + 1e-9) + 1e-9)
            model.addSol(start, free=True)
        try:
            model.optimize()
        except Exception as error:  # pyscipopt raises a bare Exception for SCIP errors
            # SoPlex occasionally fails on an LP relaxation ("error in LP solver"); the solve
            # is then repeated once from the untransformed model without the warm start, and
            # a second failure is reported as a status (no plan), not raised.
            if "LP solver" not in str(error):
                raise
            model.freeTransform()
            try:
                model.optimize()
            except Exception as again:
                if "LP solver" not in str(again):
                    raise
                return SolveStatus.UNRESOLVED, "lperror", np.nan, None
        note = model.getStatus()
        status = _SCIP_STATUS.get(note)
        if model.getNSols() == 0:
            return (SolveStatus.INFEASIBLE if status is SolveStatus.INFEASIBLE
                    else SolveStatus.UNRESOLVED), note, np.nan, None
        best = model.getBestSol()
        flat = np.array([best[c] for c in self.columns])
        values = self.values(flat)
        # The gap against the program's objective at the plan (not SCIP's epigraph variable,
        # which meets its row only to SCIP's absolute feasibility tolerance).
        return (SolveStatus.OPTIMAL if status is SolveStatus.OPTIMAL else SolveStatus.SUBOPTIMAL,
                note, proven_gap(miqp.objective(values), model.getDualbound()), values)


class _Gurobi(_CopiedModel):
    """Gurobi through ``gurobipy``: the Drake program is copied into a Gurobi model once
    (quadratic objective, linear constraints); ``x_0`` is changed through variable bounds.

    In the convex hull ``x_k = sum_i xi_ki`` (``0 < k < N``) and, with split inputs,
    ``u_k = sum_i upsilon_ki``: Gurobi gets these as expressions instead of variables, which
    keeps more models within the pip wheel's size-limited licence (the pendulum and wall at
    N = 20: 164 variables instead of 222).
    """

    def __init__(self, miqp: ModeMIQP, settings: MPCOptions) -> None:
        try:
            import gurobipy
        except ImportError as error:
            raise MethodError("MPC solver 'gurobi' needs gurobipy: pip install gurobipy (its "
                              "wheel carries a size-limited licence)") from error
        super().__init__(miqp)
        self.gurobipy = gurobipy
        try:
            environment = gurobipy.Env(empty=True)
            environment.setParam("OutputFlag", 0)
            environment.start()
            model = gurobipy.Model(env=environment)
        except gurobipy.GurobiError as error:
            raise MethodError(f"Gurobi refused to start (licence?): {error}") from error
        defaults = {"TimeLimit": settings.time_limit, "MIPGap": settings.gap}
        for key, value in {**defaults, **(settings.solver_options or {})}.items():
            try:
                model.setParam(key, value)
            except gurobipy.GurobiError as error:
                raise MethodError(f"unknown or bad Gurobi parameter {key!r}: {error}") from error
        infinity = gurobipy.GRB.INFINITY
        aliases = self._aliases(miqp)
        self.columns = [None if k in aliases else
                        model.addVar(lb=-infinity, ub=infinity,
                                     vtype=gurobipy.GRB.BINARY if binary
                                     else gurobipy.GRB.CONTINUOUS)
                        for k, binary in enumerate(self.binary)]
        for k, parts in aliases.items():
            self.columns[k] = gurobipy.quicksum(self.columns[p] for p in parts)
        self.variables_only = [c for c in self.columns if isinstance(c, gurobipy.Var)]
        for row, variables, lo, hi in _flat_rows(miqp.program):
            nonzero = np.flatnonzero(row)
            cols = self.columns_of(variables)
            expression = gurobipy.quicksum(row[k] * cols[k] for k in nonzero)
            if lo == hi:
                model.addLConstr(expression, gurobipy.GRB.EQUAL, lo)
                continue
            if np.isfinite(lo):
                model.addLConstr(expression, gurobipy.GRB.GREATER_EQUAL, lo)
            if np.isfinite(hi):
                model.addLConstr(expression, gurobipy.GRB.LESS_EQUAL, hi)
        objective = gurobipy.QuadExpr()
        for binding in miqp.program.quadratic_costs():
            H, b = binding.evaluator().Q(), binding.evaluator().b()
            cols = self.columns_of(binding.variables())
            objective += gurobipy.quicksum(0.5 * H[r, c] * cols[r] * cols[c]
                                           for r, c in zip(*np.nonzero(H)))
            objective += gurobipy.quicksum(b[k] * cols[k] for k in np.flatnonzero(b))
            objective += binding.evaluator().c()
        model.setObjective(objective, gurobipy.GRB.MINIMIZE)
        self.model = model
        self.initial = self.columns_of(miqp.x[0])
        self.first = self.columns_of(miqp.delta[0])

    def _aliases(self, miqp):
        """``{index of x_k or u_k: indices of its per-mode copies}`` (class docstring)."""
        if miqp.formulation is not Formulation.CONVEX_HULL:
            return {}
        pairs = [(miqp.x[k], miqp.xi[k]) for k in range(1, miqp.horizon)]
        if miqp.split_inputs:
            pairs += [(miqp.u[k], miqp.upsilon[k]) for k in range(miqp.horizon)]
        return {self.index[whole[d].get_id()]: [self.index[copy[d].get_id()] for copy in copies]
                for whole, copies in pairs for d in range(len(whole))}

    def solve(self, miqp, x0, guess):
        GRB = self.gurobipy.GRB
        # x_0 as fixed in the program: in its normalized units (mpc/miqp.py).
        fixed = [b.evaluator().lower_bound() for b in (miqp.initial, miqp.first_mode)]
        for column, value in zip(self.initial + self.first, np.concatenate(fixed)):
            column.LB = column.UB = value
        for column in self.variables_only:
            column.Start = GRB.UNDEFINED
        if guess is not None:
            for k, value in self.start_values(guess):
                if isinstance(self.columns[k], self.gurobipy.Var):
                    self.columns[k].Start = value
        try:
            self.model.optimize()
        except self.gurobipy.GurobiError as error:
            if error.errno == _GUROBI_SIZE_LIMIT:
                raise MethodError(
                    f"Gurobi's size-limited licence (the pip wheel's) refuses this MIQP "
                    f"({len(self.variables_only)} variables, horizon {miqp.horizon}): {error}. "
                    "Use a full Gurobi licence or another solver ('scip', 'bnb')") from error
            raise
        names = {getattr(GRB, name): name for name in ("OPTIMAL", "TIME_LIMIT", "INFEASIBLE",
                                                       "INF_OR_UNBD", "NODE_LIMIT",
                                                       "SUBOPTIMAL", "INTERRUPTED", "NUMERIC")}
        note = names.get(self.model.Status, str(self.model.Status)).lower()
        if self.model.SolCount == 0:
            return (SolveStatus.INFEASIBLE if self.model.Status == GRB.INFEASIBLE
                    else SolveStatus.UNRESOLVED), note, np.nan, None
        flat = np.array([column.X if isinstance(column, self.gurobipy.Var) else column.getValue()
                         for column in self.columns])
        values = self.values(flat)
        return (SolveStatus.OPTIMAL if self.model.Status == GRB.OPTIMAL
                else SolveStatus.SUBOPTIMAL), note, proven_gap(
                    miqp.objective(values), float(self.model.ObjBound)), values


def proven_gap(objective: float, bound: float) -> float:
    """The relative gap ``(objective - bound) / |objective|`` of a back end's plan whose
    program objective is ``objective`` (:meth:`~pwaqr_drake.mpc.miqp.ModeMIQP.objective`)
    and whose proven lower bound is ``bound`` (0 when the bound is not below the objective;
    NaN when the bound is not finite).

    Parameters
    ----------
    objective : float
    bound : float
    """
    if not (np.isfinite(objective) and np.isfinite(bound)):
        return np.nan
    return max(0.0, objective - bound) / max(abs(objective), 1e-300)


def make_backend(miqp: ModeMIQP, settings: MPCOptions, solver: MIQPSolver) -> Backend:
    """The back end ``solver`` (not ``AUTO``) of ``miqp``, with the limits and
    ``solver_options`` of ``settings``.

    Parameters
    ----------
    miqp : ModeMIQP
    settings : MPCOptions
    solver : MIQPSolver

    Raises
    ------
    MethodError
        The solver is not installed or not licensed, or an option is unknown.
    """
    return {MIQPSolver.BNB: ModeBranchAndBound, MIQPSolver.SCIP: _Scip,
            MIQPSolver.GUROBI: _Gurobi, MIQPSolver.MOSEK: _Mosek}[solver](miqp, settings)


def start_backend(miqp: ModeMIQP, settings: MPCOptions, candidates: list,
                  notes: list) -> tuple:
    """The first of ``candidates`` (popped from the front) that starts for ``miqp``.

    Parameters
    ----------
    miqp : ModeMIQP
    settings : MPCOptions
        ``solver`` (``"auto"`` falls back to the next candidate), limits, ``solver_options``.
    candidates : list of MIQPSolver
        The back ends still to try: :data:`AUTO_ORDER` for ``"auto"``, else the one asked for.
    notes : list of str
        Why earlier back ends were dropped; the skipped ones are appended.

    Returns
    -------
    name : MIQPSolver
    backend : Backend
        With ``solve(miqp, x0, guess)`` (module docstring).
    note : str
        The notes joined: why this back end ran rather than an earlier one.

    Raises
    ------
    MethodError
        The back end asked for explicitly does not start, or (``"auto"``) none does.
    """
    fallback = settings.solver is MIQPSolver.AUTO
    while candidates:
        name = candidates.pop(0)
        try:
            backend = make_backend(miqp, settings, name)
        except MethodError as error:
            if not fallback:
                raise
            notes.append(f"{name} skipped: {error}")
            continue
        return name, backend, "; ".join(notes)
    raise MethodError("no MIQP back end could start: " + "; ".join(notes))
