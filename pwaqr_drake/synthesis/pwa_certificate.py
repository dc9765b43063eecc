"""The after-the-solve check of a full-form certificate (27)/(28), and the facets it uses.

:func:`certify_pwa` checks a PWA law ``u = K_i x + b_i`` with ``V(x) = x'P_i x + 2 q_i'x +
r_i`` (27) scale-free: the decrease (28) on every pair with its cell terms
(:func:`pwaqr_drake.analysis.certificate.certify`), ``V >= 0`` on every cell by a QP, and the
closed-loop cost from check states (``docs/pwa_controller.md``). :func:`printed_29_block`
builds the paper's first matrix of (29), which the check reports; :func:`cell_facets`,
:func:`facet_choices` and :func:`minimizer_facets` are the paper's ``h(i)`` and its third
inequality.
"""

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common import RandomGenerator

from ..analysis.certificate import (Certificate, CertificateOptions, certificate_options,
                                    certify, lyapunov_matrix, sample_cell)
from ..model.control import PiecewiseAffineControlLaw
from ..model.polyhedra import violated_rows
from ..model.pwa import PiecewiseAffineSystem
from ..model.quadratic import PiecewiseQuadratic, least_value
from ..model.simulation import simulate_closed_loop
from ..records import CompactRepr, SolveStatus
from .formulation import cost_factor


@dataclass(frozen=True, eq=False, repr=False)
class PWACertificate(CompactRepr):
    """The after-the-solve checks of a full-form certificate; ``passed`` only if all hold.

    Attributes
    ----------
    decrease : Certificate
        (28) on every pair with its cell terms and on samples (:func:`certify`).
    cell_minima : dict
        ``{mode: min_{x in X_i} V_i(x)}`` by a QP on every ``I1`` cell (exact check of
        ``V >= 0``).
    sampled_minimum : float
        The smallest ``V`` over sampled states of all cells (``V > 0`` off the origin).
    origin_value : float
        ``V(0)`` (0 exactly: ``q_i = r_i = 0`` on ``I0`` cells).
    cost_checks : tuple of (float, float)
        ``(closed-loop cost, V(x0))`` for every check state whose run stayed in the domain
        and converged.
    escaped : int
        Check states whose run left the domain (reported, not a failure).
    unconverged : int
        Check states whose run had not reached the convergence tolerance within
        ``CertificateOptions.max_steps`` steps but was still decreasing, with a partial cost
        within ``V(x0)`` (reported, not a failure).
    minimizer_facets : dict
        ``{mode: facets h with (E_i W_i q_i + e_i)_h > 0}``: the paper's third inequality of
        (29) at the solution (informational: it is neither necessary nor sufficient).
    printed_29 : dict
        ``{(i, j): smallest eigenvalue}`` of the printed (29) block, normalized (negative:
        (28) fails somewhere in ``R^n`` and the cell terms are needed).
    failures : tuple of str
    """

    decrease: Certificate
    cell_minima: dict
    sampled_minimum: float
    origin_value: float
    cost_checks: tuple
    escaped: int
    minimizer_facets: dict
    printed_29: dict
    failures: tuple
    unconverged: int = 0

    def __repr__(self) -> str:
        return f"PWACertificate({self.summary()})"

    @property
    def passed(self) -> bool:
        """True when no check failed."""
        return not self.failures

    def summary(self) -> str:
        """One line for reports."""
        state = "passed" if self.passed else "FAILED: " + "; ".join(self.failures)
        slow = (f", {self.unconverged} runs still decreasing at the step cap"
                if self.unconverged else "")
        return (f"full-form certificate {state} (worst pair margin "
                f"{self.decrease.worst_pair_margin:.3g}, min V on I1 cells "
                f"{min(self.cell_minima.values(), default=float('nan')):.3g}, "
                f"{len(self.cost_checks)} runs with cost <= V(x0){slow})")


