"""PWA models of nonlinear Drake systems by first-order Taylor expansion at many points.

The paper (Section I) obtains its PWA system (1) "by performing a first order Taylor expansion
of the nonlinear dynamics at many different points". For a continuous-time Drake System
``xdot = f(x, u)`` and operating points ``(x_i, u_i)``, each with a cell ``X_i``, Drake's
``FirstOrderTaylorApproximation`` gives ``xdot ~ f_i + J_x,i (x - x_i) + J_u,i (u - u_i)``.
Written in the deviations ``dx = x - x*``, ``du = u - u*`` from a chosen origin ``(x*, u*)``,

    ``d(dx)/dt = J_x,i dx + J_u,i du + g_i``,   ``g_i = f_i - J_x,i (x_i - x*) - J_u,i (u_i - u*)``,

which is discretized at ``dt`` either by forward Euler (as in the paper's Section V-A):
``A_i = I + dt J_x,i``, ``B_i = dt J_u,i``, ``c_i = dt g_i``; or by a zero-order hold on
``du`` with Drake's ``DiscreteTimeApproximation`` (exact for the affine model).

:func:`check_partition` verifies by linear programs that the cells cover the domain and
that no two overlap (their intersection has no interior).
"""

import numbers
from collections.abc import Sequence
from enum import Enum

import numpy as np
from pydrake.geometry.optimization import HPolyhedron
from pydrake.systems.analysis import DiscreteTimeApproximation
from pydrake.systems.framework import InputPort, OutputPortSelection, System
from pydrake.systems.primitives import AffineSystem, FirstOrderTaylorApproximation

from ..errors import ModelError, ShapeError
from ..model.cover import COVER_TOLERANCE, cover_scale, overlaps, uncovered_pieces, uncovered_point
from ..model.polyhedra import contains, whole_space
from ..model.pwa import PiecewiseAffineSystem
from .systems import OperatingPoint


class Discretization(str, Enum):
    """How :func:`taylor_pwa` discretizes each mode: forward Euler (the paper) or a
    zero-order hold (``DiscreteTimeApproximation``, exact for the affine expansion). The
    values are the strings accepted in their place."""

    EULER = "euler"
    ZOH = "zoh"


def check_partition(cells: Sequence[HPolyhedron], domain: HPolyhedron | None = None,
                    tolerance: float = COVER_TOLERANCE) -> None:
    """Check by LPs that ``cells`` partition ``domain``: they cover it and do not overlap
    (:mod:`pwaqr_drake.model.cover`).

    Two cells overlap when their intersection with the domain contains a ball of radius
    greater than ``tolerance`` times the data's scale (:func:`pwaqr_drake.model.cover.cover_scale`;
    shared boundaries are allowed). The domain is covered when no ball of that radius
    remains after removing every cell from it.

    Parameters
    ----------
    cells : sequence of HPolyhedron
    domain : HPolyhedron, optional
        ``R^n`` when omitted.
    tolerance : float

    Raises
    ------
    ShapeError
        A cell or the domain is not an ``HPolyhedron`` of the common dimension.
    ModelError
        Two cells overlap, or part of the domain lies in no cell; the message names the cells
        and gives a witness point.
    """
    cells = list(cells)
    if not cells:
        raise ShapeError("cells must list at least one HPolyhedron")
    for i, cell in enumerate(cells):
        if not isinstance(cell, HPolyhedron):
            raise ShapeError(f"cell {i} must be an HPolyhedron; got {type(cell).__name__}")
    n = cells[0].ambient_dimension()
    domain = whole_space(n) if domain is None else domain
    if not isinstance(domain, HPolyhedron):
        raise ShapeError(f"domain must be an HPolyhedron; got {type(domain).__name__}")
    for name, poly in [("domain", domain)] + [(f"cell {i}", c) for i, c in enumerate(cells)]:
        if poly.ambient_dimension() != n:
            raise ShapeError(f"{name} has ambient dimension {poly.ambient_dimension()}, "
                             f"expected {n} (that of cell 0)")
    scale = cover_scale(domain, cells)
    for i, j, point in overlaps(domain, cells, scale, tolerance)[:1]:
        raise ModelError(f"cells {i} and {j} overlap inside the domain, e.g. at "
                         f"x = {np.round(point, 6)}")
    for piece in uncovered_pieces(domain, cells, scale=scale, tolerance=tolerance)[:1]:
        raise ModelError(f"the cells do not cover the domain: "
                         f"x = {np.round(uncovered_point(domain, piece, scale), 6)} lies in no cell")


def _affine_model(system, context, input_port, point):
    """``(J_x, J_u, f0)`` of Drake's Taylor expansion, ``xdot ~ J_x x + J_u u + f0``."""
    context.SetContinuousState(point.state)
    input_port.FixValue(context, point.input)
    affine = FirstOrderTaylorApproximation(
        system, context, input_port_index=input_port.get_index(),
        output_port_index=OutputPortSelection.kNoOutput)
    return affine.A(), affine.B(), affine.f0()


