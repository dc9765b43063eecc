"""Box Valkyrie: the robust certified MPC with a plant-side terminal set (dual mode).

:func:`dual_mode_mpc` builds a :class:`~pwaqr_drake.mpc.dual_mode.DualModeMPC` for a layout
and an :class:`~pwaqr_drake.systems.box_valkyrie.uncertainty.UncertaintyIntervals`: the same
planning model, costs and terminal law as :func:`~.robust_mpc.robust_mpc`, an error tube with
the terminal law's gain as its ancillary feedback and a per-mode error bound
(:func:`plant_fractions`), and as terminal set the robust invariant polytope of the PLANT
under the terminal law
(:mod:`pwaqr_drake.mpc.plant_invariant`: every vertex model with its own offset, every
disturbance), which exists on the whole stated set where the nominal state's terminal set of
:func:`~.robust_mpc.robust_mpc` does not. A plan must bring the plant into that set within
its horizon; the horizon shrinks by one per step, and once the measured state is in the set
the terminal law ``u = K x`` is applied for good.

:func:`robust_controller` chooses between the two terminals (``terminal="auto"``: the nominal
one where it exists, the plant one otherwise), the builder of the robust contenders
(:mod:`.robust_contenders`) and of the price of robustness (:mod:`.robust_price`).
"""

import numpy as np

from ...errors import MethodError, OptionError
from ...mpc.dual_mode import DualModeMPC
from ...mpc.problem import input_rows
from ...mpc.robust import RobustCertifiedMPC
from ...mpc.tube import ErrorTube
from ...systems.box_valkyrie.layout import COM, VEL, BoxValkyrieParameters
from ...systems.box_valkyrie.model import (input_bounds, planning_parameters, push_costs,
                                           uncertain_system)
from ...systems.box_valkyrie.uncertainty import UncertaintyIntervals
from .robust_mpc import COST, robust_mpc, split_fraction, terminal_law

__all__ = ["ERROR_KINDS", "PLANT_FRACTIONS", "PLANT_HORIZON", "TERMINALS", "dual_mode_mpc",
           "plant_fractions", "robust_controller"]

#: Per mode (no contact, left hand, right hand, both hands) and kind of error coordinate
#: (:data:`ERROR_KINDS`), the fraction of the state-dependent error bound
#: (:meth:`~pwaqr_drake.mpc.tube.ErrorTube.fraction_bound`: from the offsets of the
#: no-contact mode toward the whole cell) that the plant-terminal MPC's plans keep their model
#: error in: the largest horizontal envelope measured on the stated set at horizon 3 with the
#: tube's feedback ``K`` (``docs/box_valkyrie.md``, "The plant-side terminal set"). Small
#: vertical fractions leave room in the terminal set's foot reach rows; the hand modes need
#: the horizontal error room that the wall forces make.
PLANT_FRACTIONS = np.array([[0.05, 0.1, 1.0, 0.1],
                            [0.82, 0.1, 0.82, 0.1],
                            [0.82, 0.1, 0.82, 0.1],
                            [0.5, 0.1, 1.0, 0.1]])
#: The kinds of error coordinates, the columns of :data:`PLANT_FRACTIONS`: a basis vector of
#: the error subspace is of the kind of the state it points along most (the CoM's horizontal
#: or vertical velocity or its height; otherwise the hands' positions relative to the CoM).
ERROR_KINDS = ("horizontal velocity", "vertical velocity", "hand position", "height")
#: The horizon of the plant-terminal MPC (the first plan's; at most that many planned steps).
PLANT_HORIZON = 3
#: The terminal sets :func:`robust_controller` builds.
TERMINALS = ("auto", "nominal", "plant")


def plant_fractions(params: BoxValkyrieParameters,
                    intervals: UncertaintyIntervals) -> np.ndarray | None:
    """:data:`PLANT_FRACTIONS` per coordinate of the error subspace of ``intervals``
    (:meth:`~pwaqr_drake.mpc.tube.ErrorTube.error_subspace`, each column by its
    :data:`ERROR_KINDS`), shape ``(modes, r)``; None when the set has no model error
    (``r = 0``: friction alone, planned exactly at its least value).

    Parameters
    ----------
    params : BoxValkyrieParameters
    intervals : UncertaintyIntervals
    """
    uncertain = uncertain_system(params, intervals)
    basis = ErrorTube(uncertain, input_rows(input_bounds(planning_parameters(params, intervals)),
                                            uncertain.nominal.num_inputs)).error_subspace()
    if basis.shape[1] == 0:
        return None
    kinds = {VEL[0]: 0, VEL[1]: 1, COM[1]: 3}
    return PLANT_FRACTIONS[:, [kinds.get(int(np.argmax(np.abs(column))), 2)
                               for column in basis.T]]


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
        ``(horizontal, vertical)`` fractions of :func:`~.robust_mpc.split_fraction` instead
        of :func:`plant_fractions` (the default unless ``options`` gives an ``error_bound``).
    **options
        Passed to :class:`~pwaqr_drake.mpc.dual_mode.DualModeMPC` (``margin``, ``first_step``,
        ``search``, ``max_sequences``, ``error_bound``, ``feedback``: by default the terminal
        law's ``K``, the tube's ancillary feedback).

    Raises
    ------
    OptionError
        Both ``error_split`` and ``error_bound``.
    MethodError
        As :class:`~pwaqr_drake.mpc.dual_mode.DualModeMPC` (no plant-side terminal set).
    """
    if error_split is not None and "error_bound" in options:
        raise OptionError("give error_split or error_bound, not both")
    if error_split is not None:
        options["error_bound"] = split_fraction(params, intervals, *error_split)
    elif "error_bound" not in options:
        options["error_bound"] = plant_fractions(params, intervals)
    planned = planning_parameters(params, intervals)
    Q, R = push_costs(planned)[COST]
    K, P = terminal_law(planned, Q, R)
    options.setdefault("feedback", K)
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
