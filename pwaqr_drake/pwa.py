"""Discrete-time piecewise-affine (PWA) systems on polyhedral cells, paper eq. (1).

``x[k+1] = A_i x[k] + B_i u[k] + c_i``  for ``x[k]`` in cell ``X_i``, a subset of the domain.

The paper calls the affine term ``a_i``; we call it ``c_i`` (``a`` is Drake's
name for the inequality matrix of an ``HPolyhedron``).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.geometry.optimization import HPolyhedron

from .errors import CostError, ModelError, OutsideDomainError, ShapeError
from .polyhedra import whole_space

#: Slack used when testing membership of a point in a cell: ``H x <= h + tol * (1 + |h|)``.
#: Points on a shared boundary belong to every adjacent cell; :meth:`PiecewiseAffineSystem.mode_of`
#: then returns the lowest index (the tie rule).
MEMBERSHIP_TOLERANCE = 1e-9


def _as_matrix(value, shape, what):
    array = np.asarray(value, dtype=float)
    if array.shape != shape:
        raise ShapeError(f"{what} must have shape {shape}; got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ModelError(f"{what} has non-finite entries")
    return array


@dataclass(frozen=True)
class Trajectory:
    """A closed-loop trajectory returned by :meth:`PiecewiseAffineSystem.simulate`.

    Attributes
    ----------
    states : ndarray, shape (steps + 1, n)
    inputs : ndarray, shape (steps, m)
    modes : ndarray of int, shape (steps + 1,)
        The cell of each state (tie rule of :meth:`PiecewiseAffineSystem.mode_of`).
    stage_costs : ndarray, shape (steps,) or None
        ``x_k' Q_{i(k)} x_k + u_k' R_{i(k)} u_k``, eq. (12); None when no cost was given.
    """

    states: np.ndarray
    inputs: np.ndarray
    modes: np.ndarray
    stage_costs: np.ndarray | None

    @property
    def cost(self):
        """The accumulated cost (12) over the simulated horizon."""
        if self.stage_costs is None:
            raise ValueError("this trajectory was simulated without Q and R")
        return float(np.sum(self.stage_costs))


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

    Raises
    ------
    ShapeError
        A matrix has the wrong shape, or the lists disagree in length.
    ModelError
        Non-finite data; the origin lies in no cell or outside the domain; a cell that
        contains the origin has ``c_i != 0`` (the paper assumes ``a_i = 0`` on ``I0``).
    """

    def __init__(self, A, B, c=None, cells=None, domain=None):
        A = list(A)
        B = list(B)
        if not A:
            raise ShapeError("A must list at least one mode")
        if len(B) != len(A):
            raise ShapeError(f"A lists {len(A)} modes but B lists {len(B)}")
        first_a = np.asarray(A[0], dtype=float)
        first_b = np.asarray(B[0], dtype=float)
        if first_a.ndim != 2 or first_a.shape[0] != first_a.shape[1]:
            raise ShapeError(f"mode 0: A must be square (n, n); got {first_a.shape}")
        if first_b.ndim != 2:
            raise ShapeError(f"mode 0: B must be a 2-D (n, m) array; got {first_b.shape}")
        n, m = first_a.shape[0], first_b.shape[1]
        self._A = tuple(_as_matrix(a, (n, n), f"mode {i}: A") for i, a in enumerate(A))
        self._B = tuple(_as_matrix(b, (n, m), f"mode {i}: B") for i, b in enumerate(B))
        if c is None:
            c = [np.zeros(n)] * len(A)
        c = list(c)
        if len(c) != len(A):
            raise ShapeError(f"A lists {len(A)} modes but c lists {len(c)}")
        self._c = tuple(_as_matrix(ci, (n,), f"mode {i}: c") for i, ci in enumerate(c))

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
            _as_matrix(cell.A(), (cell.A().shape[0], n), f"mode {i}: cell H")
            _as_matrix(cell.b(), (cell.A().shape[0],), f"mode {i}: cell h")
        self._cells = tuple(cells)
        if domain is None:
            domain = whole_space(n)
        if not isinstance(domain, HPolyhedron) or domain.ambient_dimension() != n:
            raise ShapeError(f"domain must be an HPolyhedron in R^{n}")
        self._domain = domain

        origin = np.zeros(n)
        if not self._contains(domain.A(), domain.b(), origin):
            raise ModelError("the origin lies outside the domain")
        self._origin_modes = tuple(
            i for i, cell in enumerate(cells) if self._contains(cell.A(), cell.b(), origin))
        if not self._origin_modes:
            raise ModelError("the origin lies in no cell; the paper requires it to be an equilibrium")
        for i in self._origin_modes:
            if np.any(self._c[i] != 0):
                raise ModelError(
                    f"mode {i}: c = {self._c[i]} is nonzero but cell {i} contains the origin "
                    "(the paper assumes a_i = 0 for i in I0)")

    @classmethod
    def from_linear(cls, A, B):
        """The one-mode PWA system ``x+ = A x + B u`` on the whole space."""
        return cls([A], [B])

    @staticmethod
    def _contains(H, h, x):
        return bool(np.all(H @ x <= h + MEMBERSHIP_TOLERANCE * (1.0 + np.abs(h))))

    @property
    def num_modes(self):
        """Number of modes (cells) ``s``."""
        return len(self._A)

    @property
    def num_states(self):
        """State dimension ``n``."""
        return self._A[0].shape[0]

    @property
    def num_inputs(self):
        """Input dimension ``m``."""
        return self._B[0].shape[1]

    @property
    def A(self):
        """Tuple of the modes' state matrices."""
        return self._A

    @property
    def B(self):
        """Tuple of the modes' input matrices."""
        return self._B

    @property
    def c(self):
        """Tuple of the modes' affine terms (the paper's ``a_i``)."""
        return self._c

    @property
    def cells(self):
        """Tuple of the modes' cells as ``HPolyhedron``."""
        return self._cells

    @property
    def domain(self):
        """The state set ``𝕏`` as an ``HPolyhedron``."""
        return self._domain

    @property
    def origin_modes(self):
        """``I0``: the indices of the cells that contain the origin."""
        return self._origin_modes

    @property
    def other_modes(self):
        """``I1 = I \\ I0``: the cells that do not contain the origin."""
        return tuple(i for i in range(self.num_modes) if i not in self._origin_modes)

    @property
    def is_linear(self):
        """True when every affine term is zero (every mode is linear)."""
        return all(not np.any(ci) for ci in self._c)

    def all_transitions(self):
        """The default transition set ``S = I x I`` as a tuple of pairs ``(i, j)``."""
        s = self.num_modes
        return tuple((i, j) for i in range(s) for j in range(s))

    def check_transitions(self, transitions):
        """Validate a user-given transition set ``S`` and return it as a sorted tuple.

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

    def mode_of(self, x):
        """Return the index of the cell containing ``x``.

        A point on a boundary shared by several cells belongs to all of them (within
        :data:`MEMBERSHIP_TOLERANCE`); the lowest index is returned.

        Raises
        ------
        OutsideDomainError
            ``x`` lies outside the domain or in no cell.
        """
        x = _as_matrix(x, (self.num_states,), "state x")
        if not self._contains(self._domain.A(), self._domain.b(), x):
            raise OutsideDomainError(f"state {x} lies outside the domain")
        for i, cell in enumerate(self._cells):
            if self._contains(cell.A(), cell.b(), x):
                return i
        raise OutsideDomainError(f"state {x} lies in no cell")

    def step(self, x, u):
        """Return ``A_i x + B_i u + c_i`` with ``i = mode_of(x)``."""
        i = self.mode_of(x)
        u = _as_matrix(u, (self.num_inputs,), "input u")
        return self._A[i] @ x + self._B[i] @ u + self._c[i]

    def per_mode_costs(self, Q, R):
        """Validate the cost matrices of (12) and return them as per-mode tuples.

        ``Q`` and ``R`` are either one matrix shared by all modes or a sequence with one
        matrix per mode. ``Q_i`` must be symmetric PSD and ``R_i`` symmetric PD.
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
            Qi = _as_matrix(Qi, (n, n), f"mode {i}: Q")
            Ri = _as_matrix(Ri, (m, m), f"mode {i}: R")
            for name, M, strict in (("Q", Qi, False), ("R", Ri, True)):
                scale = max(1.0, float(np.max(np.abs(M))))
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

    def simulate(self, x0, controller, steps, Q=None, R=None):
        """Simulate the closed loop ``x+ = A_i x + B_i controller(x) + c_i``.

        Parameters
        ----------
        x0 : array_like, shape (n,)
        controller : callable
            ``controller(x) -> u`` with ``u`` of shape (m,).
        steps : int
            Number of steps to simulate.
        Q, R : optional
            Cost matrices of (12) (shared or per mode); when given, the stage costs are
            recorded and :attr:`Trajectory.cost` is their sum.

        Returns
        -------
        Trajectory
        """
        if (Q is None) != (R is None):
            raise ShapeError("give both Q and R, or neither")
        costs = self.per_mode_costs(Q, R) if Q is not None else None
        x = _as_matrix(x0, (self.num_states,), "initial state x0")
        states, inputs, modes, stage = [x], [], [self.mode_of(x)], []
        for _ in range(int(steps)):
            i = modes[-1]
            u = _as_matrix(controller(x), (self.num_inputs,), "controller output u")
            if costs is not None:
                stage.append(float(x @ costs[0][i] @ x + u @ costs[1][i] @ u))
            x = self._A[i] @ x + self._B[i] @ u + self._c[i]
            states.append(x)
            inputs.append(u)
            modes.append(self.mode_of(x))
        return Trajectory(
            states=np.array(states),
            inputs=np.array(inputs).reshape(int(steps), self.num_inputs),
            modes=np.array(modes, dtype=int),
            stage_costs=np.array(stage) if costs is not None else None,
        )

    def __repr__(self):
        return (f"PiecewiseAffineSystem(num_modes={self.num_modes}, num_states={self.num_states}, "
                f"num_inputs={self.num_inputs}, origin_modes={self.origin_modes})")
