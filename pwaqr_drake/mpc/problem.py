"""One MPC problem, many solver forms: :class:`MPCProblem` and the rows of a mode sequence.

An MPC problem of a PWA system (1) over ``N`` steps is: the stage costs ``Q_i``, ``R_i`` of
(12) per mode, the rows ``x_0`` must meet in its (the plant's) mode ``s_0``
(:attr:`MPCProblem.start_cells`), the rows the planned ``x_k`` meet in mode ``s_k`` for
``1 <= k <= N-1`` (:attr:`MPCProblem.stage_cells`: the planning cells, tightened by the
margin), the input set ``U = {F u <= f}`` and the terminal pieces: each a set
``{H x <= h, V(x) <= level}`` for ``x_N`` with its cost ``V`` and a
:class:`TerminalKind` that says what makes it invariant. A *mode sequence* is
``(s_0, .., s_{N-1}, j)``, the modes and then the terminal piece ``j``.

:meth:`MPCProblem.rows` is the one writer of a sequence's rows (:class:`SequenceRows`:
dynamics, costs, start, stage, input and terminal rows); every solver form reads them: the
condensed QP of certified MPC (:mod:`.condense`), its sparse program (:mod:`.sequence_program`)
and feasible set (:mod:`.feasible_set`), the enumeration of hybrid MPC (:mod:`.brute_force`)
and the model-limit LP (:mod:`.push_limit`). The MIQP (:mod:`.miqp`) reads the problem's
per-mode rows directly (it switches modes with binaries instead of fixing a sequence).

The problem is built by the two MPC constructors, :class:`~pwaqr_drake.mpc.hybrid.HybridMPC`
(:func:`~pwaqr_drake.mpc.hybrid.hybrid_problem`) and
:class:`~pwaqr_drake.mpc.certified.CertifiedMPC`
(:func:`certified_problem`), and by :func:`~pwaqr_drake.mpc.push_limit.push_problem`.
"""

import enum
import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.geometry.optimization import HPolyhedron

from ..errors import MethodError, OptionError, OutsideDomainError, ShapeError
from ..model.cells import cell_region
from ..model.invariant import bounds_polyhedron
from ..model.polyhedra import contains
from ..model.pwa import PiecewiseAffineSystem
from ..model.quadratic import PiecewiseQuadratic
from ..records import CompactRepr
from ..validation import as_array, integer, real

__all__ = ["MPCProblem", "SequenceRows", "TerminalKind", "TerminalPiece", "certified_problem",
           "check_piece", "input_rows"]


class TerminalKind(enum.Enum):
    """What makes a terminal piece invariant, which decides where its law's successor must
    lie for the plan's shift (:meth:`~pwaqr_drake.mpc.certified.CertifiedMPC.shift`).

    Members
    -------
    CELL
        A cell's piece of a certified piecewise-quadratic ``V`` (:func:`certified_terminal`):
        the sublevel set ``Omega_c`` over the whole domain is invariant, so the successor lies
        in the domain, in the piece of whichever cell it reaches.
    INVARIANT
        The piece's own set ``{H x <= h, V(x) <= level}`` is invariant (the LQR piece,
        :func:`subsystem_terminal`, a piece given by hand): the successor lies in it.
    PLANT
        The polytope holds the *plant's* state and is robustly invariant for the plant under
        the law (:func:`~.plant_invariant.plant_invariant`): with a tube the plan's ``x_N``
        keeps its rows moved in by the error set of the sequence, so the plant lands in it.
    COST
        A terminal cost on a terminal set without a law (:class:`~pwaqr_drake.mpc.hybrid.
        HybridMPC`'s ``x_N'P_N x_N`` on ``X ∩ X_N``): nothing to shift.
    REST
        ``x_N = 0`` (the model-limit program, :mod:`pwaqr_drake.mpc.push_limit`).
    FREE
        No constraint on ``x_N`` and no cost.
    """

    CELL = "cell"
    INVARIANT = "invariant"
    PLANT = "plant"
    COST = "cost"
    REST = "rest"
    FREE = "free"


