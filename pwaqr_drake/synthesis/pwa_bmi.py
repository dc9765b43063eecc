"""PWA controllers ``u = K_i x + b_i`` with full-form PWQ Lyapunov functions: Section IV.

The paper's BMIs (29) search ``(W, q, r, Y, b)`` for ``V(x) = x'P_i x + 2 q_i'x + r_i`` (27)
satisfying the decrease condition (28). The derivation in ``docs/pwa_controller.md`` shows:

* the first inequality of (29) is exactly (28) *for all* ``x in R^n`` (Schur complement and a
  congruence by ``diag(W_i, 1)``; :func:`printed_29_block` builds it);
* so, like (17), it is infeasible for every contact system of interest: for a pair
  ``(k, k)`` of a mode with ``c_k != 0`` (or any cycle of ``S`` through it) and ``Q, R > 0``
  no ``(K, b, V)`` satisfies (28) on all of ``R^n`` (iterate the mode's affine map);
* the third and fourth lines of (29) neither imply ``V >= 0`` on the cell (``r_i`` is free)
  nor are needed for it. The exact condition, ``min_{X_i} V_i >= 0``, is by Lagrange duality
  of that convex QP the LMI ``[P_i, q_i + H'nu/2; *, r_i - h'nu] >= 0`` with ``nu >= 0``
  (cell ``H x <= h``), so the disjunction over ``h(i)`` is replaced by one convex condition;
* in P-space, (28) *with* the cell terms (the slab S-procedure of (9)/(20) and half-space
  multipliers) is a BMI in ``(P, q, r, multipliers) x (K, b)``: the domain information that
  the paper's conclusion says "cannot be incorporated" enters the P-space BMI linearly.

:func:`synthesize_pwa` solves that BMI locally by alternating two LMIs (``docs/pwa_controller.md``):
the *V-step* fixes ``(K, b)`` and minimizes the sum of ``V`` over objective points in
``(P, q, r, multipliers)``; the *K-step* fixes ``V`` and minimizes ``theta`` such that
``theta V`` is a certificate, in ``(K, b, multipliers, theta)``. Both start feasible at the
previous iterate, so the objective never increases; nothing more is claimed.
"""

import itertools
import time
from dataclasses import dataclass

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.solvers import MathematicalProgram

from ..analysis.certificate import (Certificate, CertificateOptions, sample_cell,
                                    certificate_options, certify, lyapunov_matrix)
from ..errors import MethodError, OutsideDomainError, ShapeError
from ..model.cells import automatic_slabs, validate_slabs
from ..model.control import PiecewiseAffineControlLaw
from ..model.fingerprint import Fingerprint, check_result
from ..model.polyhedra import violated_rows
from ..model.pwa import PiecewiseAffineSystem
from ..model.quadratic import least_value
from ..model.simulation import simulate_closed_loop
from ..records import CompactRepr
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable
from ..sdp.solvers import make_options, make_solver, solver_status
from .formulation import cost_factor
from .options import PWASynthesisOptions, pwa_synthesis_options
from .pl import synthesize_pl
from .results import PLSynthesisResult, PWASynthesisResult


@dataclass(frozen=True)
class IterationRecord:
    """One step of the alternation.

    Attributes
    ----------
    iteration : int
        0 for the start (the PL solution), then 1, 2, ...
    step : str
        ``"start"``, ``"V"`` (Lyapunov step) or ``"K"`` (controller step).
    objective : float
        ``sum_k V(x_k)`` over the objective points after the step.
    theta : float or None
        The K-step's scale (``theta V`` certifies the new ``(K, b)``); None for V-steps.
    seconds : float
        Wall time of the step (build and solve).
    status : str
        Drake's solution result of the step's program.
    """

    iteration: int
    step: str
    objective: float
    theta: float | None
    seconds: float
    status: str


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


def printed_29_block(A, B, c, W_i, W_j, Y_i, b_i, q_i, q_j, r_i, r_j, Q, R) -> np.ndarray:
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


