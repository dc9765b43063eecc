"""Robust certified MPC in dual mode: plan the plant into a set it never leaves, then hold the
law that keeps it there.

:class:`DualModeMPC` plans on the nominal model of an :class:`~pwaqr_drake.model.uncertainty.
UncertainPWA` with the rows of every planned state moved in by the error tube (:mod:`.tube`,
with or without the state-dependent bound), and asks of the last planned state that the
*plant* lands in the plant-side terminal set ``T`` (:func:`~.plant_invariant.plant_invariant`:
robustly invariant for the plant itself under ``u = K x``, every model of the set and every
disturbance). Online:

* the first step plans at the horizon ``N`` from the measured state;
* each later step re-plans at one step less than the last plan had left, from the measured
  state, with that plan's tail (its inputs after the first, in its modes) as the incumbent: the
  tail is feasible whatever model and disturbance acted (``docs/math.md``, "Robust certified
  MPC: the plant-side terminal set", Claim R5), so a step without a plan cannot happen;
* once the plant is in ``T`` (by the membership rule) or the last planned input has been
  applied, the terminal law ``u = K x`` is applied for as long as the plant stays in ``T``
  (every plant of the set does); a state outside it is a new push, planned for at ``N``.

So at most ``N`` planned steps follow a push, and from then on ``T``'s invariance keeps every
row of its cell on every plant of the set. The certified region is the feasible set of the
horizon-``N`` problem (:meth:`DualModeMPC.feasible_set`), and ``T`` itself.
"""

import time

import numpy as np
from numpy.typing import ArrayLike
from pydrake.geometry.optimization import HPolyhedron

from ..errors import ShapeError
from ..model.fingerprint import Fingerprint
from ..model.polyhedra import MEMBERSHIP_TOLERANCE, contains
from ..model.tighten import planning_cells
from ..model.uncertainty import UncertainPWA
from ..records import SolveStatus
from ..validation import integer
from .certified import CertifiedMPC
from .feasible_set import MPCFeasibleSet
from .first_step import FirstStep
from .plant_invariant import plant_invariant
from .problem import input_rows
from .robust import robust_tube
from .sequence_search import SequenceSearch
from .solution import MPCSolution, MPCSolveError
from .tube import ErrorBound, TubeTightening

__all__ = ["DualModeMPC"]

#: After a plan's last step and in the terminal phase the plant counts as in ``T`` within this
#: relative slack of the membership rule (the plans' acceptance is at ``1e-7``); beyond it the
#: plant has left ``T``, which no plant of the set does, so a new push is planned for at ``N``.
REENTRY_TOLERANCE = 1e-6


