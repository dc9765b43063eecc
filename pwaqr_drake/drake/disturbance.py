"""A disturbance source: a Drake ``LeafSystem`` that outputs ``w_k`` in a polytope ``W``.

:class:`DisturbanceSource` holds ``w_k`` constant over step ``k`` (``t`` in
``[k T, (k + 1) T)``), chosen by a policy ``(k) -> w``: :meth:`DisturbanceSource.random`
draws it within ``W`` (seeded, the same ``w_k`` whatever order the steps are evaluated in),
:meth:`DisturbanceSource.worst_vertex` is the vertex of ``W`` that maximizes a linear
functional ``a' w`` (the adversary that pushes one constraint), and any callable gives an
adversary of the user's. :class:`AdversarialDisturbance` is the adversary of the current plan:
fed the model state and the controller's input, it outputs the vertex of ``W`` that drives
the tightest row of the predicted next state furthest (:func:`binding_disturbance`).
"""

from collections.abc import Callable

import numpy as np
from pydrake.systems.framework import BasicVector, Context, InputPort, LeafSystem, OutputPort

from ..errors import ShapeError
from ..model.pwa import PiecewiseAffineSystem
from ..model.uncertainty import DisturbanceSet
from ..validation import as_array, integer
from .systems import as_period

__all__ = ["AdversarialDisturbance", "DisturbanceSource", "binding_disturbance"]


class DisturbanceSource(LeafSystem):
    """Outputs ``w_k = policy(k)`` on step ``k`` of period ``time_step``.

    Ports
    -----
    output ``w`` (q)
        The disturbance; no inputs.

    Parameters
    ----------
    disturbance : DisturbanceSet
        ``W``: its dimension ``q`` is the port's size. The policy's values are not projected
        on ``W``: a callable policy is trusted to stay in it (:meth:`random` and
        :meth:`worst_vertex` do).
    time_step : float
    policy : callable
        ``policy(k) -> w`` (shape (q,)) for the integer step ``k >= 0``.
    """

    def __init__(self, disturbance: DisturbanceSet, time_step: float,
                 policy: Callable[[int], np.ndarray]) -> None:
        LeafSystem.__init__(self)
        if not isinstance(disturbance, DisturbanceSet):
            raise ShapeError(f"disturbance must be a DisturbanceSet; got "
                             f"{type(disturbance).__name__}")
        if not callable(policy):
            raise ShapeError("policy must be a callable (k) -> w")
        self._set, self._period, self._policy = disturbance, as_period(time_step), policy
        self._port = self.DeclareVectorOutputPort("w", disturbance.vertices.shape[1],
                                                  self._output)

    @classmethod
    def random(cls, disturbance: DisturbanceSet, time_step: float,
               seed: int = 0) -> "DisturbanceSource":
        """``w_k`` random in ``W`` (:meth:`~pwaqr_drake.model.uncertainty.DisturbanceSet.
        sample` with the generator seeded by ``(seed, k)``).

        Parameters
        ----------
        disturbance : DisturbanceSet
        time_step : float
            The period (s) of the steps.
        seed : int, default 0
            Non-negative; step ``k`` draws with the generator seeded by ``(seed, k)``.
        """
        seed = integer(seed, "seed", minimum=0)
        return cls(disturbance, time_step,
                   lambda k: disturbance.sample(np.random.default_rng([seed, k]), 1)[0])

    @classmethod
    def worst_vertex(cls, disturbance: DisturbanceSet, time_step: float,
                     functional: np.ndarray) -> "DisturbanceSource":
        """``w_k`` the vertex of ``W`` with the largest ``a' w`` (``a = functional``, shape
        (q,)) at every step.

        Parameters
        ----------
        disturbance : DisturbanceSet
        time_step : float
            The period (s) of the steps.
        functional : ndarray, shape (q,)
            ``a``.
        """
        a = as_array(functional, (disturbance.vertices.shape[1],), "functional")
        vertex = disturbance.vertices[int(np.argmax(disturbance.vertices @ a))].copy()
        return cls(disturbance, time_step, lambda k: vertex)

    def get_output_port_w(self) -> OutputPort:
        """The output port ``w``."""
        return self._port

    def step_value(self, k: int) -> np.ndarray:
        """``w_k``, checked to have the port's size.

        Parameters
        ----------
        k : int
            The step (>= 0).
        """
        return as_array(self._policy(k), (self._set.vertices.shape[1],),
                        f"the disturbance policy's value at step {k}")

    def _output(self, context: Context, output: BasicVector) -> None:
        # The plant's update at t = k T reads the value of step k (a small slack for the
        # rounding of k T).
        k = int(np.floor(context.get_time() / self._period + 1e-9))
        output.SetFromVector(self.step_value(k))


