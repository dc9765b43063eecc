"""The constraints a certified region must satisfy, as rows of each cell.

:class:`RegionConstraints` holds the validated input limits ``u_min <= u <= u_max``, state
constraints ``G x <= g``, the states that must lie in the region and the gaps of the cell
cover; :meth:`RegionConstraints.rows` turns them, with the domain facets on the successor,
into rows ``a_x' x + a_u' u <= b`` of one cell, each named by a :class:`ConstraintRow`.
The post-solve region (:mod:`pwaqr_drake.analysis.region`) and the constraint LMIs of the
synthesis (:mod:`pwaqr_drake.synthesis.constraint_lmis`) read the same rows.
"""

import dataclasses
import enum
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ModelError, OptionError, OutsideDomainError, ShapeError
from ..model.pwa import PiecewiseAffineSystem
from ..records import CompactRepr
from ..validation import as_array, bound_pair


class RowKind(str, enum.Enum):
    """What a :class:`ConstraintRow` constrains (str values: they appear in reports)."""

    STATE = "state"
    INPUT = "input"
    SUCCESSOR = "successor"
    TRANSITION = "transition"
    GAP = "gap"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class ConstraintRow:
    """One constraint row ``a_x' x + a_u' u <= b`` of a cell.

    Attributes
    ----------
    kind : RowKind
        ``STATE`` (row ``index`` of ``G x <= g``), ``INPUT`` (``u[index] <= u_max`` with
        ``side`` ``"upper"``, or ``u[index] >= u_min``), ``SUCCESSOR`` (row ``index`` of the
        domain ``D x+ <= d``, with ``x+ = A_i x + B_i u + c_i``), ``TRANSITION`` (the
        successor lies in cell ``index``, a pair not in ``S``) or ``GAP`` (the successor
        lies in polyhedron ``index`` of ``gaps``, a part of the domain in no cell). Its
        string value is accepted and converted.
    index : int
    side : str or None
    """

    kind: RowKind
    index: int
    side: str | None = None

    def __post_init__(self):
        try:
            object.__setattr__(self, "kind", RowKind(self.kind))
        except ValueError:
            raise OptionError(f"ConstraintRow: kind must be one of "
                              f"{[k.value for k in RowKind]}; got {self.kind!r}") from None

    def __str__(self) -> str:
        if self.kind is RowKind.INPUT:
            return f"input {self.index} {'<= u_max' if self.side == 'upper' else '>= u_min'}"
        if self.kind is RowKind.TRANSITION:
            return f"successor in cell {self.index} (pair not in S)"
        if self.kind is RowKind.GAP:
            return f"successor in gap {self.index} (in no cell)"
        return f"{self.kind} row {self.index}"


