"""Lower bounds on the sequences of a certified MPC that see their rows: Farkas and
multiplier cuts (``docs/math.md``, "Lower bounds that see the rows").

The enumeration of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC` visits the sequences of
a first mode in the order of their unconstrained minima. Far from the origin most sequences
have rows that no input satisfies (a contact mode the hands cannot reach in time), yet a low
unconstrained minimum, so that every one of them costs a DAQP QP and the elastic QPs of
:func:`.first_step.row_bound` (on ``slippery_fast`` at N = 5: 246 of 256 sequences).

A **cut** is a vector ``y >= 0`` on the first rows of a sequence's condensed QP
``A U <= b + E x_0`` (:mod:`.condense`). For any ``y >= 0`` and ``t >= 0``, ``t y`` is a
multiplier of the QP ``min J(U) = U'H U + 2 g'U + j_0`` s.t. ``A U <= rhs``, so by weak
duality (the dual function of :func:`.first_step.dual_bound` at ``lam = t y``)

    J*  >=  J_free - t alpha - t^2 beta,   alpha = y'rhs + g'H^{-1}A'y,
                                           beta  = (A'y)'H^{-1}(A'y) / 4,

with ``J_free = j_0 - g'H^{-1}g`` the unconstrained minimum; at the best ``t`` this is
``J_free + alpha^2 / (4 beta)`` when ``alpha < 0``. A Farkas vector of the rows
(``A'y = 0``, ``y'rhs < 0``) makes ``beta`` vanish and the bound grow without limit: the
sequence is out of the race against any plan. The bound is **valid for every** ``y >= 0`` and
every ``x_0`` (weak duality; no claim of infeasibility is made, a sequence is only pruned
against a plan already held), so a cut found at one state is used at every other, where it
proves what it proves there; its ``alpha`` and ``beta`` are affine and constant in ``x_0``,
precomputed per (sequence, cut), and the bounds of all sequences are one matrix product.

A Farkas vector found for one sequence uses only rows up to its last nonzero entry; it is
attached to every sequence of the group whose rows up to there are the same (the sequences
that share the prefix of modes those rows belong to). :meth:`FarkasCuts.learn` finds cuts at
given states (offline): every sequence whose rows DAQP calls empty and no cut yet bounds gets
one, from the LP ``min w'y`` s.t. ``A'y = 0``, ``rhs'y = -1``, ``y >= 0`` (HiGHS) with
weights ``w`` growing with the row index, so that the vector leans on early rows and is
shared widely; every sequence DAQP solves gets its optimal multipliers (the bound is then its
optimum at that state, and close to it nearby), unless its cuts are already that tight.
:func:`prepare_cuts` learns at given states and on the model's closed loop from them
(:meth:`~pwaqr_drake.mpc.certified.CertifiedMPC.prepare`); the branch and bound keeps the cuts
of each prefix and sequence it visits (:class:`SingleSequence`). The finite cap
:data:`MAX_GAIN` keeps a bound from ever standing in for a proof that no plan exists.
"""

from ctypes import c_int

import numpy as np
from scipy.optimize import linprog

from ..errors import OptionError, OutsideDomainError
from ..validation import as_array, integer
from .condense import CondensedSequence
from .qp import DAQP_INFEASIBLE, DAQP_SOLVED, PRIMAL_TOLERANCE

__all__ = ["CUT_MARGIN", "ROLLOUT_QPS", "FarkasCuts", "SingleSequence", "farkas_vector",
           "prepare_cuts"]

#: A step of :func:`prepare_cuts`'s rollouts that solves more QPs learns cuts.
ROLLOUT_QPS = 4

#: A cut counts at ``x_0`` only when ``alpha`` is below ``-CUT_MARGIN (1 + y'|rhs|)``: clear of
#: the rounding of its own evaluation.
CUT_MARGIN = 1e-9
#: A sequence whose cuts bound it to within this (relative) of its optimum at a state gets no
#: new cut there.
TIGHT = 1e-3
#: The largest rise of a bound over the free minimum (finite: see :meth:`FarkasCuts.bounds`).
MAX_GAIN = 1e300
#: A bound this far (relative) above the unconstrained minimum rules a sequence out.
RULED_OUT = 1e6
#: Entries of an LP's vector below this times its largest entry are rounding (dropped).
SUPPORT = 1e-9


