"""The robust parts of :func:`~pwaqr_drake.synthesis.pl.synthesize_pl` on an uncertainty set.

Given an :class:`~pwaqr_drake.model.uncertainty.UncertainPWA`, the synthesis imposes the
LMIs of every pair at every vertex model of its mode, sharing ``W_i``, ``Y_i`` and each
slab's multiplier (:class:`~pwaqr_drake.synthesis.formulation.Formulation` with
``models``), and its constraint LMIs at every vertex model with the successor rows
tightened by the additive terms (:func:`~pwaqr_drake.analysis.robust.robust_constraints`).
Why the vertices suffice for the whole polytope, and what the cost bound becomes, is in
``docs/math.md`` ("Robust certificates"). After the solve the certificate is checked at
every vertex and at sampled interior models (:func:`~pwaqr_drake.analysis.robust.
robust_certify`), and a constrained result's region is the robust one
(:func:`~pwaqr_drake.analysis.robust.robust_region`).
"""

from collections.abc import Sequence

import numpy as np

from ..analysis.certificate import Certificate, CertificateOptions, certify
from ..analysis.constraints import RegionConstraints
from ..analysis.region import CertifiedRegion
from ..analysis.robust import RobustRegion, robust_certify, robust_region
from ..errors import MethodError
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable
from ..model.control import PiecewiseAffineControlLaw
from ..model.pwa import PiecewiseAffineSystem
from ..model.uncertainty import UncertainPWA
from . import constraint_lmis

__all__ = ["add_invariance_lmis", "certify_law", "check_region", "robust_models"]


def certify_law(system: PiecewiseAffineSystem | UncertainPWA, Q, R,
                law: PiecewiseAffineControlLaw, P, transitions, sprocedure: dict | None,
                options: CertificateOptions, *, strict: bool) -> Certificate:
    """The post-solve certificate of the synthesis: :func:`~pwaqr_drake.analysis.certificate.
    certify` on a system, :func:`~pwaqr_drake.analysis.robust.robust_certify` on a set.

    Parameters
    ----------
    system : PiecewiseAffineSystem or UncertainPWA
    Q, R : tuples of per-mode cost matrices (as from ``pwa.per_mode_costs``)
    law : PiecewiseAffineControlLaw
    P : sequence of (n, n) arrays
        ``V(x) = x' P_i x`` on cell ``i``.
    transitions : tuple of (i, j)
    sprocedure : dict or None
        The S-procedure terms of each pair (:func:`~pwaqr_drake.analysis.certificate.certify`).
    options : CertificateOptions
    strict : bool
        Overrides ``options.strict``.
    """
    if isinstance(system, UncertainPWA):
        return robust_certify(system, Q, R, law.K, law.b, P, transitions, sprocedure, options,
                              strict=strict)
    return certify(system, Q, R, law, P, transitions, sprocedure, options, strict=strict)


def check_region(system: PiecewiseAffineSystem | UncertainPWA, law: PiecewiseAffineControlLaw,
                 P: Sequence[np.ndarray], transitions: Sequence[tuple[int, int]],
                 constraints: RegionConstraints, level: float,
                 gaps: tuple = ()) -> tuple[CertifiedRegion | RobustRegion, str]:
    """``(region, shortfall at level)`` of the synthesis: the exact region
    (:func:`~pwaqr_drake.synthesis.constraint_lmis.check_region`) on a system, the robust
    one (:func:`~pwaqr_drake.analysis.robust.robust_region`) on a set.

    Parameters
    ----------
    system : PiecewiseAffineSystem or UncertainPWA
    law : PiecewiseAffineControlLaw
    P : Sequence[ndarray]
        ``V(x) = x' P_i x`` on cell ``i``.
    transitions : Sequence[tuple[int, int]]
    constraints : RegionConstraints
    level : float
        The level the region must reach (the shortfall is measured at it).
    gaps : tuple, default ()
        The gaps ``(H, h)`` of the cell cover.
    """
    if not isinstance(system, UncertainPWA):
        return constraint_lmis.check_region(system, law, P, transitions, constraints, level,
                                            gaps)
    region = robust_region(system, law.K, P, transitions, constraints, gaps)
    return region, region.shortfall(level)


def _couples(system: PiecewiseAffineSystem, groups: list) -> bool:
    """Whether some mode of ``system`` links two of the decoupled ``groups``."""
    for g, (x, _) in enumerate(groups):
        others_x = np.concatenate([y for h, (y, _) in enumerate(groups) if h != g] or [[]])
        others_u = np.concatenate([v for h, (_, v) in enumerate(groups) if h != g] or [[]])
        others_x, others_u = others_x.astype(int), others_u.astype(int)
        for A, B in zip(system.A, system.B):
            if np.any(A[np.ix_(x, others_x)]) or np.any(B[np.ix_(x, others_u)]):
                return True
    return False


