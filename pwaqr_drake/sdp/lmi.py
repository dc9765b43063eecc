"""Building linear matrix inequalities as numeric coefficient matrices.

An LMI ``F0 + sum_k z_k F_k >= 0`` is handed to Drake through
``MathematicalProgram.AddLinearMatrixInequalityConstraint(F, z)`` with numeric
``F_k``. Building the ``F_k`` with numpy from a basis of each matrix variable is far
cheaper than forming symbolic expression matrices and lets Drake pass the cone to
the solver without slack variables or equality constraints (``docs/math.md``, "How the LMIs
reach the solver": the expression-matrix PSD form measured 7x slower in Clarabel).

This module knows nothing of PWA systems; :mod:`pwaqr_drake.synthesis.pl` assembles the
paper's LMIs from it.
"""

import numpy as np


def _symmetric_basis(n):
    pairs = [(a, b) for b in range(n) for a in range(b, n)]
    basis = np.zeros((len(pairs), n, n))
    for k, (a, b) in enumerate(pairs):
        basis[k, a, b] = 1.0
        basis[k, b, a] = 1.0
    return basis


def _full_basis(rows, cols):
    return np.eye(rows * cols).reshape(rows * cols, rows, cols)


class MatrixVariable:
    """A matrix of new decision variables, ``X = sum_k z_k basis[k]``.

    Parameters
    ----------
    prog : MathematicalProgram
    rows, cols : int
    symmetric : bool
        A symmetric variable has ``rows (rows + 1) / 2`` scalar unknowns.
    name : str
    """

    def __init__(self, prog, rows, cols, symmetric=False, name="X"):
        if symmetric and rows != cols:
            raise ValueError("a symmetric matrix variable must be square")
        self.shape = (rows, cols)
        self.basis = _symmetric_basis(rows) if symmetric else _full_basis(rows, cols)
        self.variables = prog.NewContinuousVariables(len(self.basis), name)

    def value(self, result):
        """The variable's value in a ``MathematicalResult``.

        Parameters
        ----------
        result : MathematicalProgramResult
        """
        return np.tensordot(result.GetSolution(self.variables), self.basis, axes=1)

    def coefficients(self, matrix):
        """The objective coefficients ``c`` with ``<matrix, X> = c' z``.

        Parameters
        ----------
        matrix : array_like
        """
        return np.einsum("kab,ab->k", self.basis, matrix)


class AffineBlockMatrix:
    """A symmetric block matrix affine in matrix variables, built block by block.

    Only the lower blocks ``(r, c)`` with ``r >= c`` are added; the upper half follows by
    symmetry.

    Parameters
    ----------
    sizes : sequence of int
        Sizes of the diagonal blocks.
    """

    def __init__(self, sizes):
        self.sizes = tuple(int(s) for s in sizes)
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(int)
        self.size = int(self.offsets[-1])
        self.constant = np.zeros((self.size, self.size))
        self._terms = {}

    def _slices(self, r, c):
        if r < c:
            raise ValueError("add lower blocks only (r >= c)")
        return (slice(self.offsets[r], self.offsets[r + 1]),
                slice(self.offsets[c], self.offsets[c + 1]))

    def _place(self, target, r, c, block):
        rows, cols = self._slices(r, c)
        if r == c:
            target[..., rows, cols] += 0.5 * (block + np.swapaxes(block, -1, -2))
        else:
            target[..., rows, cols] += block
            target[..., cols, rows] += np.swapaxes(block, -1, -2)

    def add_constant(self, r, c, matrix):
        """Add a numeric matrix to block ``(r, c)``.

        Parameters
        ----------
        r, c : int
            The block row and column.
        matrix : array_like
        """
        self._place(self.constant, r, c, np.asarray(matrix, dtype=float))

    def add(self, r, c, variable, left=None, right=None):
        """Add ``left @ X @ right`` to block ``(r, c)`` for a :class:`MatrixVariable` ``X``.

        Parameters
        ----------
        r, c : int
            The block row and column.
        variable : MatrixVariable
        left, right : optional
        """
        block = variable.basis
        if left is not None:
            block = np.einsum("ab,kbc->kac", left, block)
        if right is not None:
            block = np.einsum("kab,bc->kac", block, right)
        key = id(variable)
        if key not in self._terms:
            self._terms[key] = (variable, np.zeros((len(variable.basis), self.size, self.size)))
        self._place(self._terms[key][1], r, c, block)

    def add_scaled(self, r, c, scalar, matrix):
        """Add ``z * matrix`` to block ``(r, c)`` for a 1x1 :class:`MatrixVariable` ``z``.

        Parameters
        ----------
        r, c : int
            The block row and column.
        scalar : MatrixVariable
            A 1 x 1 variable.
        matrix : array_like
        """
        matrix = np.asarray(matrix, dtype=float)
        key = id(scalar)
        if key not in self._terms:
            self._terms[key] = (scalar, np.zeros((1, self.size, self.size)))
        self._place(self._terms[key][1], r, c, matrix[None])

    def bind(self, prog):
        """Add ``self >= 0`` to ``prog`` as one LMI and return the binding.

        Parameters
        ----------
        prog : MathematicalProgram
        """
        variables = [v.variables for v, _ in self._terms.values()]
        coefficients = [self.constant] + [F for _, tensor in self._terms.values() for F in tensor]
        return prog.AddLinearMatrixInequalityConstraint(
            coefficients, np.concatenate(variables))

    def evaluate(self, result):
        """The numeric value of the block matrix at a solution.

        Parameters
        ----------
        result : MathematicalProgramResult
        """
        value = self.constant.copy()
        for variable, tensor in self._terms.values():
            value += np.tensordot(result.GetSolution(variable.variables), tensor, axes=1)
        return value


def dual_matrix(result, binding, size):
    """The dual matrix of an LMI binding, or None when the solver gives none.

    Drake returns the dual of an LMI as the lower triangle stacked column by column
    (checked for Clarabel: the returned ``Z`` satisfies ``M Z = 0`` at the optimum).

    Parameters
    ----------
    result : MathematicalProgramResult
    binding : Binding
        The LMI's constraint binding.
    size : int
        The matrix's order.
    """
    try:
        vector = np.asarray(result.GetDualSolution(binding), dtype=float)
    except (RuntimeError, ValueError):
        return None
    if vector.shape != (size * (size + 1) // 2,) or not np.all(np.isfinite(vector)):
        return None
    dual = np.zeros((size, size))
    rows, cols = np.triu_indices(size)
    # triu of the transpose enumerates the lower triangle column by column
    dual[cols, rows] = vector
    return dual + np.tril(dual, -1).T