@dataclass(frozen=True, eq=False, repr=False)
class RegionConstraints(CompactRepr):
    """Validated constraints: input limits, state constraints and states that must be in ``L``.

    Build with :meth:`from_arguments`. ``input_lower``/``input_upper`` hold ``-inf``/``inf``
    for unlimited inputs; ``G`` has no rows when there are no state constraints;
    ``must_contain`` has shape ``(p, n)``. ``multipliers`` (synthesis only,
    :func:`~pwaqr_drake.synthesis.constraint_lmis.cell_multipliers`) maps ``(mode, row)``
    to the cell multipliers ``nu >= 0`` with which
    :func:`~pwaqr_drake.synthesis.constraint_lmis.add_constraint_lmis` aggregates that row
    with the cell's facets, and
    ``(mode, ("gap", k))`` to ``(r, nu)``: the row ``r`` of gap ``k`` that the successor
    violates, with the multipliers of the cell's facets and of the gap's other rows.
    ``gaps`` (synthesis only, :func:`check_gaps`) are the polyhedra of the domain in no cell.
    ``successor_margin`` (robust only, shape ``(s, rows of the domain)``) tightens each
    successor row of each mode by the largest additive term along it
    (:meth:`~pwaqr_drake.model.uncertainty.UncertainPWA.additive_support`), so that the
    disturbed successor stays in the domain; None for none.
    """

    input_lower: np.ndarray
    input_upper: np.ndarray
    G: np.ndarray
    g: np.ndarray
    must_contain: np.ndarray
    multipliers: dict = dataclasses.field(default_factory=dict)
    gaps: tuple = ()
    successor_margin: np.ndarray | None = None

    @classmethod
    def from_arguments(cls, pwa: PiecewiseAffineSystem,
                       input_bounds: tuple[ArrayLike, ArrayLike] | None = None,
                       state_constraints: tuple[ArrayLike, ArrayLike] | None = None,
                       must_contain: ArrayLike | None = None) -> "RegionConstraints":
        """Check the keyword arguments of the certified region and of the PL synthesis.

        (:func:`~pwaqr_drake.analysis.region.certified_region`,
        :func:`~pwaqr_drake.synthesis.pl.synthesize_pl`.)

        Parameters
        ----------
        pwa : PiecewiseAffineSystem
        input_bounds : (array_like, array_like), optional
            ``(u_min, u_max)``, each of shape ``(m,)``; ``u_min = -inf`` or ``u_max = inf``
            leave that side of an input unbounded.
        state_constraints : (array_like, array_like), optional
            ``(G, g)`` with ``G`` of shape ``(k, n)`` and ``g`` of shape ``(k,)``.
        must_contain : array_like, optional
            States of shape ``(p, n)``, each in the domain.

        Raises
        ------
        ShapeError
            A bound, ``G``, ``g`` or ``must_contain`` has the wrong shape, is not numeric or
            is not a pair.
        ModelError
            ``u_min > u_max``, ``u_min = +inf`` or ``u_max = -inf`` (no input satisfies
            it), a NaN bound, non-finite ``G`` or ``g``, or a state to contain outside the
            domain.
        """
        n, m = pwa.num_states, pwa.num_inputs
        lower, upper = np.full(m, -np.inf), np.full(m, np.inf)
        if input_bounds is not None:
            lower, upper = bound_pair(input_bounds, m, "input_bounds", ("u_min", "u_max"))
        G, g = np.zeros((0, n)), np.zeros(0)
        if state_constraints is not None:
            G, g = _rows(state_constraints, "state_constraints", "(G, g)", n)
        points = np.zeros((0, n))
        if must_contain is not None:
            points = _numeric(must_contain, "must_contain")
            if points.ndim != 2 or points.shape[1] != n:
                raise ShapeError(f"must_contain must have shape (p, {n}) (one state per row); "
                                 f"got {points.shape}")
            if not np.all(np.isfinite(points)):
                raise ModelError("must_contain has non-finite entries")
            for k, x in enumerate(points):
                try:
                    pwa.mode_of(x)
                except OutsideDomainError as error:
                    raise ModelError(f"must_contain: state {k} = {x} lies outside the domain "
                                     "or in no cell") from error
        return cls(input_lower=lower, input_upper=upper, G=G, g=g, must_contain=points)

    @property
    def active(self) -> bool:
        """True when there is an input limit, a state constraint or a state to contain."""
        return bool(np.any(np.isfinite(self.input_lower)) or np.any(np.isfinite(self.input_upper))
                    or len(self.g) or len(self.must_contain))

    def rows(self, pwa: PiecewiseAffineSystem, i: int) -> list:
        """The rows of cell ``i`` as ``(ConstraintRow, a_x, a_u, b)``: ``a_x' x + a_u' u <= b``.

        The successor rows ``D_r (A_i x + B_i u + c_i) <= d_r`` come from the domain facets
        and keep ``L`` inside the domain after a step (``docs/math.md``).

        Parameters
        ----------
        pwa : PiecewiseAffineSystem
        i : int
        """
        n, m = pwa.num_states, pwa.num_inputs
        rows = [(ConstraintRow(RowKind.STATE, r), G_r, np.zeros(m), float(g_r))
                for r, (G_r, g_r) in enumerate(zip(self.G, self.g))]
        for k in range(m):
            e = np.eye(m)[k]
            if np.isfinite(self.input_upper[k]):
                rows.append((ConstraintRow(RowKind.INPUT, k, "upper"), np.zeros(n), e,
                             float(self.input_upper[k])))
            if np.isfinite(self.input_lower[k]):
                rows.append((ConstraintRow(RowKind.INPUT, k, "lower"), np.zeros(n), -e,
                             -float(self.input_lower[k])))
        D, d = pwa.domain.A(), pwa.domain.b()
        margin = (np.zeros(len(d)) if self.successor_margin is None
                  else self.successor_margin[i])
        for r, (D_r, d_r) in enumerate(zip(D, d)):
            rows.append((ConstraintRow(RowKind.SUCCESSOR, r), pwa.A[i].T @ D_r, pwa.B[i].T @ D_r,
                         float(d_r - D_r @ pwa.c[i] - margin[r])))
        return rows

    def gap_rows(self, pwa: PiecewiseAffineSystem, i: int) -> Iterator[tuple]:
        """The conditions of mode ``i`` that keep a successor out of each gap.

        Yields ``(k, r, row, facets)`` for gap ``k = {H y <= h}`` and each of its rows ``r``:
        with ``x+ = A_i x + B_i u + c_i``, ``x+`` is outside the gap when row ``r`` is
        violated, ``H_r x+ > h_r``, which is the row ``row = (a_x, a_u, b)`` (``a_x'x + a_u'u
        <= b``, made strict by the margin of
        :func:`~pwaqr_drake.synthesis.constraint_lmis.add_constraint_lmis`); it needs to hold
        only where the gap's other rows hold at ``x+``, the ``facets = (F_x, F_u, f)``
        (``F_x x + F_u u <= f``) with which it is aggregated (``docs/math.md``).

        Parameters
        ----------
        pwa : PiecewiseAffineSystem
        i : int
        """
        for k, (H, h) in enumerate(self.gaps):
            S_x, S_u, bound = H @ pwa.A[i], H @ pwa.B[i], h - H @ pwa.c[i]
            for r in range(len(h)):
                others = np.arange(len(h)) != r
                yield (k, r, (-S_x[r], -S_u[r], -float(bound[r])),
                       (S_x[others], S_u[others], bound[others]))

    def coupled_states(self, pwa: PiecewiseAffineSystem) -> list:
        """Index sets of states that one constraint row or contained state links.

        The synthesis treats each set as coupled in
        :func:`pwaqr_drake.synthesis.pl.decoupled_groups`, so that every constraint LMI lives in
        one group (a row ``[b^2, r; r', W]`` over several groups is their sum, not separate).

        Parameters
        ----------
        pwa : PiecewiseAffineSystem
        """
        sets = [np.flatnonzero(G_r) for G_r in self.G]
        if self.active:
            sets += [np.flatnonzero(D_r) for D_r in pwa.domain.A()]
        sets += [np.flatnonzero(x) for x in self.must_contain]
        if self.active:
            sets += [np.flatnonzero(np.any(H != 0, axis=0)) for H, _ in self.gaps]
        return [s for s in sets if len(s) > 1]


