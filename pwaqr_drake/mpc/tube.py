"""The error tube of robust certified MPC: the reachable sets of the plant's error from its plan.

The plant is any model of an :class:`~pwaqr_drake.model.uncertainty.UncertainPWA` with any
disturbance, ``x+ = A^t x + B^t u + c^t + E w`` on the cell of mode ``s``; the plan is made on
the nominal model ``z+ = A_s z + B_s v + c_s`` from ``z_0 = x_0`` (the measured state), and the
plan's inputs are applied as they are (``u_k = v_k``: the re-planning at every step is the
feedback). The error ``e_k = x_k - z_k`` then obeys

    e_{k+1} = A_{s_k} e_k + d_k,   d_k = (A^t - A_s) x_k + (B^t - B_s) u_k + (c^t - c_s) + E w_k,

and ``d_k`` lies in the additive set ``D_s``, the hull of those terms over the vertex models,
the plant's cell ``x_k in X_s`` (with the domain), ``u_k in U`` and ``w_k in W``. The reachable
error set after the modes ``s_0 .. s_{k-1}`` is the Minkowski sum
``E_k = sum_{j<k} Phi_{k,j} D_{s_j}`` with ``Phi_{k,j} = A_{s_{k-1}} .. A_{s_{j+1}}``, and its
support in a direction ``a`` is the sum of the supports of the ``D_{s_j}`` in the directions
``Phi_{k,j}' a``; each is an LP over the cell and the input set per vertex model
(:func:`~pwaqr_drake.model.cells.maximize`). Rows of the plan tightened by these supports hold
for the plant (``docs/math.md``, "Robust certified MPC: tubes").

With a *model error bound* ``D-bar`` (:class:`ErrorBound`, a box in the error subspace) the
additive set of every mode is ``D-bar ⊕ E W`` instead: the plan itself then keeps the model
error of each of its steps in ``D-bar``, by the rows ``d^v(z_k, v_k) = (A^v - A) z_k +
(B^v - B) v_k + (c^v - c) in D-bar ⊖ (A^v - A) E_k`` for every vertex model ``v``
(:meth:`ErrorTube.error_rows`; exact in the measured ``x_0`` at ``k = 0``), affine in the plan.
The bound is then the plan's own, not the whole cell's (``docs/math.md``, "State-dependent
error bounds").

With a *feedback* ``K_e`` (``ErrorTube(feedback=...)``) the tube is that of the plant's input
``v_k + K_e e_k``: the error is carried by ``A_s + B_s K_e``, the error rows see
``(A^v - A) + (B^v - B) K_e``, and the inputs of later steps keep ``K_e E_k`` inside ``U``
(:meth:`ErrorTube.input_rows`); the dual-mode controller of :mod:`.dual_mode` uses it
(``docs/math.md``, "Robust certified MPC: the plant-side terminal set").

:class:`ErrorTube` computes and caches those supports; :class:`TubeTightening` is the hook of
:class:`~.problem.MPCProblem` that moves each planned row in by them.
"""

import itertools

import numpy as np

from ..errors import MethodError, ModelError, ShapeError
from ..validation import as_array, real
from ..model.cells import cell_region, maximize
from ..model.uncertainty import UncertainPWA

__all__ = ["ErrorBound", "ErrorTube", "TubeTightening"]

#: Entries of a direction or a model difference below this (relative to its largest entry)
#: are taken as zero: a row the error cannot reach is not tightened by rounding.
ZERO = 1e-12


