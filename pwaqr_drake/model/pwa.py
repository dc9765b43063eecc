"""Discrete-time piecewise-affine (PWA) systems on polyhedral cells, paper eq. (1).

``x[k+1] = A_i x[k] + B_i u[k] + c_i``  for ``x[k]`` in cell ``X_i``, a subset of the domain.

The paper calls the affine term ``a_i``; we call it ``c_i`` (``a`` is Drake's
name for the inequality matrix of an ``HPolyhedron``).
"""

import math

import numpy as np
from pydrake.geometry.optimization import HPolyhedron

from ..errors import CostError, ModelError, OutsideDomainError, ShapeError
from ..validation import as_array
from .cover import overlaps, uncovered_pieces
from .lcs import LCSModes, lcs_modes
from .polyhedra import (INTERIOR_TOLERANCE, MEMBERSHIP_TOLERANCE, PolyhedronStack, contains,
                        inscribed_ball, whole_space)

__all__ = ["MEMBERSHIP_TOLERANCE", "OUTSIDE", "PiecewiseAffineSystem", "as_system"]

#: The mode recorded for a state outside the domain (or in no cell): see
#: :meth:`PiecewiseAffineSystem.modes_of` and
#: :class:`~pwaqr_drake.model.simulation.Trajectory`.
OUTSIDE = -1