class FarkasCuts:
    """The cuts of the sequences of one first mode (module docstring).

    Parameters
    ----------
    group : SequenceGroup or SingleSequence
        The condensed sequences of that first mode (or one node of the branch and bound):
        its ``raw`` sequences and their ``minima(x0)``.

    Attributes
    ----------
    count : int
        Cuts found.
    pairs : int
        (sequence, cut) pairs whose bound is evaluated online.
    """

    def __init__(self, group) -> None:
        self.group = group
        n = group.raw[0].F.shape[1]
        self.count = 0
        # Per pair: its sequence, alpha = K x_0 + k, beta, and the scale of y'|rhs| (Y, y0).
        self._index = np.zeros(0, dtype=int)
        self._K, self._k = np.zeros((0, n)), np.zeros(0)
        self._beta = np.zeros(0)
        self._scale_E, self._scale_b = np.zeros((0, n)), np.zeros(0)

    @property
    def pairs(self) -> int:
        """The (sequence, cut) pairs evaluated per step."""
        return len(self._index)

    def bounds(self, x0: np.ndarray, unconstrained: np.ndarray) -> np.ndarray:
        """The lower bound of every sequence of the group at ``x0``: the largest of its
        unconstrained minimum and its cuts' bounds.

        Parameters
        ----------
        x0 : (n,) ndarray
        unconstrained : (S,) ndarray
            The unconstrained minima of the group's sequences at ``x0``.
        """
        best = np.array(unconstrained, dtype=float)
        if not self.pairs:
            return best
        alpha = self._K @ x0 + self._k
        scale = np.abs(self._scale_E @ x0 + self._scale_b)
        useful = alpha < -CUT_MARGIN * (1.0 + scale)
        if not np.any(useful):
            return best
        index = self._index[useful]
        with np.errstate(divide="ignore", over="ignore"):
            # Finite always: a bound prunes against a plan held, never in place of a proof
            # that no plan exists (an infinite one would end the search without a plan).
            gain = np.minimum(alpha[useful] ** 2 / (4.0 * self._beta[useful]), MAX_GAIN)
        np.maximum.at(best, index, best[index] + gain)
        return best

    def add(self, sequence_index: int, y: np.ndarray) -> int:
        """Attach the cut ``y`` (on the first ``len(y)`` rows of the sequence at
        ``sequence_index``) to every sequence of the group with the same first rows; returns
        how many.

        Parameters
        ----------
        sequence_index : int
        y : (r,) ndarray
            ``>= 0``.
        """
        sequence_index = integer(sequence_index, "sequence_index", minimum=0,
                                 maximum=len(self.group.raw) - 1)
        origin = self.group.raw[sequence_index]
        y = as_array(y, None, "y")
        r = len(y)
        if y.ndim != 1 or not 0 < r <= len(origin.b) or np.any(y < 0):
            raise OptionError(f"y must be a nonnegative vector of 1 to {len(origin.b)} "
                              f"entries (the sequence's rows); got shape {y.shape}")
        A0, b0, E0 = origin.A[:r], origin.b[:r], origin.E[:r]
        rows = []
        for k, data in enumerate(self.group.raw):
            if (len(data.b) >= r and np.array_equal(data.A[:r], A0)
                    and np.array_equal(data.b[:r], b0) and np.array_equal(data.E[:r], E0)):
                rows.append(self._pair(k, data, y))
        if rows:
            self.count += 1
            K, k, beta, scale_E, scale_b, index = zip(*rows)
            self._index = np.concatenate([self._index, index])
            self._K = np.vstack([self._K, K])
            self._k = np.concatenate([self._k, k])
            self._beta = np.concatenate([self._beta, beta])
            self._scale_E = np.vstack([self._scale_E, scale_E])
            self._scale_b = np.concatenate([self._scale_b, scale_b])
        return len(rows)

    @staticmethod
    def _pair(k, data, y):
        r = len(y)
        Ay = data.A[:r].T @ y                       # A'y over all of the sequence's inputs
        a = data.Hinv @ Ay
        # alpha = y'(b + E x_0) + (F x_0 + f)'a.
        K = data.E[:r].T @ y + data.F.T @ a
        return (K, float(y @ data.b[:r] + data.f @ a), float(Ay @ a) / 4.0,
                np.abs(data.E[:r]).T @ y, float(np.abs(data.b[:r]) @ y), k)

    def learn(self, x0: np.ndarray) -> int:
        """Find cuts at ``x0`` (offline); returns the cuts added. A sequence whose rows DAQP
        calls empty gets a Farkas vector unless a cut already bounds it there; one that
        DAQP solves gets its optimal multipliers (a tight bound at ``x0``, near tight close
        by) unless the cuts already bound it to within :data:`TIGHT` of its optimum.

        Parameters
        ----------
        x0 : (n,) ndarray

        Raises
        ------
        ShapeError
            ``x0`` has the wrong shape.
        """
        import daqp

        x0 = as_array(x0, (self.group.raw[0].F.shape[1],), "x0")
        group = self.group
        minima = group.minima(x0)
        bounds = self.bounds(x0, minima)
        added = 0
        for k, data in enumerate(group.raw):
            if not len(data.b):
                continue                             # no rows: its free minimum is exact
            g, rhs = data.F @ x0 + data.f, data.b + data.E @ x0
            U, _, flag, info = daqp.solve(2.0 * data.H, 2.0 * g, data.A, rhs,
                                          np.full(len(rhs), -1e30),
                                          np.zeros(len(rhs), dtype=c_int),
                                          primal_tol=PRIMAL_TOLERANCE)
            if flag == DAQP_INFEASIBLE:
                if bounds[k] - minima[k] > RULED_OUT * (1.0 + abs(minima[k])):
                    continue                         # a cut already rules it out here
                y = farkas_vector(data.A, rhs)
            elif flag in DAQP_SOLVED and np.all(np.isfinite(U)):
                optimum = data.cost(np.asarray(U, dtype=float), x0)
                if bounds[k] >= optimum - TIGHT * (1.0 + abs(optimum)):
                    continue
                y = np.clip(np.asarray(info["lam"], dtype=float), 0.0, None)
                if not np.any(y > 0):
                    continue                         # no row active: nothing to add
                y = y[:int(np.flatnonzero(y)[-1]) + 1]
            else:
                continue
            if y is not None and self.add(k, y):
                added += 1
                bounds = self.bounds(x0, minima)
        return added