class ErrorBound:
    """The model error bound ``D-bar_s = {U y : lower_s <= y <= upper_s}`` per mode ``s``, in
    an orthonormal basis ``U`` of the error subspace (:meth:`ErrorTube.error_subspace`).

    Parameters
    ----------
    basis : ndarray, shape (n, r)
    lower, upper : ndarray, shape (s, r)
        Per mode, ``lower <= upper``.

    Raises
    ------
    ShapeError
        Wrong shapes, or ``lower > upper`` somewhere.
    """

    def __init__(self, basis: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        basis = np.asarray(basis, dtype=float)
        lower, upper = (np.atleast_2d(np.asarray(part, dtype=float)) for part in (lower, upper))
        r = basis.shape[1] if basis.ndim == 2 else -1
        if (lower.shape != upper.shape or lower.shape[1:] != (r,)
                or not np.all(lower <= upper)):
            raise ShapeError(f"an ErrorBound needs lower <= upper of shape (modes, {r}); got "
                             f"{lower!r} and {upper!r}")
        self.basis, self.lower, self.upper = basis, lower, upper

    def support(self, mode: int, directions: np.ndarray) -> np.ndarray:
        """``max_{d in D-bar_s} a'd`` per row ``a`` of ``directions`` (k, n).

        Parameters
        ----------
        mode : int
        directions : ndarray, shape (k, n)
        """
        y = np.atleast_2d(directions) @ self.basis
        return np.maximum(y * self.lower[mode], y * self.upper[mode]).sum(axis=1)

    def rows(self, mode: int) -> tuple[np.ndarray, np.ndarray]:
        """``(G, g)`` with ``d in D-bar_s`` iff ``G d <= g`` for ``d`` in the error subspace:
        ``+-U'``.

        Parameters
        ----------
        mode : int
        """
        return (np.vstack([self.basis.T, -self.basis.T]),
                np.concatenate([self.upper[mode], -self.lower[mode]]))


class ErrorTube:
    """The additive sets ``D_s`` of an uncertain PWA system and the supports of the reachable
    error sets ``E_k`` along a mode sequence (module docstring).

    Parameters
    ----------
    uncertain : UncertainPWA
        Its nominal system is the planning model; its vertex models (with their affine terms
        as they are) and its disturbance are the plant's.
    inputs : (F, f)
        The input set ``U = {u : F u <= f}``; it must be bounded where a vertex model's ``B``
        differs from the nominal one.
    bound : ErrorBound, optional
        ``D-bar``: the additive set of every mode is ``D-bar ⊕ E W`` and the plans keep their
        model error in it (:meth:`error_rows`); None: the whole-cell sets ``D_s``.
    feedback : ndarray, shape (m, n), optional
        ``K_e``: the plant's input in the tube is ``v_k + K_e e_k``, so the error is carried by
        ``A_s + B_s K_e`` and the inputs of later steps keep ``K_e E_k`` in ``U``
        (:meth:`input_rows`); None: ``u_k = v_k``.

    Raises
    ------
    ShapeError
        ``uncertain`` is not an UncertainPWA, or ``inputs`` has the wrong shape.
    MethodError
        A vertex model's ``B`` differs from the nominal one and ``U`` is unbounded, or a cell
        is unbounded in a direction the model error grows along.
    """

    def __init__(self, uncertain: UncertainPWA, inputs: tuple,
                 bound: ErrorBound | None = None, feedback: np.ndarray | None = None) -> None:
        if not isinstance(uncertain, UncertainPWA):
            raise ShapeError(f"uncertain must be an UncertainPWA; got {type(uncertain).__name__}")
        self.uncertain = uncertain
        pwa = uncertain.nominal
        n, m = pwa.num_states, pwa.num_inputs
        F, f = (np.asarray(part, dtype=float) for part in inputs)
        if F.ndim != 2 or F.shape[1] != m or f.shape != (F.shape[0],):
            raise ShapeError(f"inputs must be (F, f) with F of shape (k, {m}); got {F.shape}")
        self.inputs = (F, f)
        #: Per mode, the differences (A^v - A, B^v - B, c^v - c) of its vertex models.
        self.differences = tuple(
            tuple((a - pwa.A[i], b - pwa.B[i], c - pwa.c[i]) for a, b, c in models)
            for i, models in enumerate(uncertain.vertices))
        self._joint = []
        for i in range(pwa.num_modes):
            H, h = cell_region(pwa, i)
            uses_inputs = any(np.any(dB) for _, dB, _ in self.differences[i])
            if uses_inputs and F.shape[0] == 0:
                raise MethodError(f"mode {i}: a vertex model's B differs from the nominal one, "
                                  "so the model error depends on u: input_bounds are needed")
            if uses_inputs:
                H = np.block([[H, np.zeros((len(h), m))], [np.zeros((len(f), n)), F]])
                h = np.concatenate([h, f])
            self._joint.append((H, h, uses_inputs))
        self._additive = {}
        if bound is not None and not isinstance(bound, ErrorBound):
            raise ShapeError(f"bound must be an ErrorBound or None; got {type(bound).__name__}")
        if bound is not None and (bound.basis.shape[0] != n
                                  or len(bound.lower) != pwa.num_modes):
            raise ShapeError(f"the ErrorBound must have a basis of {n} rows and a box per "
                             f"mode ({pwa.num_modes})")
        #: ``D-bar`` (:class:`ErrorBound`) or None.
        self.bound = bound
        #: ``K_e`` (m, n) or None: the plant's input is ``v_k + K_e e_k`` in the tube.
        self.feedback = None if feedback is None else as_array(feedback, (m, n), "feedback")
        #: Per mode, the matrix that carries the error one step: ``A_s + B_s K_e``.
        self.closed = tuple(pwa.A[i] + (0.0 if feedback is None else pwa.B[i] @ self.feedback)
                            for i in range(pwa.num_modes))

    @property
    def num_states(self) -> int:
        """``n``."""
        return self.uncertain.nominal.num_states

    def additive_support(self, mode: int, direction: np.ndarray) -> float:
        """``max_{d in D_s} a' d`` for the direction ``a`` and the mode ``s``: the largest model
        error plus disturbance along ``a`` over the cell, the input set and the vertex models.

        Parameters
        ----------
        mode : int
        direction : ndarray, shape (n,)

        Raises
        ------
        MethodError
            The cell (or ``U``) is unbounded along a direction the error grows in.
        """
        a = np.asarray(direction, dtype=float)
        scale = float(np.max(np.abs(a), initial=0.0))
        if scale == 0.0:
            return 0.0
        # A support is positively homogeneous: cache it for the direction of unit max-norm.
        a = a / scale
        key = (mode, np.round(a, 12).tobytes())
        if key not in self._additive and self.bound is not None:
            W = self.uncertain.disturbance
            self._additive[key] = float(self.bound.support(mode, a[None, :])[0]) + (
                0.0 if W is None else float(W.support(a[None, :])[0]))
        if key not in self._additive:
            H, h, uses_inputs = self._joint[mode]
            best = -np.inf
            for dA, dB, dc in self.differences[mode]:
                g = dA.T @ a
                if uses_inputs:
                    g = np.concatenate([g, dB.T @ a])
                g[np.abs(g) <= ZERO * max(1.0, float(np.max(np.abs(g))))] = 0.0
                value = 0.0 if not np.any(g) else maximize(H, h, g)
                if value is None:
                    raise ModelError(f"mode {mode}: its cell is empty")
                if not np.isfinite(value):
                    raise MethodError(f"mode {mode}: the model error is unbounded on its cell "
                                      "(bound the cell, or give input_bounds)")
                best = max(best, value + float(a @ dc))
            W = self.uncertain.disturbance
            self._additive[key] = best + (0.0 if W is None else float(W.support(a[None, :])[0]))
        return scale * self._additive[key]

    def error_subspace(self) -> np.ndarray:
        """An orthonormal basis ``U`` (n, r) of the smallest subspace that holds every additive
        term (the model differences' columns and affine terms, ``E``) and is invariant under every
        nominal ``A_s``: without a feedback every error set lies in it, and a row ``a`` with
        ``U'a = 0`` is never tightened (e.g. the box Valkyrie's contact rows, which its error
        never reaches); every model error lies in it in any case (the basis of ``D-bar``)."""
        pwa = self.uncertain.nominal
        W = self.uncertain.disturbance
        columns = [np.column_stack([dA, dB, dc]) for mode in self.differences
                   for dA, dB, dc in mode]
        if W is not None:
            columns.append(W.matrix)
        basis = np.zeros((self.num_states, 0))
        spanned = np.column_stack(columns)
        while True:
            U, sigma, _ = np.linalg.svd(np.column_stack([basis, spanned]), full_matrices=False)
            rank = int(np.sum(sigma > ZERO * max(1.0, float(np.max(sigma, initial=0.0)))))
            if rank == basis.shape[1]:
                return basis
            basis = U[:, :rank]
            spanned = np.column_stack([A @ basis for A in pwa.A])

    def fraction_bound(self, fraction: float, mode: int) -> ErrorBound:
        """Per mode ``s``, ``D-bar_s`` a ``fraction`` of the way from the box of the offsets of
        ``mode`` (the model errors ``c^v - c`` at ``z = 0, v = 0``, which the bound must hold
        for the plans to come to rest there) to the box of the whole-cell set ``D_s`` (without
        ``E W``), in the basis of :meth:`error_subspace`.

        Parameters
        ----------
        fraction : float or array_like, shape (r,) or (modes, r)
            In ``(0, 1]``; one for all, one per coordinate of the basis, or one per mode and
            coordinate.
        mode : int
            The terminal law's mode.

        Raises
        ------
        OptionError
            ``fraction`` outside ``(0, 1]``.
        ShapeError
            ``fraction`` of another length than the basis.
        """
        basis = self.error_subspace()
        r, count = basis.shape[1], self.uncertain.nominal.num_modes
        if np.ndim(fraction) > 2 or np.shape(fraction) not in ((), (r,), (count, r)):
            raise ShapeError(f"fraction must be a number, {r} numbers (one per coordinate of "
                             f"the error subspace) or ({count}, {r}) (per mode); got "
                             f"{fraction!r}")
        fraction = np.broadcast_to(np.array(
            [real(f, "fraction", lower=0.0, upper=1.0, strict=True)
             for f in np.ravel(np.asarray(fraction, dtype=float))]).reshape(np.shape(fraction)),
            (count, r))
        W = self.uncertain.disturbance
        whole = ErrorTube(self.uncertain, self.inputs)

        def side(s, a):
            w = 0.0 if W is None else float(W.support(a[None, :])[0])
            return whole.additive_support(s, a) - w
        modes = range(self.uncertain.nominal.num_modes)
        lower = np.array([[-side(s, -e) for e in basis.T] for s in modes])
        upper = np.array([[side(s, e) for e in basis.T] for s in modes])
        offsets = np.array([basis.T @ dc for _, _, dc in self.differences[mode]])
        rest_lower, rest_upper = np.min(offsets, axis=0), np.max(offsets, axis=0)
        return ErrorBound(basis, rest_lower + fraction * (lower - rest_lower),
                          rest_upper + fraction * (upper - rest_upper))

    def error_rows(self, prefix: tuple, mode: int) -> tuple:
        """``(Hx, Hu, h)``: the rows ``Hx z + Hu v <= h`` that keep the model error of a planned
        step ``(z, v)`` in mode ``mode`` after the modes ``prefix`` inside ``D-bar`` for every
        plant: ``G d^v(z, v) <= g - sigma_{E_k}((A^v - A)' G')`` per vertex model ``v``, with
        ``(G, g)`` the rows of ``D-bar`` (:meth:`ErrorBound.rows`) and ``E_k`` the error set
        after ``prefix`` (zero for the empty prefix: ``x_0`` is measured). Empty without a
        bound.

        Parameters
        ----------
        prefix : tuple of int
        mode : int
        """
        n, m = self.num_states, self.uncertain.nominal.num_inputs
        if self.bound is None:
            return np.zeros((0, n)), np.zeros((0, m)), np.zeros(0)
        G, g = self.bound.rows(mode)
        Hx, Hu, h = [], [], []
        for dA, dB, dc in self.differences[mode]:
            # The plant's (x, u) = (z + e, v + K_e e): its error moves by (dA + dB K_e) e.
            moved = dA if self.feedback is None else dA + dB @ self.feedback
            second = self.support(tuple(prefix), G @ moved)
            Hx.append(G @ dA), Hu.append(G @ dB), h.append(g - G @ dc - second)
        return np.vstack(Hx), np.vstack(Hu), np.concatenate(h)

    def input_rows(self, prefix: tuple) -> tuple:
        """``(Hx, Hu, h)``: with a feedback ``K_e``, the input rows of a planned step after the
        modes ``prefix``, ``F v <= f - sigma_{E_k}(K_e' F')``, so that the plant's input
        ``v + K_e e`` stays in ``U``; empty without a feedback, input bounds or a prefix.

        Parameters
        ----------
        prefix : tuple of int
        """
        n, m = self.num_states, self.uncertain.nominal.num_inputs
        F, f = self.inputs
        if self.feedback is None or not len(prefix) or not len(f):
            return np.zeros((0, n)), np.zeros((0, m)), np.zeros(0)
        return (np.zeros((len(f), n)), F,
                f - self.support(tuple(prefix), F @ self.feedback))

    def support(self, prefix: tuple, H: np.ndarray) -> np.ndarray:
        """``max_{e in E_k} a' e`` for each row ``a`` of ``H``, with ``E_k`` the error set after
        the modes ``prefix = (s_0, .., s_{k-1})`` (zero for the empty prefix: ``x_0`` is measured).

        Parameters
        ----------
        prefix : tuple of int
        H : ndarray, shape (r, n)
        """
        H = np.asarray(H, dtype=float)
        total = np.zeros(H.shape[0])
        directions = H.copy()             # Phi_{k,j}' a, from j = k - 1 down to 0
        for j in range(len(prefix) - 1, -1, -1):
            s = prefix[j]
            total += [self.additive_support(s, a) for a in directions]
            directions = directions @ self.closed[s]
        return total

    def propagated_support(self, horizon: int, direction: np.ndarray) -> float:
        """``max`` of ``a' Phi d`` over every sequence ``(s_0, .., s_{N-1})`` and
        ``d in D_{s_0}``, ``Phi = A_{s_{N-1}} .. A_{s_1}``: the support of the one-step error
        propagated to the end of the horizon (the shift of a plan carries it there).

        Parameters
        ----------
        horizon : int
            ``N >= 1``.
        direction : ndarray, shape (n,)
        """
        pwa = self.uncertain.nominal
        best = -np.inf
        for later in itertools.product(range(pwa.num_modes), repeat=horizon - 1):
            a = np.asarray(direction, dtype=float)
            for s in reversed(later):
                a = a @ self.closed[s]
            best = max(best, max(self.additive_support(s0, a) for s0 in range(pwa.num_modes)))
        return best


class TubeTightening:
    """The rows of a plan moved in by the error tube: the hook of
    :meth:`~.problem.MPCProblem.rows` (its ``tightening``).

    The rows of ``x_k`` after the modes ``(s_0, .., s_{k-1})`` lose the support of ``E_k``
    (:meth:`ErrorTube.support`); the inputs are not tightened (they are applied as planned).
    Each (prefix, row set) is computed once.

    Parameters
    ----------
    tube : ErrorTube
    """

    def __init__(self, tube: ErrorTube) -> None:
        if not isinstance(tube, ErrorTube):
            raise ShapeError(f"tube must be an ErrorTube; got {type(tube).__name__}")
        self.tube = tube
        self._rows = {}

    def rows(self, prefix: tuple, key, H: np.ndarray, h: np.ndarray) -> tuple:
        """``(H, h - support)`` of the rows ``(H, h)`` of a state after ``prefix``.

        Parameters
        ----------
        prefix : tuple of int
            The modes before the state.
        key : hashable
            Names the row set (the mode of a stage cell) for the cache.
        H : ndarray, shape (r, n)
        h : ndarray, shape (r,)
        """
        cache = (tuple(prefix), key)
        if cache not in self._rows:
            self._rows[cache] = h - self.tube.support(tuple(prefix), H)
        return H, self._rows[cache]

    @property
    def coupled(self) -> bool:
        """Whether the planned steps have rows in both state and input (a bound or a
        feedback)."""
        return self.tube.bound is not None or self.tube.feedback is not None

    def couplings(self, prefix: tuple, mode: int) -> tuple:
        """The rows ``(Hx, Hu, h)`` of a planned step in ``mode`` after ``prefix``: the model
        error rows (:meth:`ErrorTube.error_rows`, with a bound) and the input rows of the
        feedback (:meth:`ErrorTube.input_rows`).

        Parameters
        ----------
        prefix : tuple of int
            The modes before the step.
        mode : int
            The step's mode.
        """
        cache = (tuple(prefix), "error", mode)
        if cache not in self._rows:
            parts = (self.tube.error_rows(tuple(prefix), mode), self.tube.input_rows(prefix))
            self._rows[cache] = tuple(np.concatenate(rows) if rows[0].ndim == 1
                                      else np.vstack(rows) for rows in zip(*parts))
        return self._rows[cache]
