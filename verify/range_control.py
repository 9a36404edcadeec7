"""The range certificate's control points of a cell, computed once per plant box
(:mod:`fuzzimp.verify.range_pieces` takes them for every cell).

A cell's control points are the tensor Bernstein coefficients of its piece's polynomial re-expressed
on the cell: along every coordinate, the affine substitution taking the cell's σ to the piece's
(``q_j = Σ_i C(i, j) α^(i-j) β^j p_i``) and then the change to the Bernstein basis. Both are one
small matrix along that axis, so here they are applied as their product, one pass per axis (the
checker, :mod:`fuzzimp.certificate_polynomials`, applies them one after the other: a second route
to the same numbers, to rounding). Two facts make most of the work of a cell's control points
shared with its neighbours or skipped:

* The passes along different axes commute. The plant factors' passes come first and are kept for
  the piece and the plant sub-box (a march along K_e keeps both), so a new cell pays only the pass
  along K_e (a 3 x 3 matrix on the tensor's first axis).
* An entry of A whose polynomial is a constant has that constant as every control point (the
  Bernstein basis sums to one: the matrices' first columns are exactly 1 and their constant
  coefficient is exactly kept), so only the entries that vary are transformed (29 of 64 on the
  shipped fuzzy design's box).

The numbers are those of the re-expressed polynomial's control points to rounding (tests hold them
to the checker's route); the proof does not lean on them being the checker's own: the checker
recomputes its own and re-verifies every P there.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict

import numpy as np

PLANT_CACHE = 12  # plant sub-boxes whose plant passes are kept (LRU): ~5 MB each on the fuzzy box


@functools.lru_cache(maxsize=1024)
def axis_matrix(degree: int, alpha: float, beta: float) -> np.ndarray:
    """The Bernstein coefficients on [-1, 1] of ``p(α + β τ)`` from the power coefficients of
    ``p(σ)`` of ``degree``: the substitution, then the change of basis (:func:`_bernstein`).

    Examples
    --------
    >>> axis_matrix(2, 0.0, 1.0) @ np.array([0.0, 0.0, 1.0])  # σ² on [-1, 1]: its hull [-1, 1]
    array([ 1., -1.,  1.])
    >>> axis_matrix(2, 0.5, 0.5) @ np.array([0.0, 0.0, 1.0])  # on [0, 1]: 0, 0, 1
    array([0., 0., 1.])
    """
    substitution = np.zeros((degree + 1, degree + 1))  # q_j = Σ_i C(i, j) α^(i-j) β^j p_i
    for i in range(degree + 1):
        for j in range(i + 1):
            substitution[j, i] = math.comb(i, j) * alpha ** (i - j) * beta ** j
    if alpha == 0.0 and beta == 1.0:
        substitution = np.eye(degree + 1)
    out = _bernstein(degree) @ substitution
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=64)
def _bernstein(degree: int) -> np.ndarray:
    """Power coefficients in σ ∈ [-1, 1] to Bernstein coefficients: σ = 2s - 1 expanded in s, then
    ``s^i = Σ_{k >= i} C(k, i) / C(d, i) B_k,d(s)``."""
    d = degree
    to_s = np.zeros((d + 1, d + 1))
    for j in range(d + 1):
        for i in range(j + 1):
            to_s[i, j] = math.comb(j, i) * 2.0 ** i * (-1.0) ** (j - i)
    to_b = np.zeros((d + 1, d + 1))
    for k in range(d + 1):
        for i in range(k + 1):
            to_b[k, i] = math.comb(k, i) / math.comb(d, i)
    return to_b @ to_s


def _apply(T: np.ndarray, C: np.ndarray, axis: int) -> np.ndarray:
    """``T`` along ``axis`` of ``C`` (``out[..., i, ...] = Σ_j T[i, j] C[..., j, ...]``), as a few
    whole-array products and sums: no BLAS call, whose threads, on a loaded machine, each wait for
    a core (one matrix product of this size took 100 times its quiet time there)."""
    if T.shape == (1, 1) and T[0, 0] == 1.0:
        return C
    C = np.moveaxis(np.asarray(C), axis, 0)
    out = np.empty((T.shape[0],) + C.shape[1:])
    for i in range(T.shape[0]):
        row = T[i]
        acc = row[0] * C[0]
        for j in range(1, row.size):
            if row[j] != 0.0:
                acc += row[j] * C[j]
        out[i] = acc
    return np.moveaxis(out, 0, axis)


class SparsePolynomial:
    """A matrix polynomial (coefficients of :func:`~fuzzimp.certificate.polynomial_values`' layout)
    kept as its monomials with a non-zero coefficient (a few per cent of the tensor: few entries of
    A depend on each factor), evaluated as that sum."""

    def __init__(self, coefficients: np.ndarray, variables: int) -> None:
        C = np.asarray(coefficients, dtype=float)
        grid = C.shape[:variables]
        self.matrix_shape = C.shape[variables:]
        flat = C.reshape(math.prod(grid), -1)
        rows = np.flatnonzero(np.any(flat != 0.0, axis=1))
        self.exponents = np.array(np.unravel_index(rows, grid), dtype=int).T.reshape(rows.size, variables)
        self.terms = np.ascontiguousarray(flat[rows])

    def values(self, sigmas) -> np.ndarray:
        """The polynomial at each point of ``sigmas`` (n_points, variables): (n_points, ...)."""
        S = np.atleast_2d(np.asarray(sigmas, dtype=float))
        table = np.ones((S.shape[0], self.exponents.shape[0]))
        for axis in range(S.shape[1]):
            table *= S[:, axis:axis + 1] ** self.exponents[None, :, axis]
        return np.einsum("pt,tc->pc", table, self.terms).reshape(S.shape[0], *self.matrix_shape)


class ControlPoints:
    """The control points of the cells of a run's pieces: :meth:`of` for one cell, the plant
    factors' passes kept for the last :data:`PLANT_CACHE` (piece, damping, plant maps)."""

    def __init__(self) -> None:
        self._plant: OrderedDict = OrderedDict()

    def of(self, key, coefficients: np.ndarray, maps: list[tuple[float, float]]) -> np.ndarray:
        """Control points (flattened grid, k, k) of the polynomial ``coefficients`` (its first
        ``len(maps)`` axes the coordinates, the last two the matrix) re-expressed by ``maps``
        (``(α, β)`` per coordinate, K_e first); ``key`` names the polynomial (the same key, the same
        coefficients; None: not kept)."""
        m = len(maps)
        C = np.asarray(coefficients, dtype=float)
        grid, k = C.shape[:m], C.shape[-1]
        cache_key = None if key is None else (key, tuple(maps[1:]))
        found = None if cache_key is None else self._plant.get(cache_key)
        if found is None:
            flat = C.reshape(math.prod(grid), k * k)
            varying = np.flatnonzero(np.any(flat[1:] != 0.0, axis=0))
            partial = flat[:, varying].reshape(grid + (varying.size,))
            for axis in range(1, m):
                partial = _apply(axis_matrix(grid[axis] - 1, *maps[axis]), partial, axis)
            found = (flat[0].copy(), varying, partial)
            if cache_key is not None:
                self._plant[cache_key] = found
                while len(self._plant) > PLANT_CACHE:
                    self._plant.popitem(last=False)
        else:
            self._plant.move_to_end(cache_key)
        constant, varying, partial = found
        points = _apply(axis_matrix(grid[0] - 1, *maps[0]), partial, 0) if m else partial
        out = np.empty((math.prod(grid), k * k))
        out[:] = constant
        if varying.size:
            out[:, varying] = points.reshape(-1, varying.size)
        return out.reshape(-1, k, k)