def taylor_pwa(system: System, operating_points: Sequence[OperatingPoint],
               cells: Sequence[HPolyhedron], origin: OperatingPoint, time_step: float,
               *, discretization: Discretization | str = Discretization.EULER,
               domain: HPolyhedron | None = None, input_port: InputPort | None = None,
               equilibrium_tolerance: float = 1e-9, check: bool = True) -> PiecewiseAffineSystem:
    """A PWA system (1) from Taylor expansions of a continuous-time Drake System.

    Mode ``i`` is the first-order Taylor expansion of ``xdot = f(x, u)`` at
    ``operating_points[i]``, expressed in the deviations from ``origin`` and discretized at
    ``time_step`` (module docstring). Cells and domain are given in those deviations.

    Parameters
    ----------
    system : System
        Continuous-time, with a vector input port; its continuous state is ``x``.
    operating_points : sequence of OperatingPoint
        ``(x_i, u_i)``, one per mode; ``x_i - x*`` must lie in cell ``i``.
    cells : sequence of HPolyhedron
        ``X_i`` in deviation coordinates.
    origin : OperatingPoint
        ``(x*, u*)``, an equilibrium of ``f``: the cells that contain the deviation 0 must
        get ``c_i = 0`` (the paper's ``a_i = 0`` on ``I0``).
    time_step : float
    discretization : Discretization or {"euler", "zoh"}
        Forward Euler (the paper) or a zero-order hold (``DiscreteTimeApproximation``).
    domain : HPolyhedron, optional
        ``R^n`` when omitted.
    input_port : InputPort, optional
        The input to expand in; the system's only input port when omitted.
    equilibrium_tolerance : float
        In cells containing the origin, ``|c_i| <= equilibrium_tolerance * (1 + |x*|)``
        (rounding in ``f(x*, u*)``) is set to exactly zero; a larger one is an error.
    check : bool
        Run :func:`check_partition` on the cells and domain.

    Returns
    -------
    PiecewiseAffineSystem

    Raises
    ------
    ShapeError
        Lists of different lengths; an operating point or the origin of the wrong size; no
        input port named for a system with several.
    ModelError
        A discrete-time system; unknown discretization; an operating point outside its
        cell; the origin not an equilibrium of a mode whose cell contains it; the cells
        not a partition of the domain.
    """
    try:
        discretization = Discretization(discretization)
    except ValueError:
        raise ModelError(f"unknown discretization {discretization!r}; choose one of "
                         f"{', '.join(d.value for d in Discretization)}") from None
    if (isinstance(time_step, (bool, np.bool_)) or not isinstance(time_step, numbers.Real)
            or not (np.isfinite(time_step) and time_step > 0)):
        raise ModelError(f"time_step must be a positive finite number; got {time_step!r}")
    if not isinstance(system, System):
        raise ShapeError(f"system must be a Drake System; got {type(system).__name__}")
    context = system.CreateDefaultContext()
    n = context.num_continuous_states()
    if n == 0 or context.num_discrete_state_groups() or context.num_abstract_states():
        raise ModelError(f"system {system.get_name()!r} must be continuous-time (it has "
                         f"{n} continuous states, {context.num_discrete_state_groups()} "
                         f"discrete groups and {context.num_abstract_states()} abstract states)")
    if input_port is None:
        if system.num_input_ports() != 1:
            raise ShapeError(f"system {system.get_name()!r} has {system.num_input_ports()} "
                             "input ports; name the one to expand in with input_port")
        input_port = system.get_input_port()
    m = input_port.size()
    operating_points, cells = list(operating_points), list(cells)
    if not operating_points:
        raise ShapeError("operating_points must list at least one point")
    if len(cells) != len(operating_points):
        raise ShapeError(f"{len(operating_points)} operating points but {len(cells)} cells")
    for name, point in [("origin", origin)] + [
            (f"operating point {i}", p) for i, p in enumerate(operating_points)]:
        if not isinstance(point, OperatingPoint):
            raise ShapeError(f"{name} must be an OperatingPoint; got {type(point).__name__}")
        if point.state.shape != (n,) or point.input.shape != (m,):
            raise ShapeError(f"{name} has state size {point.state.size} and input size "
                             f"{point.input.size}; the system has n = {n}, m = {m}")
    domain = whole_space(n) if domain is None else domain
    if check:
        check_partition(cells, domain)

    A, B, c = [], [], []
    for i, (point, cell) in enumerate(zip(operating_points, cells)):
        deviation = point.state - origin.state
        if not contains(cell.A(), cell.b(), deviation):
            raise ModelError(f"operating point {i} (deviation {deviation}) lies outside cell {i}")
        J_x, J_u, f0 = _affine_model(system, context, input_port, point)
        if not all(np.all(np.isfinite(v)) for v in (J_x, J_u, f0)):
            # Caught here: a NaN Jacobian would reach the discretization's matrix exponential.
            raise ModelError(f"operating point {i}: the system's Taylor expansion at x = "
                             f"{point.state}, u = {point.input} has non-finite entries")
        # xdot = J_x x + J_u u + f0 in the plant's coordinates becomes, in deviations,
        # d(dx)/dt = J_x dx + J_u du + g with g = f0 + J_x x* + J_u u*.
        g = f0 + J_x @ origin.state + J_u @ origin.input
        if discretization is Discretization.EULER:
            A.append(np.eye(n) + time_step * J_x)
            B.append(time_step * J_u)
            c.append(time_step * g)
        else:
            discrete = DiscreteTimeApproximation(
                AffineSystem(A=J_x, B=J_u, f0=g, C=np.zeros((0, n)), D=np.zeros((0, m)),
                             y0=np.zeros(0)), time_step)
            A.append(discrete.A())
            B.append(discrete.B())
            c.append(discrete.f0())
        if contains(cell.A(), cell.b(), np.zeros(n)):
            scale = equilibrium_tolerance * (1.0 + np.max(np.abs(origin.state)))
            if np.max(np.abs(c[-1])) > scale:
                raise ModelError(
                    f"mode {i}: cell {i} contains the origin but c = {c[-1]} is not zero: the "
                    f"origin (x* = {origin.state}, u* = {origin.input}) is not an equilibrium "
                    "of this mode's Taylor model")
            c[-1] = np.zeros(n)
    return PiecewiseAffineSystem(A, B, c, cells=cells, domain=domain)
