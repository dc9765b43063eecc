"""Robust certified MPC: every constraint holds for every model of an uncertainty set.

The plan is made on the nominal model of an :class:`~pwaqr_drake.model.uncertainty.
UncertainPWA` with every row of a planned state moved in by the reachable error set of the
modes before it (:mod:`.tube`), and the terminal set is the largest polytope in which the
shift of a plan stays feasible whatever the plant did in between
(:func:`~.tube_terminal.robust_terminal`). The problem is the one :class:`~.problem.MPCProblem`
with its ``tightening``, so :class:`RobustCertifiedMPC` is a :class:`~.certified.
CertifiedMPC` (the same search, bounded first step, branch and bound, shift and feasible set);
the proofs are in ``docs/math.md``, "Robust certified MPC: tubes".
"""

import itertools

import numpy as np
from numpy.typing import ArrayLike
from pydrake.geometry.optimization import HPolyhedron

from ..errors import ShapeError
from ..model.fingerprint import Fingerprint
from ..model.tighten import planning_cells
from ..model.uncertainty import UncertainPWA
from ..validation import integer
from .certified import CertifiedMPC
from .first_step import FirstStep
from .problem import input_rows
from .sequence_search import SequenceSearch
from .tube import ErrorBound, ErrorTube, TubeTightening
from .tube_terminal import robust_terminal

__all__ = ["RobustCertifiedMPC", "robust_tube"]


def _psd_root(M):
    """``S`` with ``S S' = M`` for a symmetric positive semidefinite ``M``."""
    w, U = np.linalg.eigh(0.5 * (M + M.T))
    return U * np.sqrt(np.clip(w, 0.0, None))


def robust_tube(uncertain: UncertainPWA, inputs: tuple,
                error_bound: "float | ArrayLike | ErrorBound | None", mode: int,
                feedback: ArrayLike | None = None) -> ErrorTube:
    """The error tube of a robust MPC: the whole-cell sets (``error_bound=None``), or with the
    model error bound ``D-bar`` (an :class:`~.tube.ErrorBound`, or the fractions of
    :meth:`~.tube.ErrorTube.fraction_bound` toward the whole-cell box from the offsets of
    ``mode``).

    Parameters
    ----------
    uncertain : UncertainPWA
    inputs : (F, f)
        ``U``.
    error_bound : float, array_like, ErrorBound or None
    mode : int
        The terminal law's mode.
    feedback : array_like, shape (m, n), optional
        ``K_e`` of the tube (:class:`~.tube.ErrorTube`).
    """
    if error_bound is not None and not isinstance(error_bound, ErrorBound):
        error_bound = ErrorTube(uncertain, inputs).fraction_bound(error_bound, mode)
    return ErrorTube(uncertain, inputs, error_bound, feedback)


