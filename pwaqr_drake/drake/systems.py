"""Drake ``LeafSystem`` wrappers of PWA plants, PWA control laws and MPC.

* :class:`PiecewiseAffinePlant` is the discrete-time PWA system (1) as a Drake System: its
  state is updated every ``time_step`` seconds by ``x+ = A_i x + B_i u + c_i``.
* :class:`PiecewiseLinearController` evaluates a control law ``u = K_i x + b_i`` (the PL
  controller (2), or the PWA controller (26)), optionally about an :class:`OperatingPoint`
  ``(x*, u*)`` so that it can drive a nonlinear Drake plant, and optionally saturated.
* :class:`MPCController` solves an MPC problem at every sample and applies its first input.

The controllers share their ports (input ``x``, outputs ``u`` and ``mode``), so that
:func:`~pwaqr_drake.drake.closed_loop.build_closed_loop` closes the loop with either.
"""

from dataclasses import dataclass

import time
from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import (BasicVector, Context, EventStatus, InputPort, LeafSystem,
                                       OutputPort)

from ..errors import ModelError, ShapeError
from ..model.control import PiecewiseAffineControlLaw
from ..model.pwa import OUTSIDE, PiecewiseAffineSystem
from ..mpc.solution import MPCSolution, MPCSolveError, RecedingHorizon
from ..records import CompactRepr
from ..validation import as_array, real


def as_vector(value: object, size: int, what: str) -> np.ndarray:
    """A finite size-``size`` vector (a scalar is accepted when ``size`` is 1).

    Parameters
    ----------
    value : object
    size : int
    what : str

    Raises
    ------
    ShapeError, ModelError
        From :func:`~pwaqr_drake.validation.as_array`, naming ``what``.
    """
    return as_array([value] if size == 1 and np.ndim(value) == 0 else value, (size,), what)


def _limit(value, size, what):
    """An input limit: a scalar for every input, or a size-m vector; ``±inf`` allowed."""
    scalar = np.ndim(value) == 0 if not isinstance(value, (list, tuple)) else False
    array = as_array(value, () if scalar else (size,),
                     f"{what} (a scalar or a vector of size {size})", finite=False)
    array = np.full(size, float(array)) if scalar else array
    if np.any(np.isnan(array)):
        raise ModelError(f"{what} must not be NaN")
    return array


def as_period(time_step: float) -> float:
    """``time_step`` checked as a positive finite period (a bad Drake event period aborts
    in Drake, so it is refused here with an OptionError).

    Parameters
    ----------
    time_step : float
    """
    return real(time_step, "time_step", lower=0.0, strict=True)


@dataclass(frozen=True, eq=False, repr=False)
class OperatingPoint(CompactRepr):
    """The point ``(x*, u*)`` about which a PWA model is expressed.

    The model's coordinates are the deviations ``x - x*`` and ``u - u*``; a controller on
    this operating point applies ``u = u* + K_i (x - x*) + b_i`` to the plant. Two operating
    points are equal when their arrays are (value equality, unlike the result classes).

    Attributes
    ----------
    state : ndarray, shape (n,)
    input : ndarray, shape (m,)
    """

    state: np.ndarray
    input: np.ndarray

    def __post_init__(self):
        for name in ("state", "input"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim != 1:
                raise ShapeError(
                    f"operating point {name} must be a vector; got shape {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ModelError(f"operating point {name} has non-finite entries")
            object.__setattr__(self, name, value)

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, OperatingPoint) and np.array_equal(self.state, other.state)
                and np.array_equal(self.input, other.input))

    __hash__ = None

    @classmethod
    def zero(cls, num_states: int, num_inputs: int) -> "OperatingPoint":
        """The origin ``(0, 0)``: model coordinates are the plant's own.

        Parameters
        ----------
        num_states, num_inputs : int
        """
        return cls(np.zeros(num_states), np.zeros(num_inputs))