class PiecewiseAffineSystem:
    """A discrete-time PWA system ``x+ = A_i x + B_i u + c_i`` on cells ``X_i`` (eq. (1)).

    Parameters
    ----------
    A : sequence of (n, n) arrays, one per mode
    B : sequence of (n, m) arrays, one per mode
    c : sequence of (n,) arrays, optional
        Affine terms (the paper's ``a_i``); zero when omitted.
    cells : sequence of HPolyhedron, optional
        ``X_i = {x | H_i x <= h_i}``; use :func:`pwaqr_drake.cell_from_geq` for the
        paper's ``E_i x >= e_i``. May be omitted only for a single mode (whole space).
    domain : HPolyhedron, optional
        The state set ``𝕏`` that the cells partition; ``R^n`` when omitted.
    partition : bool, optional
        True only when the caller has proved that the cells partition the domain (as
        :meth:`from_lcs` does where :attr:`~pwaqr_drake.model.lcs.LCSModes.partition` holds):
        the pairwise overlap LPs are skipped and no part of the domain is taken to be in no
        cell (:meth:`uncovered_pieces`, :attr:`partition`). Default False: both are checked.

    Raises
    ------
    ShapeError
        A matrix has the wrong shape, or the lists disagree in length.
    ModelError
        Non-finite data; a cell is empty or has no interior within the domain (one LP per
        cell, :func:`pwaqr_drake.model.polyhedra.inscribed_ball`); two cells overlap, i.e. their
        intersection has an interior (one LP per pair, :func:`pwaqr_drake.model.cover.overlaps`;
        the message names a point in both); the origin lies in no cell or
        outside the domain; a cell that contains the origin has ``c_i != 0`` (the paper
        assumes ``a_i = 0`` on ``I0``).
    """

    def __init__(self, A, B, c=None, cells=None, domain=None, *, partition: bool = False) -> None:
        A = list(A)
        B = list(B)
        if not A:
            raise ShapeError("A must list at least one mode")
        if len(B) != len(A):
            raise ShapeError(f"A lists {len(A)} modes but B lists {len(B)}")
        first_a = as_array(A[0], None, "mode 0: A", finite=False)
        first_b = as_array(B[0], None, "mode 0: B", finite=False)
        if first_a.ndim != 2 or first_a.shape[0] != first_a.shape[1]:
            raise ShapeError(f"mode 0: A must be square (n, n); got {first_a.shape}")
        if first_b.ndim != 2:
            raise ShapeError(f"mode 0: B must be a 2-D (n, m) array; got {first_b.shape}")
        n, m = first_a.shape[0], first_b.shape[1]
        self._A = tuple(as_array(a, (n, n), f"mode {i}: A") for i, a in enumerate(A))
        self._B = tuple(as_array(b, (n, m), f"mode {i}: B") for i, b in enumerate(B))
        if c is None:
            c = [np.zeros(n)] * len(A)
        c = list(c)
        if len(c) != len(A):
            raise ShapeError(f"A lists {len(A)} modes but c lists {len(c)}")
        self._c = tuple(as_array(ci, (n,), f"mode {i}: c") for i, ci in enumerate(c))

        if cells is None:
            if len(A) != 1:
                raise ShapeError(f"cells must be given for a system with {len(A)} modes")
            cells = [whole_space(n)]
        cells = list(cells)
        if len(cells) != len(A):
            raise ShapeError(f"A lists {len(A)} modes but cells lists {len(cells)}")
        for i, cell in enumerate(cells):
            if not isinstance(cell, HPolyhedron):
                raise ShapeError(f"mode {i}: cell must be an HPolyhedron; got {type(cell).__name__}")
            if cell.ambient_dimension() != n:
                raise ShapeError(
                    f"mode {i}: cell has ambient dimension {cell.ambient_dimension()}, expected {n}")
            as_array(cell.A(), (cell.A().shape[0], n), f"mode {i}: cell H")
            as_array(cell.b(), (cell.A().shape[0],), f"mode {i}: cell h")
        self._cells = tuple(cells)
        if domain is None:
            domain = whole_space(n)
        if not isinstance(domain, HPolyhedron) or domain.ambient_dimension() != n:
            raise ShapeError(f"domain must be an HPolyhedron in R^{n}")
        self._domain = domain

        for i, cell in enumerate(cells):
            radius, _ = inscribed_ball(np.vstack([cell.A(), domain.A()]),
                                       np.concatenate([cell.b(), domain.b()]))
            if radius < -INTERIOR_TOLERANCE:
                raise ModelError(f"mode {i}: the cell is empty within the domain")
            if radius <= INTERIOR_TOLERANCE:
                # A flat cell holds only boundary points of its neighbours; the tie rule
                # would hand them to it and no sample of it could check a certificate.
                raise ModelError(f"mode {i}: the cell has no interior within the domain "
                                 f"(largest inscribed ball radius {radius:.3g})")
        # Two dynamics at one state: refused here, where it is cheap (one LP per pair).
        for i, j, point in ([] if partition else overlaps(domain, cells)[:1]):
            raise ModelError(f"cells {i} and {j} overlap: the state {point} lies inside both "
                             "(the cells must partition the domain; only boundaries may be "
                             "shared)")
        self._partition = bool(partition)
        self._uncovered = {(): ()} if partition else {}
        self._lcs = None
        # Cells first, the domain last (see locate).
        self._lookup = PolyhedronStack([*cells, domain])
        self._num_modes = len(cells)
        self._state_shape = (n,)
        # In a bounded domain a non-finite state always has a positive or NaN excess over
        # some domain row, so the lookup itself rejects it (see mode_of).
        self._lookup_rejects_non_finite = domain.IsBounded()

        origin = np.zeros(n)
        if not contains(domain.A(), domain.b(), origin):
            raise ModelError("the origin lies outside the domain")
        self._origin_modes = tuple(
            i for i, cell in enumerate(cells) if contains(cell.A(), cell.b(), origin))
        if not self._origin_modes:
            raise ModelError("the origin lies in no cell; the paper requires it to be an equilibrium")
        for i in self._origin_modes:
            if np.any(self._c[i] != 0):
                raise ModelError(
                    f"mode {i}: c = {self._c[i]} is nonzero but cell {i} contains the origin "
                    "(the paper assumes a_i = 0 for i in I0)")

    @classmethod
    def from_linear(cls, A, B) -> "PiecewiseAffineSystem":
        """The one-mode PWA system ``x+ = A x + B u`` on the whole space.

        Parameters
        ----------
        A, B : array_like
        """
        return cls([A], [B])

    @classmethod
    def from_lcs(cls, A, B, D, E, F, c=None, d=None, H=None, *, domain, time_step=None,
                 discretization="zoh") -> "PiecewiseAffineSystem":
        """The PWA model of a linear complementarity system, one mode per non-empty set of
        active contacts (:func:`pwaqr_drake.model.lcs.lcs_modes`, same arguments and
        errors); its :attr:`lcs` gives the contact forces of each mode.

        Parameters
        ----------
        A, B, D, E, F, c, d, H : array_like
            The LCS, shapes (n, n), (n, k), (n, m), (m, n), (m, m), (m,), (n,), (m, k).
        domain, time_step, discretization
            All as in :func:`~pwaqr_drake.model.lcs.lcs_modes` (``c``, ``d``, ``H`` optional).

        Raises
        ------
        ModelError
            Also when the origin's mode has a nonzero affine term (the origin must be an
            equilibrium: ``D lam(0) + d = 0``).
        """
        modes = lcs_modes(A, B, D, E, F, c, d, H, domain=domain, time_step=time_step,
                          discretization=discretization)
        # Where lcs_modes proves that the cells partition the domain (docs/math.md, "The cells
        # of an LCS cover its domain"), the overlap LPs (s^2 / 2) and the cover LPs are skipped.
        system = cls(modes.A, modes.B, modes.c, cells=modes.cells, domain=modes.domain,
                     partition=modes.partition)
        system._lcs = modes
        return system

    @property
    def partition(self) -> bool:
        """True when the cells were proven at construction to partition the domain (the
        ``partition`` argument): :meth:`uncovered_pieces` then solves no LP."""
        return self._partition

    @property
    def lcs(self) -> LCSModes | None:
        """The complementarity modes of a system made by :meth:`from_lcs` (None otherwise)."""
        return self._lcs

    @property
    def num_modes(self) -> int:
        """Number of modes (cells) ``s``."""
        return len(self._A)

    @property
    def num_states(self) -> int:
        """State dimension ``n``."""
        return self._A[0].shape[0]

    @property
    def num_inputs(self) -> int:
        """Input dimension ``m``."""
        return self._B[0].shape[1]

    @property
    def A(self) -> tuple:
        """Tuple of the modes' state matrices."""
        return self._A

    @property
    def B(self) -> tuple:
        """Tuple of the modes' input matrices."""
        return self._B

    @property
    def c(self) -> tuple:
        """Tuple of the modes' affine terms (the paper's ``a_i``)."""
        return self._c

    @property
    def cells(self) -> tuple:
        """Tuple of the modes' cells as ``HPolyhedron``."""
        return self._cells

    @property
    def domain(self) -> HPolyhedron:
        """The state set ``𝕏`` as an ``HPolyhedron``."""
        return self._domain

    @property
    def origin_modes(self) -> tuple:
        """``I0``: the indices of the cells that contain the origin."""
        return self._origin_modes

    @property
    def other_modes(self) -> tuple:
        """``I1 = I \\ I0``: the cells that do not contain the origin."""
        return tuple(i for i in range(self.num_modes) if i not in self._origin_modes)

    @property
    def is_linear(self) -> bool:
        """True when every affine term is zero (every mode is linear)."""
        return all(not np.any(ci) for ci in self._c)

    def uncovered_pieces(self, covered=()) -> tuple:
        """The parts of the domain in no cell (and in none of ``covered``), as disjoint
        polyhedra ``(H, h)`` (``{x : H x <= h}``, the domain's rows left out), computed once
        by :func:`pwaqr_drake.model.cover.uncovered_pieces` and cached.

        :func:`pwaqr_drake.certified_region` and :func:`pwaqr_drake.synthesize_pl` add them
        to the ``gaps`` they are given (``covered``), so that a certified region never
        steps into a part of the domain the cells leave out.

        Parameters
        ----------
        covered : default ()

        Raises
        ------
        ModelError
            The cover needs more LPs than :data:`pwaqr_drake.model.cover.MAX_COVER_LPS`.
        """
        covered = tuple((np.asarray(H, dtype=float), np.asarray(h, dtype=float))
                        for H, h in covered)
        key = tuple((H.shape, H.tobytes(), h.tobytes()) for H, h in covered)
        if key not in self._uncovered:
            self._uncovered[key] = uncovered_pieces(self._domain, self._cells, covered)
        return self._uncovered[key]

    def all_transitions(self) -> tuple:
        """The default transition set ``S = I x I`` as a tuple of pairs ``(i, j)``."""
        s = self.num_modes
        return tuple((i, j) for i in range(s) for j in range(s))

    def check_transitions(self, transitions) -> tuple:
        """Validate a user-given transition set ``S`` and return it as a sorted tuple.

        Parameters
        ----------
        transitions : sequence of (int, int) or str, optional

        Raises
        ------
        ShapeError
            A pair is not a pair of mode indices, or some mode has no outgoing pair
            (its Lyapunov matrix would be unconstrained).
        """
        s = self.num_modes
        pairs = []
        for pair in transitions:
            if len(pair) != 2 or not all(isinstance(k, (int, np.integer)) for k in pair):
                raise ShapeError(f"transition {pair!r} is not a pair of mode indices")
            i, j = int(pair[0]), int(pair[1])
            if not (0 <= i < s and 0 <= j < s):
                raise ShapeError(f"transition ({i}, {j}) names a mode outside 0..{s - 1}")
            pairs.append((i, j))
        pairs = tuple(sorted(set(pairs)))
        for i in range(s):
            if not any(p[0] == i for p in pairs):
                raise ShapeError(f"mode {i} has no outgoing transition in S")
        return pairs

    def locate(self, x) -> int:
        """The lowest cell containing ``x`` (shape (n,), float); ``-1`` outside the domain
        (or for NaN), ``-2`` inside the domain but in no cell.

        Unchecked, for the simulator's inner loop: ``x`` must already be a float vector of
        shape (n,); :meth:`mode_of` is the checked form that raises instead.

        Parameters
        ----------
        x : array_like, shape (n,)
        """
        excess = self._lookup.excess(x)
        if excess[-1] != 0.0:
            return -1
        # The domain's excess is 0, so the first minimum is the lowest containing cell, or
        # the domain itself when no cell contains x.
        i = int(excess.argmin())
        return i if i < self._num_modes else -2

    def mode_of(self, x) -> int:
        """Return the index of the cell containing ``x``.

        A point on a boundary shared by several cells belongs to all of them (within
        :data:`MEMBERSHIP_TOLERANCE`); the lowest index is returned. The cells' inequalities
        are stacked once at construction, so this is one matrix-vector product.

        Parameters
        ----------
        x : array_like, shape (n,)

        Raises
        ------
        ShapeError
            ``x`` is not a vector of size ``n``.
        ModelError
            ``x`` has non-finite entries.
        OutsideDomainError
            ``x`` lies outside the domain or in no cell.
        """
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as error:
            raise ShapeError(f"state x must be a vector of {self.num_states} numbers; got "
                             f"{x!r}") from error
        if x.shape != self._state_shape:
            raise ShapeError(f"state x must have shape ({self.num_states},); got {x.shape}")
        i = self.locate(x)
        # The sum is finite for every finite x short of overflow; the exact test settles that.
        if i < 0 or (not self._lookup_rejects_non_finite and not math.isfinite(x.sum())
                     and not np.isfinite(x).all()):
            as_array(x, (self.num_states,), "state x")
            where = "outside the domain" if i == -1 else "in no cell"
            raise OutsideDomainError(f"state {x} lies {where}")
        return i

    def modes_of(self, states) -> np.ndarray:
        """The cell of every row of ``states`` (shape (N, n)), :data:`OUTSIDE` for a row
        outside the domain or in no cell; the tie rule of :meth:`mode_of`.

        Parameters
        ----------
        states : array_like, shape (N, n)

        Raises
        ------
        ShapeError
            ``states`` is not an (N, n) array.
        ModelError
            ``states`` has non-finite entries.
        """
        states = np.asarray(states, dtype=float)
        if states.ndim != 2 or states.shape[1] != self.num_states:
            raise ShapeError(f"states must have shape (N, {self.num_states}); "
                             f"got {states.shape}")
        as_array(states, states.shape, "states")
        inside = self._lookup.contains_many(states)
        modes = inside[:, :-1].argmax(axis=1)
        found = inside[:, :-1].any(axis=1) & inside[:, -1]
        return np.where(found, modes, OUTSIDE)

    def step(self, x, u) -> np.ndarray:
        """Return ``A_i x + B_i u + c_i`` with ``i = mode_of(x)``.

        Parameters
        ----------
        x : array_like, shape (n,)
        u : array_like, shape (m,)
        """
        i = self.mode_of(x)
        x = np.asarray(x, dtype=float)
        u = as_array(u, (self.num_inputs,), "input u")
        return self._A[i] @ x + self._B[i] @ u + self._c[i]

    def per_mode_costs(self, Q, R) -> tuple:
        """Validate the cost matrices of (12) and return them as per-mode tuples.

        ``Q`` and ``R`` are either one matrix shared by all modes or a sequence with one
        matrix per mode. ``Q_i`` must be symmetric PSD and ``R_i`` symmetric PD.

        Parameters
        ----------
        Q, R : array_like or sequence of array_like
        """
        n, m, s = self.num_states, self.num_inputs, self.num_modes

        def expand(value, name):
            try:
                array = np.asarray(value, dtype=float)
            except ValueError as error:
                raise ShapeError(f"{name} must be one matrix or one matrix per mode") from error
            if array.ndim == 2:
                return [array] * s
            if array.ndim != 3 or array.shape[0] != s:
                raise ShapeError(
                    f"{name} must be one matrix or a list of {s} matrices (one per mode); "
                    f"got an array of shape {array.shape}")
            return list(array)

        Qs, Rs = [], []
        for i, (Qi, Ri) in enumerate(zip(expand(Q, "Q"), expand(R, "R"))):
            Qi = as_array(Qi, (n, n), f"mode {i}: Q")
            Ri = as_array(Ri, (m, m), f"mode {i}: R")
            for name, M, strict in (("Q", Qi, False), ("R", Ri, True)):
                # Relative to the matrix itself: R = 1e-12 is a valid cost in other units.
                scale = float(np.max(np.abs(M)))
                if np.max(np.abs(M - M.T)) > 1e-12 * scale:
                    raise CostError(f"mode {i}: {name} is not symmetric")
                lowest = float(np.min(np.linalg.eigvalsh(M)))
                if (strict and lowest <= 1e-12 * scale) or (not strict and lowest < -1e-12 * scale):
                    kind = "positive definite" if strict else "positive semidefinite"
                    raise CostError(
                        f"mode {i}: {name} must be {kind}; its smallest eigenvalue is {lowest:.3g}")
            Qs.append(0.5 * (Qi + Qi.T))
            Rs.append(0.5 * (Ri + Ri.T))
        return tuple(Qs), tuple(Rs)

    def __repr__(self) -> str:
        return (f"PiecewiseAffineSystem(num_modes={self.num_modes}, num_states={self.num_states}, "
                f"num_inputs={self.num_inputs}, origin_modes={self.origin_modes})")


def as_system(value, what: str = "pwa") -> PiecewiseAffineSystem:
    """``value`` if it is a :class:`PiecewiseAffineSystem`.

    Parameters
    ----------
    value : object
    what : str, default 'pwa'

    Raises
    ------
    ShapeError
        Anything else (a file name, a dict, a Drake System: build the model first).
    """
    if not isinstance(value, PiecewiseAffineSystem):
        raise ShapeError(f"{what} must be a PiecewiseAffineSystem; got {type(value).__name__}")
    return value

