"""The sampled certificate of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`: the Lyapunov
inequality ``J_N(x^+) <= J_N(x) - l(x, u_0)``, the shift inequality ``J(shift at x^+) <= J_N(x)
- l(x, u_0)`` with the applied plan costing at most the shift, and the bound ``J_N <= V`` on
``Omega_c`` (the argument of :mod:`pwaqr_drake.mpc.certified` and ``docs/math.md``), checked
on the actual plant.
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .certified import CertifiedMPC

__all__ = ["DecreaseCheck", "check_decrease"]


@dataclass(frozen=True)
class DecreaseCheck:
    """The sampled Lyapunov inequality ``J_N(x^+) - J_N(x) + l(x, u_0) <= 0`` of
    :class:`CertifiedMPC`.

    Attributes
    ----------
    count : int
        Sampled steps (states whose problem was feasible).
    worst : float
        Largest ``(J_N(x^+) - J_N(x) + l(x, u_0)) / J_N(x)`` over the samples.
    infeasible_successors : int
        Steps whose successor's problem was infeasible (recursive feasibility says none).
    worst_bound_ratio : float
        Largest ``J_N(x) / V(x)`` over the samples in ``Omega_c`` (at most 1 by the argument).
    tolerance : float
    worst_shift : float
        Largest ``(J_shift(x^+) - J_N(x) + l(x, u_0)) / J_N(x)``, ``J_shift`` the cost of the
        stored plan's shift at ``x^+`` (Claim 2: at most 0).
    missing_shifts : int
        Steps whose shift was not feasible at ``x^+``. Claim 1 says none on the model with a
        margin ``> 0`` and invariant pieces; with margin 0 a plan whose ``x_1`` lies on a
        boundary shared by two cells may use the other cell's mode than the plant's tie
        rule, so :attr:`passed` does not count these (the exact solve still decides).
    worst_over_shift : float
        Largest ``(J(x^+) - J_shift(x^+)) / J_N(x)``, ``J(x^+)`` the cost of the plan the
        receding step applies (at most 0: it never costs more than the shift).
    """

    count: int
    worst: float
    infeasible_successors: int
    worst_bound_ratio: float
    tolerance: float
    worst_shift: float = -np.inf
    missing_shifts: int = 0
    worst_over_shift: float = -np.inf

    @property
    def passed(self) -> bool:
        """True when every sampled step decreased ``J_N`` by its stage cost (within tolerance)
        and the bound ``J_N <= V`` held on ``Omega_c``."""
        return (self.count > 0 and self.worst <= self.tolerance
                and self.infeasible_successors == 0
                and self.worst_bound_ratio <= 1.0 + self.tolerance
                and self.worst_shift <= self.tolerance
                and self.worst_over_shift <= self.tolerance)


def check_decrease(mpc: CertifiedMPC, states: ArrayLike,
                   tolerance: float = 1e-6) -> DecreaseCheck:
    """Check the certificate of :class:`CertifiedMPC` on sampled states.

    For every ``x`` in ``states`` with a feasible problem: ``u_0`` of the exact optimum is
    applied to the plant (``pwa.step``), and ``J_N(x^+) <= J_N(x) - l(x, u_0)`` is checked
    (relative to ``J_N(x)``), as is ``J_N(x) <= V(x)`` where ``x`` lies in ``Omega_c``. The
    receding step (:meth:`~CertifiedMPC.solve_receding`, from a reset MPC at ``x``, then at
    ``x^+``) gives the shift's cost at ``x^+``, checked against the same inequality, and the
    cost of the plan it applies, checked against the shift's. The MPC's stored plan is
    forgotten (:meth:`~CertifiedMPC.reset`) before and after.

    Parameters
    ----------
    mpc : CertifiedMPC
    states : (k, n) array_like
        The sampled states (one state: ``(n,)``).
    tolerance : float, default 1e-6
        The relative tolerance of the checked inequalities.

    Returns
    -------
    DecreaseCheck
    """
    pwa = mpc.pwa
    worst, ratio, count, lost = -np.inf, -np.inf, 0, 0
    worst_shift, missing, over = -np.inf, 0, -np.inf
    for x in np.atleast_2d(states):
        mpc.reset()
        solution = mpc.solve_receding(x)  # no stored plan: the exact optimum
        if not solution.success:
            continue
        count += 1
        i, u = pwa.mode_of(x), solution.inputs[0]
        stage = float(x @ mpc.problem.Q[i] @ x + u @ mpc.problem.R[i] @ u)
        x_next = pwa.step(x, u)
        scale = max(solution.cost, 1e-12)
        receding = mpc.solve_receding(x_next)
        if np.isfinite(receding.shift_cost):
            worst_shift = max(worst_shift, (receding.shift_cost - solution.cost + stage) / scale)
            over = max(over, (receding.cost - receding.shift_cost) / scale)
        else:
            missing += 1
        successor = mpc.solve(x_next)
        if not successor.success:
            lost += 1
            continue
        worst = max(worst, (successor.cost - solution.cost + stage) / scale)
        value = mpc.bound(x)
        if np.isfinite(value) and value > 0:
            ratio = max(ratio, solution.cost / value)
    mpc.reset()
    return DecreaseCheck(count=count, worst=float(worst), infeasible_successors=lost,
                         worst_bound_ratio=float(ratio), tolerance=tolerance,
                         worst_shift=float(worst_shift), missing_shifts=missing,
                         worst_over_shift=float(over))