@dataclass(frozen=True, eq=False, repr=False)
class TerminalPiece(CompactRepr):
    """One piece of the terminal set and cost of an MPC problem
    (:class:`~pwaqr_drake.mpc.problem.MPCProblem`): ``V(x) = x'P x + 2 q'x + r`` on
    ``{x : H x <= h, V(x) <= level}``, with (for ``CELL`` and ``INVARIANT`` pieces) the law
    ``u = K x + b`` of mode ``mode``, which keeps the piece invariant and decreases ``V`` by
    the stage cost there.

    Attributes
    ----------
    V : PiecewiseQuadratic
        One piece: the terminal cost.
    H : ndarray, shape (k, n)
    h : ndarray, shape (k,)
    level : float or None
        The sublevel bound; None when the polytope alone is imposed (the LQR piece).
    K : ndarray, shape (m, n), or None
    b : ndarray, shape (m,), or None
        The law (None for a ``COST``, ``REST`` or ``FREE`` piece).
    mode : int or None
        The mode whose dynamics the law is certified for.
    source : str
        Where the piece comes from (the synthesis method, "lqr").
    kind : TerminalKind
        What makes it invariant (``INVARIANT`` by default, the kind of a piece given by hand).
    """

    V: PiecewiseQuadratic
    H: np.ndarray
    h: np.ndarray
    level: float | None
    K: np.ndarray | None
    b: np.ndarray | None
    mode: int | None
    source: str
    kind: TerminalKind = TerminalKind.INVARIANT

    @property
    def P(self) -> np.ndarray:
        """``P`` of :attr:`V`."""
        return self.V.P[0]

    @property
    def q(self) -> np.ndarray:
        """``q`` of :attr:`V`."""
        return self.V.q[0]

    @property
    def r(self) -> float:
        """``r`` of :attr:`V`."""
        return self.V.r[0]

    def value(self, x: np.ndarray) -> float:
        """``V(x)``.

        Parameters
        ----------
        x : (n,) ndarray
        """
        return self.V.value(x)


@dataclass(frozen=True, eq=False, repr=False)
class SequenceRows(CompactRepr):
    """The rows of one mode sequence ``(s_0, .., s_{N-1}, j)`` of an :class:`MPCProblem`.

    Attributes
    ----------
    sequence : tuple of int
    modes : tuple of int
        ``s_0 .. s_{N-1}``.
    piece : TerminalPiece
        Piece ``j``: its ``V`` is the terminal cost, its ``level`` (if any) bounds ``V(x_N)``.
    dynamics : tuple of (A, B, c)
        ``x_{k+1} = A x_k + B u_k + c`` of mode ``s_k``, per step.
    costs : tuple of (Q, R)
        The stage cost ``x_k'Q x_k + u_k'R u_k`` of mode ``s_k``, per step.
    start : (H, h)
        The rows of ``x_0`` (the plant's cell of ``s_0``).
    stages : tuple of (H, h)
        The rows of ``x_1 .. x_{N-1}`` (``N - 1`` of them).
    inputs : (F, f)
        The rows of every ``u_k``.
    terminal : (H, h)
        The rows of ``x_N`` (the piece's polytope).
    couplings : tuple of (Hx, Hu, h)
        Per step ``k = 0 .. N-1``, rows ``Hx x_k + Hu u_k <= h`` of the state and input of
        that step (robust MPC's model error rows, :meth:`~.tube.ErrorTube.error_rows`); empty
        (no steps) for the nominal problem.
    """

    sequence: tuple
    modes: tuple
    piece: TerminalPiece
    dynamics: tuple
    costs: tuple
    start: tuple
    stages: tuple
    inputs: tuple
    terminal: tuple
    couplings: tuple = ()

    @property
    def horizon(self) -> int:
        """``N``."""
        return len(self.modes)

    @property
    def num_states(self) -> int:
        """``n``."""
        return self.dynamics[0][0].shape[0]

    @property
    def num_inputs(self) -> int:
        """``m``."""
        return self.dynamics[0][1].shape[1]


