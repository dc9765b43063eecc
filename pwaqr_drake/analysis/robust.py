"""Robust certificates and regions: the checks of a PL result on an uncertainty set.

For an :class:`~pwaqr_drake.model.uncertainty.UncertainPWA` (``docs/math.md``, "Robust
certificates"):

* :func:`robust_certify` checks the decrease certificate (:func:`~.certificate.certify`) at
  every vertex model of every mode and at sampled models inside the polytope (random
  convex combinations), with sampled states; the certificate it returns is the worst of
  all (a failure names its model).
* :func:`robust_region` is the robust invariant sublevel set ``L = {V <= rho}``: every
  state of ``L`` satisfies the constraints, and its successor under every model of the set
  and every disturbance lies in the domain, out of every gap, and in ``L``. It needs a
  linear law and linear (certificate part of the) modes, ``c_i^v = 0`` outside the offsets.
"""

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MethodError, ModelError
from ..model.control import PiecewiseAffineControlLaw
from ..model.fingerprint import check_result
from ..model.quadratic import PiecewiseQuadratic
from ..model.uncertainty import UncertainPWA
from ..records import CompactRepr
from .certificate import Certificate, CellSamples, CertificateOptions, certify
from .constraints import RegionConstraints, all_gaps, check_gaps
from .region import CertifiedRegion, region_from_parts

__all__ = ["INTERIOR_MODELS", "RobustRegion", "robust_certified_region", "robust_certify",
           "robust_constraints", "robust_region"]

#: Sampled models inside the polytope at which :func:`robust_certify` checks the
#: certificate besides the vertices (the vertices suffice by ``docs/math.md``; the samples
#: check that claim and the code behind it).
INTERIOR_MODELS = 8


def robust_certify(uncertain: UncertainPWA, Q, R, K: Sequence[np.ndarray],
                   b: Sequence[np.ndarray], P, transitions, sprocedure: dict | None,
                   options: CertificateOptions, *, strict: bool = False) -> Certificate:
    """:func:`~.certificate.certify` of the law ``u = K_i x + b_i`` and ``V = x'P_i x`` at
    every vertex model (:meth:`~pwaqr_drake.model.uncertainty.UncertainPWA.vertex_systems`)
    and at :data:`INTERIOR_MODELS` sampled models (seeded by ``options.seed``), merged: per
    pair the largest margin, per cell the worst sample, every failure with its model.

    Parameters
    ----------
    uncertain : UncertainPWA
        The uncertainty set: its vertex models and its sampled interior models are checked.
    Q, R : tuples of per-mode cost matrices (as from ``pwa.per_mode_costs``)
    K : sequence of (m, n) arrays
        The gains ``K_i`` of the law, one per mode.
    b : sequence of (m,) arrays
        The offsets ``b_i`` of the law, one per mode.
    P : sequence of (n, n) arrays
        ``V(x) = x' P_i x`` on cell ``i``.
    transitions : tuple of (i, j)
    sprocedure : dict or None
        The S-procedure terms of each pair, as :func:`~.certificate.certify` takes them.
    options : CertificateOptions
        Tolerance and sampling; ``options.seed`` also seeds the sampled models.
    strict : bool, default False
        Overrides ``options.strict`` (passed to :func:`~.certificate.certify` as ``strict=``).
    """
    generator = np.random.default_rng(options.seed)
    models = [("vertex model", k, system) for k, system in enumerate(uncertain.vertex_systems())]
    models += [("sampled model", k, system) for k, system in
               enumerate(uncertain.interior_systems(generator, INTERIOR_MODELS))]
    pairs, cells, failures, lyapunov = {}, {}, [], None
    for name, k, system in models:
        law = PiecewiseAffineControlLaw(system, K, b)
        checked = certify(system, Q, R, law, P, transitions, sprocedure, options, strict=strict)
        lyapunov = checked.lyapunov
        failures += [f"{name} {k}: {failure}" for failure in checked.failures]
        for pair in checked.pairs:
            old = pairs.get(pair.pair)
            pairs[pair.pair] = pair if old is None or not pair.margin <= old.margin else old
        for cell in checked.cells:
            old = cells.get(cell.mode)
            cells[cell.mode] = cell if old is None else CellSamples(
                mode=cell.mode, count=old.count + cell.count,
                worst=float(np.nanmax([old.worst, cell.worst])),
                outside_transitions=tuple(sorted(set(old.outside_transitions)
                                                 | set(cell.outside_transitions))),
                escaped=old.escaped + cell.escaped)
    return Certificate(tolerance=options.tolerance, lyapunov=lyapunov,
                       pairs=tuple(pairs[pair] for pair in transitions),
                       cells=tuple(cells[i] for i in sorted(cells)), failures=tuple(failures))


