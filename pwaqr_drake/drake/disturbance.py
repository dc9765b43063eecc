"""A disturbance source: a Drake ``LeafSystem`` that outputs ``w_k`` in a polytope ``W``.

:class:`DisturbanceSource` holds ``w_k`` constant over step ``k`` (``t`` in
``[k T, (k + 1) T)``), chosen by a policy ``(k) -> w``: :meth:`DisturbanceSource.random`
draws it within ``W`` (seeded, the same ``w_k`` whatever order the steps are evaluated in),
:meth:`DisturbanceSource.worst_vertex` is the vertex of ``W`` that maximizes a linear
functional ``a' w`` (the adversary that pushes one constraint), and any callable gives an
adversary of the user's.
"""

from collections.abc import Callable

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem, OutputPort

from ..errors import ShapeError
from ..model.uncertainty import DisturbanceSet
from ..validation import as_array, integer
from .systems import as_period

__all__ = ["DisturbanceSource"]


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