def facet_choices(pwa: PiecewiseAffineSystem, facets: dict | None = None):
    """The paper's enumeration of ``h(i)``: every assignment of one facet to each ``I1`` cell.

    Returns an iterator of ``{mode: (h,)}`` over the product of the (pruned, irredundant)
    candidate facets, to be passed as ``positivity_facets`` to :func:`synthesize_pwa`. The
    default ``positivity_facets=None`` imposes all facets at once with nonnegative
    multipliers; its feasible set contains that of every assignment (set the other
    multipliers to zero), so one convex condition replaces the whole enumeration.
    """
    facets = cell_facets(pwa) if facets is None else facets
    modes = pwa.other_modes
    for choice in itertools.product(*(range(len(facets[i][1])) for i in modes)):
        yield {i: (h,) for i, h in zip(modes, choice)}


def minimizer_facets(H, h, P, q) -> tuple:
    """Facets ``k`` that the unconstrained minimizer ``-P^{-1} q`` of ``V`` violates.

    In the paper's form ``X = {E x >= e}`` (``E = -H``, ``e = -h``) these are the ``k`` with
    ``(E W q + e)_k > 0``, the third inequality of (29).
    """
    return tuple(int(k) for k in violated_rows(H, h, -np.linalg.solve(P, q)))


def _lift(n):
    """``L = [I, 0]`` and ``e = [0; 1]`` of the ``[x; 1]`` coordinates."""
    return np.hstack([np.eye(n), np.zeros((n, 1))]), np.append(np.zeros(n), 1.0)[:, None]


def _halfspace_term(block, row, variable, H, h, n):
    """Add ``[0, H'nu/2; nu'H/2, -h'nu]`` to block ``(row, row)``: ``-sum nu_k (h_k - H_k x)``
    in ``[x; 1]`` coordinates, for a ``(k, 1)`` variable ``nu >= 0``."""
    L, e = _lift(n)
    block.add(row, row, variable, left=L.T @ H.T, right=e.T)
    block.add(row, row, variable, left=-e @ h[None, :], right=e.T)


def _add_cell_terms(program, block, key, slab, facets, terms):
    """Add the S-procedure terms of pair ``key = (i, j, p)`` to ``block`` and bind it.

    The slab term ``lambda [F'F, F'f; fF, f^2 - 1]`` (when ``slab`` is given) and the
    half-space term of the cell's facets (when ``facets`` is given), each with new
    nonnegative multipliers, recorded in ``terms[(i, j)]``.
    """
    i, j, p = key
    entry = {}
    if slab is not None:
        lam = program.nonnegative(1, f"lam{i}_{j}_{p}")
        block.add_scaled(0, 0, lam, slab.matrix())
        entry["slab"] = (lam, slab.matrix())
    if facets is not None:
        H, h = facets[i]
        mu = program.nonnegative(len(h), f"mu{i}_{j}_{p}")
        _halfspace_term(block, 0, mu, H, h, H.shape[1])
        entry["halfspace"] = (mu, H, h)
    block.bind(program.prog)
    terms.setdefault((i, j), []).append(entry)


class _Program:
    """A Drake program with the bookkeeping of nonnegative multipliers."""

    def __init__(self):
        self.prog = MathematicalProgram()
        self.multipliers = []

    def matrix(self, rows, cols, symmetric=False, name="X"):
        return MatrixVariable(self.prog, rows, cols, symmetric=symmetric, name=name)

    def nonnegative(self, rows, name):
        variable = self.matrix(rows, 1, name=name)
        self.prog.AddBoundingBoxConstraint(0.0, np.inf, variable.variables)
        return variable


def _cell_blocks(i, slabs, cell_bounds):
    """The slabs that give the pair blocks of cell ``i``: one block per slab, or one without."""
    if cell_bounds and i in slabs:
        return list(slabs[i])
    return [None]


