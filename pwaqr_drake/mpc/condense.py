"""The condensed QP of one mode sequence of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`.

For a fixed sequence ``(s_0 .. s_{N-1}, j)`` (modes, then the terminal piece ``j``) the
states are affine in the stacked inputs ``U = (u_0, .., u_{N-1})`` and ``x_0``:
``x_k = Phi_k x_0 + Gam_k U + phi_k``. The cost ``sum_k l(x_k, u_k) + V_j(x_N)`` is then
``U'H U + 2 U'(F x_0 + f) + x_0'Y x_0 + 2 y'x_0 + w`` and the stage, input and terminal
polytope rows are ``A U <= b + E x_0``. :class:`SequenceGroup` stacks the sequences that start
in one mode, so that their unconstrained minimizers (lower bounds on their QPs) are one
batched linear map of ``x_0``.
"""

import numpy as np
import scipy.linalg

__all__ = ["SequenceGroup", "condense", "plan_cost"]


def condense(pwa, Q, R, sequence, stage_cells, piece, Fu, fu) -> dict:
    """The QP data of ``sequence = (s_0 .. s_{N-1}, j)`` in the stacked inputs ``U``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : sequence of ndarray
        Per-mode stage costs.
    sequence : tuple of int
    stage_cells : list of (H, h)
        Per mode, the rows imposed on ``x_k`` for ``1 <= k <= N-1`` (``x_0`` is measured).
    piece : TerminalPiece
        Its polytope is imposed on ``x_N`` and its ``V`` is the terminal cost.
    Fu, fu : ndarray
        Input rows, imposed on every ``u_k``.

    Returns
    -------
    dict
        ``H, Hinv, F, f, Y, y, w, A, b, E, Phi, Gam, phi`` (module docstring; ``Phi, Gam,
        phi`` of ``x_N``) and ``M = A L^{-T}``, ``Linv_T = L^{-T}`` of ``H = L L'``.
    """
    *modes, _ = sequence
    N = len(modes)
    n, m = pwa.num_states, pwa.num_inputs
    Phi, Gam, phi = np.eye(n), np.zeros((n, N * m)), np.zeros(n)
    H = np.zeros((N * m, N * m))
    F, f = np.zeros((N * m, n)), np.zeros(N * m)
    Y, y, w = np.zeros((n, n)), np.zeros(n), 0.0
    A_rows, b_rows, E_rows = [], [], []
    for k, i in enumerate(modes):
        H += Gam.T @ Q[i] @ Gam
        H[k * m:(k + 1) * m, k * m:(k + 1) * m] += R[i]
        F += Gam.T @ Q[i] @ Phi
        f += Gam.T @ Q[i] @ phi
        Y += Phi.T @ Q[i] @ Phi
        y += Phi.T @ Q[i] @ phi
        w += phi @ Q[i] @ phi
        if k > 0:
            Hc, hc = stage_cells[i]
            A_rows.append(Hc @ Gam), b_rows.append(hc - Hc @ phi), E_rows.append(-Hc @ Phi)
        select = np.zeros((m, N * m))
        select[:, k * m:(k + 1) * m] = np.eye(m)
        A_rows.append(Fu @ select), b_rows.append(fu), E_rows.append(np.zeros((len(fu), n)))
        Phi, Gam, phi = (pwa.A[i] @ Phi, pwa.A[i] @ Gam + pwa.B[i] @ select,
                         pwa.A[i] @ phi + pwa.c[i])
    P, q, r = piece.P, piece.q, piece.r
    A_rows.append(piece.H @ Gam), b_rows.append(piece.h - piece.H @ phi)
    E_rows.append(-piece.H @ Phi)
    H += Gam.T @ P @ Gam
    F += Gam.T @ P @ Phi
    f += Gam.T @ (P @ phi + q)
    Y += Phi.T @ P @ Phi
    y += Phi.T @ (P @ phi + q)
    w += phi @ P @ phi + 2.0 * q @ phi + r
    H = 0.5 * (H + H.T)
    L = np.linalg.cholesky(H)
    Linv_T = scipy.linalg.solve_triangular(L, np.eye(N * m), lower=True).T
    A = np.vstack(A_rows)
    return {"H": H, "Hinv": Linv_T @ Linv_T.T, "F": F, "f": f, "Y": Y, "y": y,
            "w": np.array(w), "A": A, "b": np.concatenate(b_rows), "E": np.vstack(E_rows),
            "M": A @ Linv_T, "Linv_T": Linv_T, "Phi": Phi, "Gam": Gam, "phi": phi}


def plan_cost(data: dict, U: np.ndarray, x0: np.ndarray) -> float:
    """The cost of the inputs ``U`` of a condensed sequence from ``x0``."""
    g = data["F"] @ x0 + data["f"]
    return float(U @ data["H"] @ U + 2.0 * U @ g + x0 @ data["Y"] @ x0
                 + 2.0 * data["y"] @ x0 + float(data["w"]))


class SequenceGroup:
    """The condensed QPs of every mode sequence that starts in one mode, with the data of the
    batched unconstrained step stacked (constraint rows padded with the trivial ``0 <= 1``).

    Attributes
    ----------
    sequences : list of tuple
    raw : list of dict
        :func:`condense` per sequence.
    index : dict
        Sequence -> its position.
    """

    def __init__(self, sequences, data):
        self.sequences, self.raw = list(sequences), list(data)
        self.index = {sequence: k for k, sequence in enumerate(self.sequences)}
        rows = max(len(d["b"]) for d in data)
        for key in ("Hinv", "F", "f", "Y", "y", "w"):
            setattr(self, key, np.array([d[key] for d in data]))
        pad = [rows - len(d["b"]) for d in data]
        self.A = np.array([np.vstack([d["A"], np.zeros((p, d["A"].shape[1]))])
                           for d, p in zip(data, pad)])
        self.E = np.array([np.vstack([d["E"], np.zeros((p, d["E"].shape[1]))])
                           for d, p in zip(data, pad)])
        self.b = np.array([np.concatenate([d["b"], np.ones(p)]) for d, p in zip(data, pad)])