class SingleSequence:
    """One condensed QP in the form :class:`FarkasCuts` reads (``raw``, ``minima``), without
    the stacked arrays of a :class:`~.condense.SequenceGroup`: a node of the branch and bound.

    Parameters
    ----------
    data : CondensedSequence
    """

    def __init__(self, data: CondensedSequence) -> None:
        self.raw = [data]

    def minima(self, x0: np.ndarray) -> np.ndarray:
        """The unconstrained minimum at ``x0``, as a one-entry array.

        Parameters
        ----------
        x0 : (n,) ndarray
        """
        data = self.raw[0]
        g = data.F @ x0 + data.f
        return np.array([float(x0 @ data.Y @ x0 + 2.0 * data.y @ x0 + data.w
                               - g @ data.Hinv @ g)])


def farkas_vector(A: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
    """A vector ``y >= 0`` with ``A'y = 0`` and ``rhs'y = -1`` leaning on the first rows
    (module docstring), cut after its last nonzero entry, or None (HiGHS found none).

    Parameters
    ----------
    A : (r, k) ndarray
    rhs : (r,) ndarray
    """
    rows = len(rhs)
    # Rows scaled to unit size, so that the LP's tolerances mean the same for every row.
    scale = np.linalg.norm(A, axis=1) + np.abs(rhs)
    scale[scale == 0.0] = 1.0
    As, rs = A / scale[:, None], rhs / scale
    weights = 1.0 + 10.0 * np.arange(rows) / max(rows, 1)
    result = linprog(weights, A_eq=np.vstack([As.T, rs[None, :]]),
                     b_eq=np.concatenate([np.zeros(A.shape[1]), [-1.0]]),
                     bounds=(0, None), method="highs")
    if result.status != 0:
        return None
    z = np.clip(np.asarray(result.x, dtype=float), 0.0, None)
    z[z < SUPPORT * float(np.max(z))] = 0.0
    last = int(np.flatnonzero(z)[-1]) + 1
    return (z / scale)[:last]


def prepare_cuts(mpc, states: list, rollout: int) -> int:
    """:meth:`~pwaqr_drake.mpc.certified.CertifiedMPC.prepare`: cuts at ``states``, then at
    the steps of the closed loop on the MPC's own model from each (up to ``rollout`` steps)
    that solved more than :data:`ROLLOUT_QPS` QPs; returns the cuts held.

    Parameters
    ----------
    mpc : CertifiedMPC
    states : list of (n,) ndarray
        Checked states.
    rollout : int
    """
    pwa = mpc.pwa

    def learn(x):
        if mpc.cuts is not None:
            mpc.cuts[pwa.mode_of(x)].learn(x)
            return
        mpc.prefixes.learning = True             # the nodes the search visits from x
        try:
            mpc.solve(x)
        finally:
            mpc.prefixes.learning = False

    for x in states:
        learn(x)
    for x in states:
        mpc.reset()
        for _ in range(rollout):
            solution = mpc.solve_receding(x)
            if not solution.success:
                break
            if solution.qps > ROLLOUT_QPS:
                learn(x)
            i = pwa.mode_of(x)
            x = pwa.A[i] @ x + pwa.B[i] @ solution.inputs[0] + pwa.c[i]
            try:
                pwa.mode_of(x)
            except OutsideDomainError:
                break
    mpc.reset()
    cuts = mpc.cuts.values() if mpc.cuts is not None else mpc.prefixes.cuts.values()
    return sum(each.count for each in cuts)