@dataclass(frozen=True, eq=False, repr=False)
class MPCProblem(CompactRepr):
    """The data of an MPC problem (module docstring), read by every solver form.

    Attributes
    ----------
    system : PiecewiseAffineSystem
    horizon : int
        ``N``.
    Q, R : tuple of ndarray
        Per-mode stage costs of (12).
    margin : float
        The planning margin of :attr:`stage_cells` (0 for hybrid MPC).
    modes : tuple of int
        The modes a plan may use (hybrid MPC: those whose cell meets ``X``).
    start_cells : tuple of (H, h)
        Per mode, the rows of ``x_0`` in that mode.
    stage_cells : tuple of (H, h)
        Per mode, the rows of a planned ``x_k``, ``1 <= k <= N-1``.
    inputs : (F, f)
        ``U = {u : F u <= f}`` (``(0, m)`` rows without bounds).
    state_set : (G, g)
        ``X``: the domain (certified MPC), or the domain ∩ state bounds (hybrid MPC).
    pieces : tuple of TerminalPiece
    tightening : TubeTightening or None
        Robust MPC (:mod:`.tube`): the rows of each planned state ``x_k``, ``1 <= k <= N-1``,
        moved in by the error set of the modes before it, the rows of a ``PLANT`` terminal
        piece by the error set of the whole sequence (an ``INVARIANT`` piece of
        :mod:`.tube_terminal` is moved in already), and with a model error bound or a
        feedback the rows of every step's ``(x_k, u_k)`` (:attr:`SequenceRows.couplings`);
        None for the nominal problem.
    """

    system: PiecewiseAffineSystem
    horizon: int
    Q: tuple
    R: tuple
    margin: float
    modes: tuple
    start_cells: tuple
    stage_cells: tuple
    inputs: tuple
    state_set: tuple
    pieces: tuple
    tightening: object = None

    def check_state(self, x0: ArrayLike) -> np.ndarray:
        """``x0`` as a finite ``(n,)`` array in the state set ``X``.

        Parameters
        ----------
        x0 : (n,) array_like

        Raises
        ------
        ShapeError
            Not a finite vector of shape ``(n,)``.
        OutsideDomainError
            ``x0`` lies outside ``X`` (the domain ∩ ``state_bounds``).
        """
        n = self.system.num_states
        x0 = as_array(x0, (n,), "x0", finite=False)
        if not np.all(np.isfinite(x0)):
            raise ShapeError(f"x0 must be a finite vector of shape ({n},); got {x0!r}")
        if not contains(*self.state_set, x0):
            raise OutsideDomainError(f"x0 = {x0} lies outside the MPC state set "
                                     "(domain ∩ state_bounds)")
        return x0

    def num_sequences(self, cap: int) -> int:
        """The number of mode sequences from one first mode, counted only up to just past
        ``cap`` (a long horizon's count has more digits than Python formats).

        Parameters
        ----------
        cap : int
            Stop counting once the count exceeds it.
        """
        count = len(self.pieces)
        for _ in range(self.horizon - 1):
            if count > cap:
                break
            count *= len(self.modes)
        return count

    def sequences(self, first: int) -> list[tuple]:
        """The sequences ``(s_0, .., s_{N-1}, j)`` with ``s_0 = first``, every later mode in
        :attr:`modes` and every piece ``j``.

        Parameters
        ----------
        first : int
            The plant's mode of ``x_0``.

        Raises
        ------
        OptionError
            ``first`` is not a mode.
        """
        first = integer(first, "first", minimum=0, maximum=self.system.num_modes - 1)
        return [(first,) + middle + (j,)
                for middle in itertools.product(self.modes, repeat=self.horizon - 1)
                for j in range(len(self.pieces))]

    def rows(self, sequence: tuple) -> SequenceRows:
        """The rows of ``sequence`` (:class:`SequenceRows`): the one place they are written.

        Parameters
        ----------
        sequence : tuple of int
            ``(s_0, .., s_{N-1}, j)``.

        Raises
        ------
        OptionError
            Not ``N`` modes of the problem and a piece index.
        """
        sequence = tuple(sequence)
        *modes, j = sequence if sequence else (None,)
        if (len(modes) != self.horizon or not all(i in self.modes for i in modes)
                or j not in range(len(self.pieces))):
            raise OptionError(f"sequence must be {self.horizon} modes of {self.modes} and a "
                              f"terminal piece below {len(self.pieces)}; got {sequence!r}")
        pwa, piece, tube = self.system, self.pieces[j], self.tightening
        stages = tuple(self.stage_cells[i] for i in modes[1:])
        couplings = ()
        if tube is not None:
            # x_k after the modes s_0 .. s_{k-1} keeps the support of their error set E_k.
            stages = tuple(tube.rows(modes[:k], i, *cell)
                           for k, (i, cell) in enumerate(zip(modes[1:], stages), start=1))
            if tube.coupled:
                couplings = tuple(tube.couplings(modes[:k], i) for k, i in enumerate(modes))
        terminal = (piece.H, piece.h)
        if tube is not None and piece.kind is TerminalKind.PLANT:
            # The plant's x_N = z_N + e_N must lie in the piece: z_N keeps the support of E_N.
            terminal = tube.rows(tuple(modes), ("terminal", j), *terminal)
        return SequenceRows(
            sequence=sequence, modes=tuple(modes), piece=piece,
            dynamics=tuple((pwa.A[i], pwa.B[i], pwa.c[i]) for i in modes),
            costs=tuple((self.Q[i], self.R[i]) for i in modes),
            start=self.start_cells[modes[0]], stages=stages,
            inputs=self.inputs, terminal=terminal, couplings=couplings)


