"""Closed-loop evaluation of control laws from many initial states (numpy only)."""

from dataclasses import dataclass

import numpy as np

from .cells import bounding_box
from .errors import ModelError, OutsideDomainError


@dataclass(frozen=True)
class ClosedLoopRuns:
    """Closed-loop runs of one control law from a set of initial states.

    Attributes
    ----------
    initial_states : ndarray, shape (N, n)
    costs : ndarray, shape (N,)
        The cost (12) summed over the horizon; ``inf`` where the run left the domain.
    final_norms : ndarray, shape (N,)
        ``|x_T|`` at the end of the horizon (``inf`` where the run left the domain).
    visited : tuple of frozenset
        The modes each run visited.
    """

    initial_states: np.ndarray
    costs: np.ndarray
    final_norms: np.ndarray
    visited: tuple

    def converged(self, tolerance=1e-6):
        """Runs that stayed in the domain and ended within ``tolerance`` of the origin."""
        return self.final_norms <= tolerance

    def visiting(self, mode):
        """Runs that visited ``mode`` at least once."""
        return np.array([mode in modes for modes in self.visited])


def initial_states_in_box(lower, upper, count, seed):
    """``count`` seeded uniform samples of the box ``[lower, upper]``."""
    rng = np.random.default_rng(seed)
    return rng.uniform(np.asarray(lower, float), np.asarray(upper, float),
                       size=(count, len(lower)))


def initial_states_in_domain(pwa, fraction, count, seed):
    """``count`` seeded uniform samples of the domain's bounding box shrunk by ``fraction``
    about the origin (the box from one LP per coordinate and sign)."""
    lower, upper = bounding_box(pwa.domain.A(), pwa.domain.b())
    if not np.all(np.isfinite(upper)) or not np.all(np.isfinite(lower)):
        raise ModelError("the domain is unbounded: give a box to initial_states_in_box")
    return initial_states_in_box(fraction * lower, fraction * upper, count, seed)


def run_closed_loop(pwa, law, initial_states, steps, Q, R):
    """Simulate ``law`` on ``pwa`` from every initial state for ``steps`` steps."""
    costs, norms, visited = [], [], []
    for x0 in initial_states:
        try:
            trajectory = pwa.simulate(x0, law, steps, Q, R)
        except OutsideDomainError:
            costs.append(np.inf)
            norms.append(np.inf)
            visited.append(frozenset())
            continue
        costs.append(trajectory.cost)
        norms.append(float(np.linalg.norm(trajectory.states[-1])))
        visited.append(frozenset(int(i) for i in trajectory.modes))
    return ClosedLoopRuns(initial_states=np.asarray(initial_states, float),
                          costs=np.array(costs), final_norms=np.array(norms),
                          visited=tuple(visited))