def check_gaps(pwa: PiecewiseAffineSystem, gaps: Sequence | None) -> tuple:
    """``gaps`` as a tuple of float pairs ``(H, h)`` (``{x : H x <= h}``), shapes checked;
    None means no gaps, like ``()``.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    gaps : Sequence

    Raises
    ------
    ShapeError
        ``gaps`` is not a sequence, a gap is not a pair, or ``H`` is not ``(k, n)`` with
        ``h`` of shape ``(k,)``.
    ModelError
        A gap has non-finite entries.
    """
    if gaps is None:
        gaps = ()
    if isinstance(gaps, (str, bytes, np.ndarray)) or not hasattr(gaps, "__iter__"):
        raise ShapeError(f"gaps must be a sequence of pairs (H, h) or None; got {gaps!r}")
    return tuple(_rows(gap, f"gaps[{k}]", "(H, h)", pwa.num_states)
                 for k, gap in enumerate(gaps))


def all_gaps(pwa: PiecewiseAffineSystem, gaps: tuple) -> tuple:
    """The checked ``gaps`` (:func:`check_gaps`) and the parts of the domain in no cell that
    they leave (:meth:`~pwaqr_drake.model.pwa.PiecewiseAffineSystem.uncovered_pieces`): every
    polyhedron a certified region must not step into. Results record the given gaps only
    (the rest follows from the system, which their fingerprint records).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    gaps : tuple
    """
    return tuple(gaps) + pwa.uncovered_pieces(gaps)


def _pair(value, name, form):
    if isinstance(value, (str, bytes)):
        raise ShapeError(f"{name} must be a pair {form}; got {value!r}")
    try:
        first, second = value
    except (TypeError, ValueError) as error:
        raise ShapeError(f"{name} must be a pair {form}") from error
    return first, second


def _numeric(value, what):
    """``value`` as a float array of its own shape; ShapeError for strings, objects or
    ragged nesting (:func:`~pwaqr_drake.validation.as_array`)."""
    return as_array(value, np.shape(np.asarray(value, dtype=object)), what, finite=False)


def _rows(value, name, form, n):
    """The pair ``value = (G, g)`` (names from ``form``) of ``G x <= g``: ``G`` of shape
    ``(k, n)``, ``g`` of shape ``(k,)``, both finite.

    Raises
    ------
    ShapeError
        Not a pair, not numeric, or the wrong shapes.
    ModelError
        Non-finite entries.
    """
    G, g = _pair(value, name, form)
    G_name, g_name = form.strip("()").split(", ")
    G, g = _numeric(G, f"{name}: {G_name}"), _numeric(g, f"{name}: {g_name}")
    if G.ndim != 2 or G.shape[1] != n or g.shape != (G.shape[0],):
        raise ShapeError(f"{name}: {G_name} must have shape (k, {n}) and {g_name} (k,); got "
                         f"{G_name} {G.shape} and {g_name} {g.shape}")
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(g))):
        raise ModelError(f"{name}: {G_name} and {g_name} must be finite")
    return G, g