def input_rows(input_bounds: tuple | HPolyhedron | None, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``(F, f)`` of ``U = {u : F u <= f}`` (shape ``(0, m)`` without bounds).

    Parameters
    ----------
    input_bounds : (lower, upper) or HPolyhedron or None
    m : int
        The number of inputs.
    """
    if input_bounds is None:
        return np.zeros((0, m)), np.zeros(0)
    U = bounds_polyhedron(input_bounds, m, "input_bounds")
    return U.A(), U.b()


def check_piece(pwa: PiecewiseAffineSystem, k: int, piece: TerminalPiece) -> TerminalPiece:
    """A terminal piece given by hand, checked against ``pwa`` (float arrays, a convex
    ``V`` of one piece, a mode of ``pwa``, a positive level or None, kind ``INVARIANT`` or ``PLANT``).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    k : int
        Its position among the given pieces (for the messages).
    piece : TerminalPiece

    Raises
    ------
    ShapeError
        Wrong dimensions, or not a TerminalPiece.
    OptionError
        A bad mode, level or kind.
    MethodError
        ``P`` is not positive semidefinite.
    """
    n, m = pwa.num_states, pwa.num_inputs
    what = f"CertifiedMPC: terminal piece {k}"
    if not isinstance(piece, TerminalPiece) or not isinstance(piece.V, PiecewiseQuadratic):
        raise ShapeError(f"{what} must be a TerminalPiece with a PiecewiseQuadratic V")
    if piece.kind not in (TerminalKind.INVARIANT, TerminalKind.PLANT):
        raise OptionError(f"{what}: a piece given by hand must be of kind INVARIANT or PLANT "
                          f"(its own set invariant under its law); got {piece.kind}")
    if piece.V.num_pieces != 1:
        raise ShapeError(f"{what}: V must have one piece; got {piece.V.num_pieces}")
    rows = np.shape(piece.H)[0] if np.ndim(piece.H) == 2 else -1
    mode = integer(piece.mode, f"{what}: mode", minimum=0, maximum=pwa.num_modes - 1)
    level = None if piece.level is None else real(piece.level, f"{what}: level", lower=0.0,
                                                   strict=True)
    V = PiecewiseQuadratic.of(as_array(piece.P, (n, n), f"{what}: P"),
                              as_array(piece.q, (n,), f"{what}: q"), real(piece.r, f"{what}: r"),
                              what=what)
    V.check_convex(what)
    return TerminalPiece(
        V, as_array(piece.H, (rows, n), f"{what}: H"), as_array(piece.h, (rows,), f"{what}: h"),
        level, as_array(piece.K, (m, n), f"{what}: K"), as_array(piece.b, (m,), f"{what}: b"),
        mode, str(piece.source), piece.kind)


def certified_problem(pwa: PiecewiseAffineSystem, horizon: int, Q: tuple, R: tuple,
                      margin: float, stage_cells: list, inputs: tuple, pieces: list,
                      max_sequences: int, tightening=None) -> MPCProblem:
    """The problem of a certified MPC: ``x_0`` in its plant cell ∩ domain, the planned
    states in the planning cells ``stage_cells``, the given terminal pieces.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    horizon : int
    Q, R : tuple of ndarray
        Per-mode costs (checked).
    margin : float
        The margin of ``stage_cells``.
    stage_cells : list of (H, h)
        :func:`~pwaqr_drake.model.tighten.planning_cells`.
    inputs : (F, f)
    pieces : list of TerminalPiece
        Checked.
    max_sequences : int
        Refuse more sequences per first mode than this.
    tightening : TubeTightening, optional
        The error tube of robust MPC (:attr:`MPCProblem.tightening`).

    Raises
    ------
    MethodError
        No piece, or more than ``max_sequences`` sequences.
    """
    s = pwa.num_modes
    if not pieces:
        raise MethodError("CertifiedMPC needs at least one certified result or terminal piece")
    problem = MPCProblem(
        system=pwa, horizon=horizon, Q=tuple(Q), R=tuple(R), margin=margin,
        modes=tuple(range(s)), start_cells=tuple(cell_region(pwa, i) for i in range(s)),
        stage_cells=tuple(stage_cells), inputs=inputs,
        state_set=(pwa.domain.A(), pwa.domain.b()), pieces=tuple(pieces), tightening=tightening)
    if problem.num_sequences(max_sequences) > max_sequences:
        raise MethodError(f"certified MPC would enumerate {s}^{horizon - 1} x "
                          f"{len(pieces)} mode sequences (> max_sequences="
                          f"{max_sequences}); use a shorter horizon or "
                          "search='branch-and-bound'")
    return problem