class PiecewiseAffinePlant(LeafSystem):
    """The discrete-time PWA system (1), ``x[k+1] = A_i x[k] + B_i u[k] + c_i``, as a System.

    The state is one discrete group of size ``n``, updated by a periodic discrete update
    every ``time_step`` seconds (offset 0) with :meth:`PiecewiseAffineSystem.step`, so that
    after ``k`` periods the state equals the ``k``-th iterate of ``pwa.step``.

    Ports
    -----
    input ``u`` (size m)
        The input, sampled at each update.
    output ``x`` (size n)
        The state (no direct feedthrough).
    output ``mode`` (size 1)
        The index of the cell containing the state (tie rule of
        :meth:`PiecewiseAffineSystem.mode_of`), as a float.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    time_step : float
        The sampling period of the model (the ``Δt`` its matrices were discretized with).
    initial_state : array_like, shape (n,), optional
        Default state of new contexts; zero when omitted.

    Raises
    ------
    ModelError
        ``pwa`` is not a :class:`PiecewiseAffineSystem`.
    OptionError
        ``time_step`` is not a positive finite number.
    ShapeError
        ``initial_state`` has the wrong size.
    """

    def __init__(self, pwa: PiecewiseAffineSystem, time_step: float,
                 initial_state: np.ndarray | None = None) -> None:
        LeafSystem.__init__(self)
        if not isinstance(pwa, PiecewiseAffineSystem):
            raise ModelError(f"pwa must be a PiecewiseAffineSystem; got {type(pwa).__name__}")
        self._pwa = pwa
        self._time_step = as_period(time_step)
        n, m = pwa.num_states, pwa.num_inputs
        x0 = np.zeros(n) if initial_state is None else as_vector(initial_state, n, "initial_state")
        self._u_port = self.DeclareVectorInputPort(name="u", size=m)
        self._state_index = self.DeclareDiscreteState(x0)
        self._x_port = self.DeclareStateOutputPort("x", self._state_index)
        # The mode depends on the state only; declaring it keeps the port free of direct
        # feedthrough, so that a feedback loop through a controller is not algebraic.
        self._mode_port = self.DeclareVectorOutputPort(
            name="mode", size=1, calc=self._calc_mode,
            prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._time_step, offset_sec=0.0, update=self._update)

    @property
    def pwa(self) -> PiecewiseAffineSystem:
        """The wrapped :class:`PiecewiseAffineSystem`."""
        return self._pwa

    @property
    def time_step(self) -> float:
        """The update period in seconds."""
        return self._time_step

    def get_input_port_u(self) -> InputPort:
        """The input port ``u``."""
        return self._u_port

    def get_output_port_x(self) -> OutputPort:
        """The state output port ``x``."""
        return self._x_port

    def get_output_port_mode(self) -> OutputPort:
        """The mode output port ``mode``."""
        return self._mode_port

    def SetState(self, context: Context, x: np.ndarray) -> None:
        """Set the state of ``context`` (this System's own context) to ``x``.

        Parameters
        ----------
        context : Context
        x : ndarray
        """
        context.SetDiscreteState(self._state_index, as_vector(x, self._pwa.num_states, "state x"))

    def _calc_mode(self, context, output):
        x = context.get_discrete_state(self._state_index).value()
        output.SetAtIndex(0, float(self._pwa.mode_of(x)))

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state_index).value()
        u = self._u_port.Eval(context)
        discrete_state.set_value(self._state_index, self._pwa.step(x, u))