def printed_29_block(A: np.ndarray, B: np.ndarray, c: np.ndarray, W_i: np.ndarray,
                     W_j: np.ndarray, Y_i: np.ndarray, b_i: np.ndarray, q_i: np.ndarray,
                     q_j: np.ndarray, r_i: float, r_j: float, Q: np.ndarray,
                     R: np.ndarray) -> np.ndarray:
    """The first matrix of (29) for one pair, as printed (``Q^{1/2}``, ``R^{1/2}`` factors).

    It is PSD exactly when (28) holds for all ``x in R^n`` with ``P = W^{-1}``,
    ``K_i = Y_i W_i^{-1}`` (docs: Schur complement, then congruence by ``diag(W_i, 1)``).
    """
    n, m = B.shape
    closed = A @ W_i + B @ Y_i
    a_cl = B @ b_i + c
    C, R_half = cost_factor(Q), np.linalg.cholesky(R).T
    k = C.shape[0]
    size = [n, 1, n, k, m]
    offsets = np.concatenate([[0], np.cumsum(size)])
    M = np.zeros((offsets[-1], offsets[-1]))

    def put(row, col, block):
        M[offsets[row]:offsets[row + 1], offsets[col]:offsets[col + 1]] = block
        M[offsets[col]:offsets[col + 1], offsets[row]:offsets[row + 1]] = np.atleast_2d(block).T

    put(0, 0, W_i)
    put(1, 0, (-q_j @ closed + q_i @ W_i)[None, :])
    put(1, 1, np.array([[-2.0 * q_j @ a_cl + r_i - r_j]]))
    put(2, 0, closed)
    put(2, 1, a_cl[:, None])
    put(2, 2, W_j)
    put(3, 0, C @ W_i)
    put(3, 3, np.eye(k))
    put(4, 0, R_half @ Y_i)
    put(4, 1, (R_half @ b_i)[:, None])
    put(4, 4, np.eye(m))
    return M


def cell_facets(pwa: PiecewiseAffineSystem) -> dict:
    """The irredundant facets ``H x <= h`` of every cell within the domain, rows normalized.

    Redundant rows are dropped (Drake's ``ReduceInequalities``): the unconstrained minimizer
    of ``V_i`` violates some facet of ``X_i`` iff it violates an irredundant one, so this
    pruning of the ``h(i)`` candidates loses nothing.

    Returns
    -------
    dict
        ``{mode: (H, h)}`` for every mode.
    """
    facets = {}
    for i, cell in enumerate(pwa.cells):
        region = cell.Intersection(pwa.domain).ReduceInequalities()
        H, h = region.A(), region.b()
        norms = np.linalg.norm(H, axis=1)
        keep = norms > 0
        facets[i] = (H[keep] / norms[keep, None], h[keep] / norms[keep])
    return facets


def facet_choices(pwa: PiecewiseAffineSystem, facets: dict | None = None) -> Iterator[dict]:
    """The paper's enumeration of ``h(i)``: every assignment of one facet to each ``I1`` cell.

    Returns an iterator of ``{mode: (h,)}`` over the product of the (pruned, irredundant)
    candidate facets, to be passed as ``positivity_facets`` to
    :func:`~pwaqr_drake.synthesis.pwa_bmi.synthesize_pwa`. The
    default ``positivity_facets=None`` imposes all facets at once with nonnegative
    multipliers; its feasible set contains that of every assignment (set the other
    multipliers to zero), so one convex condition replaces the whole enumeration.
    """
    facets = cell_facets(pwa) if facets is None else facets
    modes = pwa.other_modes
    for choice in itertools.product(*(range(len(facets[i][1])) for i in modes)):
        yield {i: (h,) for i, h in zip(modes, choice)}


def minimizer_facets(H: np.ndarray, h: np.ndarray, P: np.ndarray, q: np.ndarray) -> tuple:
    """Facets ``k`` that the unconstrained minimizer ``-P^{-1} q`` of ``V`` violates.

    In the paper's form ``X = {E x >= e}`` (``E = -H``, ``e = -h``) these are the ``k`` with
    ``(E W q + e)_k > 0``, the third inequality of (29).
    """
    return tuple(int(k) for k in violated_rows(H, h, -np.linalg.solve(P, q)))