def robust_models(uncertain: UncertainPWA, transitions: Sequence | str | None,
                  groups: list) -> tuple[tuple[PiecewiseAffineSystem, ...], list]:
    """The vertex systems a robust synthesis imposes its LMIs on, and the groups: those
    decoupled on the nominal system if no vertex model links them, else one group.

    Parameters
    ----------
    uncertain : UncertainPWA
    transitions : Sequence or str or None
        The pairs of the synthesis (None: all of them); ``"reachable"`` is refused.
    groups : list of (ndarray, ndarray)
        The decoupled groups of the nominal system, ``(state indices, input indices)`` each.

    Raises
    ------
    MethodError
        ``transitions="reachable"``: one-step reachability of the nominal model says
        nothing about the other models (give the pairs, or all of them).
    """
    if isinstance(transitions, str):
        raise MethodError("a robust synthesis takes the transitions as pairs or all of them "
                          "(None): 'reachable' is computed on the nominal model only")
    models = tuple(uncertain.vertex_systems())
    if len(groups) > 1 and any(_couples(model, groups) for model in models):
        n, m = uncertain.nominal.num_states, uncertain.nominal.num_inputs
        groups = [(np.arange(n), np.arange(m))]
    return models, groups


def add_invariance_lmis(formulation, uncertain: UncertainPWA,
                        transitions: Sequence[tuple[int, int]], rate: float,
                        level: float) -> None:
    """Impose, in the program of ``formulation``, that the ellipsoids ``x' W_i^-1 x <= level``
    are robustly invariant: for every pair ``(i, j)``, vertex model ``(A, B, c)`` of mode
    ``i`` and additive vertex ``d = c + E w``,
    ``(A_cl x + d)' W_j^-1 (A_cl x + d) <= rate x' W_i^-1 x + (1 - rate) level`` (the
    S-procedure of ``docs/math.md``, "Robust invariance", for fixed ``rate``), per group ``g``
    with its share ``sigma_g`` of the level (``sum_g sigma_g <= 1``):
    ``[rate W'_i, 0, *; 0, (1 - rate) sigma_g, *; A~ W'_i + B~ Y'_i, d~, W'_j] >= 0`` in the
    recentred variables (``A~ = T_j^-1 A T_i``, ``B~ = T_j^-1 B``,
    ``d~ = T_j^-1 d / sqrt(level)``). With ``P_i = W_i^-1`` (or SDP4's ``gamma W_i^-1`` and
    level 1) the ellipsoid is the sublevel set of ``V`` the region check reads.

    Parameters
    ----------
    formulation : Formulation
        The synthesis program: its ``prog``, recentring ``T``, ``T_inv``, ``groups`` and
        variables ``W``, ``Y``.
    uncertain : UncertainPWA
    transitions : Sequence[tuple[int, int]]
    rate : float
        The fixed S-procedure rate, in ``(0, 1)`` (``robust_rate`` of the options).
    level : float
        The level of the invariant ellipsoids.
    """
    prog, T, T_inv, groups = formulation.prog, formulation.T, formulation.T_inv, formulation.groups
    pwa = uncertain.nominal
    w = (np.zeros((1, pwa.num_states)) if uncertain.disturbance is None
         else uncertain.disturbance.state_vertices())
    for i, j in transitions:
        shares = [MatrixVariable(prog, 1, 1, name=f"sigma{i}_{j}_{g}") for g in range(len(groups))]
        prog.AddLinearConstraint(np.ones((1, len(shares))), -np.inf, 1.0,
                                 np.concatenate([share.variables for share in shares]))
        for A, B, c in uncertain.vertices[i]:
            A_t, B_t = T_inv[j] @ A @ T[i], T_inv[j] @ B
            ds = (c + w) @ T_inv[j].T / np.sqrt(level)
            for g, (x, u) in enumerate(groups):
                for d in np.unique(ds[:, x], axis=0):
                    block = AffineBlockMatrix([len(x), 1, len(x)])
                    block.add(0, 0, formulation.W[i][g], left=rate * np.eye(len(x)))
                    block.add_scaled(1, 1, shares[g], np.array([[1.0 - rate]]))
                    block.add(2, 0, formulation.W[i][g], left=A_t[np.ix_(x, x)])
                    block.add(2, 0, formulation.Y[i][g], left=B_t[np.ix_(x, u)])
                    block.add_constant(2, 1, d[:, None])
                    block.add(2, 2, formulation.W[j][g])
                    block.bind(prog)
