"""The sampled certificate of :class:`~pwaqr_drake.mpc.certified.CertifiedMPC`: the Lyapunov
inequality ``J_N(x^+) <= J_N(x) - l(x, u_0)`` and the bound ``J_N <= V`` on ``Omega_c``
(the argument of :mod:`pwaqr_drake.mpc.certified`), checked on the actual plant.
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
    """

    count: int
    worst: float
    infeasible_successors: int
    worst_bound_ratio: float
    tolerance: float

    @property
    def passed(self) -> bool:
        """True when every sampled step decreased ``J_N`` by its stage cost (within tolerance)
        and the bound ``J_N <= V`` held on ``Omega_c``."""
        return (self.count > 0 and self.worst <= self.tolerance
                and self.infeasible_successors == 0
                and self.worst_bound_ratio <= 1.0 + self.tolerance)


def check_decrease(mpc: CertifiedMPC, states: ArrayLike,
                   tolerance: float = 1e-6) -> DecreaseCheck:
    """Check the certificate of :class:`CertifiedMPC` on sampled states.

    For every ``x`` in ``states`` with a feasible problem: ``u_0`` is applied to the plant
    (``pwa.step``), and ``J_N(x^+) <= J_N(x) - l(x, u_0)`` is checked (relative to
    ``J_N(x)``), as is ``J_N(x) <= V(x)`` where ``x`` lies in ``Omega_c``.

    Returns
    -------
    DecreaseCheck
    """
    pwa = mpc.pwa
    worst, ratio, count, lost = -np.inf, -np.inf, 0, 0
    for x in np.atleast_2d(states):
        solution = mpc.solve(x)
        if not solution.success:
            continue
        count += 1
        i, u = pwa.mode_of(x), solution.inputs[0]
        stage = float(x @ mpc.Q[i] @ x + u @ mpc.R[i] @ u)
        successor = mpc.solve(pwa.step(x, u))
        if not successor.success:
            lost += 1
            continue
        scale = max(solution.cost, 1e-12)
        worst = max(worst, (successor.cost - solution.cost + stage) / scale)
        value = mpc.bound(x)
        if np.isfinite(value) and value > 0:
            ratio = max(ratio, solution.cost / value)
    return DecreaseCheck(count=count, worst=float(worst), infeasible_successors=lost,
                         worst_bound_ratio=float(ratio), tolerance=tolerance)