def robust_constraints(uncertain: UncertainPWA,
                       constraints: RegionConstraints) -> RegionConstraints:
    """``constraints`` with each mode's successor rows tightened by the largest additive
    term of the mode along them (offsets and ``E w``,
    :meth:`~pwaqr_drake.model.uncertainty.UncertainPWA.additive_support`), and the gaps
    grown by it (each row ``H_r y <= h_r`` of a gap by the largest ``-H_r d``): a successor
    whose undisturbed part avoids the grown gaps avoids the gaps for every disturbance.

    Parameters
    ----------
    uncertain : UncertainPWA
    constraints : RegionConstraints
        The nominal constraints, with the gaps of the cover.
    """
    pwa = uncertain.nominal
    D = pwa.domain.A()
    margin = np.array([uncertain.additive_support(i, D) for i in range(pwa.num_modes)])
    grown = tuple((H, h + np.max([uncertain.additive_support(i, -H)
                                  for i in range(pwa.num_modes)], axis=0))
                  for H, h in constraints.gaps)
    return dataclasses.replace(constraints, gaps=grown, successor_margin=np.maximum(margin, 0.0))


#: Bisection steps of :func:`least_invariant_level` (on ``log rho``).
LEVEL_STEPS = 60


def largest_square(M: np.ndarray, g: np.ndarray) -> float:
    """An upper bound, tight to rounding, of ``max ||M y + g||^2`` over ``||y|| <= 1``.

    The maximum of a convex quadratic on the ball is bounded, for every
    ``mu > lambda_max(M'M)``, by the Lagrangian dual function
    ``mu + |g|^2 + b'(mu I - M'M)^-1 b`` with ``b = M'g`` (the unconstrained maximum of the
    concave ``|My + g|^2 - mu (|y|^2 - 1)``); the bound is least at the root of
    ``|(mu I - M'M)^-1 b| = 1`` (the trust-region secular equation), found by bisection.
    Any ``mu`` gives a valid bound, so the answer never understates the maximum.

    Parameters
    ----------
    M : ndarray, shape (p, r)
    g : ndarray, shape (p,)
    """
    s, V = np.linalg.eigh(M.T @ M)
    beta = V.T @ (M.T @ g)
    top = float(s[-1])
    scale = max(top, float(beta @ beta) ** 0.5, np.finfo(float).tiny)

    def bound(mu):
        return mu + float(g @ g) + float(np.sum(beta ** 2 / (mu - s)))

    low, high = top, top + scale + float(np.linalg.norm(beta))
    # |(mu - s)^-1 beta| <= 1 at high (mu - s >= |beta| there).
    for _ in range(100):
        middle = 0.5 * (low + high)
        if middle <= low or middle >= high:
            break
        if float(np.sum(beta ** 2 / (middle - s) ** 2)) > 1.0:
            low = middle
        else:
            high = middle
    return min(bound(high), bound(top + scale) if top + scale > top else np.inf)


def _keeps(level, maps, additive, roots, P):
    """Whether every successor of ``{V <= level}`` keeps ``V <= level``: for each pair and
    model, ``max V_j(A_cl x + d) <= level`` over ``V_i(x) <= level`` and the additive vertices
    ``d`` of the model (:func:`largest_square` on ``y = P_i^(1/2) x / sqrt(level)``)."""
    for (i, j, closed), ds in zip(maps, additive):
        half = np.linalg.cholesky(0.5 * (P[j] + P[j].T)).T          # P_j = half' half
        M = np.sqrt(level) * half @ closed @ roots[i]
        if any(largest_square(M, half @ d) > level for d in ds):
            return False
    return True


