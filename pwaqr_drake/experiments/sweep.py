"""The Fig. 4 sweep: which SDP controller has the least closed-loop cost from each initial state.

Section V-B computes the controllers SDP1-SDP4 (the initial-state-dependent SDP1 and SDP4
anew for every initial state), simulates the closed loop from each initial state of a grid,
and marks the controller of least cost (12). :func:`sweep` does this with the per-state
syntheses farmed out to a pluggable executor: anything with ``submit(fn, *args)`` returning
futures with ``.result()`` -- a ``concurrent.futures`` executor, or a
``dask.distributed.Client`` -- and a tqdm progress bar.
"""

import os
from dataclasses import dataclass

import numpy as np

from ..errors import OptionError, ShapeError
from ..model.pwa import PiecewiseAffineSystem
from ..model.simulation import simulate_closed_loop
from ..records import CompactRepr
from ..synthesis.methods import get_method
from ..synthesis.pl import synthesize_pl
from .progress import progress_bar, stage

#: The controllers compared in Fig. 4.
FIG4_METHODS = ("SDP1", "SDP2", "SDP3", "SDP4")


@dataclass(frozen=True)
class ClosedLoopCost:
    """The cost (12) of one closed-loop trajectory, summed until convergence.

    Attributes
    ----------
    cost : float
    steps : int
        Steps simulated.
    converged : bool
        Whether ``|x_k| <= tol * max(1, |x_0|)`` was reached within ``max_steps`` (False too
        when the trajectory left the domain; ``cost`` then sums the steps inside it).
    """

    cost: float
    steps: int
    converged: bool


def closed_loop_cost(pwa: PiecewiseAffineSystem, controller, x0, Q, R, max_steps: int = 200,
                     tol: float = 1e-8) -> ClosedLoopCost:
    """Simulate ``x+ = A_i x + B_i u + c_i``, ``u = controller(x)``, and sum the cost (12).

    The paper sums "until convergence"; we stop once ``|x_k| <= tol * max(1, |x_0|)`` (the
    rest of the cost is below ``tol^2`` of the first stage's) or after ``max_steps`` steps:
    :func:`~pwaqr_drake.model.simulation.simulate_closed_loop` with ``on_exit="stop"`` and
    ``stop_tolerance=tol``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    controller : System or PiecewiseAffineControlLaw
    x0 : array_like, shape (n,)
    Q, R : array_like or sequence of array_like
    max_steps : int, default 200
    tol : float, default 1e-08

    Returns
    -------
    ClosedLoopCost
    """
    run = simulate_closed_loop(pwa, controller, x0, max_steps, Q, R, on_exit="stop",
                               stop_tolerance=tol)
    return ClosedLoopCost(cost=run.cost, steps=run.steps, converged=bool(run.converged))


@dataclass(frozen=True, eq=False, repr=False)
class SweepResult(CompactRepr):
    """Closed-loop costs of several SDP controllers over a set of initial states.

    Attributes
    ----------
    initial_states : ndarray, shape (k, n)
    methods : tuple of str
    costs : ndarray, shape (k, len(methods))
        Closed-loop cost (12) from each state under each method's controller; NaN where the
        synthesis failed (``success`` False) or the trajectory did not converge.
    bounds : ndarray, shape (k, len(methods))
        The certified bound ``x0' P_{i(0)} x0`` (14) of each controller; NaN where it failed.
    success : ndarray of bool, shape (k, len(methods))
    """

    initial_states: np.ndarray
    methods: tuple
    costs: np.ndarray
    bounds: np.ndarray
    success: np.ndarray

    def best_methods(self) -> tuple:
        """Per initial state, the method of least closed-loop cost (None if all failed)."""
        best = []
        for row in self.costs:
            best.append(None if np.all(np.isnan(row)) else self.methods[int(np.nanargmin(row))])
        return tuple(best)


def run_tasks(function, arguments, executor=None, progress: bool = True,
              description: str | None = None) -> list:
    """``[function(*a) for a in arguments]``, on ``executor`` when one is given.

    ``executor`` is anything with ``submit(fn, *args) -> future`` whose futures have
    ``.result()``: ``concurrent.futures.ThreadPoolExecutor``/``ProcessPoolExecutor`` or a
    ``dask.distributed.Client``. (For a process pool or Dask, ``function`` and its arguments
    must pickle.) Results are collected in submission order, with a tqdm bar.

    Parameters
    ----------
    function : callable
    arguments : sequence of tuple
        One tuple of positional arguments per task.
    executor : Executor or dask Client, optional
    progress : bool, default True
    description : str, optional
    """
    arguments = list(arguments)
    if description:
        stage(description)
    bar = progress_bar(total=len(arguments), desc=description, disable=not progress, leave=False)
    results = []
    try:
        if executor is None:
            for args in arguments:
                results.append(function(*args))
                bar.update()
        else:
            futures = [executor.submit(function, *args) for args in arguments]
            for future in futures:
                results.append(future.result())
                bar.update()
    finally:
        bar.close()
    return results