class DualModeMPC:
    """Robust certified MPC with the plant-side terminal set (module docstring); it meets
    :class:`~.solution.RecedingHorizon`.

    Parameters
    ----------
    uncertain : UncertainPWA
        The plant's set; its nominal system is the planning model.
    K : array_like, shape (m, n)
        The terminal law ``u = K x`` of ``terminal_mode``.
    P : array_like, shape (n, n)
        The terminal cost ``x'P x`` of the plans, decreasing by the stage cost under ``K`` on
        the nominal model (re-checked).
    horizon : int
        ``N``: the longest plan (the first step's).
    Q, R : array_like or sequence of array_like
    input_bounds : (lower, upper) or HPolyhedron, optional
    margin : float, default 1e-4
        The planning margin (``> 0`` keeps the planned cells disjoint).
    first_step, search, max_sequences
        As :class:`~.certified.CertifiedMPC`.
    terminal_mode : int, default 0
        The mode of the terminal law (``c = 0`` on the nominal model).
    error_bound : float, array_like or ErrorBound, optional
        As :class:`~.robust.RobustCertifiedMPC` (:func:`~.robust.robust_tube`).
    feedback : array_like, shape (m, n), optional
        ``K_e``: the tube is that of the plant's input ``v_k + K_e (x_k - z_k)`` (the error
        carried by ``A_s + B_s K_e``, the inputs of later steps tightened by ``K_e E_k``).
        Online only ``v_0`` is applied (the plan starts at the measured state); the gain
        corrects the tail that is the next step's incumbent. None: ``u_k = v_k``.

    Attributes
    ----------
    uncertain : UncertainPWA
    pwa : PiecewiseAffineSystem
        The nominal system.
    horizon : int
    tube : ErrorTube
    terminal : PlantInvariant
        ``T`` and how it was found.
    stages : tuple of CertifiedMPC
        The problems of horizons ``1 .. N`` (one tube, the same terminal piece).
    remaining : int or None
        Planned steps left when the last plan was made (0 in the terminal phase; None before
        the first step).
    restarts : int
        Steps that found no tail and re-planned at ``N`` (0 on every plant of the set).
    uncertainty : str
        The digest of the set.
    fingerprint : Fingerprint
        Of the nominal system, the costs and the set.

    Raises
    ------
    ShapeError
        ``uncertain`` of the wrong type, ``K`` or ``P`` of the wrong shape.
    MethodError
        No plant-side terminal set (:func:`~.plant_invariant.plant_invariant`), or as
        :class:`~.certified.CertifiedMPC`.
    ModelError
        The terminal set moved in by the tube holds no plan (as
        :class:`~.certified.CertifiedMPC`).
    """

    def __init__(self, uncertain: UncertainPWA, K: ArrayLike, P: ArrayLike, horizon: int,
                 Q: ArrayLike, R: ArrayLike, input_bounds: tuple | HPolyhedron | None = None,
                 margin: float = 1e-4, first_step: FirstStep | str = FirstStep.BOUNDED,
                 search: SequenceSearch | str = SequenceSearch.ENUMERATE,
                 max_sequences: int = 4096, terminal_mode: int = 0,
                 error_bound: float | ArrayLike | ErrorBound | None = None,
                 feedback: ArrayLike | None = None) -> None:
        if not isinstance(uncertain, UncertainPWA):
            raise ShapeError(f"uncertain must be an UncertainPWA; got {type(uncertain).__name__}")
        pwa = uncertain.nominal
        self.uncertain, self.pwa = uncertain, pwa
        self.horizon = integer(horizon, "horizon", minimum=1)
        inputs = input_rows(input_bounds, pwa.num_inputs)
        mode = integer(terminal_mode, "terminal_mode", minimum=0, maximum=pwa.num_modes - 1)
        Qs, Rs = pwa.per_mode_costs(Q, R)
        self.tube = robust_tube(uncertain, inputs, error_bound, mode, feedback)
        self.terminal = plant_invariant(uncertain, K, P, mode, planning_cells(pwa, margin)[mode],
                                        inputs, Qs[mode], Rs[mode])
        tightening = TubeTightening(self.tube)
        self.stages = tuple(CertifiedMPC(pwa, [self.terminal.piece], h, Q, R,
                                         input_bounds=input_bounds, margin=margin,
                                         first_step=first_step, search=search,
                                         max_sequences=max_sequences, tightening=tightening)
                            for h in range(1, self.horizon + 1))
        self.uncertainty = uncertain.digest()
        self.fingerprint = Fingerprint.of(uncertain, Qs, Rs)
        self.remaining, self.restarts, self._plan = None, 0, None

    def check_uncertainty(self, uncertain: UncertainPWA) -> None:
        """Refuse a set other than the one this MPC is robust for.

        Parameters
        ----------
        uncertain : UncertainPWA

        Raises
        ------
        MismatchError
            Another set or nominal system (naming what differs).
        """
        if not isinstance(uncertain, UncertainPWA):
            raise ShapeError(f"uncertain must be an UncertainPWA; got {type(uncertain).__name__}")
        self.fingerprint.check(uncertain, what="DualModeMPC")

    def feasible_set(self, pruned: bool | None = None) -> MPCFeasibleSet:
        """The robust certified region: the feasible set of the horizon-``N`` problem
        (:meth:`~.certified.CertifiedMPC.feasible_set`); ``T`` is certified as well.

        Parameters
        ----------
        pruned : bool, optional
            As :meth:`~.certified.CertifiedMPC.feasible_set`.
        """
        return self.stages[-1].feasible_set(pruned)

    def prepare(self, states: ArrayLike) -> int:
        """The Farkas cuts of every stage at ``states`` (offline; the plans are unchanged):
        :meth:`~.certified.CertifiedMPC.prepare`. Returns the cuts held.

        Parameters
        ----------
        states : (k, n) array_like
        """
        return sum(stage.prepare(states) for stage in self.stages)

    def _checked_state(self, x):
        n = self.pwa.num_states
        x = np.asarray(x, dtype=float)
        if x.shape != (n,) or not np.all(np.isfinite(x)):
            raise ShapeError(f"x must be a finite vector of shape ({n},); got {x!r}")
        return x

    def in_terminal(self, x: ArrayLike) -> bool:
        """Whether the plant state ``x`` lies in ``T``.

        Parameters
        ----------
        x : (n,) array_like
        """
        return self.terminal.contains(self._checked_state(x))

    def _terminal_step(self, x, start):
        """The terminal law's step at ``x`` as a one-step solution."""
        piece = self.terminal.piece
        s, u = piece.mode, piece.K @ x
        successor = self.pwa.A[s] @ x + self.pwa.B[s] @ u + self.pwa.c[s]
        return MPCSolution(x0=x, inputs=u[None, :], states=np.array([x, successor]),
                           modes=np.array([s]), cost=float(piece.value(x)),
                           status=SolveStatus.OPTIMAL, solve_time=time.perf_counter() - start,
                           terminal_piece=0, gap=0.0,
                           shift_feasible=contains(piece.H, piece.h, successor))

    def _tail(self, x):
        """The last plan without its first step, ``(sequence, U)``, re-made at the measured
        ``x`` with the feedback's correction ``v'_k = v_{k+1} + K_e (z'_k - z_{k+1})`` (Claim
        R5), or None (no plan, a one-step plan, or its next mode is not the plant's at
        ``x``)."""
        if self._plan is None:
            return None
        (*modes, j), inputs, states = self._plan
        pwa, K_e = self.pwa, self.tube.feedback
        if len(modes) < 2 or modes[1] != pwa.mode_of(x):
            return None
        tail, z = [], x
        for k, s in enumerate(modes[1:]):
            v = inputs[k + 1] + (0.0 if K_e is None else K_e @ (z - states[k + 1]))
            tail.append(v)
            z = pwa.A[s] @ z + pwa.B[s] @ v + pwa.c[s]
        return tuple(modes[1:]) + (j,), np.concatenate(tail)

    def solve(self, x0: ArrayLike) -> MPCSolution:
        """The plan from ``x0`` at the horizon ``N`` (the law's step in ``T``); no stored plan
        is used or changed.

        Parameters
        ----------
        x0 : (n,) array_like
        """
        x0 = self._checked_state(x0)
        if self.terminal.contains(x0):
            return self._terminal_step(x0, time.perf_counter())
        return self.stages[-1].solve(x0)

    def solve_receding(self, x: ArrayLike) -> MPCSolution:
        """One step of the dual-mode controller from the measured ``x`` (module docstring).

        Parameters
        ----------
        x : (n,) array_like
            The measured state.
        """
        x, start = self._checked_state(x), time.perf_counter()
        piece = self.terminal.piece
        # After a plan's last input (Claim R6) or in the terminal phase the plant is in T up to
        # the plans' acceptance slack; beyond it, it has left T, which no plant of the set
        # does: a new push, planned for at N.
        ending = self.remaining in (0, 1)
        if contains(piece.H, piece.h, x,
                    REENTRY_TOLERANCE if ending else MEMBERSHIP_TOLERANCE):
            self.remaining, self._plan = 0, None
            return self._terminal_step(x, start)
        if ending:
            self.remaining, self._plan = None, None
        tail = self._tail(x)
        if tail is None and self.remaining is not None:
            self.restarts += 1
        horizon = self.horizon if tail is None else self.remaining - 1
        solution = self.stages[horizon - 1].solve(x, tail)
        if solution.success:
            self.remaining = horizon
            self._plan = (tuple(solution.modes) + (solution.terminal_piece,),
                          solution.inputs, solution.states)
        else:
            self.remaining, self._plan = None, None
        return solution

    def control(self, x: ArrayLike) -> np.ndarray:
        """The control at ``x`` (:meth:`solve_receding`).

        Parameters
        ----------
        x : (n,) array_like
            The measured state.

        Raises
        ------
        MPCSolveError
            No plan from ``x`` (outside the certified region).
        """
        solution = self.solve_receding(x)
        if not solution.success:
            raise MPCSolveError(f"dual-mode MPC from x = {solution.x0} has no plan: "
                                f"{solution.status}")
        return solution.inputs[0]

    def reset(self) -> None:
        """Forget the stored plan and leave the terminal phase (a new push)."""
        self.remaining, self._plan = None, None