def least_invariant_level(maps, additive, roots, P, upper: float) -> float:
    """The least level ``rho <= upper`` whose set every successor keeps (bisection on
    ``log rho``; the set of such levels is an interval ``[rho_min, inf)``, ``docs/math.md``),
    rounded up; ``inf`` when ``upper`` itself is not kept.

    Parameters
    ----------
    maps : sequence of (int, int, ndarray)
        ``(i, j, A_cl)`` per pair and vertex model, ``A_cl = A + B K_i`` of shape (n, n).
    additive : sequence of ndarray
        Per entry of ``maps``, the additive vertices ``d`` of its model as rows, shape (N, n).
    roots : sequence of (n, n) arrays
        ``P_i^(-1/2)`` per mode.
    P : sequence of (n, n) arrays
        ``V(x) = x' P_i x`` on cell ``i``.
    upper : float
        The largest level considered (``rho_max``).
    """
    if not np.isfinite(upper) or not _keeps(upper, maps, additive, roots, P):
        return np.inf
    low, high = np.log(upper) - 60.0, np.log(upper)
    if _keeps(np.exp(low), maps, additive, roots, P):
        return float(np.exp(low))
    for _ in range(LEVEL_STEPS):
        middle = 0.5 * (low + high)
        if _keeps(np.exp(middle), maps, additive, roots, P):
            high = middle
        else:
            low = middle
    return float(np.exp(high))


@dataclass(frozen=True, eq=False, repr=False)
class RobustRegion(CompactRepr):
    """The robust invariant region ``L = {x in domain : V(x) <= rho}`` (:func:`robust_region`).

    Attributes
    ----------
    rho : float
        ``rho_max`` when ``rho_min <= rho_max`` and the :attr:`contraction` is below 1, else
        0 (``L`` empty: no robust level).
    rho_max : float
        The largest level whose set satisfies the constraints and whose successors (every
        model, every disturbance) stay in the domain and out of the gaps: the least level
        over the vertex models (:func:`~.region.region_from_parts` with the tightened rows
        of :func:`robust_constraints`).
    rho_min : float
        The least level (up to the bisection, rounded up) whose set every successor keeps,
        for every model and additive term (:func:`least_invariant_level`); every state of
        ``L`` converges to ``{V <= rho_min}`` (``docs/math.md``). ``inf`` when ``rho_max``
        itself is not kept.
    contraction : float
        ``c = max sqrt(lambda_max(P_i^-1/2 A_cl' P_j A_cl P_i^-1/2))`` over the pairs and
        vertex models: ``sqrt V_j(A_cl x) <= c sqrt V_i(x)``, the rate of the undisturbed
        decrease.
    additive : float
        ``e = max sqrt(V_j(d))`` over the pairs, models and their additive vertices ``d``
        (with ``c < 1``, ``(e / (1 - c))^2`` is a cruder level every successor keeps).
    region : CertifiedRegion
        The binding vertex model's region at level ``rho`` (membership, rays, slices).
    binding_model : int
        The vertex model whose rows attain ``rho_max``.
    ultimate_bounds : ndarray
        Per state, the largest ``|x_k|`` on ``{V <= rho_min}`` (``sqrt(rho_min (P_i^-1)_kk)``,
        the largest over the modes): the size of the set the state converges to.
    """

    rho: float
    rho_max: float
    rho_min: float
    contraction: float
    additive: float
    region: CertifiedRegion
    binding_model: int
    ultimate_bounds: np.ndarray

    @property
    def binding(self):
        """The binding :class:`~.region.LevelCandidate` of :attr:`region` (of ``rho_max``)."""
        return self.region.binding

    @property
    def exists(self) -> bool:
        """True when a robust level exists (``rho_min <= rho_max``, ``c < 1``)."""
        return bool(self.rho > 0)

    def contains(self, x: ArrayLike) -> bool:
        """True when ``x`` lies in ``L``.

        Parameters
        ----------
        x : array_like, shape (n,)
        """
        return self.region.contains(x)

    def largest_scaling(self, direction: ArrayLike) -> float:
        """The supremum of ``t`` with ``s d`` in ``L`` for ``0 <= s < t``
        (:meth:`~.region.CertifiedRegion.largest_scaling`).

        Parameters
        ----------
        direction : array_like, shape (n,)
            The direction ``d``.
        """
        return self.region.largest_scaling(direction)

    def plot_slice(self, *args, **kwargs):
        """:meth:`~.region.CertifiedRegion.plot_slice` of ``L``.

        Parameters
        ----------
        *args, **kwargs
            Passed on to :meth:`~.region.CertifiedRegion.plot_slice`.
        """
        return self.region.plot_slice(*args, **kwargs)

    def shortfall(self, level: float) -> str:
        """Why ``L`` falls short of ``level`` and the states to contain, or ``""``.

        Parameters
        ----------
        level : float
            The level of ``V`` that ``L`` should reach.
        """
        if not self.exists:
            return (f"no robust invariant level: the successors keep only V <= rho_min = "
                    f"{self.rho_min:.6g} (contraction {self.contraction:.6g}, additive "
                    f"{self.additive:.3g}), the constraints allow up to rho_max = "
                    f"{self.rho_max:.6g}")
        return self.region.shortfall(level)

    def summary(self) -> str:
        """One line for reports."""
        if not self.exists:
            return "robust region: none (" + self.shortfall(0.0) + ")"
        row = self.binding.row if self.binding is not None else "none"
        return (f"robust region: rho = {self.rho:.6g} (rho_min = {self.rho_min:.3g}, "
                f"contraction {self.contraction:.4f}), binding: vertex model "
                f"{self.binding_model}, {row}")