class RobustCertifiedMPC(CertifiedMPC):
    """Certified MPC whose plans keep every row for every model and disturbance of an
    :class:`~pwaqr_drake.model.uncertainty.UncertainPWA` (module docstring).

    Online it is a :class:`~.certified.CertifiedMPC` on the tightened problem: the plan
    starts at the measured state, its first input is applied (the tube's inputs are the plan's,
    so ``u = v``), and the shift of the stored plan is its certified fallback.

    Parameters
    ----------
    uncertain : UncertainPWA
        The plant's set; its nominal system is the planning model.
    K : array_like, shape (m, n)
        The terminal law ``u = K x`` of ``terminal_mode`` (e.g. the LQR of its nominal model).
    P : array_like, shape (n, n)
        The terminal cost ``x'P x``, decreasing by the stage cost under ``K`` (re-checked).
    horizon : int
    Q, R : array_like or sequence of array_like
    input_bounds : (lower, upper) or HPolyhedron, optional
    margin : float
        The planning margin (``> 0`` keeps the planned cells disjoint).
    first_step, search, max_sequences
        As :class:`~.certified.CertifiedMPC`.
    terminal_mode : int, default 0
        The mode of the terminal law (with ``c = 0``).
    error_bound : float, array_like or ErrorBound, optional
        The model error bound ``D-bar`` that the plans keep every step's model error in
        (:mod:`.tube`; ``docs/math.md``, "State-dependent error bounds"): an
        :class:`~.tube.ErrorBound`, or a fraction in ``(0, 1]`` (or one per coordinate of the
        error subspace) of the way from the terminal mode's offsets to the whole-cell box
        (:meth:`~.tube.ErrorTube.fraction_bound`).
        None: the whole-cell sets, no model error rows.

    Attributes
    ----------
    uncertain : UncertainPWA
    tube : ErrorTube
    terminal : RobustTerminal
        The robust terminal polytope and how it was found.
    uncertainty : str
        The digest of the set (:meth:`~pwaqr_drake.model.uncertainty.UncertainPWA.digest`).
    fingerprint : Fingerprint
        Of the nominal system, the costs and the set (:mod:`~pwaqr_drake.model.fingerprint`).

    Raises
    ------
    ShapeError
        ``uncertain`` of the wrong type, ``K`` or ``P`` of the wrong shape.
    MethodError
        No robust terminal polytope (:func:`~.tube_terminal.robust_terminal`), or as
        :class:`~.certified.CertifiedMPC`.
    """

    def __init__(self, uncertain: UncertainPWA, K: ArrayLike, P: ArrayLike, horizon: int,
                 Q: ArrayLike, R: ArrayLike, input_bounds: tuple | HPolyhedron | None = None,
                 margin: float = 1e-4, first_step: FirstStep | str = FirstStep.BOUNDED,
                 search: SequenceSearch | str = SequenceSearch.ENUMERATE,
                 max_sequences: int = 4096, terminal_mode: int = 0,
                 error_bound: float | ArrayLike | ErrorBound | None = None) -> None:
        if not isinstance(uncertain, UncertainPWA):
            raise ShapeError(f"uncertain must be an UncertainPWA; got {type(uncertain).__name__}")
        pwa = uncertain.nominal
        inputs = input_rows(input_bounds, pwa.num_inputs)
        mode = integer(terminal_mode, "terminal_mode", minimum=0, maximum=pwa.num_modes - 1)
        Qs, Rs = pwa.per_mode_costs(Q, R)
        self.uncertain, self.tube = uncertain, robust_tube(uncertain, inputs, error_bound, mode)
        self.terminal = robust_terminal(self.tube, K, P, mode, integer(horizon, "horizon",
                                                                       minimum=1),
                                        planning_cells(pwa, margin)[mode], inputs, Qs[mode],
                                        Rs[mode])
        self.uncertainty = uncertain.digest()
        self.fingerprint = Fingerprint.of(uncertain, Qs, Rs)
        super().__init__(pwa, [self.terminal.piece], horizon, Q, R, input_bounds=input_bounds,
                         margin=margin, first_step=first_step, search=search,
                         max_sequences=max_sequences, tightening=TubeTightening(self.tube))

    def check_uncertainty(self, uncertain: UncertainPWA) -> None:
        """Refuse a set other than the one this MPC is robust for.

        Parameters
        ----------
        uncertain : UncertainPWA

        Raises
        ------
        MismatchError
            Another set (vertex models, disturbance), another nominal system (naming what
            differs, :meth:`~pwaqr_drake.model.fingerprint.Fingerprint.check`).
        """
        if not isinstance(uncertain, UncertainPWA):
            raise ShapeError(f"uncertain must be an UncertainPWA; got {type(uncertain).__name__}")
        self.fingerprint.check(uncertain, what="RobustCertifiedMPC")

    def cost_increment(self) -> float:
        """``gamma`` of ``docs/math.md`` ("Cost and convergence"): an upper bound, over every
        first mode, sequence and one-step error ``e_1 in D_{s_0}``, of the norm of the shift's
        cost change in the cost's metric, so that ``J_{t+1} <= J_t - l(x_t, u_t) +
        2 gamma sqrt(J_t) + gamma^2``. ``D_{s_0}`` is outer-bounded by the box of its exact
        supports in the error subspace's basis, and the norm is maximized at the box's corners.
        """
        pwa, N, piece = self.pwa, self.horizon, self.terminal.piece
        basis = self.tube.error_subspace()
        if basis.shape[1] == 0:
            return 0.0
        corners = np.array(list(itertools.product((0, 1), repeat=basis.shape[1])))
        roots = [_psd_root(M) for M in self.problem.Q]
        s_T, K = piece.mode, piece.K
        A_T = pwa.A[s_T] + pwa.B[s_T] @ K
        tail = np.vstack([roots[s_T].T, _psd_root(self.problem.R[s_T]).T @ K,
                          _psd_root(piece.P).T @ A_T])
        gamma = 0.0
        for first in range(pwa.num_modes):
            lower = -np.array([self.tube.additive_support(first, -e) for e in basis.T])
            upper = np.array([self.tube.additive_support(first, e) for e in basis.T])
            errors = basis @ np.where(corners == 1, upper, lower).T       # (n, corners)
            for later in itertools.product(self.problem.modes, repeat=N - 1):
                blocks, delta = [], errors
                for s in later:
                    blocks.append(roots[s].T @ delta)
                    delta = pwa.A[s] @ delta
                blocks.append(tail @ delta)
                gamma = max(gamma, float(np.max(np.linalg.norm(np.vstack(blocks), axis=0))))
        return gamma

    def binding_rows(self, solution, tolerance: float = 1e-6) -> list[tuple[int, int, float]]:
        """The rows of a plan within ``tolerance`` (relative) of their tightened bound:
        ``(step, row, slack)`` for the stage rows of ``x_1 .. x_{N-1}`` and the terminal rows
        (step ``N``).

        Parameters
        ----------
        solution : MPCSolution
            A successful plan of this MPC.
        tolerance : float, default 1e-6
        """
        rows = self.problem.rows(tuple(solution.modes) + (solution.terminal_piece,))
        found = []
        for k, (H, h) in enumerate(rows.stages + (rows.terminal,), start=1):
            slack = h - H @ solution.states[k]
            scale = np.linalg.norm(H, axis=1) + np.abs(h) + 1.0
            found += [(k, int(i), float(slack[i])) for i in np.flatnonzero(slack <= tolerance
                                                                           * scale)]
        return found
