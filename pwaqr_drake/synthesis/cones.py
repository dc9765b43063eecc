"""The cone S-procedure of :func:`~pwaqr_drake.synthesis.gains.certify_gains` and of the cone
alternation of :func:`~pwaqr_drake.synthesis.local.synthesize_local` (docs/lcs.md; docs/math.md,
"Cone synthesis by alternation"): the rows that bound a pair of cone cells, the cross part of
a multiplier that the K-step holds, and the terms the post-solve certificate re-checks.
"""

import numpy as np

__all__ = ["cone_pair_rows", "cone_terms", "cross_terms"]


def cone_pair_rows(cones, i, j, closed_loop, successor=True):
    """The rows ``G`` with ``G x <= 0`` for every ``x`` of cell ``i`` whose successor
    ``closed_loop @ x`` lies in cell ``j``: the cone rows of cell ``i``, and (``successor``)
    those of cell ``j`` at the successor. Then ``x' G' Lambda G x >= 0`` for any ``Lambda``
    with non-negative entries, the S-procedure term of a cone (docs/lcs.md).

    Parameters
    ----------
    cones : dict
        ``{i: G_i}`` of :func:`~pwaqr_drake.model.cells.cone_rows`.
    i, j : int
        The pair's modes.
    closed_loop : (n, n) ndarray
        The closed loop of mode ``i``.
    successor : bool, default True
    """
    own = cones[i]
    if not successor or j not in cones:
        return own
    return np.vstack([own, cones[j] @ closed_loop])


def cross_terms(cones, i, multipliers):
    """``{j: G_i' Lambda_os G_j}``: the own-cone-by-successor-cone block ``Lambda_os`` of each
    pair ``(i, j)``'s cone multiplier (:func:`cone_pair_rows` stacks ``G_i`` over
    ``G_j A_cl,i``), which the K-step of the cone alternation holds fixed (docs/math.md,
    "Cone synthesis by alternation").

    Parameters
    ----------
    cones : dict
        ``{i: G_i}`` of :func:`~pwaqr_drake.model.cells.cone_rows`.
    i : int
        The mode the pairs leave.
    multipliers : dict
        ``{(i, j, "cone"): Lambda}`` of the P-step.
    """
    own = len(cones[i])
    return {j: cones[i].T @ value[:own, own:] @ cones[j]
            for (a, j, kind), value in multipliers.items()
            if a == i and kind == "cone" and len(value) > own}


def cone_terms(pwa, law, multipliers, cones, transitions, common):
    """The S-procedure terms ``T = -[G' Lambda G, 0; 0, 0]`` of :func:`certify` for the pairs
    certified with a cone multiplier (``[x; 1]' T [x; 1] <= 0`` where the pair applies).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    law : PiecewiseAffineControlLaw
    multipliers : dict
        ``{(i, j, "cone"): Lambda}``, the cone multipliers of the P-step.
    cones : dict
        ``{i: G_i}`` of :func:`~pwaqr_drake.model.cells.cone_rows`.
    transitions : sequence of (int, int)
    common : bool
        One ``V`` for every mode (the multipliers keyed ``(i, i, "cone")``).
    """
    n = pwa.num_states
    terms, made = {}, {}
    for i, j in transitions:
        key = (i, i, "cone") if common else (i, j, "cone")
        if key not in multipliers:
            continue
        if key not in made:     # with one V, one term serves every pair leaving mode i
            step = pwa.A[i] + pwa.B[i] @ law.K[i]
            rows = cone_pair_rows(cones, i, j, step, successor=not common)
            T = np.zeros((n + 1, n + 1))
            T[:n, :n] = -rows.T @ multipliers[key] @ rows
            made[key] = [T]
        terms[(i, j)] = made[key]
    return terms