def dask_client(scheduler: str, workers: int | None = None):
    """``(client, close)``: a ``dask.distributed.Client`` of the scheduler at ``scheduler``
    (e.g. ``"tcp://host:8786"``), or of a new ``LocalCluster`` for ``"local"`` (``workers``
    single-threaded processes, by default one per core); ``close()`` shuts down what was
    opened.

    Parameters
    ----------
    scheduler : str
    workers : int, optional

    Raises
    ------
    OptionError
        ``distributed`` is not installed (``pip install '.[dask]'``).
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise OptionError("--dask needs the distributed package: pip install '.[dask]'") from None
    if scheduler != "local":
        client = Client(scheduler)
        return client, client.close
    cluster = LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1,
                           processes=True, dashboard_address=None)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()

    return client, close


def _synthesize_and_simulate(pwa, Q, R, method, x0, max_steps, tol, options):
    """One task of the sweep: synthesize ``method`` for ``x0``; ``(cost, bound, success)``."""
    result = synthesize_pl(pwa, Q, R, method=method, x0=x0, **options)
    return _simulate(pwa, Q, R, result, x0, max_steps, tol)


def _simulate(pwa, Q, R, result, x0, max_steps, tol):
    if not result.success:
        return np.nan, np.nan, False
    run = closed_loop_cost(pwa, result.law, x0, Q, R, max_steps=max_steps, tol=tol)
    return (run.cost if run.converged else np.nan), result.cost_bound(x0), True


def sweep(pwa: PiecewiseAffineSystem, Q, R, initial_states, methods=FIG4_METHODS,
          max_steps: int = 200, tol: float = 1e-8, executor=None, progress: bool = True,
          synthesis_options: dict | None = None) -> SweepResult:
    """Closed-loop cost of each SDP method from each initial state (the data of Fig. 4).

    SDP2 and SDP3 (and their starred variants) do not depend on ``x0`` and are synthesized
    once; SDP1 and SDP4 (eqs. (18), (25); also SDP1*, SDP4*) are synthesized for every initial
    state, one task per state and method on ``executor`` (see :func:`run_tasks`).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : cost matrices of (12)
    initial_states : array_like, shape (k, n)
    methods : sequence of str
        A subset of :data:`pwaqr_drake.synthesis.methods.METHODS`.
    max_steps, tol :
        Passed to :func:`closed_loop_cost`.
    executor : optional
        ``concurrent.futures`` executor or ``dask.distributed.Client``; serial when omitted.
    progress : bool
        Show a tqdm progress bar.
    synthesis_options : dict, optional
        Extra keyword arguments of :func:`~pwaqr_drake.synthesize_pl` (e.g. ``solver``).

    Returns
    -------
    SweepResult

    Raises
    ------
    MethodError
        An unknown method.
    ShapeError
        ``initial_states`` is not a (k, n) array.
    """
    methods = tuple(methods)
    records = {m: get_method(m) for m in methods}
    states = np.asarray(initial_states, dtype=float)
    if states.ndim != 2 or states.shape[1] != pwa.num_states or not len(states):
        raise ShapeError(f"initial_states must have shape (k, {pwa.num_states}) with k >= 1; "
                         f"got {states.shape}")
    options = dict(synthesis_options or {})
    # The methods whose SDP depends on the initial state are solved once per state.
    per_state = {m: records[m].needs_x0 for m in methods}
    shared = {m: synthesize_pl(pwa, Q, R, method=m, **options)
              for m in methods if not per_state[m]}
    tasks, slots = [], []
    for k, x0 in enumerate(states):
        for j, method in enumerate(methods):
            if per_state[method]:
                tasks.append((pwa, Q, R, method, x0, max_steps, tol, options))
                slots.append((k, j))
    outcomes = dict(zip(slots, run_tasks(_synthesize_and_simulate, tasks, executor, progress,
                                         "SDP per initial state")))
    costs = np.full((len(states), len(methods)), np.nan)
    bounds = np.full_like(costs, np.nan)
    success = np.zeros(costs.shape, dtype=bool)
    for k, x0 in enumerate(states):
        for j, method in enumerate(methods):
            outcome = (outcomes[(k, j)] if per_state[method]
                       else _simulate(pwa, Q, R, shared[method], x0, max_steps, tol))
            costs[k, j], bounds[k, j], success[k, j] = outcome
    return SweepResult(initial_states=states, methods=methods, costs=costs, bounds=bounds,
                       success=success)


def plot_best(result: SweepResult, ax=None):
    """Scatter the initial states of a 2-D sweep coloured by their least-cost method (Fig. 4).

    Returns the matplotlib axes.

    Parameters
    ----------
    result : SweepResult
    ax : matplotlib Axes, optional
    """
    import matplotlib.pyplot as plt

    if result.initial_states.shape[1] != 2:
        raise ShapeError("plot_best draws 2-D initial states only")
    ax = ax if ax is not None else plt.gca()
    best = result.best_methods()
    for index, method in enumerate(result.methods):
        chosen = np.array([b == method for b in best])
        if np.any(chosen):
            ax.scatter(*result.initial_states[chosen].T, color=f"C{index}", label=method, s=25)
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.set_title("least-cost controller per initial state")
    ax.legend(loc="best", fontsize="small")
    return ax
