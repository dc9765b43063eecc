"""Linear complementarity systems (LCS) as PWA systems: :func:`lcs_modes`, used by
:meth:`pwaqr_drake.PiecewiseAffineSystem.from_lcs`.

An LCS (the convention of Posa's group, e.g. Aydinoglu, Preciado & Posa, T-RO 2021) is::

    x' = A x + B u + D lam + d                      (continuous, x' = dx/dt; or discrete, x[k+1])
    0 <= lam  complementary to  E x + F lam + H u + c >= 0

with ``lam`` in ``R^m`` the contact forces. With ``H = 0`` the contact forces depend on ``x``
alone; when ``F`` is a P-matrix the LCP has exactly one solution ``lam(x)`` for every ``x``,
and it is piecewise affine: on the set of states whose active contacts are ``S`` (``lam_S >= 0``,
``w_S = 0``; ``lam_N = 0``, ``w_N >= 0`` for the others ``N``),
``lam_S = -F_SS^{-1} (E_S x + c_S)``, i.e. ``lam = M_S x + m_S``. Each non-empty set of states
is one mode of a PWA system, with the dynamics ``(A + D M_S) x + B u + (D m_S + d)``
(docs/lcs.md).

**Modes by adjacency.** The cells of a P-matrix LCP tile ``R^n`` and two cells that share a
facet differ in one contact (crossing the facet ``lam_k = 0 = w_k`` switches contact ``k``).
The modes are therefore grown from the cell of a point of the domain by switching one contact
at a time; every candidate set is tested once, by one LP (the largest ball in the cell within
the domain), so the LPs number at most the non-empty cells times ``m`` and at most ``2^m``
(:attr:`LCSModes.lps` records the count), and a model with few reachable contact sets never
touches the others.

**The cover.** The growth reaches every non-empty cell when no cell is degenerate: no two of
its rows define the same half-space and no row is identically zero (then each facet is the
switch of exactly one contact; docs/math.md, "The cells of an LCS cover its domain"). A model
with a degenerate cell is completed by testing every one of the ``2^m`` sets when
``2^m <= EXHAUSTIVE_LIMIT``; otherwise the cover is not proven and :attr:`LCSModes.partition`
is False, so that the PWA model checks it by LPs.

**Uniqueness.** ``F`` is a P-matrix iff all its principal minors are positive (checked for
``m <= MINOR_LIMIT``); beyond that the sufficient condition ``F + F'`` positive definite is
required. A ``F`` that fails raises :class:`NonUniqueContactError`.

**Time.** A continuous LCS is discretized per mode with time step ``h``: exactly, by the
zero-order hold (the matrix exponential of the augmented ``[[A_S, B, c_S], [0, 0, 0]]``), or by
forward Euler. The mode is frozen over a step (the state at the sample decides it), which is the
model the certificate then covers; a continuous trajectory that switches within a step is not.
"""

from dataclasses import dataclass
from enum import Enum
from itertools import combinations

import numpy as np
import scipy.linalg
from pydrake.geometry.optimization import HPolyhedron

from ..errors import ModelError, OptionError, PwaqrValueError, ShapeError
from ..validation import as_array, real
from .polyhedra import INTERIOR_TOLERANCE, inscribed_ball

__all__ = ["Discretization", "EXHAUSTIVE_LIMIT", "InputInComplementarityError", "LCSModes",
           "NonUniqueContactError", "MINOR_LIMIT", "ROW_TOLERANCE", "degeneracy", "is_p_matrix",
           "lcs_modes"]

#: Up to this many contacts the P-matrix property is decided exactly by the ``2^m - 1``
#: principal minors; beyond, the sufficient condition ``F + F' > 0`` is used.
MINOR_LIMIT = 16

#: A model with a degenerate cell is completed by testing all ``2^m`` contact sets up to this
#: many (one LP each).
EXHAUSTIVE_LIMIT = 1024

#: Two normalized rows ``(H_r, h_r) / |H_r|`` closer than this define the same half-space; a
#: row with ``|(H_r, h_r)|`` below this (relative to the cell's largest row) is zero.
ROW_TOLERANCE = 1e-9


