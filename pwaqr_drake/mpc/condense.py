"""The condensed QP of one mode sequence of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`.

For a fixed sequence ``(s_0 .. s_{N-1}, j)`` (modes, then the terminal piece ``j``) the
states are affine in the stacked inputs ``U = (u_0, .., u_{N-1})`` and ``x_0``:
``x_k = Phi_k x_0 + Gam_k U + phi_k``. The cost ``sum_k l(x_k, u_k) + V_j(x_N)`` is then
``U'H U + 2 U'(F x_0 + f) + x_0'Y x_0 + 2 y'x_0 + w`` and the stage, input and terminal
polytope rows are ``A U <= b + E x_0``. :func:`condense` reads the sequence's rows from
:meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows` (the one writer) into a
:class:`CondensedSequence`; :class:`SequenceGroup` stacks the sequences that start in one
mode, so that their unconstrained minima (lower bounds on their QPs) are one batched
quadratic of ``x_0``.
"""

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..records import CompactRepr
from .problem import SequenceRows

__all__ = ["CondensedSequence", "SequenceGroup", "condense"]


@dataclass(frozen=True, eq=False, repr=False)
class CondensedSequence(CompactRepr):
    """The QP of one sequence in the stacked inputs ``U`` (module docstring).

    Attributes
    ----------
    rows : SequenceRows
        What it was condensed from (its ``piece`` is the terminal piece).
    H, Hinv : ndarray, shape (N m, N m)
        The Hessian (positive definite) and its inverse.
    F, f : ndarray
        The linear term ``F x_0 + f``.
    Y, y, w : ndarray
        The constant ``x_0'Y x_0 + 2 y'x_0 + w`` (``w`` a 0-d array).
    A, b, E : ndarray
        The rows ``A U <= b + E x_0``.
    Phi, Gam, phi : ndarray
        ``x_N = Phi x_0 + Gam U + phi``.
    """

    rows: SequenceRows
    H: np.ndarray
    Hinv: np.ndarray
    F: np.ndarray
    f: np.ndarray
    Y: np.ndarray
    y: np.ndarray
    w: np.ndarray
    A: np.ndarray
    b: np.ndarray
    E: np.ndarray
    Phi: np.ndarray
    Gam: np.ndarray
    phi: np.ndarray

    def cost(self, U: np.ndarray, x0: np.ndarray) -> float:
        """The cost of the inputs ``U`` from ``x0``.

        Parameters
        ----------
        U : (N m,) ndarray
        x0 : (n,) ndarray
        """
        g = self.F @ x0 + self.f
        return float(U @ self.H @ U + 2.0 * U @ g + x0 @ self.Y @ x0 + 2.0 * self.y @ x0
                     + float(self.w))

    def terminal_state(self, U: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``x_N`` of the inputs ``U`` from ``x0``.

        Parameters
        ----------
        U : (N m,) ndarray
        x0 : (n,) ndarray
        """
        return self.Phi @ x0 + self.Gam @ U + self.phi


def condense(rows: SequenceRows) -> CondensedSequence:
    """The QP of a sequence's rows in the stacked inputs ``U``.

    Parameters
    ----------
    rows : SequenceRows
        :meth:`~pwaqr_drake.mpc.problem.MPCProblem.rows` of the sequence: its dynamics and
        costs, the stage rows of ``x_1 .. x_{N-1}`` (``x_0`` is measured), the input rows of
        every ``u_k`` and the terminal piece (its polytope on ``x_N``, its ``V`` the
        terminal cost).

    Returns
    -------
    CondensedSequence
    """
    N, n, m = rows.horizon, rows.num_states, rows.num_inputs
    Fu, fu = rows.inputs
    Phi, Gam, phi = np.eye(n), np.zeros((n, N * m)), np.zeros(n)
    H = np.zeros((N * m, N * m))
    F, f = np.zeros((N * m, n)), np.zeros(N * m)
    Y, y, w = np.zeros((n, n)), np.zeros(n), 0.0
    A_rows, b_rows, E_rows = [], [], []
    for k, ((A, B, c), (Q, R)) in enumerate(zip(rows.dynamics, rows.costs)):
        H += Gam.T @ Q @ Gam
        H[k * m:(k + 1) * m, k * m:(k + 1) * m] += R
        F += Gam.T @ Q @ Phi
        f += Gam.T @ Q @ phi
        Y += Phi.T @ Q @ Phi
        y += Phi.T @ Q @ phi
        w += phi @ Q @ phi
        if k > 0:
            Hc, hc = rows.stages[k - 1]
            A_rows.append(Hc @ Gam), b_rows.append(hc - Hc @ phi), E_rows.append(-Hc @ Phi)
        select = np.zeros((m, N * m))
        select[:, k * m:(k + 1) * m] = np.eye(m)
        A_rows.append(Fu @ select), b_rows.append(fu), E_rows.append(np.zeros((len(fu), n)))
        if rows.couplings:
            # Hx x_k + Hu u_k <= h with x_k = Phi x_0 + Gam U + phi.
            Hx, Hu, hk = rows.couplings[k]
            A_rows.append(Hx @ Gam + Hu @ select), b_rows.append(hk - Hx @ phi)
            E_rows.append(-Hx @ Phi)
        Phi, Gam, phi = A @ Phi, A @ Gam + B @ select, A @ phi + c
    V = rows.piece.V
    P, q = V.P[0], V.q[0]
    Ht, ht = rows.terminal
    A_rows.append(Ht @ Gam), b_rows.append(ht - Ht @ phi), E_rows.append(-Ht @ Phi)
    H += Gam.T @ P @ Gam
    F += Gam.T @ P @ Phi
    f += Gam.T @ (P @ phi + q)
    Y += Phi.T @ P @ Phi
    y += Phi.T @ (P @ phi + q)
    w += V.value(phi)
    H = 0.5 * (H + H.T)
    L = np.linalg.cholesky(H)
    Linv_T = scipy.linalg.solve_triangular(L, np.eye(N * m), lower=True).T
    return CondensedSequence(rows=rows, H=H, Hinv=Linv_T @ Linv_T.T, F=F, f=f, Y=Y, y=y,
                             w=np.array(w), A=np.vstack(A_rows), b=np.concatenate(b_rows),
                             E=np.vstack(E_rows), Phi=Phi, Gam=Gam, phi=phi)


class SequenceGroup:
    """The condensed QPs of every mode sequence that starts in one mode, with their
    unconstrained minimizers ``M x_0 + m0`` and minima ``x_0'Y_free x_0 + 2 y_free'x_0 +
    w_free`` stacked (lower bounds on their QPs: one small product per step).

    Parameters
    ----------
    data : list of CondensedSequence
        :func:`condense` of each sequence.

    Attributes
    ----------
    sequences : list of tuple
    raw : list of CondensedSequence
    index : dict
        Sequence -> its position.
    """

    def __init__(self, data: list) -> None:
        self.raw = list(data)
        self.sequences = [d.rows.sequence for d in self.raw]
        self.index = {sequence: k for k, sequence in enumerate(self.sequences)}
        Hinv, F, f = (np.array([getattr(d, key) for d in data]) for key in ("Hinv", "F", "f"))
        Y, y, w = (np.array([getattr(d, key) for d in data]) for key in ("Y", "y", "w"))
        HF = np.einsum("sij,sjk->sik", Hinv, F)
        Hf = np.einsum("sij,sj->si", Hinv, f)
        self.M, self.m0 = -HF, -Hf
        Yfree = Y - np.einsum("sji,sjk->sik", F, HF)
        self.Yfree = 0.5 * (Yfree + Yfree.transpose(0, 2, 1))
        self.yfree = y - np.einsum("sji,sj->si", F, Hf)
        self.wfree = w - np.einsum("si,si->s", f, Hf)

    def minima(self, x0: np.ndarray) -> np.ndarray:
        """The unconstrained minimum of every sequence's cost at ``x0`` (lower bounds).

        Parameters
        ----------
        x0 : (n,) ndarray
        """
        return (self.Yfree @ x0) @ x0 + 2.0 * (self.yfree @ x0) + self.wfree

    def minimizer(self, k: int, x0: np.ndarray) -> np.ndarray:
        """The unconstrained minimizer of sequence ``k`` at ``x0``.

        Parameters
        ----------
        k : int
            Its position.
        x0 : (n,) ndarray
        """
        return self.M[k] @ x0 + self.m0[k]