def certify_pwa(pwa: PiecewiseAffineSystem, Q: Sequence[np.ndarray], R: Sequence[np.ndarray],
                law: PiecewiseAffineControlLaw, P: Sequence[np.ndarray],
                q: Sequence[np.ndarray], r: Sequence[float],
                transitions: Sequence[tuple[int, int]], sprocedure: dict, facets: dict,
                check_states: np.ndarray,
                options: CertificateOptions | None = None,
                **overrides) -> PWACertificate:
    """Check a full-form certificate (27)/(28) after the solve; see :class:`PWACertificate`.

    Checks: (28) on every pair with its cell terms and on samples of every cell and
    transition (:func:`pwaqr_drake.certify`); ``P_i > 0``; ``q_i = 0``, ``r_i = 0`` on ``I0``
    (so ``V(0) = 0`` and, with ``V >= 0`` elsewhere, the minimum of ``V`` is at the origin);
    ``min_{X_i} V_i >= 0`` on every ``I1`` cell by a QP (to ``tolerance`` relative to the
    size of ``[P_i, q_i; q_i', r_i]``) and ``V > 0`` on sampled states of every cell; and the
    closed-loop cost (12) from every check state is at most ``V(x0)``.

    The cost check runs each closed loop until ``|x_k| <= convergence_tolerance *
    max(1, |x_0|)`` or ``max_steps`` steps (:class:`CertificateOptions`). A run still short
    of the tolerance at the cap fails only if its partial cost already exceeds ``V(x0)`` or
    it is not decreasing (``|x|`` at the cap is not below ``|x|`` at half the cap); otherwise
    it is counted in ``unconverged``.

    Parameters
    ----------
    options : CertificateOptions, optional
    **overrides
        Fields of :class:`CertificateOptions` by keyword.
    """
    options = certificate_options(options, **overrides)
    tolerance = options.tolerance
    failures = []
    decrease = certify(pwa, Q, R, law, P, transitions, sprocedure, options, q=q, r=r)
    V = PiecewiseQuadratic.lyapunov(P, q, r)
    failures.extend(decrease.failures)
    for i in pwa.origin_modes:
        if np.any(q[i]) or r[i] or np.any(law.b[i]):
            failures.append(f"mode {i} contains the origin but q, r or b is nonzero there")
    cell_minima = {}
    for i in pwa.other_modes:
        H, h = facets[i]
        # The scale-free QP of model/quadratic.py; a failed solve is a failure, never a minimum.
        minimum = least_value(P[i], q[i], r[i], H, h)
        cell_minima[i] = minimum.value
        scale = np.linalg.norm(lyapunov_matrix(P[i], q[i], r[i]), 2)
        if minimum.status is SolveStatus.UNRESOLVED:
            failures.append(f"the QP of min V on cell {i} failed: {minimum.reason}")
        elif not cell_minima[i] >= -tolerance * scale:
            failures.append(f"V is negative on cell {i}: its minimum there is {cell_minima[i]:.3g}")
    # A different stream from the decrease samples of certify(), same seed discipline.
    generator = RandomGenerator(options.seed + 1)
    sampled = np.inf
    for i, cell in enumerate(pwa.cells):
        for x in sample_cell(cell, pwa.domain, 1.0, options.samples_per_cell, generator):
            if np.linalg.norm(x) > 1e-9:
                sampled = min(sampled, V.value(x, i))
    if not sampled > 0:
        failures.append(f"V is not positive on sampled states (minimum {sampled:.3g})")
    costs, escaped, unconverged = [], 0, 0
    for x0 in check_states:
        run = simulate_closed_loop(pwa, law, x0, options.max_steps, Q, R, on_exit="stop",
                                   stop_tolerance=options.convergence_tolerance)
        if run.left_domain:
            escaped += 1
            continue
        i = pwa.mode_of(x0)
        bound = V.value(x0, i)
        if run.cost > bound * (1.0 + tolerance) + tolerance:
            failures.append(f"the run from {x0} costs {run.cost:.6g} > V(x0) = {bound:.6g}"
                            + ("" if run.converged else f" within {run.steps} steps"))
        elif run.converged:
            costs.append((run.cost, bound))
        else:
            half, last = (float(np.linalg.norm(run.states[k]))
                          for k in (run.steps // 2, run.steps))
            if last < half:
                unconverged += 1
            else:
                failures.append(f"the run from {x0} is not converging: |x| = {half:.3g} after "
                                f"{run.steps // 2} steps and {last:.3g} after {run.steps}")
    W = [np.linalg.inv(p) for p in P]
    printed = {}
    for i, j in transitions:
        block = printed_29_block(pwa.A[i], pwa.B[i], pwa.c[i], W[i], W[j], law.K[i] @ W[i],
                                 law.b[i], q[i], q[j], r[i], r[j], Q[i], R[i])
        printed[(i, j)] = float(np.linalg.eigvalsh(block)[0] / np.linalg.norm(block, 2))
    return PWACertificate(
        decrease=decrease, cell_minima=cell_minima, sampled_minimum=sampled, origin_value=0.0
        if all(not np.any(q[i]) and not r[i] for i in pwa.origin_modes) else float("nan"),
        cost_checks=tuple(costs), escaped=escaped,
        minimizer_facets={i: minimizer_facets(*facets[i], P[i], q[i]) for i in pwa.other_modes},
        printed_29=printed, failures=tuple(failures), unconverged=unconverged)
