"""Checking a synthesized controller's Lyapunov certificate after the solve.

A solver's "solved" is not a proof: on badly conditioned problems it returns points that
violate the LMIs by 1e-6 in absolute terms, which after inverting a small ``W`` can be a
violation of tens of percent in P-space (``docs/math.md``, "Why a certificate after the
solve"). So every result is re-checked in P-space, at the returned values:

* ``P_i > 0`` for every mode, reported as ``lambda_min(P_i) / lambda_max(P_i)``;
* for every pair ``(i, j)`` in ``S`` the decrease matrix of (15)/(16),
  ``[A_cl' P_j A_cl - P_i + Q_i + K_i' R_i K_i, A_cl' P_j a; a' P_j A_cl, a' P_j a]`` minus the
  S-procedure term of (9) where one is used, is negative semidefinite; the reported
  margin is its largest eigenvalue divided by the sum of the norms of its terms, so it is
  scale free and a margin <= ``tolerance`` passes (``< 0`` when strict decrease is
  claimed);
* sampled states of every cell satisfy ``V(x+) - V(x) + x'Q x + u'R u <= 0``, normalized the
  same way, and every sampled transition ``(i, j)`` belongs to ``S``;
* the tolerance never certifies an unstable loop: a pair (or sample) that passes only
  within the tolerance (normalized margin above :data:`EXACT_MARGIN`, or any margin where
  the stage cost is below :data:`STAGE_SHARE` of the scale) must also have a strictly
  negative pure decrease ``V_j(x+) - V_i(x)``, without the stage cost: at most
  ``-STRICT_DECREASE`` in the same normalization, with no tolerance (``docs/math.md``,
  "Strict decrease where no cost certifies it").

``V`` is ``x' P_i x`` (the PL methods) or, when ``q`` and ``r`` are given, the full form (27)
``x' P_i x + 2 q_i' x + r_i`` of the PWA controllers (:mod:`pwaqr_drake.synthesis.pwa_bmi`), whose
decrease condition (28) has the same ``[x; 1]`` matrix with the linear and constant terms
added.
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.geometry.optimization import HPolyhedron

from ..errors import OptionError
from ..model.control import PiecewiseAffineControlLaw
from ..model.pwa import PiecewiseAffineSystem
from ..model.quadratic import PiecewiseQuadratic
from ..records import CompactRepr
from ..validation import flag, integer, real

#: Default relative tolerance of the certificate (see the module docstring).
DEFAULT_TOLERANCE = 1e-6

#: A normalized decrease margin at or below this is taken as exact: it is the accuracy
#: the SDPs reach on well-posed problems (the random LQR problems of the test suite reach
#: 1e-9, the P-only SDP 1e-11), and the LQR of a rank-deficient ``Q`` needs it, since its
#: one-step decrease ``-(Q + K'R K)`` is singular and only detectability makes it stabilize.
#: Between this and the tolerance the decrease must be strict (:data:`STRICT_DECREASE`).
#: The margin is excused only where the stage cost is at least :data:`STAGE_SHARE` of the
#: scale, so that a loop with no (or a negligible) cost never passes by it.
EXACT_MARGIN = 1e-8

#: The smallest share ``|stage| / scale`` of the stage cost for which :data:`EXACT_MARGIN`
#: is excused: a hundred times that margin.
STAGE_SHARE = 100 * EXACT_MARGIN

#: The strict-decrease margin: where the decrease condition holds only within the tolerance
#: (normalized margin above :data:`EXACT_MARGIN`), the pure decrease ``V_j(x+) - V_i(x)``
#: (stage cost left out) must be at most ``-STRICT_DECREASE`` in the same normalization,
#: with no tolerance. It is checked at the returned ``P``, so it only needs to exceed the
#: rounding of the check itself (``docs/math.md``, "Strict decrease where no cost
#: certifies it").
STRICT_DECREASE = 1e-9

#: Half-width of the box ``[-r, r]^n`` that bounds the sampling of unbounded cells. The
#: decrease condition of a linear mode is homogeneous, so the radius does not matter there.
DEFAULT_SAMPLE_RADIUS = 1.0


@dataclass(frozen=True)
class CertificateOptions:
    """How a certificate is checked after the solve (:func:`certify`, and
    :func:`pwaqr_drake.synthesis.pwa_certificate.certify_pwa`, which also runs closed loops).

    Attributes
    ----------
    tolerance : float
        Relative tolerance of every check (module docstring).
    strict : bool
        Require strict decrease (margins ``< 0``), as the stabilizing LMIs (10)/(11) claim.
    samples_per_cell : int
        Sampled states per cell for the sampled decrease check.
    sample_radius : float
        Half-width of the box that bounds the sampling of unbounded cells.
    seed : int
        Seed of the sampling (Drake's ``RandomGenerator``).
    max_steps : int
        Cap of each closed-loop run of the cost check of ``certify_pwa``; a run stops
        earlier once ``|x_k| <= convergence_tolerance * max(1, |x_0|)``.
    convergence_tolerance : float
        The stopping tolerance of those runs.

    Raises
    ------
    OptionError
        A tolerance that is negative, NaN or infinite, a count that is negative or not an
        integer, ``strict`` not a bool, a radius or convergence tolerance that is not a
        positive finite number.
    """

    tolerance: float = DEFAULT_TOLERANCE
    strict: bool = False
    samples_per_cell: int = 200
    sample_radius: float = DEFAULT_SAMPLE_RADIUS
    seed: int = 0
    max_steps: int = 20_000
    convergence_tolerance: float = 1e-6

    def __post_init__(self):
        real(self.tolerance, "tolerance", lower=0.0)
        flag(self.strict, "strict")
        for name in ("samples_per_cell", "max_steps", "seed"):
            integer(getattr(self, name), name, minimum=0)
        for name in ("sample_radius", "convergence_tolerance"):
            real(getattr(self, name), name, lower=0.0, strict=True)


def certificate_options(options: CertificateOptions | None = None,
                        **overrides) -> CertificateOptions:
    """``options`` (the defaults when None) with the keyword ``overrides`` applied.

    Raises
    ------
    OptionError
        ``options`` is not a :class:`CertificateOptions`, or a value is invalid.
    TypeError
        An override names no option.
    """
    if options is None:
        options = CertificateOptions()
    if not isinstance(options, CertificateOptions):
        raise OptionError(f"options must be a CertificateOptions; got {type(options).__name__}")
    overrides = {key: value for key, value in overrides.items() if value is not None}
    return dataclasses.replace(options, **overrides) if overrides else options


@dataclass(frozen=True)
class PairCheck:
    """The decrease condition of one transition ``(i, j)``.

    ``margin`` is the largest eigenvalue of the (normalized) decrease matrix; the pair
    passes when ``margin <= tolerance``.
    """

    pair: tuple
    margin: float


@dataclass(frozen=True)
class CellSamples:
    """The sampled decrease condition on one cell.

    Attributes
    ----------
    mode : int
    count : int
        Number of states sampled in the cell (0 when the cell has no interior in the
        sampling box).
    worst : float
        Largest normalized ``dV + l`` over the samples (<= tolerance passes).
    outside_transitions : tuple of (int, int)
        Transitions seen from samples that are not in ``S`` (each a failure).
    escaped : int
        Samples whose successor left the domain (reported, not a failure: the paper's
        certificate is about the decrease of ``V`` inside the domain).
    """

    mode: int
    count: int
    worst: float
    outside_transitions: tuple
    escaped: int


@dataclass(frozen=True, eq=False, repr=False)
class Certificate(CompactRepr):
    """The result of :func:`certify`; ``passed`` is True only when every check holds.

    Attributes
    ----------
    tolerance : float
    lyapunov : tuple of float
        ``lambda_min(P_i) / lambda_max(P_i)`` per mode.
    pairs : tuple of PairCheck
    cells : tuple of CellSamples
    failures : tuple of str
    """

    tolerance: float
    lyapunov: tuple
    pairs: tuple
    cells: tuple
    failures: tuple = field(default_factory=tuple)

    def __repr__(self) -> str:
        return f"Certificate({self.summary()})"

    @property
    def passed(self) -> bool:
        """True when no check failed."""
        return not self.failures

    @property
    def worst_pair_margin(self) -> float:
        """The largest normalized eigenvalue over all decrease matrices."""
        return max(check.margin for check in self.pairs)

    @property
    def worst_sample(self) -> float:
        """The largest normalized sampled ``dV + l`` over all cells."""
        sampled = [cell.worst for cell in self.cells if cell.count]
        return max(sampled) if sampled else float("nan")

    def summary(self) -> str:
        """One line for reports."""
        state = "passed" if self.passed else "FAILED: " + "; ".join(self.failures)
        return (f"certificate {state} (worst pair margin {self.worst_pair_margin:.3g}, "
                f"worst sample {self.worst_sample:.3g}, tolerance {self.tolerance:g})")


def lyapunov_matrix(P, q=None, r=0.0) -> np.ndarray:
    """``[P, q; q', r]``: the full-form ``V(x) = x'P x + 2 q'x + r`` (27) in ``[x; 1]``."""
    n = P.shape[0]
    q = np.zeros(n) if q is None else np.asarray(q, dtype=float)
    return np.block([[P, q[:, None]], [q[None, :], np.array([[float(r)]])]])


def decrease_terms(A, B, c, K, b, P_i, P_j, Q, R, q_i=None, q_j=None, r_i=0.0,
                   r_j=0.0) -> tuple:
    """The three terms of the decrease matrix of (15)/(28) in ``[x; 1]`` coordinates.

    Returns ``(next_value, value, stage)``: the matrices of ``V_j(x+)``, ``V_i(x)`` and
    ``x'Q x + u'R u`` for ``u = K x + b`` and ``V = x' P x`` (``q``, ``r`` omitted) or
    ``V = x'P x + 2 q'x + r``.
    """
    n = A.shape[0]
    step = np.vstack([np.hstack([A + B @ K, (B @ b + c)[:, None]]),
                      np.append(np.zeros(n), 1.0)[None, :]])
    control = np.hstack([K, b[:, None]])
    lift = np.hstack([np.eye(n), np.zeros((n, 1))])
    next_value = step.T @ lyapunov_matrix(P_j, q_j, r_j) @ step
    value = lyapunov_matrix(P_i, q_i, r_i)
    stage = lift.T @ Q @ lift + control.T @ R @ control
    return next_value, value, stage


def decrease_matrix(A, B, c, K, b, P_i, P_j, Q, R, q_i=None, q_j=None, r_i=0.0,
                    r_j=0.0) -> tuple:
    """The matrix of (15), or of (28) for the full form, for one pair in ``[x; 1]`` coordinates.

    Returns ``(M, scale)`` where ``[x; 1]' M [x; 1] = V_j(x+) - V_i(x) + x'Q x + u'R u``
    (the terms of :func:`decrease_terms`) and ``scale`` is the sum of the norms of its three
    terms (used to normalize eigenvalues).
    """
    next_value, value, stage = decrease_terms(A, B, c, K, b, P_i, P_j, Q, R, q_i, q_j, r_i, r_j)
    return next_value - value + stage, _scale(next_value, value, stage)


def _scale(next_value, value, stage):
    scale = np.linalg.norm(next_value, 2) + np.linalg.norm(value, 2) + np.linalg.norm(stage, 2)
    return max(scale, np.finfo(float).tiny)


def strict_margin(next_value, value, terms, scale) -> float:
    """The normalized pure decrease of a pair: the largest eigenvalue of
    ``next_value - value - T`` over the S-procedure terms ``T`` (as in :func:`certify`),
    divided by ``scale + |T|``; the decrease is strict when it is ``<= -STRICT_DECREASE``."""
    return max(float(np.max(np.linalg.eigvalsh(next_value - value - T)))
               / (scale + np.linalg.norm(T, 2)) for T in terms)


def sample_cell(cell, domain, radius, count, generator):
    """``count`` uniform samples (Drake's hit-and-run ``UniformSample``) of ``cell`` within
    ``domain``, shape (count, n); an unbounded region is cut to the box ``|x_j| <= radius``.

    No samples (shape (0, n)) when the region is empty or has no interior.
    """
    n = cell.ambient_dimension()
    region = cell.Intersection(domain)
    if not region.IsBounded():
        region = region.Intersection(HPolyhedron.MakeBox(-radius * np.ones(n), radius * np.ones(n)))
    try:
        center = region.ChebyshevCenter()
    except RuntimeError:
        return np.zeros((0, n))
    H, h = region.A(), region.b()
    slack = h - H @ center
    if H.shape[0] and np.min(slack) <= 1e-9 * (1.0 + np.max(np.abs(h))):
        return np.zeros((0, n))
    samples, previous = [], center
    for _ in range(count):
        previous = region.UniformSample(generator, previous, mixing_steps=5)
        samples.append(previous)
    return np.array(samples)


def certify(pwa: PiecewiseAffineSystem, Q, R, law: PiecewiseAffineControlLaw, P, transitions,
            sprocedure: dict | None = None, options: CertificateOptions | None = None, *,
            q=None, r=None, **overrides) -> Certificate:
    """Check the Lyapunov certificate of a PWA control law; see the module docstring.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : tuples of per-mode cost matrices (as from ``pwa.per_mode_costs``)
    law : PiecewiseAffineControlLaw
    P : sequence of (n, n) arrays, ``V(x) = x' P_i x`` on cell ``i``
    transitions : tuple of (i, j)
    sprocedure : dict, optional
        ``{(i, j): [T, ...]}``: for a pair certified by the S-procedure (9), the terms
        ``lambda_p [F' F, F' f; f' F, f' f - 1]`` already multiplied by their multipliers
        (any matrix ``T`` with ``[x; 1]' T [x; 1] <= 0`` on the cell will do);
        the pair passes when ``M - T_p`` is NSD for every ``p`` (the cell lies in the union
        of the slabs, so each slab's condition is needed).
    options : CertificateOptions, optional
        Tolerance, strictness and sampling; the defaults when omitted.
    q, r : sequences, optional
        Linear and constant terms of the full-form ``V`` (27), one ``(n,)`` vector and one
        scalar per mode; zero when omitted.
    **overrides
        Fields of :class:`CertificateOptions` by keyword (``tolerance=``, ``strict=``,
        ``samples_per_cell=``, ``sample_radius=``, ``seed=``), applied to ``options``.

    Returns
    -------
    Certificate
    """
    options = certificate_options(options, **overrides)
    tolerance, strict = options.tolerance, options.strict
    q = [np.zeros(pwa.num_states)] * pwa.num_modes if q is None else [np.asarray(v, float) for v in q]
    r = [0.0] * pwa.num_modes if r is None else [float(v) for v in r]
    threshold = 0.0 if strict else tolerance
    unusable = [i for i in range(pwa.num_modes)
                if not (np.all(np.isfinite(P[i])) and np.all(np.isfinite(q[i]))
                        and np.isfinite(r[i]) and np.all(np.isfinite(law.K[i]))
                        and np.all(np.isfinite(law.b[i])))]
    if unusable:
        # Nothing can be checked with them (and the eigenvalue routines would raise).
        return Certificate(tolerance=tolerance, lyapunov=(float("nan"),) * pwa.num_modes,
                           pairs=tuple(PairCheck(pair=pair, margin=float("nan"))
                                       for pair in transitions), cells=(),
                           failures=(f"P, q, r, K or b of modes {unusable} have non-finite "
                                     "entries",))
    failures = []
    lyapunov = []
    for i, P_i in enumerate(P):
        eigenvalues = np.linalg.eigvalsh(0.5 * (P_i + P_i.T))
        ratio = float(eigenvalues[0] / eigenvalues[-1]) if eigenvalues[-1] > 0 else -np.inf
        lyapunov.append(ratio)
        if not np.all(np.isfinite(P_i)) or ratio <= 0:
            failures.append(f"P_{i} is not positive definite (lambda_min/lambda_max = {ratio:.3g})")

    pairs = []
    for i, j in transitions:
        parts = decrease_terms(pwa.A[i], pwa.B[i], pwa.c[i], law.K[i], law.b[i],
                               P[i], P[j], Q[i], R[i], q[i], q[j], r[i], r[j])
        scale = _scale(*parts)
        terms = (sprocedure or {}).get((i, j))
        if terms is None:
            terms = [np.zeros_like(parts[0])]
            if not (np.any(pwa.c[i]) or np.any(law.b[i]) or np.any(q[i]) or np.any(q[j])
                    or r[i] or r[j]):
                # (16) for a linear pair: the row of the constant is zero, so the x-block
                # alone decides (and a strict claim is not masked by that zero eigenvalue).
                parts = tuple(term[:-1, :-1] for term in parts)
                terms = [np.zeros_like(parts[0])]
        next_value, value, stage = parts
        M = next_value - value + stage
        margin = max(float(np.max(np.linalg.eigvalsh(M - T))) / (scale + np.linalg.norm(T, 2))
                     for T in terms)
        pairs.append(PairCheck(pair=(i, j), margin=margin))
        if not margin <= threshold:
            failures.append(f"decrease matrix of pair ({i}, {j}) has normalized eigenvalue "
                            f"{margin:.3g}" + (" (strict decrease required)" if strict else ""))
        elif ((margin > EXACT_MARGIN or np.linalg.norm(stage, 2) < STAGE_SHARE * scale) and not
              (decrease := strict_margin(next_value, value, terms, scale)) <= -STRICT_DECREASE):
            failures.append(f"pair ({i}, {j}): V_j(x+) - V_i(x) is not strictly negative "
                            f"(normalized {decrease:.3g} > -{STRICT_DECREASE:g}): the decrease "
                            "holds only within the tolerance, which does not prove stability "
                            "(a singular Q?)")

    allowed = set(transitions)
    V = PiecewiseQuadratic(tuple(P), tuple(q), tuple(r))
    generator = RandomGenerator(options.seed)
    cells = []
    for i, cell in enumerate(pwa.cells):
        samples = sample_cell(cell, pwa.domain, options.sample_radius,
                               options.samples_per_cell, generator)
        worst, outside, escaped, flat = -np.inf, set(), 0, 0
        inputs = samples @ law.K[i].T + law.b[i]
        successors = samples @ pwa.A[i].T + inputs @ pwa.B[i].T + pwa.c[i]
        targets = pwa.modes_of(successors).tolist()
        for x, u, successor, j in zip(samples, inputs, successors, targets):
            if j < 0:
                escaped += 1
                continue
            if (i, j) not in allowed:
                outside.add((i, j))
                continue
            now, after = V.value(x, i), V.value(successor, j)
            stage = x @ Q[i] @ x + u @ R[i] @ u
            # |V| in the normalization: the full form may be negative off its own cell.
            norm = max(abs(after) + abs(now) + stage, np.finfo(float).tiny)
            sampled = (after - now + stage) / norm
            worst = max(worst, sampled)
            # The strict decrease of strict_margin, at the sample.
            excused = sampled <= EXACT_MARGIN and stage >= STAGE_SHARE * norm
            if not excused and not (after - now) / norm <= -STRICT_DECREASE:
                flat += 1
        cells.append(CellSamples(mode=i, count=len(samples), worst=float(worst),
                                 outside_transitions=tuple(sorted(outside)), escaped=escaped))
        if worst > threshold:
            failures.append(f"sampled states of cell {i} violate the decrease condition "
                            f"(normalized {worst:.3g})")
        if flat:
            failures.append(f"{flat} sampled states of cell {i} decrease V only within the "
                            f"tolerance and not strictly (normalized V(x+) - V(x) > "
                            f"-{STRICT_DECREASE:g})")
        if outside:
            failures.append(f"sampled states of cell {i} make transitions {sorted(outside)} "
                            "that are not in S")
    return Certificate(tolerance=tolerance, lyapunov=tuple(lyapunov), pairs=tuple(pairs),
                       cells=tuple(cells), failures=tuple(failures))
