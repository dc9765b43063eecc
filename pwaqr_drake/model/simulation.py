"""The closed-loop simulator of a PWA system under a state feedback (numpy only).

``x[k+1] = A_i x[k] + B_i u[k] + c_i`` with ``u[k] = policy(x[k])`` and ``i`` the cell of
``x[k]`` (eq. (1)); the stage cost ``x' Q_i x + u' R_i u`` of (12) is recorded when ``Q`` and
``R`` are given. What happens when a state leaves the domain is an explicit policy:

``on_exit="raise"``
    raise :class:`~pwaqr_drake.OutsideDomainError` (a model or controller that must keep
    the state inside);
``on_exit="stop"``
    end the run there; the trajectory keeps the state outside as its last row (mode
    :data:`~pwaqr_drake.model.pwa.OUTSIDE`) and its ``cost`` sums the stages inside the domain
    (a partial cost);
``on_exit="inf"``
    the same trajectory, but its ``cost`` is ``inf`` (leaving the domain is unacceptable).

With ``stop_tolerance`` the run also ends once ``|x_k| <= stop_tolerance * max(1, |x_0|)``:
the paper's cost is summed "until convergence", and what remains is below
``stop_tolerance^2`` of the first stage's scale for a converging loop.

:func:`pwaqr_drake.analysis.evaluation.run_closed_loop`,
:func:`pwaqr_drake.experiments.sweep.closed_loop_cost` and the cost check of
:func:`pwaqr_drake.synthesis.pwa_certificate.certify_pwa` are this function with one policy each.
"""

import numbers
from dataclasses import dataclass

import numpy as np

from ..errors import OptionError, OutsideDomainError, ShapeError
from ..records import CompactRepr
from ..validation import as_array
from .pwa import OUTSIDE, PiecewiseAffineSystem


@dataclass(frozen=True, eq=False, repr=False)
class Trajectory(CompactRepr):
    """A closed-loop trajectory (:func:`pwaqr_drake.model.simulation.simulate_closed_loop`).

    Attributes
    ----------
    states : ndarray, shape (k + 1, n)
        ``x_0 .. x_k``; after an exit from the domain the last row is the state outside.
    inputs : ndarray, shape (k, m)
    modes : ndarray of int, shape (k + 1,)
        The cell of each state (tie rule of :meth:`PiecewiseAffineSystem.mode_of`);
        :data:`OUTSIDE` for a state that left the domain.
    stage_costs : ndarray, shape (k,) or None
        ``x_k' Q_{i(k)} x_k + u_k' R_{i(k)} u_k``, eq. (12); None when no cost was given.
    left_domain : bool
        The run ended because its last state left the domain (or lies in no cell).
    converged : bool or None
        With a stopping tolerance: whether the run reached it; None without one.
    on_exit : str
        The exit policy the run was simulated with (``"raise"``, ``"stop"`` or ``"inf"``).
    """

    states: np.ndarray
    inputs: np.ndarray
    modes: np.ndarray
    stage_costs: np.ndarray | None
    left_domain: bool = False
    converged: bool | None = None
    on_exit: str = "raise"

    @property
    def steps(self) -> int:
        """The number of steps simulated (inputs applied)."""
        return len(self.inputs)

    @property
    def cost(self) -> float:
        """The accumulated cost (12) over the simulated steps; ``inf`` for a run that left
        the domain under ``on_exit="inf"``."""
        if self.stage_costs is None:
            raise ValueError("this trajectory was simulated without Q and R")
        if self.left_domain and self.on_exit == "inf":
            return float("inf")
        return float(np.sum(self.stage_costs))


#: The exit policies of :func:`simulate_closed_loop`.
EXIT_POLICIES = ("raise", "stop", "inf")


def check_steps(steps, name: str = "steps") -> int:
    """``steps`` as an int; an :class:`~pwaqr_drake.errors.OptionError` unless it is a
    non-negative integer (``bool`` and non-integral floats are refused).

    Parameters
    ----------
    steps : int
    name : str, default 'steps'
    """
    if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 0:
        raise OptionError(f"{name} must be a non-negative integer; got {steps!r}")
    return int(steps)


def simulate_closed_loop(pwa: PiecewiseAffineSystem, policy, x0, steps: int, Q=None, R=None,
                         *, on_exit: str = "raise",
                         stop_tolerance: float | None = None) -> Trajectory:
    """Simulate ``x+ = A_i x + B_i policy(x) + c_i`` from ``x0`` (module docstring).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    policy : callable
        ``policy(x) -> u`` with ``u`` of shape (m,), e.g. a
        :class:`~pwaqr_drake.PiecewiseAffineControlLaw`.
    x0 : array_like, shape (n,)
    steps : int
        The number of steps (the cap when ``stop_tolerance`` is given).
    Q, R : optional
        Cost matrices of (12), shared or per mode; give both or neither.
    on_exit : {"raise", "stop", "inf"}
        What a state outside the domain (or in no cell) does (module docstring).
    stop_tolerance : float, optional
        Stop once ``|x_k| <= stop_tolerance * max(1, |x_0|)``; the trajectory's
        ``converged`` tells whether that happened within ``steps``.

    Returns
    -------
    Trajectory

    Raises
    ------
    OptionError
        ``steps`` is not a non-negative integer, ``on_exit`` is unknown, or
        ``stop_tolerance`` is not positive.
    ShapeError
        ``x0`` or an output of ``policy`` has the wrong shape; only one of ``Q``, ``R``.
    ModelError
        ``x0`` or an output of ``policy`` is not finite.
    OutsideDomainError
        With ``on_exit="raise"``, a state outside the domain or in no cell.
    """
    steps = check_steps(steps)
    if on_exit not in EXIT_POLICIES:
        raise OptionError(f"on_exit must be one of {', '.join(EXIT_POLICIES)}; got {on_exit!r}")
    if stop_tolerance is not None and not stop_tolerance > 0:
        raise OptionError(f"stop_tolerance must be positive; got {stop_tolerance!r}")
    if (Q is None) != (R is None):
        raise ShapeError("give both Q and R, or neither")
    Qs, Rs = pwa.per_mode_costs(Q, R) if Q is not None else (None, None)
    n, m = pwa.num_states, pwa.num_inputs
    x = as_array(x0, (n,), "initial state x0")
    threshold = (None if stop_tolerance is None
                 else stop_tolerance * max(1.0, float(np.linalg.norm(x))))
    states, inputs, modes, stage = [x], [], [], []
    converged = None
    left = False
    for _ in range(steps + 1):
        i = pwa.locate(x)
        if i < 0:
            if on_exit == "raise":
                where = "outside the domain" if i == -1 else "in no cell"
                raise OutsideDomainError(f"state {x} at step {len(inputs)} lies {where}")
            modes.append(OUTSIDE)
            left = True
            break
        modes.append(i)
        if threshold is not None and np.linalg.norm(x) <= threshold:
            converged = True
            break
        if len(inputs) == steps:
            break
        u = as_array(policy(x), (m,), "policy output u")
        if Qs is not None:
            stage.append(float(x @ Qs[i] @ x + u @ Rs[i] @ u))
        x = pwa.A[i] @ x + pwa.B[i] @ u + pwa.c[i]
        states.append(x)
        inputs.append(u)
    if threshold is not None and converged is None:
        converged = False
    return Trajectory(states=np.array(states), inputs=np.array(inputs).reshape(len(inputs), m),
                      modes=np.array(modes, dtype=int),
                      stage_costs=np.array(stage) if Qs is not None else None,
                      left_domain=left, converged=converged, on_exit=on_exit)