def binding_disturbance(disturbance: DisturbanceSet, state: np.ndarray, H: np.ndarray,
                        h: np.ndarray) -> np.ndarray:
    """The vertex ``v`` of ``W`` that drives the tightest row of ``H x <= h`` furthest: the
    one maximizing ``max_i (H_i (x + E v) - h_i) / ||H_i||`` at ``x = state``.

    Over a polytope ``W`` a linear function of ``w`` is largest at a vertex, so the vertex is
    the worst disturbance of the whole set for that row; the rows are scaled to unit norm so
    that the choice does not depend on how a row is written (rows of norm 0 are skipped).

    Parameters
    ----------
    disturbance : DisturbanceSet
        ``W`` and ``E`` (its ``matrix``).
    state : ndarray, shape (n,)
        The predicted next state ``x`` without the disturbance.
    H : ndarray, shape (r, n)
    h : ndarray, shape (r,)
        The rows the next state must meet.

    Returns
    -------
    ndarray, shape (q,)
        A copy of the vertex (the first one on ties).

    Raises
    ------
    ShapeError
        ``disturbance`` is not a DisturbanceSet, or the shapes do not match ``E``.
    """
    if not isinstance(disturbance, DisturbanceSet):
        raise ShapeError(f"disturbance must be a DisturbanceSet; got "
                         f"{type(disturbance).__name__}")
    E = disturbance.matrix
    x = as_array(state, (E.shape[0],), "state")
    H = as_array(H, None, "H")
    if H.ndim != 2 or H.shape[1] != E.shape[0]:
        raise ShapeError(f"H must have shape (r, {E.shape[0]}); got {H.shape}")
    h = as_array(h, (H.shape[0],), "h")
    norms = np.linalg.norm(H, axis=1)
    keep = norms > 0
    if not keep.any():
        return disturbance.vertices[0].copy()
    H, h, norms = H[keep], h[keep], norms[keep]
    # Row i after vertex j: (H_i x - h_i + H_i E v_j) / ||H_i||; the worst row per vertex.
    excess = ((H @ x - h)[:, None] + H @ E @ disturbance.vertices.T) / norms[:, None]
    return disturbance.vertices[int(np.argmax(excess.max(axis=0)))].copy()


class AdversarialDisturbance(LeafSystem):
    """Outputs the disturbance of ``W`` that drives the binding constraint of the current
    plan: from the model state ``x_k`` and the controller's input ``u_k``, the next state the
    plan predicts, ``A_i x_k + B_i u_k + c_i`` (mode ``i`` of ``x_k`` in ``pwa``), and the
    vertex of ``W`` that pushes the tightest of the rows it must meet furthest
    (:func:`binding_disturbance`).

    The rows are by default those of the predicted state's cell of ``pwa`` (a cell holds the
    domain's rows too: the cones, the force, reach and speed bounds), or the domain's where it
    lies in no cell; a mode switch the plan did not make is then a constraint driven too.

    Ports
    -----
    input ``x`` (n)
        The model state ``x_k`` (the plan's first state).
    input ``u`` (m)
        The controller's input ``u_k`` (the plan's first input).
    output ``w`` (q)
        ``w_k``, direct feedthrough from both inputs.

    Parameters
    ----------
    disturbance : DisturbanceSet
        ``W``; its ``matrix`` maps ``w`` into the model state (shape (n, q)).
    pwa : PiecewiseAffineSystem
        The model the controller plans on.
    rows : callable, optional
        ``rows(x_next) -> (H, h)``: the rows to drive instead of the cell's.

    Raises
    ------
    ShapeError
        A wrong type, or ``E`` without ``n`` rows.
    """

    def __init__(self, disturbance: DisturbanceSet, pwa: PiecewiseAffineSystem,
                 rows: Callable[[np.ndarray], tuple] | None = None) -> None:
        LeafSystem.__init__(self)
        if not isinstance(disturbance, DisturbanceSet):
            raise ShapeError(f"disturbance must be a DisturbanceSet; got "
                             f"{type(disturbance).__name__}")
        if not isinstance(pwa, PiecewiseAffineSystem):
            raise ShapeError(f"pwa must be a PiecewiseAffineSystem; got {type(pwa).__name__}")
        if disturbance.matrix.shape[0] != pwa.num_states:
            raise ShapeError(f"the disturbance matrix E must have {pwa.num_states} rows (the "
                             f"model's states); got {disturbance.matrix.shape}")
        if rows is not None and not callable(rows):
            raise ShapeError("rows must be a callable x_next -> (H, h) or None")
        self._set, self._pwa, self._rows = disturbance, pwa, rows
        self._x_port = self.DeclareVectorInputPort("x", pwa.num_states)
        self._u_port = self.DeclareVectorInputPort("u", pwa.num_inputs)
        self._port = self.DeclareVectorOutputPort("w", disturbance.vertices.shape[1],
                                                  self._output)

    def get_input_port_x(self) -> InputPort:
        """The input port ``x``."""
        return self._x_port

    def get_input_port_u(self) -> InputPort:
        """The input port ``u``."""
        return self._u_port

    def get_output_port_w(self) -> OutputPort:
        """The output port ``w``."""
        return self._port

    def value(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``w`` for the model state ``x`` and the input ``u`` (what the port outputs).

        Parameters
        ----------
        x : ndarray, shape (n,)
        u : ndarray, shape (m,)
        """
        pwa = self._pwa
        x = as_array(x, (pwa.num_states,), "x")
        u = as_array(u, (pwa.num_inputs,), "u")
        mode = pwa.locate(x)
        # Outside the model's cells there is no prediction: the state itself is driven.
        x_next = x if mode < 0 else pwa.A[mode] @ x + pwa.B[mode] @ u + pwa.c[mode]
        if self._rows is not None:
            H, h = self._rows(x_next)
        else:
            cell = pwa.locate(x_next)
            region = pwa.domain if cell < 0 else pwa.cells[cell]
            H, h = region.A(), region.b()
        return binding_disturbance(self._set, x_next, H, h)

    def _output(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.value(self._x_port.Eval(context), self._u_port.Eval(context)))
