"""The benchmark systems: one table of systems, costs, bounds and initial states.

Every experiment that compares controllers across systems (:mod:`.comparison`,
:mod:`.mpc_vs_sdp`, the scripts of ``benchmarks/`` and the MPC notebook) takes its systems
from :func:`benchmark_systems`, so that a system is added or changed in one place.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..model.pwa import PiecewiseAffineSystem
from ..records import CompactRepr


def grid(lower: ArrayLike, upper: ArrayLike, points: int, skip_origin: bool = True) -> np.ndarray:
    """A ``points x points`` grid of 2-D initial states on the box ``[lower, upper]``.

    Parameters
    ----------
    lower, upper : array_like
    points : int
    skip_origin : bool, default True
    """
    axes = [np.linspace(lo, hi, points) for lo, hi in zip(lower, upper)]
    states = np.array([[a, b] for a in axes[0] for b in axes[1]])
    return states[np.linalg.norm(states, axis=1) > 0] if skip_origin else states


@dataclass(frozen=True, eq=False, repr=False)
class BenchmarkSystem(CompactRepr):
    """One system of the benchmarks.

    Attributes
    ----------
    name : str
    make : callable
        ``make() -> PiecewiseAffineSystem`` (module-level, so that tasks pickle).
    Q, R : ndarray
        The cost matrices of (12).
    input_bounds, state_bounds : (lower, upper) or None
        Passed to the MPCs (state bounds are needed when the domain is unbounded).
    pl_method : str
        The x0-independent PL controller (``"SDP2"``, or ``"SDP2*"`` for affine modes): the
        law of the side-by-side comparison and the one timed online.
    sdp_methods : tuple of str
        The SDP controllers of the cost section of :mod:`.mpc_vs_sdp` (SDP1/2/4 or starred).
    states : ndarray, shape (k, n)
        Initial states of the side-by-side comparison (:func:`.comparison.compare`).
    grid_states : ndarray, shape (k, n), or None
        Initial states of the online and cost sections of :mod:`.mpc_vs_sdp` (None for a
        system in none of its ``sections``).
    sections : tuple of str
        Which of ``"online"``, ``"cost"``, ``"fig4"`` of :mod:`.mpc_vs_sdp` include it.
    terminal : {"dare", "none"}
        The MIQP terminal cost: ``x_N' P x_N`` with ``P`` the DARE solution of the first
        mode containing the origin (without it, short-horizon MPC on an unstable system can
        settle away from the origin: measured on the pendulum at N = 5), or none.
    max_steps : int
        Closed-loop steps of :mod:`.mpc_vs_sdp` before a run counts as not converged.
    tol : float
        Convergence test of :mod:`.mpc_vs_sdp`'s closed loops. The MPC loop cannot go much
        further: SCIP's feasibility tolerance is ~1e-6, and Drake's branch and bound fails
        near the origin (measured: at ``|x| ~ 2e-5`` on the pendulum a Clarabel relaxation
        ended in a numerical error). The cost left after ``|x| <= 1e-4 |x0|`` is ~1e-7 of
        the total.
    """

    name: str
    make: Callable[[], PiecewiseAffineSystem]
    Q: np.ndarray
    R: np.ndarray
    input_bounds: tuple | None
    state_bounds: tuple | None
    pl_method: str
    sdp_methods: tuple[str, ...]
    states: np.ndarray
    grid_states: np.ndarray | None = None
    sections: tuple[str, ...] = ()
    terminal: str = "dare"
    max_steps: int = 1000
    tol: float = 1e-4


def benchmark_systems(quick: bool) -> tuple[BenchmarkSystem, ...]:
    """The 4-cell system (the paper's state box and grid of initial states) and the two wall
    systems (``|u| <= 30``; comparison states seeded in 60 % of the domain box); two initial
    states each when ``quick``.

    Parameters
    ----------
    quick : bool
    """
    from ..analysis.evaluation import initial_states_in_domain
    from ..systems import four_cell, pendulum_wall, spring_wall

    four_grid = grid([-5, -5], [5, 5], 4)
    four_quick = np.array([[-4.0, -5.0], [3.0, 2.0]])
    systems = [BenchmarkSystem(
        name="four_cell", make=four_cell.make_system, Q=four_cell.Q, R=four_cell.R,
        # The 4-cell cells are whole quadrants: MPC needs state bounds. These and the input
        # bounds are far from active on the trajectories from the grid.
        input_bounds=([-20.0], [20.0]), state_bounds=([-10.0, -10.0], [10.0, 10.0]),
        pl_method="SDP2", sdp_methods=("SDP1", "SDP2", "SDP4"), terminal="none",
        states=four_quick if quick else four_grid[::2],
        grid_states=four_quick if quick else four_grid, sections=("online", "cost", "fig4"))]
    # The pendulum's grid of the online and cost sections; the spring wall takes no part.
    pendulum_grid = (np.array([[0.3, 0.0], [-0.3, 0.5]]) if quick
                     else grid([-0.35, -2.0], [0.35, 2.0], 4))
    for name, module, grid_states in (("pendulum_wall", pendulum_wall, pendulum_grid),
                                      ("spring_wall", spring_wall, None)):
        systems.append(BenchmarkSystem(
            name=name, make=module.make_system, Q=module.Q, R=module.R,
            input_bounds=([-30.0], [30.0]), state_bounds=None, pl_method="SDP2*",
            sdp_methods=("SDP1*", "SDP2*", "SDP4*"),
            sections=() if grid_states is None else ("online", "cost"),
            states=initial_states_in_domain(module.make_system(), 0.6, 2 if quick else 6,
                                            seed=7),
            grid_states=grid_states))
    return tuple(systems)
