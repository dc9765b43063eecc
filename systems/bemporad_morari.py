"""The piecewise-affine example of Bemporad and Morari (Automatica 35(3), 1999).

A planar state that turns by 60 degrees per step and shrinks by 0.8, the sense of rotation
set by the sign of ``x_1``, with an input that pushes ``x_2``:

    ``x+ = 0.8 [cos a, -sin a; sin a, cos a] x + [0; 1] u``,
    ``a = pi/3`` for ``x_1 >= 0`` (mode 0), ``a = -pi/3`` for ``x_1 <= 0`` (mode 1),

on the box ``|x_1|, |x_2| <= 10`` with the input limit ``|u| <= 1``. Both modes shrink the
Euclidean norm by 0.8 per step, so the free response converges, but the box is not
invariant: from ``[10, 10]`` one step of mode 0 reaches ``x_2 = 10.93``, and only an input
``u <= -0.93`` keeps it inside. Both cells contain the origin and the modes are linear, so
every method applies (SDP1-SDP4 included).

The limit is the point of the example: the unconstrained SDP2 controller commands
``|u| ~ 7`` from ``[9, 9]``; :func:`synthesize` imposes ``|u| <= 1`` on its certified region
(:mod:`pwaqr_drake.analysis.region`). Costs: ``Q = I``, ``R = 1`` (our choice).
"""

import numpy as np

from pwaqr_drake.model.polyhedra import box
from pwaqr_drake.model.pwa import PiecewiseAffineSystem
from pwaqr_drake.synthesis.pl import synthesize_pl
from pwaqr_drake.synthesis.results import PLSynthesisResult

DECAY = 0.8
ANGLE = np.pi / 3
STATE_LIMIT = 10.0
INPUT_LIMIT = 1.0
B = np.array([[0.0], [1.0]])
Q = np.eye(2)
R = np.eye(1)

#: ``(u_min, u_max)`` for the ``input_bounds=`` of the synthesis and the region.
INPUT_BOUNDS = (np.array([-INPUT_LIMIT]), np.array([INPUT_LIMIT]))


def rotation(angle: float) -> np.ndarray:
    """``DECAY`` times the rotation by ``angle``: the state matrix of one mode.

    Parameters
    ----------
    angle : float
    """
    return DECAY * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


def make_system() -> PiecewiseAffineSystem:
    """The 2-mode PWA system: mode 0 on ``x_1 >= 0``, mode 1 on ``x_1 <= 0``, within the box."""
    limit = STATE_LIMIT
    return PiecewiseAffineSystem(
        [rotation(ANGLE), rotation(-ANGLE)], [B, B],
        cells=[box([0.0, -limit], [limit, limit]), box([-limit, -limit], [0.0, limit])],
        domain=box([-limit, -limit], [limit, limit]))


def synthesize(method: str = "SDP2", must_contain: np.ndarray | None = None,
               input_bounds: tuple[np.ndarray, np.ndarray] | None = INPUT_BOUNDS,
               **options: object) -> PLSynthesisResult:
    """``synthesize_pl`` on :func:`make_system` with ``|u| <= 1`` on the certified region.

    ``must_contain`` (states of shape ``(p, 2)``) must lie in the certified region;
    ``input_bounds=None`` gives the unconstrained controller. Returns the
    :class:`~pwaqr_drake.PLSynthesisResult` (check its ``success``).

    Parameters
    ----------
    method : str, default 'SDP2'
    must_contain : ndarray, optional
    input_bounds : tuple[ndarray, ndarray], optional
    **options
    """
    return synthesize_pl(make_system(), Q, R, method=method, input_bounds=input_bounds,
                         must_contain=must_contain, **options)