def _v_step(pwa, Q, R, K, b, transitions, slabs, facets, positivity, points, cell_bounds,
            affine, solver, options):
    """The Lyapunov step: with ``(K, b)`` fixed, minimize ``sum V(points)``; an LMI in
    ``(P, q, r, multipliers)``. Returns ``(status, values)``; values None on failure."""
    n, s = pwa.num_states, pwa.num_modes
    program = _Program()
    P = [program.matrix(n, n, symmetric=True, name=f"P{i}") for i in range(s)]
    free = pwa.other_modes if affine else ()
    q = {i: program.matrix(n, 1, name=f"q{i}") for i in free}
    r = {i: program.matrix(1, 1, name=f"r{i}") for i in free}
    L, e = _lift(n)

    def add_value(block, i, sign, left=None):
        """``sign * [P_i, q_i; q_i', r_i]`` congruent by ``left`` (``(n+1)``-square)."""
        left = np.eye(n + 1) if left is None else left
        block.add(0, 0, P[i], left=sign * left.T @ L.T, right=L @ left)
        if i in q:
            block.add(0, 0, q[i], left=2.0 * sign * left.T @ L.T, right=e.T @ left)
            block.add(0, 0, r[i], left=sign * left.T @ e, right=e.T @ left)

    terms = {}
    for i, j in transitions:
        step = np.vstack([np.hstack([pwa.A[i] + pwa.B[i] @ K[i], (pwa.B[i] @ b[i] + pwa.c[i])[:, None]]),
                          e.T])
        control = np.hstack([K[i], b[i][:, None]])
        stage = L.T @ Q[i] @ L + control.T @ R[i] @ control
        for p, slab in enumerate(_cell_blocks(i, slabs, cell_bounds)):
            block = AffineBlockMatrix([n + 1])
            add_value(block, i, 1.0)
            add_value(block, j, -1.0, left=step)
            block.add_constant(0, 0, -stage)
            _add_cell_terms(program, block, (i, j, p), slab, facets if cell_bounds else None,
                            terms)
    for i in range(s):
        definite = AffineBlockMatrix([n])
        definite.add(0, 0, P[i])
        definite.bind(program.prog)
    nu = {}
    for i in free:
        H, h = facets[i]
        rows = positivity.get(i, tuple(range(len(h))))
        nu[i] = (program.nonnegative(len(rows), f"nu{i}"), H[list(rows)], h[list(rows)])
        block = AffineBlockMatrix([n + 1])
        add_value(block, i, 1.0)
        _halfspace_term(block, 0, nu[i][0], nu[i][1], nu[i][2], n)
        block.bind(program.prog)
    modes = pwa.modes_of(points)
    for i in range(s):
        here = points[modes == i]
        if not len(here):
            continue
        program.prog.AddLinearCost(P[i].coefficients(here.T @ here), 0.0, P[i].variables)
        if i in q:
            program.prog.AddLinearCost(q[i].coefficients(2.0 * here.sum(axis=0)[:, None]), 0.0,
                                       q[i].variables)
            program.prog.AddLinearCost(r[i].coefficients(np.array([[len(here)]])), 0.0,
                                       r[i].variables)
    result = solver.Solve(program.prog, None, options)
    status = result.get_solution_result().name
    if not result.is_success():
        return f"{status} ({solver_status(result)})", None
    P_val = [0.5 * (v.value(result) + v.value(result).T) for v in P]
    q_val = [q[i].value(result)[:, 0] if i in q else np.zeros(n) for i in range(s)]
    r_val = [float(r[i].value(result)[0, 0]) if i in r else 0.0 for i in range(s)]
    sprocedure = {pair: [_term_value(entry, result, n) for entry in entries]
                  for pair, entries in terms.items()}
    return status, (P_val, q_val, r_val, sprocedure)


def _term_value(entry, result, n):
    """The P-space cell term ``T = lambda S + [0, H'mu/2; mu'H/2, -h'mu]`` of one pair block:
    ``[x; 1]' T [x; 1] <= 0`` on the cell, and the block is ``T - M >= 0``, which is what
    :func:`pwaqr_drake.certify` checks (``M - T <= 0``)."""
    L, e = _lift(n)
    T = np.zeros((n + 1, n + 1))
    if "slab" in entry:
        lam, S = entry["slab"]
        T += float(lam.value(result)[0, 0]) * S
    if "halfspace" in entry:
        mu, H, h = entry["halfspace"]
        linear = H.T @ mu.value(result)[:, 0]
        T += 0.5 * (L.T @ linear[:, None] @ e.T + e @ linear[None, :] @ L)
        T -= float(h @ mu.value(result)[:, 0]) * (e @ e.T)
    return T