class NonUniqueContactError(PwaqrValueError):
    """``F`` is not (or not provably) a P-matrix: ``lam(x)`` may be non-unique or missing."""


class InputInComplementarityError(PwaqrValueError):
    """``H != 0``: the contact mode depends on the input, which a PWA model in ``x`` cannot say."""


class Discretization(Enum):
    """How a continuous LCS becomes discrete (module docstring)."""

    ZOH = "zoh"
    EULER = "euler"


@dataclass(frozen=True, eq=False)
class LCSModes:
    """The modes of an LCS: the data of its PWA model and the contact forces on each mode.

    Attributes
    ----------
    active_sets : tuple of tuple of int
        Mode ``i`` has the active contacts ``active_sets[i]``.
    A, B, c : tuples of ndarray
        The (discrete) dynamics of each mode, ``x+ = A_i x + B_i u + c_i``.
    cells : tuple of HPolyhedron
    domain : HPolyhedron
    force_gain, force_offset : tuple of ndarray
        ``lam(x) = force_gain[i] @ x + force_offset[i]`` on cell ``i`` (shapes (m, n), (m,)).
    time_step : float or None
        ``None`` for a discrete LCS.
    discretization : Discretization or None
    lps : int
        LPs solved to find the modes (at most ``2^m``).
    partition : bool
        The cells are proven to have disjoint interiors and to cover the domain (``F`` is a
        P-matrix, and every cell is non-degenerate or all ``2^m`` sets were tested; module
        docstring): the PWA model skips its overlap and cover LPs.
    """

    active_sets: tuple
    A: tuple
    B: tuple
    c: tuple
    cells: tuple
    domain: HPolyhedron
    force_gain: tuple
    force_offset: tuple
    time_step: float | None
    discretization: Discretization | None
    lps: int
    partition: bool

    def forces(self, mode: int, x) -> np.ndarray:
        """``lam(x)`` for ``x`` in cell ``mode``.

        Parameters
        ----------
        mode : int
        x : array_like, shape (n,)
        """
        return self.force_gain[mode] @ np.asarray(x, dtype=float) + self.force_offset[mode]

    def contact_aware_law(self, K, L) -> tuple:
        """The law ``u = K x + L lam`` as per-mode gains: ``(K + L M_S, L m_S)`` for each mode.

        Parameters
        ----------
        K : array_like, shape (k, n)
        L : array_like, shape (k, m)

        Returns
        -------
        (tuple of ndarray, tuple of ndarray)
            Gains and offsets, as :func:`pwaqr_drake.certify_gains` takes them (``u = K_i x
            + b_i``).
        """
        (m, n), k = self.force_gain[0].shape, self.B[0].shape[1]
        K = as_array(K, (k, n), "K")
        L = as_array(L, (k, m), "L")
        return (tuple(K + L @ M for M in self.force_gain),
                tuple(L @ f for f in self.force_offset))


def is_p_matrix(F) -> tuple:
    """``(True, None)`` when ``F`` is a P-matrix, else ``(False, why)``.

    Exact (all principal minors positive) for ``m <= MINOR_LIMIT``; beyond, True only under the
    sufficient condition that ``F + F'`` is positive definite.

    Parameters
    ----------
    F : ndarray, shape (m, m)
    """
    m = F.shape[0]
    if m > MINOR_LIMIT:
        lowest = float(np.linalg.eigvalsh(F + F.T).min())
        if lowest > 0:
            return True, None
        return False, (f"with m = {m} > {MINOR_LIMIT} contacts only the sufficient condition "
                       f"F + F' > 0 is checked, and its smallest eigenvalue is {lowest:.3g}")
    scale = max(float(np.max(np.abs(F))), 1e-300)
    for size in range(1, m + 1):
        for rows in combinations(range(m), size):
            minor = float(np.linalg.det(F[np.ix_(rows, rows)] / scale))
            if not minor > 1e-12:
                return False, (f"the principal minor of rows {list(rows)} is "
                               f"{minor * scale ** size:.3g}")
    return True, None


