"""The two convex steps of the alternation of PWA synthesis (BMIs (28)-(29)).

They are the steps of :func:`~pwaqr_drake.synthesis.pwa_bmi.synthesize_pwa`.

In P-space, (28) with the cell terms (the slab S-procedure of (9)/(20) and half-space
multipliers) is a BMI in ``(P, q, r, multipliers) x (K, b)`` (``docs/pwa_controller.md``):
:func:`v_step` fixes ``(K, b)`` and is an LMI in ``(P, q, r, multipliers)``; :func:`k_step`
fixes ``V`` and is an LMI in ``(K, b, multipliers, theta)``. Both work in the ``[x; 1]``
coordinates of the full form (27).
"""

from collections.abc import Sequence

import numpy as np
from pydrake.solvers import MathematicalProgram, SolverInterface, SolverOptions

from ..analysis.certificate import lyapunov_matrix
from ..model.pwa import PiecewiseAffineSystem
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable
from ..sdp.solvers import PypiClarabelSolver, solver_status
from .formulation import cost_factor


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


def v_step(pwa: PiecewiseAffineSystem, Q: Sequence[np.ndarray], R: Sequence[np.ndarray],
           K: Sequence[np.ndarray], b: Sequence[np.ndarray],
           transitions: Sequence[tuple[int, int]], slabs: dict, facets: dict, positivity: dict,
           points: np.ndarray, cell_bounds: bool, affine: bool,
           solver: SolverInterface | PypiClarabelSolver,
           options: SolverOptions) -> tuple[str, tuple | None]:
    """The Lyapunov step: with ``(K, b)`` fixed, minimize ``sum V(points)``; an LMI in
    ``(P, q, r, multipliers)``. Returns ``(status, values)``; values None on failure.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R, K, b : Sequence[ndarray]
    transitions : Sequence[tuple[int, int]]
    slabs, facets, positivity : dict
    points : ndarray
    cell_bounds, affine : bool
    solver : SolverInterface or PypiClarabelSolver
    options : SolverOptions
    """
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
    :func:`pwaqr_drake.analysis.certificate.certify` checks (``M - T <= 0``)."""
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


def k_step(pwa: PiecewiseAffineSystem, Q: Sequence[np.ndarray], R: Sequence[np.ndarray],
           P: Sequence[np.ndarray], q: Sequence[np.ndarray], r: Sequence[float],
           transitions: Sequence[tuple[int, int]], slabs: dict, facets: dict, cell_bounds: bool,
           affine: bool, solver: SolverInterface | PypiClarabelSolver,
           options: SolverOptions) -> tuple[str, tuple | None]:
    """The controller step: with ``V`` fixed, minimize ``theta`` such that ``theta V``
    certifies ``(K, b)``; an LMI in ``(K, b, multipliers, theta)``.

    Dividing (28) for ``theta V`` by ``theta`` gives ``V_i - V_j(x+) - l(x) / theta >= 0``;
    the Schur complement of ``P_j`` (generalized, so ``P_j >= 0`` suffices), of
    ``theta R^{-1}`` and of ``theta I`` makes it linear in ``(K, b, theta)`` because ``q_j``
    and ``P_j`` are data here. Returns ``(status, values)``; values None on failure.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R, P, q : Sequence[ndarray]
    r : Sequence[float]
    transitions : Sequence[tuple[int, int]]
    slabs, facets : dict
    cell_bounds, affine : bool
    solver : SolverInterface or PypiClarabelSolver
    options : SolverOptions
    """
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