def robust_region(uncertain: UncertainPWA, K: Sequence[np.ndarray], P: Sequence[np.ndarray],
                  transitions: Sequence[tuple[int, int]], constraints: RegionConstraints,
                  gaps: tuple = ()) -> RobustRegion:
    """The :class:`RobustRegion` of ``V = x'P_i x`` and the law ``u = K_i x`` on
    ``uncertain`` (its decrease is assumed certified by :func:`robust_certify`).

    ``constraints`` are the nominal ones with the gaps of the cover (``gaps``); they are
    tightened here (:func:`robust_constraints`). ``transitions`` must be every pair: a
    disturbance can carry a successor into any cell.

    Parameters
    ----------
    uncertain : UncertainPWA
    K : sequence of (m, n) arrays
        The gains ``K_i`` of the law, one per mode.
    P : sequence of (n, n) arrays
        ``V(x) = x' P_i x`` on cell ``i``.
    transitions : sequence of (i, j)
        Every pair ``(i, j)``.
    constraints : RegionConstraints
        The nominal constraints with the gaps of the cover.
    gaps : tuple of (ndarray, ndarray), default ()
        The gaps ``(H, h)`` of the cover (``{x : H x <= h}``).

    Raises
    ------
    MethodError
        A pair is missing from ``transitions``, or a vertex model has an affine term outside
        the ``I0`` cells (the contraction argument needs linear modes).
    ModelError
        A ``P_i`` is not positive definite.
    """
    pwa = uncertain.nominal
    n = pwa.num_states
    if set(transitions) != set(pwa.all_transitions()):
        raise MethodError("a robust region needs every pair (i, j) in the transitions: a "
                          "disturbance can carry a successor into any cell")
    systems = uncertain.vertex_systems()
    if any(np.any(c) for system in systems for c in system.c):
        raise MethodError("the robust region needs linear modes (affine terms only as "
                          "offsets of I0 cells); a contact mode's wall term is not covered")
    roots = []
    for i, p in enumerate(P):
        eigenvalues, vectors = np.linalg.eigh(0.5 * (p + p.T))
        if not eigenvalues[0] > 0:
            raise ModelError(f"P_{i} is not positive definite")
        roots.append(vectors / np.sqrt(eigenvalues) @ vectors.T)    # P_i^(-1/2)
    maps, additive_sets = [], []
    w = (np.zeros((1, n)) if uncertain.disturbance is None
         else uncertain.disturbance.state_vertices())
    for i, j in transitions:
        for (A, B, _), offset in zip(uncertain.vertices[i], uncertain.offsets(i)):
            # The model and its own offset: x+ is affine in (model, w) jointly, so the
            # extreme successors pair each vertex model with its offset.
            maps.append((i, j, A + B @ K[i]))
            additive_sets.append(offset + w)
    contraction = max(float(np.linalg.norm(roots[i] @ closed.T @ P[j] @ closed @ roots[i], 2))
                      ** 0.5 for i, j, closed in maps)
    additive = max(float(np.max(np.einsum("ki,ij,kj->k", ds, P[j], ds))) ** 0.5
                   for (_, j, _), ds in zip(maps, additive_sets))
    tightened = robust_constraints(uncertain, constraints)
    regions = []
    for system in systems:
        law = PiecewiseAffineControlLaw(system, K)
        regions.append(region_from_parts(system, law, PiecewiseQuadratic.lyapunov(P),
                                         transitions, tightened, tightened.gaps))
    binding = int(np.argmin([region.rho for region in regions]))
    rho_max = float(regions[binding].rho)
    rho_min = least_invariant_level(maps, additive_sets, roots, P, rho_max)
    # Convergence needs c < 1 (docs/math.md); a kept level with c = 1 certifies no more.
    rho = (rho_max if rho_min <= rho_max and contraction < 1.0 and not regions[binding].unresolved
           else 0.0)
    region = regions[binding]
    if rho != region.rho:
        region = dataclasses.replace(region, rho=rho, closed=False)
    bounds = np.max([np.sqrt(rho_min * np.diag(np.linalg.inv(p))) for p in P], axis=0)
    if not np.isfinite(rho_min):
        # The rate bound gives the level the crude way (e / (1 - c))^2, if any.
        rho_min = (additive / (1.0 - contraction)) ** 2 if contraction < 1.0 else np.inf
    return RobustRegion(rho=float(rho), rho_max=rho_max, rho_min=float(rho_min),
                        contraction=contraction, additive=additive, region=region,
                        binding_model=binding, ultimate_bounds=bounds)


