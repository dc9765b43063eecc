"""What every MPC of the package returns and offers online: :class:`MPCSolution` and the
receding-horizon protocol :class:`RecedingHorizon`.

:class:`~pwaqr_drake.mpc.hybrid.HybridMPC` and :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`
are thin online shells around an :class:`~pwaqr_drake.mpc.problem.MPCProblem`; both meet
:class:`RecedingHorizon`, so that a caller (:class:`~pwaqr_drake.drake.systems.MPCController`,
the experiments) uses either without asking which it has. Every solve is an
:class:`MPCSolution` with a :class:`~pwaqr_drake.records.SolveStatus`.
"""

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from ..model.pwa import PiecewiseAffineSystem
from ..records import CompactRepr, SolveStatus
from .options import MIQPSolver

__all__ = ["MPCSolution", "MPCSolveError", "RecedingHorizon"]


class MPCSolveError(RuntimeError):
    """A control step of an MPC returned no plan (infeasible, or a solver limit hit)."""


@dataclass(frozen=True, eq=False, repr=False)
class MPCSolution(CompactRepr):
    """One solve of an MPC problem from ``x0``.

    Attributes
    ----------
    x0 : ndarray, shape (n,)
    inputs : ndarray, shape (N, m)
        The plan's inputs; ``inputs[0]`` is the receding-horizon control (NaN without a plan).
    states : ndarray, shape (N + 1, n)
        The plan re-simulated with its modes from ``x0``.
    modes : ndarray of int, shape (N,)
        ``s_0 .. s_{N-1}`` (``s_0`` the plant's mode of ``x0``; -1 without a plan).
    cost : float
        The cost of the returned plan, re-evaluated from ``inputs`` and ``modes`` (stage
        costs of (12) plus the terminal piece's ``V(x_N)``); NaN without a plan.
    status : SolveStatus
        ``OPTIMAL`` (proven optimal: to the MIQP's gap, or every sequence decided),
        ``SUBOPTIMAL`` (a feasible plan, not proven optimal: a limit hit, or a sequence
        left undecided), ``INFEASIBLE`` (proven: no plan exists) or ``UNRESOLVED`` (no plan
        and no verdict).
    solve_time : float
        Wall-clock seconds of the whole online step.
    terminal_piece : int
        The terminal piece of ``x_N`` (index into the problem's pieces; -1 without a plan).
    gap : float
        The proven relative gap ``(cost - lower bound) / |cost|`` (hybrid MPC: the back
        end's proven bound mapped to the original units against the re-evaluated cost, at
        most the MIQP's gap when optimal; certified MPC: 0 when optimal; NaN when
        no bound is known).
    solver : MIQPSolver or None
        The MIQP back end that ran (None for the enumeration of certified MPC).
    solver_note : str
        Why that back end ran when it is not the one asked for; empty otherwise.
    solver_status : str
        The solver's own status text (SCIP's, Gurobi's, Drake's), for the reader only.
    shift_feasible : bool
        The terminal law's step from ``x_N`` stays in its piece (so the shifted plan is a
        candidate at the next step); False for a piece without a law.
    sequences : int
        Mode sequences whose first mode is the plant's (certified MPC by enumeration), or the
        full sequences visited (by branch and bound).
    qps : int
        Constrained QPs solved (certified MPC).
    used_shift : bool
        The plan is the shift of the stored plan.
    shift_cost : float
        The shift's cost at ``x0`` (NaN without a feasible shift).
    cones : int
        Clarabel solves (terminal ellipsoid, or a QP DAQP did not decide).
    unresolved : int
        Sequences whose solves gave no confirmed answer (skipped).
    """

    x0: np.ndarray
    inputs: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    cost: float
    status: SolveStatus
    solve_time: float
    terminal_piece: int = -1
    gap: float = np.nan
    solver: MIQPSolver | None = None
    solver_note: str = ""
    solver_status: str = ""
    shift_feasible: bool = False
    sequences: int = 0
    qps: int = 0
    used_shift: bool = False
    shift_cost: float = np.nan
    cones: int = 0
    unresolved: int = 0

    @property
    def success(self) -> bool:
        """A feasible plan was found (``OPTIMAL`` or ``SUBOPTIMAL``)."""
        return self.status in (SolveStatus.OPTIMAL, SolveStatus.SUBOPTIMAL)

    @property
    def optimal(self) -> bool:
        """The plan is proven optimal."""
        return self.status is SolveStatus.OPTIMAL


def no_plan(x0: np.ndarray, horizon: int, num_inputs: int, status: SolveStatus,
            solve_time: float, **record) -> MPCSolution:
    """The :class:`MPCSolution` of a solve without a plan (NaN inputs and states).

    Parameters
    ----------
    x0 : ndarray
    horizon : int
    num_inputs : int
    status : SolveStatus
        ``INFEASIBLE`` or ``UNRESOLVED``.
    solve_time : float
    **record
        The other fields of :class:`MPCSolution`.
    """
    return MPCSolution(x0=x0, inputs=np.full((horizon, num_inputs), np.nan),
                       states=np.full((horizon + 1, len(x0)), np.nan), modes=np.full(horizon, -1),
                       cost=np.nan, status=status, solve_time=solve_time, **record)


@runtime_checkable
class RecedingHorizon(Protocol):
    """The online face of an MPC (:class:`~pwaqr_drake.mpc.hybrid.HybridMPC`,
    :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`)."""

    pwa: PiecewiseAffineSystem

    def solve(self, x0: ArrayLike) -> MPCSolution:
        """The plan from ``x0``, with no stored plan used or changed.

        Parameters
        ----------
        x0 : (n,) array_like
        """

    def solve_receding(self, x: ArrayLike) -> MPCSolution:
        """One receding-horizon step from the measured ``x`` (using and storing the plan).

        Parameters
        ----------
        x : (n,) array_like
        """

    def control(self, x: ArrayLike) -> np.ndarray:
        """The receding-horizon control ``u_0`` at ``x``; raises :class:`MPCSolveError`
        without a plan.

        Parameters
        ----------
        x : (n,) array_like
        """

    def reset(self) -> None:
        """Forget the stored plan."""
