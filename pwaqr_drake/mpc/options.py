"""The settings of :class:`~pwaqr_drake.mpc.hybrid.HybridMPC`: the MIQP formulation and back
end kinds as enumerations, and the solver settings as one frozen :class:`MPCOptions`.

The enumerations have string values, so the names users write (``formulation="big-M"``,
``solver="scip"``) are accepted and converted to the member; an unknown name raises
:class:`~pwaqr_drake.errors.MethodError` listing the choices.
"""

from dataclasses import dataclass
from enum import Enum

from ..errors import MethodError, OptionError
from ..validation import flag, real, with_overrides

__all__ = ["DEFAULT_GAP", "DEFAULT_TIME_LIMIT", "Formulation", "MIQPSolver", "MPCOptions",
           "NamedEnum", "RelaxationSolver", "choice", "mpc_options"]

#: Seconds a solve may take before it returns its best plan.
DEFAULT_TIME_LIMIT = 30.0
#: Relative gap (upper - lower) / |upper| at which a back end stops and reports ``optimal``.
DEFAULT_GAP = 1e-6


class NamedEnum(str, Enum):
    """An enumeration whose members are their string values: ``str()``, formatting, ``==`` and
    ``hash`` are those of the value, so a member serializes as its name and looks up a
    dictionary keyed by the name (Enum's default hash is that of the member's Python name,
    which breaks ``==``-then-``hash`` for a ``str`` mixin)."""

    def __str__(self) -> str:
        return str.__str__(self)

    def __format__(self, spec: str) -> str:
        return str.__format__(self, spec)

    __hash__ = str.__hash__


class Formulation(NamedEnum):
    """The two mixed-integer formulations of the mode logic
    (:mod:`pwaqr_drake.mpc.hybrid`)."""

    BIG_M = "big-M"
    CONVEX_HULL = "convex-hull"


class MIQPSolver(NamedEnum):
    """The mixed-integer back ends of :class:`~pwaqr_drake.mpc.hybrid.HybridMPC`
    (:mod:`pwaqr_drake.mpc.backends`); ``AUTO`` takes the first of
    :data:`~pwaqr_drake.mpc.backends.AUTO_ORDER` that is installed and licensed."""

    AUTO = "auto"
    BNB = "bnb"
    SCIP = "scip"
    GUROBI = "gurobi"
    MOSEK = "mosek"


class RelaxationSolver(NamedEnum):
    """The QP solvers of the branch-and-bound relaxations (``MIQPSolver.BNB`` only)."""

    CLARABEL = "clarabel"
    OSQP = "osqp"


def choice(kind: type[Enum], value: Enum | str, what: str) -> Enum:
    """``value`` (a member of ``kind`` or its string value) as the member.

    Parameters
    ----------
    kind : type of Enum
    value : Enum or str
    what : str
        What is chosen, for the message.

    Raises
    ------
    MethodError
        ``value`` is neither, naming ``what`` and the choices.
    """
    try:
        return kind(value)
    except ValueError:
        names = ", ".join(member.value for member in kind)
        raise MethodError(f"unknown {what} {value!r}; choose one of {names}") from None


# No arrays: the dataclass repr is short and names the members; identity equality as for
# the package's other settings and results.
@dataclass(frozen=True, eq=False)
class MPCOptions:
    """How :class:`~pwaqr_drake.mpc.hybrid.HybridMPC` solves its MIQP (its problem data are
    the system, horizon, costs, bounds, terminal set and formulation).

    Attributes
    ----------
    solver : MIQPSolver or str
        ``"auto"`` (the default) takes the first of
        :data:`~pwaqr_drake.mpc.backends.AUTO_ORDER` (Gurobi, SCIP, the branch and bound)
        that is installed and licensed; when Gurobi's size-limited licence refuses the model
        at the first solve, the next one takes over. ``"bnb"`` is the branch and bound of
        :mod:`pwaqr_drake.mpc.branch_and_bound` over Drake QPs (always available);
        ``"scip"`` needs ``pyscipopt``, ``"gurobi"`` needs ``gurobipy``.
    relaxation_solver : RelaxationSolver or str
        The QP solver of the branch-and-bound relaxations (``"bnb"`` only).
    time_limit : float
        Seconds per solve (every back end).
    gap : float
        Relative optimality gap in ``[0, 1)`` at which the back end stops.
    warm_start : bool
        In :meth:`~pwaqr_drake.mpc.hybrid.HybridMPC.control`, start SCIP and Gurobi from the
        shifted previous plan.
    solver_options : dict or None
        SCIP parameters (e.g. ``{"limits/nodes": 100}``), Gurobi parameters, Drake options
        for MOSEK, or the branch and bound's ``max_explored_nodes`` and
        ``integrality_tolerance``; they override the limits above. They need an explicit
        ``solver`` (their names are the back end's).

    The string names are converted to the enumeration members.

    Raises
    ------
    MethodError
        An unknown solver or relaxation solver, or ``solver_options`` with ``solver="auto"``.
    OptionError
        ``time_limit`` not a positive number, ``gap`` not in ``[0, 1)``, ``warm_start`` not a
        boolean, ``solver_options`` not a dict.
    """

    solver: MIQPSolver = MIQPSolver.AUTO
    relaxation_solver: RelaxationSolver = RelaxationSolver.CLARABEL
    time_limit: float = DEFAULT_TIME_LIMIT
    gap: float = DEFAULT_GAP
    warm_start: bool = True
    solver_options: dict | None = None

    def __post_init__(self):
        convert = {
            "solver": choice(MIQPSolver, self.solver, "MPC solver"),
            "relaxation_solver": choice(RelaxationSolver, self.relaxation_solver,
                                        "relaxation solver"),
            "time_limit": real(self.time_limit, "time_limit", lower=0.0, strict=True),
            "gap": real(self.gap, "gap", lower=0.0),
            "warm_start": flag(self.warm_start, "warm_start"),
        }
        if convert["gap"] >= 1.0:
            raise OptionError(f"gap must be a real number >= 0 and < 1; got {self.gap!r}")
        if self.solver_options is not None and not isinstance(self.solver_options, dict):
            raise OptionError("solver_options must be a dict of the back end's parameters; "
                              f"got {type(self.solver_options).__name__}")
        if convert["solver"] is MIQPSolver.AUTO and self.solver_options:
            explicit = ", ".join(member.value for member in MIQPSolver
                                 if member is not MIQPSolver.AUTO)
            raise MethodError(f"solver_options {sorted(self.solver_options)} are named by one "
                              f"back end: give solver= (one of {explicit}) with them")
        for name, value in convert.items():
            object.__setattr__(self, name, value)


def mpc_options(options: MPCOptions | None = None, **overrides) -> MPCOptions:
    """``options`` (the defaults when None) with the keyword ``overrides``, fields of
    :class:`MPCOptions`.

    Parameters
    ----------
    options : MPCOptions, optional
    **overrides
        Field values of :class:`MPCOptions`.

    Raises
    ------
    OptionError
        ``options`` is not an :class:`MPCOptions`, an override names no field (the error
        names it), or a value is invalid.
    MethodError
        From :class:`MPCOptions`: an unknown solver name.
    """
    return with_overrides(MPCOptions, options, overrides)