def robust_certified_region(result: object, uncertain: UncertainPWA,
                            input_bounds: tuple[ArrayLike, ArrayLike] | None = None,
                            state_constraints: tuple[ArrayLike, ArrayLike] | None = None,
                            gaps: Sequence | None = ()) -> RobustRegion:
    """The :class:`RobustRegion` of a robust PL result (:func:`~pwaqr_drake.synthesize_pl`
    given an ``UncertainPWA``) under the constraints: the robust counterpart of
    :func:`~.region.certified_region`, with the same arguments.

    Parameters
    ----------
    result : object
        A robust PL result (certified on ``uncertain``): its ``law``, ``K``, ``P`` and
        ``transitions`` are read.
    uncertain : UncertainPWA
        The set the result certifies.
    input_bounds : (array_like, array_like), optional
        ``(u_min, u_max)``, as in :func:`~.region.certified_region`.
    state_constraints : (array_like, array_like), optional
        ``(G, g)``: ``G x <= g`` must hold on ``L``, as in :func:`~.region.certified_region`.
    gaps : sequence of (array_like, array_like), optional
        The gaps of the cover, as in :func:`~.region.certified_region`.

    Raises
    ------
    MethodError
        The result carries no certified controller, or the set is outside
        :func:`robust_region`'s reach.
    MismatchError
        The result certifies another system or set, or is nominal-only.
    """
    if not isinstance(uncertain, UncertainPWA):
        raise MethodError(f"uncertain must be an UncertainPWA; got {type(uncertain).__name__}")
    pwa = uncertain.nominal
    if result.law is None:
        raise MethodError(f"the result carries no certified controller: {result.message}")
    if any(np.any(b) for b in result.law.b):
        raise MethodError("the robust region needs a linear law (b_i = 0)")
    constraints = RegionConstraints.from_arguments(pwa, input_bounds, state_constraints)
    given = check_gaps(pwa, gaps)
    check_result(result, uncertain, gaps=given, what="certified_region: the result")
    gaps = all_gaps(pwa, given)
    return robust_region(uncertain, result.K, result.P, result.transitions,
                         dataclasses.replace(constraints, gaps=gaps), gaps)
