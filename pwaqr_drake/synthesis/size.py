"""The memory a synthesis would take, estimated from the problem's sizes before anything is built.

One pass of :func:`~pwaqr_drake.synthesize_pl` holds, for every block of
:class:`~pwaqr_drake.synthesis.formulation.Formulation` of ``b`` rows in ``k`` scalar
unknowns, the dense coefficients ``(k + 1) b^2`` (kept by the block, by Drake's LMI and by the
conic form: three copies), and Clarabel holds the block's dense scaling (``e^2`` for its
``e = b (b + 1) / 2`` entries), the factor's panel of the block (``e k``) and the reduced
system in all ``V`` unknowns, dense where every mode pair is coupled (``V^2 / 2``). The
factorization fills in more than these counts (its ordering does not eliminate the blocks
first), by a factor that grows with the problem: measured on the certifiable family (peak
resident memory against the estimate with :data:`FILL`), (4 modes, 12 states, 4 inputs)
0.42 GB for 0.91 (pair form), (4, 20, 8) 2.0 for 5.0 (pair) and 0.81 for 4.8 (shared),
(16, 12, 4) 1.0 for 3.6 (shared), (16, 20, 8) 6.8 for 26 (shared: refused by the default
limit on a 24 GB machine although it fits, until the shared form's own factor below); the two
that crashed before this check, Clarabel asking for 47 GB on the pair form of (16, 20, 8)
(estimate 62 GB) and for 26 GB on the shared form of (64, 12, 4) (estimate 30 GB).
:data:`FILL` is the smallest round factor above both, so the estimate errs high, up to about
six times on the others: a constant factor cannot follow a fill that grows with the number of
blocks.

That fill comes from the coupling: in the pair and shared forms every mode's unknowns meet
every other's (through the pair blocks or the bounds ``W_j - L_i``). The hub form of
:mod:`~pwaqr_drake.synthesis.successor` couples the modes through ``U`` alone, the reduced
system is arrow-shaped (each mode's ``W_i, Y_i, L_i`` dense with themselves and with ``U``),
and the factorization's peak stays at the counts: measured (peak resident memory over base,
coefficients and the solver's counts with a factor 1) 0.7 at (8, 20, 8), 0.9 at (16, 20, 8)
and 0.9 at (64, 12, 4). There the counts are multiplied by :data:`ARROW_FILL` instead, a
factor 2 above the largest measured: the estimates 1.8, 3.4 and 1.8 GB for measured peaks
1.2, 2.3 and 1.3 GB.

In the shared form alone (every mode with pairs shared, no hub) the fill over the counts
grows like the square root of the number of pairs ``|S|``: measured (the same ratio) 0.73 at
(4, 20, 8, 16 pairs), 0.98 at (8, 12, 4, 64), 1.93 at (8, 20, 8, 64), 2.80 at (16, 12, 4,
256), 2.97 at (16, 20, 8, 256) and 13.4 at (64, 12, 4, 4096, Clarabel's failed request),
at most ``0.24 sqrt(|S|)``. There the counts are multiplied by ``SHARED_FILL sqrt(|S|)``
(at least :data:`ARROW_FILL`), twice the largest measured: the estimates 1.1, 3.4 and 14 GB
for peaks 0.81, 2.2 and 6.8 GB at (4, 20, 8), (8, 20, 8), (16, 20, 8), and 58 GB where
26 GB were asked. The pair form keeps :data:`FILL` (its fill is larger and measured at fewer
sizes).

The estimate counts the pair, slab, cost and successor blocks (all that grows with ``S``);
the start, objective and constraint blocks, which grow with the modes only, are left out.
A problem whose estimate exceeds the limit (:func:`memory_limit`) is refused with
:class:`~pwaqr_drake.errors.ProblemTooLargeError` before it is built, rather than crashing the
machine.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..errors import ProblemTooLargeError
from ..validation import real
from .formulation import SPLIT_FROM

__all__ = ["ARROW_FILL", "FILL", "SHARED_FILL", "MemoryEstimate", "check_memory",
           "estimate_memory", "memory_limit"]

#: The factorization's peak over the solver's counts (module docstring).
FILL = 16.0

#: The same for the arrow-shaped reduced system of the hub form (module docstring).
ARROW_FILL = 2.0

#: In the shared form alone, the fill per square root of the number of pairs (module
#: docstring).
SHARED_FILL = 0.5

#: What the interpreter, Drake and the model take before any block (measured: 0.2-0.3 GB).
BASE_BYTES = 0.3e9

#: The default limit: this fraction of the machine's physical memory.
MEMORY_FRACTION = 0.75


@dataclass(frozen=True, eq=False)
class MemoryEstimate:
    """The estimated peak memory of one pass, in bytes, and its parts.

    Attributes
    ----------
    coefficients : float
        The dense LMI coefficients, three copies.
    solver : float
        Clarabel's scaling blocks, factor panels and reduced system, times :data:`FILL`
        (:data:`ARROW_FILL` for the hub form, a multiple of :data:`SHARED_FILL` for the
        shared form).
    blocks, variables : int
        The counted blocks and the scalar unknowns.
    """

    coefficients: float
    solver: float
    blocks: int
    variables: int

    @property
    def total(self) -> float:
        return BASE_BYTES + self.coefficients + self.solver


def _entries(rows: int) -> int:
    return rows * (rows + 1) // 2


def estimate_memory(pwa, method, transitions, slabs: dict, groups, shared) -> MemoryEstimate:
    """The :class:`MemoryEstimate` of a pass of ``method`` on ``pwa`` with the transition
    set ``transitions``, the slabs, the decoupled ``groups`` and the ``shared`` modes of
    :mod:`~pwaqr_drake.synthesis.successor` (the fields of ``synthesize_pl``'s problem).
    The rank of ``Q_i`` is bounded by the group's states.

    Parameters
    ----------
    pwa, method, transitions, slabs
        As for :func:`~pwaqr_drake.synthesis.successor.shared_modes`.
    groups : list of (sequence of int, sequence of int)
        The decoupled groups, each its state and input indices.
    shared : frozenset of int
        The modes whose pairs share a successor bound (:func:`shared_modes`; a
        :class:`~pwaqr_drake.synthesis.successor.SharedModes` with ``hub`` for the hub form).
    """
    s = pwa.num_modes
    costs = method.certifies_cost
    leaving = [sum(1 for a, _ in transitions if a == i) for i in range(s)]
    split = {i for i in range(s) if costs and leaving[i] >= SPLIT_FROM and i not in shared}
    hub = getattr(shared, "hub", False)
    # The hub couples the modes through U alone when every mode with pairs is shared.
    only_shared = bool(transitions) and all(i in shared for i, _ in transitions)
    arrow = hub and only_shared
    blocks, variables, reduced = [], 0, 0.0
    for x, u in groups:
        n, m = len(x), len(u)
        w, y = _entries(n), m * n
        cost_rows = n + m if costs else 0
        variables += s * (w + y) + w * (len(split) + len(shared) + hub)
        blocks += [(n + cost_rows, 2 * w + y)] * len(split)
        blocks += [(2 * n + cost_rows, 2 * w + y)] * len(shared)
        if hub:
            targets = {j for i, j in transitions if i in shared}
            blocks += [(n, 2 * w)] * (len(shared) + len(targets))
        # Arrow-shaped: each mode's W, Y, L dense with themselves and with U (module docstring).
        reduced += s * ((2 * w + y) ** 2 / 2 + (2 * w + y) * w) + w * w / 2
        for i, j in transitions:
            if i in shared:
                if not hub:
                    blocks.append((n, 2 * w))
                continue
            inline = 0 if i in split else cost_rows
            unknowns = 2 * w + y + (w if i in split else 0)
            if i in slabs:
                blocks += [(2 * n + 1 + inline, unknowns + 1)] * len(slabs[i])
            else:
                blocks.append((2 * n + inline, unknowns))
    coefficients = 3.0 * 8 * sum((k + 1) * b * b for b, k in blocks)
    counts = (sum(_entries(b) * (_entries(b) + k) for b, k in blocks)
              + (reduced if arrow else variables ** 2 / 2))
    if arrow:
        fill = ARROW_FILL
    elif only_shared:
        fill = max(ARROW_FILL, SHARED_FILL * len(transitions) ** 0.5)
    else:
        fill = FILL
    return MemoryEstimate(coefficients=coefficients, solver=fill * 8 * counts,
                          blocks=len(blocks), variables=variables)


def memory_limit(limit: float | None) -> float:
    """The limit in bytes: ``limit`` GB (1e9 bytes; ``inf`` never refuses), or
    :data:`MEMORY_FRACTION` of the physical memory when None.

    Parameters
    ----------
    limit : float or None
        In GB; ``inf`` never refuses; None: a fraction of the physical memory.

    Raises
    ------
    OptionError
        ``limit`` not a positive real number.
    """
    if limit is None:
        return MEMORY_FRACTION * os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    return 1e9 * real(limit, "memory_limit (GB)", lower=0.0, allow_inf=True, strict=True)


def check_memory(estimate: MemoryEstimate, limit: float | None, what: str) -> None:
    """Refuse ``what`` when ``estimate`` exceeds the limit (:func:`memory_limit`).

    Parameters
    ----------
    estimate : MemoryEstimate
    limit : float or None
        In GB, as :func:`memory_limit` reads it.
    what : str
        What is refused, for the message.

    Raises
    ------
    ProblemTooLargeError
        Naming the estimate, its parts, the limit and what to change.
    """
    bound = memory_limit(limit)
    if estimate.total > bound:
        raise ProblemTooLargeError(
            f"{what} would need about {estimate.total / 1e9:.1f} GB ({estimate.blocks} LMI "
            f"blocks in {estimate.variables} unknowns: {estimate.coefficients / 1e9:.1f} GB of "
            f"coefficients, {estimate.solver / 1e9:.1f} GB in the solver), above the limit of "
            f"{bound / 1e9:.1f} GB; fewer transitions (transitions='reachable'), "
            "pair_form='hub' (sufficient, not exact), or a higher memory_limit (GB; inf "
            "never refuses) may help")
