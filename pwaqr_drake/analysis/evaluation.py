"""Closed-loop evaluation of control laws from many initial states (numpy only)."""

from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from ..model.cells import bounding_box
from ..model.pwa import OUTSIDE, PiecewiseAffineSystem
from ..model.simulation import simulate_closed_loop
from ..records import CompactRepr
from ..validation import as_array, integer, real


@dataclass(frozen=True, eq=False, repr=False)
class ClosedLoopRuns(CompactRepr):
    """Closed-loop runs of one control law from a set of initial states.

    Attributes
    ----------
    initial_states : ndarray, shape (N, n)
    costs : ndarray, shape (N,)
        The cost (12) summed over the horizon; ``inf`` where the run left the domain.
    final_norms : ndarray, shape (N,)
        ``|x_T|`` at the end of the horizon (``inf`` where the run left the domain).
    visited : tuple of frozenset
        The modes each run visited (empty for a run that left the domain).
    """

    initial_states: np.ndarray
    costs: np.ndarray
    final_norms: np.ndarray
    visited: tuple

    def converged(self, tolerance: float = 1e-6) -> np.ndarray:
        """Runs that stayed in the domain and ended within ``tolerance`` of the origin.

        Parameters
        ----------
        tolerance : float, default 1e-06
        """
        return self.final_norms <= tolerance

    def visiting(self, mode: int) -> np.ndarray:
        """Runs that visited ``mode`` at least once.

        Parameters
        ----------
        mode : int
        """
        return np.array([mode in modes for modes in self.visited])


def initial_states_in_box(lower, upper, count: int, seed: int) -> np.ndarray:
    """``count`` seeded uniform samples of the box ``[lower, upper]``.

    Parameters
    ----------
    lower, upper : array_like
    count, seed : int

    Raises
    ------
    ShapeError, ModelError
        ``lower``, ``upper`` not finite vectors of one size; ``lower > upper`` somewhere.
    OptionError
        ``count`` or ``seed`` not an integer >= 0.
    """
    lower = as_array(lower, (np.size(lower),), "lower")
    upper = as_array(upper, lower.shape, "upper (the size of lower)")
    if np.any(lower > upper):
        raise ModelError(f"lower > upper somewhere: {lower} and {upper}")
    count = integer(count, "count", minimum=0)
    rng = np.random.default_rng(integer(seed, "seed", minimum=0))
    return rng.uniform(lower, upper, size=(count, len(lower)))


def initial_states_in_domain(pwa: PiecewiseAffineSystem, fraction: float, count: int,
                             seed: int) -> np.ndarray:
    """``count`` seeded uniform samples of the domain's bounding box shrunk by ``fraction``
    about the origin (the box from one LP per coordinate and sign).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    fraction : float
    count, seed : int

    Raises
    ------
    ModelError
        The domain is unbounded.
    OptionError
        ``fraction`` not a number in ``(0, 1]``; bad ``count`` or ``seed``.
    """
    fraction = real(fraction, "fraction", lower=0.0, upper=1.0, strict=True)
    lower, upper = bounding_box(pwa.domain.A(), pwa.domain.b())
    if not np.all(np.isfinite(upper)) or not np.all(np.isfinite(lower)):
        raise ModelError("the domain is unbounded: give a box to initial_states_in_box")
    return initial_states_in_box(fraction * lower, fraction * upper, count, seed)


def run_closed_loop(pwa: PiecewiseAffineSystem, law, initial_states, steps: int, Q,
                    R) -> ClosedLoopRuns:
    """Simulate ``law`` on ``pwa`` from every initial state for ``steps`` steps.

    :func:`~pwaqr_drake.model.simulation.simulate_closed_loop` with ``on_exit="inf"``: a run that
    leaves the domain gets an infinite cost and final norm.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    law : PiecewiseAffineControlLaw
    initial_states : array_like, shape (N, n)
    steps : int
    Q, R : array_like or sequence of array_like
    """
    costs, norms, visited = [], [], []
    for x0 in initial_states:
        run = simulate_closed_loop(pwa, law, x0, steps, Q, R, on_exit="inf")
        costs.append(run.cost)
        norms.append(np.inf if run.left_domain else float(np.linalg.norm(run.states[-1])))
        visited.append(frozenset() if run.left_domain
                       else frozenset(int(i) for i in run.modes if i != OUTSIDE))
    return ClosedLoopRuns(initial_states=np.asarray(initial_states, float),
                          costs=np.array(costs), final_norms=np.array(norms),
                          visited=tuple(visited))