class PiecewiseLinearController(LeafSystem):
    """The state feedback ``u = u* + K_i (x - x*) + b_i`` of a PWA control law, as a System.

    With ``b_i = 0`` this is the PL controller (2); otherwise the PWA controller (26). The
    cell ``i`` is that of the model state ``x - x*`` (:meth:`PiecewiseAffineSystem.mode_of`,
    lowest index on shared boundaries). The output has direct feedthrough from ``x`` and no
    state: placed in front of a :class:`PiecewiseAffinePlant` it is sampled at the plant's
    updates; in front of a continuous plant, :func:`build_closed_loop` inserts a zero-order
    hold.

    Saturation. With ``input_limits = (lower, upper)`` each entry of ``u`` is clipped to
    ``[lower, upper]`` after the law is evaluated (``u*`` included). The certificate of the
    synthesized controller (Lemma 1/2) holds only where the clipping is inactive.

    Ports
    -----
    input ``x`` (size n)
        The plant state.
    output ``u`` (size m)
        The (saturated) input.
    output ``mode`` (size 1)
        The index of the cell whose gain is applied, as a float.

    Parameters
    ----------
    law : PiecewiseAffineControlLaw
        For example ``synthesize_pl(...).law``.
    operating_point : OperatingPoint, optional
        ``(x*, u*)`` about which the law's PWA model is expressed; the origin when omitted.
    input_limits : (array_like, array_like), optional
        Lower and upper bounds of ``u`` (scalars or size-m vectors; ``±inf`` allowed).

    Raises
    ------
    ModelError
        ``law`` is not a :class:`PiecewiseAffineControlLaw`; a lower limit exceeds
        its upper limit.
    ShapeError
        The operating point or the limits do not match the law's dimensions.
    """

    def __init__(self, law: PiecewiseAffineControlLaw,
                 operating_point: OperatingPoint | None = None,
                 input_limits: tuple[object, object] | None = None) -> None:
        LeafSystem.__init__(self)
        if not isinstance(law, PiecewiseAffineControlLaw):
            raise ModelError(
                f"law must be a PiecewiseAffineControlLaw; got {type(law).__name__}")
        n, m = law.pwa.num_states, law.pwa.num_inputs
        if operating_point is None:
            operating_point = OperatingPoint.zero(n, m)
        if not isinstance(operating_point, OperatingPoint):
            raise ModelError(
                f"operating_point must be an OperatingPoint; got {type(operating_point).__name__}")
        if operating_point.state.shape != (n,) or operating_point.input.shape != (m,):
            raise ShapeError(
                f"operating point has state size {operating_point.state.size} and input size "
                f"{operating_point.input.size}; the control law has n = {n}, m = {m}")
        self._law = law
        self._operating_point = operating_point
        if input_limits is None:
            self._limits = None
        else:
            try:
                lower, upper = input_limits
            except (TypeError, ValueError) as error:
                raise ShapeError("input_limits must be a pair (lower, upper)") from error
            lower = _limit(lower, m, "lower input limit")
            upper = _limit(upper, m, "upper input limit")
            bad = np.flatnonzero(lower > upper)
            if bad.size:
                raise ModelError(
                    f"input limits: lower > upper for input {int(bad[0])} "
                    f"({lower[bad[0]]} > {upper[bad[0]]})")
            self._limits = (lower, upper)
        self._x_port = self.DeclareVectorInputPort(name="x", size=n)
        self._u_port = self.DeclareVectorOutputPort(name="u", size=m, calc=self._calc_u)
        self._mode_port = self.DeclareVectorOutputPort(name="mode", size=1, calc=self._calc_mode)

    @property
    def law(self) -> PiecewiseAffineControlLaw:
        """The wrapped :class:`PiecewiseAffineControlLaw`."""
        return self._law

    @property
    def operating_point(self) -> OperatingPoint:
        """The :class:`OperatingPoint` ``(x*, u*)``."""
        return self._operating_point

    @property
    def input_limits(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(lower, upper)`` arrays, or None without saturation."""
        return self._limits

    def get_input_port_x(self) -> InputPort:
        """The state input port ``x``."""
        return self._x_port

    def get_output_port_u(self) -> OutputPort:
        """The control output port ``u``."""
        return self._u_port

    def get_output_port_mode(self) -> OutputPort:
        """The mode output port ``mode``."""
        return self._mode_port

    def control(self, x: np.ndarray) -> np.ndarray:
        """``u = u* + K_i (x - x*) + b_i``, clipped to the input limits, for a plant state ``x``.

        Parameters
        ----------
        x : ndarray
        """
        u = self._operating_point.input + self._law(x - self._operating_point.state)
        return u if self._limits is None else np.clip(u, *self._limits)

    def _calc_u(self, context, output):
        output.SetFromVector(self.control(self._x_port.Eval(context)))

    def _calc_mode(self, context, output):
        deviation = self._x_port.Eval(context) - self._operating_point.state
        output.SetAtIndex(0, float(self._law.mode_of(deviation)))


class MPCController(LeafSystem):
    """The receding-horizon control of an MPC as a System: ``u_k`` is the first input of the
    plan from ``x_k``.

    Any MPC of the receding-horizon protocol (:class:`~pwaqr_drake.mpc.solution.
    RecedingHorizon`: :class:`~pwaqr_drake.mpc.hybrid.HybridMPC`, warm-started from the
    previous plan where it asks for it; :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`, the
    shift of its stored plan as the first candidate) is solved by its ``solve_receding``; its
    stored plan is forgotten (``reset``) at every initialization of a simulation, so a Diagram
    simulated twice starts afresh. Direct feedthrough: wired to a discrete-time plant it
    closes the loop with no delay; Drake caches the output, so one problem is solved per
    distinct state.

    Every solve is kept, in order, in :attr:`solutions` (each an
    :class:`~pwaqr_drake.mpc.solution.MPCSolution`, with its ``status`` and
    ``shift_feasible`` flag), :attr:`step_times` (wall-clock seconds around the call, the
    online cost of a control step) and :attr:`cpu_times` (this process's CPU seconds of the
    same calls: on a shared machine the wall clock also counts the waits for a core). A solve without a plan raises
    :class:`~pwaqr_drake.mpc.hybrid.MPCSolveError` (after being kept): the simulation stops
    with the MPC's own error, which a caller tells apart from a PWA law's
    :class:`~pwaqr_drake.errors.OutsideDomainError`.

    Ports
    -----
    input ``x`` (size n)
        The state of the MPC's PWA model.
    output ``u`` (size m)
        The first input of the plan.
    output ``mode`` (size 1)
        The cell of ``x`` (lowest index on shared boundaries; :data:`~pwaqr_drake.model.pwa.
        OUTSIDE` outside the domain or in no cell), as a float: the ports of
        :class:`PiecewiseLinearController`.

    Parameters
    ----------
    mpc : RecedingHorizon
        E.g. a HybridMPC or a CertifiedMPC.

    Raises
    ------
    ModelError
        ``mpc`` does not meet the receding-horizon protocol.
    """

    def __init__(self, mpc: RecedingHorizon) -> None:
        LeafSystem.__init__(self)
        if not isinstance(mpc, RecedingHorizon):
            raise ModelError("mpc must meet the receding-horizon protocol (solve, "
                             "solve_receding, control, reset; e.g. a HybridMPC or a "
                             f"CertifiedMPC); got {type(mpc).__name__}")
        self._mpc = mpc
        self._solve = mpc.solve_receding
        # Each simulation starts without the previous one's plan (the certified MPC's shift,
        # the hybrid MPC's warm start).
        self.DeclareInitializationPublishEvent(self._initialize)
        self._solutions: list[MPCSolution] = []
        self._step_times: list[float] = []
        self._cpu_times: list[float] = []
        self._x_port = self.DeclareVectorInputPort(name="x", size=mpc.pwa.num_states)
        self._u_port = self.DeclareVectorOutputPort(name="u", size=mpc.pwa.num_inputs,
                                                    calc=self._calc_u)
        self._mode_port = self.DeclareVectorOutputPort(name="mode", size=1, calc=self._calc_mode)

    @property
    def mpc(self) -> RecedingHorizon:
        """The wrapped MPC."""
        return self._mpc

    @property
    def solutions(self) -> Sequence[MPCSolution]:
        """Every solve so far, in order (read-only view)."""
        return tuple(self._solutions)

    @property
    def step_times(self) -> Sequence[float]:
        """The seconds of each solve of :attr:`solutions`."""
        return tuple(self._step_times)

    @property
    def cpu_times(self) -> Sequence[float]:
        """The CPU seconds (``time.process_time``) of each solve of :attr:`solutions`."""
        return tuple(self._cpu_times)

    def get_input_port_x(self) -> InputPort:
        """The state input port ``x``."""
        return self._x_port

    def get_output_port_u(self) -> OutputPort:
        """The control output port ``u``."""
        return self._u_port

    def get_output_port_mode(self) -> OutputPort:
        """The mode output port ``mode``."""
        return self._mode_port

    def control(self, x: np.ndarray) -> np.ndarray:
        """The first input of the plan from ``x``, kept in :attr:`solutions`.

        Parameters
        ----------
        x : ndarray

        Raises
        ------
        MPCSolveError
            The MPC found no plan from ``x``.
        """
        start, clock = time.perf_counter(), time.process_time()
        try:
            solution = self._solve(np.asarray(x, dtype=float))
        finally:
            self._step_times.append(time.perf_counter() - start)
            self._cpu_times.append(time.process_time() - clock)
        self._solutions.append(solution)
        if not solution.success:
            raise MPCSolveError(f"the MPC has no plan from x = {solution.x0}: {solution.status}")
        return solution.inputs[0]

    def _initialize(self, context: Context) -> EventStatus:
        self._mpc.reset()
        return EventStatus.Succeeded()

    def _calc_u(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.control(self._x_port.Eval(context)))

    def _calc_mode(self, context: Context, output: BasicVector) -> None:
        mode = self._mpc.pwa.locate(self._x_port.Eval(context))
        output.SetAtIndex(0, float(mode if mode >= 0 else OUTSIDE))