def _k_step(pwa, Q, R, P, q, r, transitions, slabs, facets, cell_bounds, affine, solver,
            options):
    """The controller step: with ``V`` fixed, minimize ``theta`` such that ``theta V``
    certifies ``(K, b)``; an LMI in ``(K, b, multipliers, theta)``.

    Dividing (28) for ``theta V`` by ``theta`` gives ``V_i - V_j(x+) - l(x) / theta >= 0``;
    the Schur complement of ``P_j`` (generalized, so ``P_j >= 0`` suffices), of
    ``theta R^{-1}`` and of ``theta I`` makes it linear in ``(K, b, theta)`` because ``q_j``
    and ``P_j`` are data here. Returns ``(status, values)``; values None on failure."""
    n, m, s = pwa.num_states, pwa.num_inputs, pwa.num_modes
    program = _Program()
    gains = [program.matrix(m, n + 1, name=f"Kb{i}") for i in range(s)]
    for i in range(s) if not affine else pwa.origin_modes:
        # b_i = 0 on I0: the origin stays an equilibrium of the closed loop.
        program.prog.AddBoundingBoxConstraint(0.0, 0.0, gains[i].variables[n::n + 1])
    theta = program.matrix(1, 1, name="theta")
    L, e = _lift(n)
    terms = {}
    for i, j in transitions:
        C = cost_factor(Q[i])
        sizes = [n + 1, n, m] + ([C.shape[0]] if C.shape[0] else [])
        fixed = lyapunov_matrix(P[i], q[i], r[i])
        shift = np.hstack([pwa.A[i], pwa.c[i][:, None]])
        # V_i - (linear and constant part of V_j(x+)); P_j's part is Schur-complemented below.
        fixed = fixed - (np.hstack([np.zeros((n + 1, n)), (shift.T @ q[j])[:, None]])
                         + np.vstack([np.zeros((n, n + 1)), (shift.T @ q[j])[None, :]]))
        fixed -= r[j] * (e @ e.T)
        for p, slab in enumerate(_cell_blocks(i, slabs, cell_bounds)):
            block = AffineBlockMatrix(sizes)
            block.add_constant(0, 0, fixed)
            block.add(0, 0, gains[i], left=-2.0 * e @ (q[j] @ pwa.B[i])[None, :])
            block.add_constant(1, 0, P[j] @ shift)
            block.add(1, 0, gains[i], left=P[j] @ pwa.B[i])
            block.add_constant(1, 1, P[j])
            block.add(2, 0, gains[i])
            block.add_scaled(2, 2, theta, np.linalg.inv(R[i]))
            if C.shape[0]:
                block.add_constant(3, 0, C @ L)
                block.add_scaled(3, 3, theta, np.eye(C.shape[0]))
            _add_cell_terms(program, block, (i, j, p), slab, facets if cell_bounds else None,
                            terms)
    program.prog.AddLinearCost(np.ones(1), 0.0, theta.variables)
    result = solver.Solve(program.prog, None, options)
    status = result.get_solution_result().name
    if not result.is_success():
        return f"{status} ({solver_status(result)})", None
    values = [v.value(result) for v in gains]
    K = [value[:, :n] for value in values]
    # Exact zeros where b is fixed (the solver returns ~1e-19 for a variable bounded to 0).
    b = [np.zeros(m) if i in pwa.origin_modes or not affine else value[:, n]
         for i, value in enumerate(values)]
    return status, (K, b, float(theta.value(result)[0, 0]))


