"""Uncertainty sets of a PWA system: a polytope of models per mode and additive disturbances.

The plant is ``x+ = A x + B u + c + E w`` on cell ``i``, where ``(A, B, c)`` is any
convex combination of the mode's vertex models ``(A_i^v, B_i^v, c_i^v)`` and ``w`` any
point of the disturbance polytope ``W = conv{w_k}`` (``docs/math.md``, "Robust
certificates"). :class:`DisturbanceSet` is ``W`` with its matrix ``E``;
:class:`UncertainPWA` is the nominal system with both sets.

An affine term of a vertex model in a cell that contains the origin (``I0``) is an
equilibrium shift of that model: its origin is no longer a fixed point, so no decrease
certificate can hold at it. The robust analysis therefore splits every ``I0`` vertex model
into its linear part ``(A_i^v, B_i^v)``, which the certificate checks, and its offset
``c_i^v``, an additive term like ``E w`` (:meth:`UncertainPWA.offsets`). On the other cells
the vertex affine terms enter the certificate as they are.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.geometry.optimization import HPolyhedron, VPolytope

from ..errors import ModelError, ShapeError
from ..validation import as_array
from .fingerprint import digest
from .pwa import PiecewiseAffineSystem, as_system

__all__ = ["DisturbanceSet", "UncertainPWA"]


@dataclass(frozen=True, eq=False)
class DisturbanceSet:
    """The additive disturbance ``E w`` with ``w`` in ``W = conv{vertices}``.

    Attributes
    ----------
    vertices : ndarray, shape (N, q)
        The points whose convex hull is ``W`` (need not all be extreme points).
    matrix : ndarray, shape (n, q)
        ``E``: how ``w`` enters the state.

    Build with :meth:`box`, :meth:`from_polyhedron` or the constructor.
    """

    vertices: np.ndarray
    matrix: np.ndarray

    def __post_init__(self):
        vertices = as_array(self.vertices, None, "disturbance vertices")
        if vertices.ndim != 2 or vertices.shape[0] == 0 or vertices.shape[1] == 0:
            raise ShapeError(f"disturbance vertices must have shape (N, q) with N, q >= 1; got "
                             f"{vertices.shape}")
        matrix = as_array(self.matrix, None, "disturbance matrix E")
        if matrix.ndim != 2 or matrix.shape[1] != vertices.shape[1]:
            raise ShapeError(f"disturbance matrix E must have shape (n, {vertices.shape[1]}) "
                             f"(one column per disturbance component); got {matrix.shape}")
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "matrix", matrix)

    @classmethod
    def box(cls, lower, upper, matrix) -> "DisturbanceSet":
        """``W = {lower <= w <= upper}`` (its ``2^q`` corners) entering as ``E w``.

        Parameters
        ----------
        lower, upper : array_like, shape (q,)
        matrix : array_like, shape (n, q)
            ``E``.
        """
        lower = as_array(lower, None, "disturbance lower")
        if lower.ndim != 1:
            raise ShapeError(f"disturbance lower must be a vector (q,); got shape {lower.shape}")
        upper = as_array(upper, lower.shape, "disturbance upper")
        if not np.all(lower <= upper):
            raise ModelError(f"disturbance box: lower <= upper is required; got {lower} and "
                             f"{upper}")
        corners = np.array(np.meshgrid(*zip(lower, upper), indexing="ij")).reshape(len(lower), -1)
        return cls(np.unique(corners.T, axis=0), matrix)

    @classmethod
    def from_polyhedron(cls, polyhedron: HPolyhedron, matrix) -> "DisturbanceSet":
        """``W`` given as a bounded ``HPolyhedron`` (its vertices by Drake's ``VPolytope``).

        Parameters
        ----------
        polyhedron : HPolyhedron
            ``W``, in ``R^q``.
        matrix : array_like, shape (n, q)
            ``E``.
        """
        if not isinstance(polyhedron, HPolyhedron):
            raise ShapeError(f"the disturbance polyhedron must be an HPolyhedron; got "
                             f"{type(polyhedron).__name__}")
        if not polyhedron.IsBounded() or polyhedron.IsEmpty():
            raise ModelError("the disturbance polyhedron must be bounded and non-empty")
        return cls(VPolytope(polyhedron).vertices().T, matrix)

    @property
    def num_states(self) -> int:
        """``n``: the rows of ``E``."""
        return self.matrix.shape[0]

    def state_vertices(self) -> np.ndarray:
        """The vertices of ``E W`` in the state space, shape (N, n)."""
        return self.vertices @ self.matrix.T

    def support(self, directions: np.ndarray) -> np.ndarray:
        """``max_{w in W} a' E w`` for each row ``a`` of ``directions`` (k, n), shape (k,).

        Parameters
        ----------
        directions : ndarray, shape (k, n)
        """
        return np.max(np.atleast_2d(directions) @ self.state_vertices().T, axis=1)

    def sample(self, generator: np.random.Generator, count: int) -> np.ndarray:
        """``count`` random points of ``W`` (Dirichlet weights on its vertices), (count, q).

        Parameters
        ----------
        generator : numpy.random.Generator
        count : int
        """
        weights = generator.dirichlet(np.ones(len(self.vertices)), size=count)
        return weights @ self.vertices

    def digest(self) -> str:
        """The digest of the vertices and ``E`` (:func:`~.fingerprint.digest`)."""
        return digest(self.vertices, self.matrix)


@dataclass(frozen=True, eq=False)
class UncertainPWA:
    """A PWA system with a polytope of models per mode and additive disturbances.

    Attributes
    ----------
    nominal : PiecewiseAffineSystem
        Its cells and domain are every model's; its matrices are one model of the set (the
        one controllers are usually designed for), which the set need not contain.
    vertices : tuple of tuple of (A, B, c)
        Per mode, the vertex models ``(A_i^v, B_i^v, c_i^v)`` of shapes (n, n), (n, m),
        (n,); the mode's models are their convex hull.
    disturbance : DisturbanceSet or None
        ``E W``; None for no additive disturbance.

    Raises
    ------
    ShapeError
        A mode without vertex models, the wrong number of modes, or a matrix of the wrong
        shape (named ``vertices[mode i][v].A``).
    ModelError
        Non-finite entries, or a disturbance of another state dimension.
    """

    nominal: PiecewiseAffineSystem
    vertices: tuple
    disturbance: DisturbanceSet | None = None

    def __post_init__(self):
        pwa = as_system(self.nominal, "nominal")
        n, m = pwa.num_states, pwa.num_inputs
        try:
            vertices = None if isinstance(self.vertices, (str, bytes)) else list(self.vertices)
        except TypeError:
            vertices = None
        if vertices is None or len(vertices) != pwa.num_modes:
            raise ShapeError(f"vertices must list the vertex models of each of the "
                             f"{pwa.num_modes} modes")
        checked = []
        for i, models in enumerate(vertices):
            try:
                models = list(models)
            except TypeError:
                raise ShapeError(f"vertices[mode {i}] must list models (A, B, c)") from None
            if not models:
                raise ShapeError(f"vertices[mode {i}] lists no model")
            mode = []
            for v, model in enumerate(models):
                where = f"vertices[mode {i}][{v}]"
                if not isinstance(model, (tuple, list)) or len(model) != 3:
                    raise ShapeError(f"{where} must be a triple (A, B, c)")
                A, B, c = model
                mode.append((as_array(A, (n, n), f"{where}.A"), as_array(B, (n, m), f"{where}.B"),
                             as_array(c, (n,), f"{where}.c")))
            checked.append(tuple(mode))
        object.__setattr__(self, "vertices", tuple(checked))
        if self.disturbance is not None:
            if not isinstance(self.disturbance, DisturbanceSet):
                raise ShapeError(f"disturbance must be a DisturbanceSet or None; got "
                                 f"{type(self.disturbance).__name__}")
            if self.disturbance.num_states != n:
                raise ModelError(f"the disturbance matrix E has {self.disturbance.num_states} "
                                 f"rows; the system has {n} states")

    @classmethod
    def from_nominal(cls, pwa: PiecewiseAffineSystem,
                     disturbance: DisturbanceSet | None = None) -> "UncertainPWA":
        """The nominal model as the only model of each mode, with ``disturbance``.

        Parameters
        ----------
        pwa : PiecewiseAffineSystem
        disturbance : DisturbanceSet, optional
            None: no disturbance.
        """
        pwa = as_system(pwa, "nominal")
        return cls(pwa, tuple(((a, b, c),) for a, b, c in zip(pwa.A, pwa.B, pwa.c)), disturbance)

    @property
    def num_models(self) -> int:
        """The largest number of vertex models of a mode."""
        return max(len(models) for models in self.vertices)

    def offsets(self, i: int) -> np.ndarray:
        """The additive offsets of mode ``i``'s vertex models, shape (V, n): their affine
        terms on an ``I0`` cell (module docstring), zeros elsewhere.

        Parameters
        ----------
        i : int
            The mode.
        """
        n = self.nominal.num_states
        return np.array([c if i in self.nominal.origin_modes else np.zeros(n)
                         for _, _, c in self.vertices[i]])

    def additive_vertices(self, i: int) -> np.ndarray:
        """The vertices of the additive term of mode ``i``, offset plus ``E w``, (k, n).

        Parameters
        ----------
        i : int
            The mode.
        """
        offsets = self.offsets(i)
        if self.disturbance is None:
            return offsets
        w = self.disturbance.state_vertices()
        return (offsets[:, None, :] + w[None, :, :]).reshape(-1, offsets.shape[1])

    def additive_support(self, i: int, directions: np.ndarray) -> np.ndarray:
        """``max`` of ``a' d`` over the additive terms ``d`` of mode ``i``
        (:meth:`additive_vertices`), for each row ``a`` of ``directions`` (k, n).

        Parameters
        ----------
        i : int
            The mode.
        directions : ndarray, shape (k, n)
        """
        return np.max(np.atleast_2d(directions) @ self.additive_vertices(i).T, axis=1)

    def system(self, models) -> PiecewiseAffineSystem:
        """The PWA system with mode ``i``'s model ``models[i]`` ``(A, B, c)``, its offset (if
        any) removed: the model the certificate checks (module docstring).

        Parameters
        ----------
        models : sequence of (ndarray, ndarray, ndarray)
            ``(A, B, c)`` per mode.
        """
        return PiecewiseAffineSystem(
            [a for a, _, _ in models], [b for _, b, _ in models],
            [np.zeros_like(c) if i in self.nominal.origin_modes else c
             for i, (_, _, c) in enumerate(models)],
            cells=self.nominal.cells, domain=self.nominal.domain)

    def vertex_systems(self) -> list[PiecewiseAffineSystem]:
        """:data:`num_models` systems that together hold every vertex model of every mode
        (system ``k`` has mode ``i``'s vertex ``k mod V_i``). Every check of a pair
        ``(i, j)`` reads mode ``i``'s model only, so checking these systems checks every
        vertex of every mode."""
        return [self.system([models[k % len(models)] for models in self.vertices])
                for k in range(self.num_models)]

    def interior_systems(self, generator: np.random.Generator,
                         count: int) -> list[PiecewiseAffineSystem]:
        """``count`` systems whose mode models are random convex combinations (Dirichlet
        weights) of the mode's vertex models.

        Parameters
        ----------
        generator : numpy.random.Generator
        count : int
        """
        systems = []
        for _ in range(count):
            models = []
            for mode in self.vertices:
                weights = generator.dirichlet(np.ones(len(mode)))
                models.append(tuple(sum(w * part for w, part in zip(weights, parts))
                                    for parts in zip(*mode)))
            systems.append(self.system(models))
        return systems

    def digest(self) -> str:
        """The digest of every vertex model and of the disturbance set."""
        parts = [part for mode in self.vertices for model in mode for part in model]
        parts += [np.array([len(mode) for mode in self.vertices])]
        if self.disturbance is not None:
            parts += [self.disturbance.vertices, self.disturbance.matrix]
        return digest(*parts)
