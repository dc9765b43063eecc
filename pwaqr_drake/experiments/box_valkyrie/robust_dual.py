"""Box Valkyrie: the robust certified MPC with a plant-side terminal set (dual mode).

:func:`dual_mode_mpc` builds a :class:`~pwaqr_drake.mpc.dual_mode.DualModeMPC` for a layout
and an :class:`~pwaqr_drake.systems.box_valkyrie.uncertainty.UncertaintyIntervals`: the same
planning model, costs, terminal law and error tube as :func:`~.robust_mpc.robust_mpc`, but its
terminal set is the robust invariant polytope of the PLANT under the terminal law
(:mod:`pwaqr_drake.mpc.plant_invariant`: every vertex model with its own offset, every
disturbance), which exists on the whole stated set where the nominal state's terminal set of
:func:`~.robust_mpc.robust_mpc` does not. A plan must bring the plant into that set within
its horizon; the horizon shrinks by one per step, and once the measured state is in the set
the terminal law ``u = K x`` is applied for good.

:func:`robust_controller` chooses between the two terminals (``terminal="auto"``: the nominal
one where it exists, the plant one otherwise), the builder of the robust contenders
(:mod:`.robust_contenders`) and of the price of robustness (:mod:`.robust_price`).
"""

from ...errors import MethodError, OptionError
from ...mpc.dual_mode import DualModeMPC
from ...mpc.robust import RobustCertifiedMPC
from ...systems.box_valkyrie.layout import BoxValkyrieParameters
from ...systems.box_valkyrie.model import (input_bounds, planning_parameters, push_costs,
                                           uncertain_system)
from ...systems.box_valkyrie.uncertainty import UncertaintyIntervals
from .robust_mpc import COST, robust_mpc, split_fraction, terminal_law

__all__ = ["PLANT_HORIZON", "PLANT_SPLITS", "TERMINALS", "dual_mode_mpc", "robust_controller"]

#: Per horizon, the ``(horizontal, vertical)`` fractions of the state-dependent error bound
#: (:func:`~.robust_mpc.split_fraction`) of the plant-terminal MPC on the slippery floor's
#: stated set: the largest envelopes measured (``docs/box_valkyrie.md``, "The plant-side
#: terminal set"). A larger horizontal fraction leaves the plans larger forces; the vertical
#: error must stay small, since the terminal set's foot reach rows absorb it.
PLANT_SPLITS = {2: (0.8, 0.05), 3: (0.6, 0.05)}
#: The horizon of the plant-terminal MPC the experiments run: at its split it certifies the
#: largest horizontal envelope of :data:`PLANT_SPLITS` on the stated set.
PLANT_HORIZON = 2
#: The terminal sets :func:`robust_controller` builds.
TERMINALS = ("auto", "nominal", "plant")


def dual_mode_mpc(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
                  horizon: int = PLANT_HORIZON, error_split: tuple | None = None,
                  **options) -> DualModeMPC:
    """The plant-terminal robust MPC of a layout on ``intervals`` (module docstring).

    Parameters
    ----------
    params : BoxValkyrieParameters
        The nominal parameters (e.g. ``LAYOUTS["slippery"]``).
    intervals : UncertaintyIntervals
    horizon : int, default PLANT_HORIZON
    error_split : (float, float), optional
        ``(horizontal, vertical)`` fractions of :func:`~.robust_mpc.split_fraction`; by default
        ``PLANT_SPLITS[horizon]`` unless ``options`` gives an ``error_bound``, or none for a
        horizon without an entry (the whole-cell tube).
    **options
        Passed to :class:`~pwaqr_drake.mpc.dual_mode.DualModeMPC` (``margin``, ``first_step``,
        ``search``, ``max_sequences``, ``error_bound``).

    Raises
    ------
    OptionError
        Both ``error_split`` and ``error_bound``.
    MethodError
        As :class:`~pwaqr_drake.mpc.dual_mode.DualModeMPC` (no plant-side terminal set).
    """
    if error_split is not None and options.get("error_bound") is not None:
        raise OptionError("give error_split or error_bound, not both")
    if error_split is None and options.get("error_bound") is None:
        error_split = PLANT_SPLITS.get(horizon)
    if error_split is not None:
        options["error_bound"] = split_fraction(params, intervals, *error_split)
    planned = planning_parameters(params, intervals)
    Q, R = push_costs(planned)[COST]
    K, P = terminal_law(planned, Q, R)
    return DualModeMPC(uncertain_system(params, intervals), K, P, horizon, Q, R,
                       input_bounds=input_bounds(planned), **options)


def robust_controller(params: BoxValkyrieParameters, intervals: UncertaintyIntervals,
                      terminal: str = "auto", horizon: int | None = None
                      ) -> RobustCertifiedMPC | DualModeMPC:
    """The robust certified MPC of ``intervals`` with the terminal set ``terminal``.

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    terminal : {"auto", "nominal", "plant"}, default "auto"
        ``"nominal"``: :func:`~.robust_mpc.robust_mpc` (the nominal state's terminal set);
        ``"plant"``: :func:`dual_mode_mpc`; ``"auto"``: the nominal one, or the plant one
        where the nominal one does not exist (``MethodError``).
    horizon : int, optional
        By default the builder's (:data:`~.robust_mpc.HORIZON`, :data:`PLANT_HORIZON`).

    Raises
    ------
    OptionError
        An unknown ``terminal``.
    MethodError
        No robust MPC with that terminal on ``intervals``.
    """
    if terminal not in TERMINALS:
        raise OptionError(f"terminal must be one of {', '.join(TERMINALS)}; got {terminal!r}")
    chosen = {} if horizon is None else {"horizon": horizon}
    if terminal != "plant":
        try:
            return robust_mpc(params, intervals, **chosen)
        except MethodError:
            if terminal == "nominal":
                raise
    return dual_mode_mpc(params, intervals, **chosen)