def certify_pwa(pwa: PiecewiseAffineSystem, Q, R, law: PiecewiseAffineControlLaw, P, q, r,
                transitions, sprocedure: dict, facets: dict, check_states,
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
        if minimum.status == "failed":
            failures.append(f"the QP of min V on cell {i} failed: {minimum.reason}")
        elif not cell_minima[i] >= -tolerance * scale:
            failures.append(f"V is negative on cell {i}: its minimum there is {cell_minima[i]:.3g}")
    # A different stream from the decrease samples of certify(), same seed discipline.
    generator = RandomGenerator(options.seed + 1)
    sampled = np.inf
    for i, cell in enumerate(pwa.cells):
        for x in sample_cell(cell, pwa.domain, 1.0, options.samples_per_cell, generator):
            if np.linalg.norm(x) > 1e-9:
                sampled = min(sampled, float(x @ P[i] @ x + 2.0 * q[i] @ x + r[i]))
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
        bound = float(x0 @ P[i] @ x0 + 2.0 * q[i] @ x0 + r[i])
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


def _default_points(pwa, count, seed):
    """``count`` seeded uniform samples of every cell within the domain."""
    generator = RandomGenerator(seed)
    points = [sample_cell(cell, pwa.domain, 1.0, count, generator) for cell in pwa.cells]
    return np.vstack([p for p in points if len(p)])


def _objective(pwa, points, P, q, r):
    return float(sum(x @ P[i] @ x + 2.0 * q[i] @ x + r[i]
                     for x, i in zip(points, pwa.modes_of(points))))


def synthesize_pwa(pwa: PiecewiseAffineSystem, Q, R, transitions=None, slabs=None, *,
                   start: PLSynthesisResult | None = None,
                   options: PWASynthesisOptions | None = None,
                   **overrides) -> PWASynthesisResult:
    """Synthesize a PWA controller (26) with a full-form PWQ Lyapunov function (27).

    A local method for the BMI of (28) (module docstring, ``docs/pwa_controller.md``):
    starting from the PL solution ``start`` (``q = 0``, ``r = 0``, ``b = 0``), alternate the
    V-step and the K-step until the objective ``sum_k V(x_k)`` over the objective points
    improves by less than ``rtol`` (relative) or ``max_iterations`` K-steps were made. The
    objective never increases; the result is certified after the solve.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : array_like or sequence of array_like
        Cost matrices of (12), shared or one per mode.
    transitions : sequence of (int, int), optional
        ``S``; all pairs when omitted.
    slabs : dict, optional
        Slabs of the ``I1`` cells (as for :func:`synthesize_pl`); automatic when omitted.
    start : PLSynthesisResult, optional
        A certified PL solution; SDP2 (every ``c_i = 0``) or SDP2* otherwise when omitted.
    options : PWASynthesisOptions, optional
        The settings; the defaults when omitted.
    **overrides
        Fields of :class:`PWASynthesisOptions` by keyword (``cell_bounds=False``,
        ``affine=False``, ``max_iterations=``, ``objective_points=``, ``check_states=``,
        ``solver=``, ``certificate=CertificateOptions(...)``, ...; :func:`pwa_synthesis_options`).

    Returns
    -------
    PWASynthesisResult
        ``success`` only when every step solved and the certificate passed.

    Raises
    ------
    ShapeError
        ``objective_points`` or ``check_states`` of the wrong shape, or a
        ``positivity_facets`` entry naming a mode outside ``I1`` or a facet that does not exist.
    OutsideDomainError
        An objective point lies outside the domain.
    MethodError
        ``start`` is not a certified PL result, or the solver is unavailable.
    OptionError
        An invalid option.
    """
    settings = pwa_synthesis_options(options, **overrides)
    cell_bounds, affine = settings.cell_bounds, settings.affine
    max_iterations, rtol, solver = settings.max_iterations, settings.rtol, settings.solver
    Q, R = pwa.per_mode_costs(Q, R)
    n = pwa.num_states
    transitions = (pwa.all_transitions() if transitions is None
                   else pwa.check_transitions(transitions))
    facets = cell_facets(pwa)
    positivity = _check_positivity_facets(pwa, settings.positivity_facets, facets)
    if settings.objective_points is None:
        points = _default_points(pwa, settings.points_per_cell, settings.seed)
    else:
        points = _check_states(settings.objective_points, n, "objective_points")
        outside = np.flatnonzero(pwa.modes_of(points) < 0)
        if outside.size:
            raise OutsideDomainError(f"objective point {int(outside[0])} "
                                     f"({points[outside[0]]}) lies outside the domain")
    checks = (points if settings.check_states is None
              else _check_states(settings.check_states, n, "check_states"))
    if cell_bounds:
        slabs = automatic_slabs(pwa) if slabs is None else validate_slabs(pwa, slabs)
    else:
        slabs = {}
    solver_name, solver_instance = make_solver(solver)
    options = make_options(solver_name, solver_instance, settings.solver_options)
    if start is None:
        start = synthesize_pl(pwa, Q, R, method="SDP2" if pwa.is_linear else "SDP2*",
                              transitions=transitions, solver=solver)
    if getattr(start, "law", None) is None:
        raise MethodError("start must be a certified PLSynthesisResult "
                          f"({getattr(start, 'message', type(start).__name__)})")
    check_result(start, pwa, what="start")

    s = pwa.num_modes
    K, b = list(start.law.K), [np.zeros(pwa.num_inputs)] * s
    P, q, r = list(start.P), [np.zeros(n)] * s, [0.0] * s
    log = [IterationRecord(0, "start", _objective(pwa, points, P, q, r), None, 0.0, "start")]
    clock = time.perf_counter()

    def finish(message, sprocedure=None, success_possible=True):
        elapsed = time.perf_counter() - clock
        if not success_possible:
            return PWASynthesisResult(
                K=tuple(K), b=tuple(b), P=tuple(P), q=tuple(q), r=tuple(r),
                transitions=transitions, slabs=slabs, facets=facets, sprocedure={},
                objective_points=points, iterations=tuple(log), start=start,
                solve_time=elapsed, certificate=None, success=False, message=message,
                law=None, fingerprint=Fingerprint.of(pwa, Q, R))
        law = PiecewiseAffineControlLaw(pwa, K, b)
        certificate = certify_pwa(pwa, Q, R, law, P, q, r, transitions, sprocedure, facets,
                                  checks, settings.certificate)
        success = certificate.passed
        return PWASynthesisResult(
            K=tuple(K), b=tuple(b), P=tuple(P), q=tuple(q), r=tuple(r), transitions=transitions,
            slabs=slabs, facets=facets, sprocedure=sprocedure, objective_points=points,
            iterations=tuple(log), start=start, solve_time=elapsed, certificate=certificate,
            success=success, message=f"{message}; {certificate.summary()}",
            law=law if success else None, fingerprint=Fingerprint.of(pwa, Q, R))

    sprocedure = None
    # The gains the last successful V-step certified (restored if a later V-step fails).
    previous = (K, b)
    for iteration in range(1, max_iterations + 2):
        began = time.perf_counter()
        status, values = _v_step(pwa, Q, R, K, b, transitions, slabs, facets, positivity,
                                 points, cell_bounds, affine, solver_instance, options)
        if values is None:
            log.append(IterationRecord(iteration, "V", float("nan"), None,
                                       time.perf_counter() - began, status))
            if sprocedure is None:
                return finish(f"the first V-step is infeasible ({status}): (28) has no "
                              "full-form certificate for the start controller"
                              + ("" if cell_bounds else " on all of R^n (printed (29))"),
                              success_possible=False)
            K, b = previous
            break
        P, q, r, sprocedure = values
        log.append(IterationRecord(iteration, "V", _objective(pwa, points, P, q, r), None,
                                   time.perf_counter() - began, status))
        improvement = log[-3].objective - log[-1].objective if len(log) >= 3 else np.inf
        if iteration > max_iterations or improvement <= rtol * abs(log[-1].objective):
            break
        began = time.perf_counter()
        status, values = _k_step(pwa, Q, R, P, q, r, transitions, slabs, facets, cell_bounds,
                                 affine, solver_instance, options)
        theta = values[2] if values is not None else float("nan")
        log.append(IterationRecord(iteration, "K", log[-1].objective * theta
                                   if values is not None else float("nan"), theta,
                                   time.perf_counter() - began, status))
        if values is None or not theta < 1.0 - rtol:
            break
        previous = (K, b)
        K, b = values[0], values[1]
    return finish(f"{sum(1 for e in log if e.step == 'K')} K-steps, objective "
                  f"{log[0].objective:.6g} -> {min(e.objective for e in log if e.step == 'V'):.6g}",
                  sprocedure)


def _check_states(states, n, name):
    states = np.atleast_2d(np.asarray(states, dtype=float))
    if states.ndim != 2 or states.shape[1] != n or not len(states):
        raise ShapeError(f"{name} must have shape (N, {n}); got {np.shape(states)}")
    return states


def _check_positivity_facets(pwa, chosen, facets):
    if chosen is None:
        return {}
    unknown = set(chosen) - set(pwa.other_modes)
    if unknown:
        raise ShapeError(f"positivity_facets names modes {sorted(unknown)}, which are not in "
                         f"I1 = {pwa.other_modes}")
    checked = {}
    for i, rows in chosen.items():
        rows = tuple(int(k) for k in rows)
        count = len(facets[i][1])
        if not rows or any(not 0 <= k < count for k in rows):
            raise ShapeError(f"mode {i}: positivity facets {rows} must be a nonempty subset of "
                             f"0..{count - 1} (the rows of cell_facets)")
        checked[i] = rows
    return checked