def degeneracy(H, h) -> str | None:
    """Why ``{x : H x <= h}`` is degenerate, or None: a row is zero (``lam_k`` or ``w_k``
    vanishes on the whole cell, whose interior then is another set's too) or two rows define the
    same half-space (a facet may switch several contacts at once; module docstring).

    Parameters
    ----------
    H : ndarray, shape (r, n)
    h : ndarray, shape (r,)
    """
    rows = np.hstack([H, h[:, None]])
    size = np.linalg.norm(rows, axis=1)
    if np.any(size <= ROW_TOLERANCE * max(float(size.max(initial=0.0)), 1e-300)):
        return "zero row"
    norms = np.linalg.norm(H, axis=1)
    # A constant row 0 <= h_r with h_r > 0 holds everywhere: no facet, no switch.
    keep = norms > ROW_TOLERANCE * size
    unit = rows[keep] / norms[keep, None]
    gaps = np.linalg.norm(unit[:, None, :] - unit[None, :, :], axis=2)
    return "same half-space" if np.any(gaps[np.triu_indices(len(unit), 1)] <= ROW_TOLERANCE) \
        else None


def _cell(E, F, c, active, domain):
    """``(H, h, M, f)``: the cell ``{H x <= h}`` of the active set and ``lam = M x + f`` on it."""
    m, n = E.shape
    S = list(active)
    N = [k for k in range(m) if k not in active]
    M, f = np.zeros((m, n)), np.zeros(m)
    if S:
        inverse = np.linalg.inv(F[np.ix_(S, S)])
        M[S] = -inverse @ E[S]
        f[S] = -inverse @ c[S]
    # lam_S >= 0 and w_N = E_N x + F_N lam + c_N >= 0.
    H = np.vstack([-M[S], -(E[N] + F[N] @ M)])
    h = np.concatenate([f[S], c[N] + F[N] @ f])
    return H, h, M, f


def _discretize(A, B, c, time_step, discretization):
    n, k = B.shape
    if time_step is None:
        return A, B, c
    if discretization is Discretization.EULER:
        return np.eye(n) + time_step * A, time_step * B, time_step * c
    augmented = np.zeros((n + k + 1, n + k + 1))
    augmented[:n, :n], augmented[:n, n:n + k], augmented[:n, -1] = A, B, c
    exponential = scipy.linalg.expm(augmented * time_step)
    return exponential[:n, :n], exponential[:n, n:n + k], exponential[:n, -1]


def lcs_modes(A, B, D, E, F, c=None, d=None, H=None, *, domain: HPolyhedron,
              time_step: float | None = None, discretization: str = "zoh") -> LCSModes:
    """The modes of the LCS of the module docstring, one per non-empty contact set.

    Parameters
    ----------
    A, B, D : arrays of shapes (n, n), (n, k), (n, m)
    E, F : arrays of shapes (m, n), (m, m)
    c : (m,) array, optional
        Zero when omitted.
    d : (n,) array, optional
        Affine term of the dynamics; zero when omitted.
    H : (m, k) array, optional
        Must be zero (or omitted): see :class:`InputInComplementarityError`.
    domain : HPolyhedron
        The states the model covers (bounded, containing the origin).
    time_step : float, optional
        ``None``: the LCS is discrete. Otherwise the step ``h > 0`` of the discretization.
    discretization : {"zoh", "euler"}
        For a continuous LCS.

    Raises
    ------
    ShapeError
        A matrix has the wrong shape; ``domain`` is not an HPolyhedron in ``R^n``.
    ModelError
        Non-finite data; the domain is not bounded.
    InputInComplementarityError
        ``H != 0``.
    NonUniqueContactError
        ``F`` is not (provably) a P-matrix.
    OptionError
        A bad ``time_step`` or ``discretization``.
    """
    A = as_array(A, None, "A")
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ShapeError(f"A must be square (n, n); got {A.shape}")
    n = A.shape[0]
    B = as_array(B, None, "B")
    if B.ndim != 2 or B.shape[0] != n:
        raise ShapeError(f"B must have shape ({n}, k); got {B.shape}")
    D = as_array(D, None, "D")
    if D.ndim != 2 or D.shape[0] != n:
        raise ShapeError(f"D must have shape ({n}, m); got {D.shape}")
    k, m = B.shape[1], D.shape[1]
    E = as_array(E, (m, n), "E")
    F = as_array(F, (m, m), "F")
    c = np.zeros(m) if c is None else as_array(c, (m,), "c")
    d = np.zeros(n) if d is None else as_array(d, (n,), "d")
    if H is not None and np.any(as_array(H, (m, k), "H")):
        raise InputInComplementarityError(
            "H != 0: the input enters the complementarity condition, so the contact mode "
            "depends on u and the LCS is not a PWA system in x (docs/limitations.md); give a "
            "model with H = 0")
    if time_step is not None:
        time_step = real(time_step, "time_step", lower=0.0, strict=True)
    try:
        discretization = Discretization(discretization)
    except ValueError:
        raise OptionError(f"discretization must be one of "
                          f"{[e.value for e in Discretization]}; got {discretization!r}") from None
    if not isinstance(domain, HPolyhedron) or domain.ambient_dimension() != n:
        raise ShapeError(f"domain must be an HPolyhedron in R^{n}")
    if not domain.IsBounded():
        raise ModelError("domain must be bounded")
    unique, why = is_p_matrix(F)
    if not unique:
        raise NonUniqueContactError(f"F is not a P-matrix ({why}): the contact forces lam(x) "
                                    "need not be unique, so the LCS has no PWA model")

    def ball(active):
        H_i, h_i, _, _ = _cell(E, F, c, active, domain)
        return inscribed_ball(np.vstack([H_i, domain.A()]), np.concatenate([h_i, domain.b()]))

    # Grow the modes from the cell of the domain's centre by switching one contact at a time.
    centre = inscribed_ball(domain.A(), domain.b())[1]
    w = E @ centre + c
    start = frozenset(int(i) for i in np.flatnonzero(w < 0))
    tested, found, frontier = {}, [], [start]
    # The centre may lie on a boundary or in a cell other than this guess: test the guess's
    # neighbours as well (the search below does) and start from any non-empty one.
    while frontier:
        active = frontier.pop()
        if active in tested:
            continue
        radius, _ = ball(active)
        tested[active] = radius > INTERIOR_TOLERANCE
        if tested[active] or not found:
            if tested[active]:
                found.append(active)
            frontier.extend(active ^ {j} for j in range(m) if active ^ {j} not in tested)
    def reasons():
        return {degeneracy(*_cell(E, F, c, tuple(sorted(s)), domain)[:2]) for s in found} - {None}

    if reasons() and 2 ** m <= EXHAUSTIVE_LIMIT:
        for size in range(m + 1):
            for active in map(frozenset, combinations(range(m), size)):
                if active not in tested:
                    tested[active] = ball(tuple(sorted(active)))[0] > INTERIOR_TOLERANCE
                    found += [active] if tested[active] else []
    found.sort(key=lambda s: (len(s), sorted(s)))
    why = reasons()

    A_d, B_d, c_d, cells, gains, offsets = [], [], [], [], [], []
    for active in found:
        H_i, h_i, M, f = _cell(E, F, c, tuple(sorted(active)), domain)
        A_i, B_i, c_i = _discretize(A + D @ M, B, D @ f + d, time_step, discretization)
        A_d.append(A_i)
        B_d.append(B_i)
        c_d.append(c_i)
        cells.append(HPolyhedron(H_i, h_i))
        gains.append(M)
        offsets.append(f)
    return LCSModes(active_sets=tuple(tuple(sorted(s)) for s in found), A=tuple(A_d),
                    B=tuple(B_d), c=tuple(c_d), cells=tuple(cells), domain=domain,
                    force_gain=tuple(gains), force_offset=tuple(offsets), time_step=time_step,
                    discretization=None if time_step is None else discretization,
                    lps=len(tested), 
                    partition=not why or (len(tested) == 2 ** m and "zero row" not in why))
