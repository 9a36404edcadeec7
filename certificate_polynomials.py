"""The polynomial algebra of the range certificate's re-check, numpy only (:mod:`fuzzimp.certificate`).

A piece of a verdict's range certificate is a matrix polynomial in the coordinates σ ∈ [-1, 1]^m of
its box. This module holds what the checker does to one: its tensor Bernstein control points
(:func:`bernstein_tensor`: their convex hull holds the polynomial on the box), the affine change of
coordinates onto a cell (:func:`substituted`, :func:`axis_map`), its values at points
(:func:`polynomial_values`, :func:`polynomial_at`), the states a certificate keeps, balanced
(:func:`reduced`), and a lifted piece's stages (:func:`lifted_reduced`, :func:`polynomial_product`,
:func:`lifted_values`). :mod:`fuzzimp.certificate` re-exports these names, and the toolkit's own
certificate (:mod:`fuzzimp.verify.range_certificate`) imports them from there. Imports numpy and
the standard library only.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["LIFTED_INPUT", "axis_map", "bernstein_tensor", "bernstein_vertices", "lifted_coordinates",
           "lifted_reduced", "lifted_selection", "lifted_values", "polynomial_at", "polynomial_product",
           "polynomial_values", "reduced", "substituted"]


def bernstein_vertices(coefficients) -> np.ndarray:
    """Matrices whose convex hull holds ``A(σ) = Σ_j C_j σ^j`` for every σ in [-1, 1].

    ``coefficients`` is ``(C_0, ..., C_d)``, shape (d + 1, ...). The result is the polynomial's
    Bernstein control points on [-1, 1], shape (d + 1, ...): with σ = 2s - 1,
    ``A = Σ_k b_k B_k,d(s)`` where the Bernstein basis ``B_k,d(s) = C(d, k) s^k (1 - s)^(d-k)`` is
    non-negative and sums to 1, so every A(σ) is a convex combination of the b_k. The first and
    last are A(-1) and A(1) themselves; the others approach the curve as the interval shrinks.

    Examples
    --------
    >>> b = bernstein_vertices(np.array([[[0.0]], [[0.0]], [[1.0]]]))  # σ² on [-1, 1]
    >>> b[:, 0, 0].tolist()  # hull [-1, 1] holds σ² in [0, 1]
    [1.0, -1.0, 1.0]
    """
    C = np.asarray(coefficients, dtype=float)
    return np.tensordot(_bernstein_matrix(C.shape[0] - 1), C, axes=(1, 0))


@functools.lru_cache(maxsize=64)
def _bernstein_matrix(d: int) -> np.ndarray:
    """T with ``b_k = Σ_j T[k, j] C_j`` (:func:`bernstein_vertices`)."""
    # σ^j = (2s - 1)^j = Σ_i C(j, i) 2^i (-1)^(j-i) s^i: power coefficients in s
    to_s = np.zeros((d + 1, d + 1))
    for j in range(d + 1):
        for i in range(j + 1):
            to_s[i, j] = math.comb(j, i) * 2.0 ** i * (-1.0) ** (j - i)
    # s^i = Σ_{k>=i} C(k, i) / C(d, i) B_k,d(s)
    to_b = np.zeros((d + 1, d + 1))
    for k in range(d + 1):
        for i in range(k + 1):
            to_b[k, i] = math.comb(k, i) / math.comb(d, i)
    out = to_b @ to_s
    out.setflags(write=False)
    return out


def bernstein_tensor(coefficients, variables: int) -> np.ndarray:
    """:func:`bernstein_vertices` of a polynomial in several σ_i ∈ [-1, 1] (tensor product).

    ``coefficients[j_1, ..., j_v]`` multiplies ``σ_1^j_1 ... σ_v^j_v`` (the first ``variables``
    axes; the rest are the matrix's). The result has the same shape: its entries along those axes
    are control points whose convex hull holds the polynomial at every point of the box, the
    tensor-product Bernstein basis being non-negative and summing to 1 there. The corners are
    the polynomial's values at the box's corners.

    Examples
    --------
    >>> b = bernstein_tensor(np.array([[0.0, 0.0], [0.0, 1.0]]), 2)  # σ_1 σ_2: its four corners
    >>> b.tolist()
    [[1.0, -1.0], [-1.0, 1.0]]
    """
    C = np.asarray(coefficients, dtype=float)
    for axis in range(variables):
        C = _along(_bernstein_matrix(C.shape[axis] - 1), C, axis)
    return C


def _along(T: np.ndarray, C: np.ndarray, axis: int) -> np.ndarray:
    """``T`` applied along ``axis`` of ``C`` (``out[..., k, ...] = Σ_j T[k, j] C[..., j, ...]``),
    as whole-array scaled sums, one per non-zero of ``T``: no BLAS call, whose threads on a loaded
    machine each wait for a core (a matrix product of the range certificate's ~10 MB tensors took
    a hundred times its quiet time there)."""
    C = np.asarray(C)
    moved = np.moveaxis(C, axis, 0)
    out = np.zeros((T.shape[0],) + moved.shape[1:])
    for k in range(T.shape[0]):
        for j in range(T.shape[1]):
            if T[k, j] != 0.0:
                out[k] += T[k, j] * moved[j]
    return np.ascontiguousarray(np.moveaxis(out, 0, axis))


def substituted(coefficients, maps: list[tuple[float, float]]) -> np.ndarray:
    """The polynomial ``p(σ)`` in new coordinates τ, ``σ_i = α_i + β_i τ_i`` (``maps[i] = (α_i, β_i)``,
    one per leading axis): the coefficients of ``q(τ) = p(α + β τ)``, exact up to rounding.

    Examples
    --------
    >>> substituted(np.array([0.0, 0.0, 1.0]), [(0.5, 0.5)]).tolist()  # σ² with σ = (1 + τ)/2
    [0.25, 0.5, 0.25]
    """
    C = np.asarray(coefficients, dtype=float)
    for axis, (alpha, beta) in enumerate(maps):
        d = C.shape[axis] - 1
        T = np.zeros((d + 1, d + 1))  # q_j = Σ_i C(i, j) α^(i-j) β^j p_i
        for i in range(d + 1):
            for j in range(i + 1):
                T[j, i] = math.comb(i, j) * alpha ** (i - j) * beta ** j
        C = _along(T, C, axis)
    return C


def axis_map(kind: str, whole: tuple[float, float], part: tuple[float, float]) -> tuple[float, float]:
    """(α, β) taking the coordinate τ ∈ [-1, 1] of the interval ``part`` to the coordinate σ of
    ``whole`` (``σ = α + β τ``): linear in the value for ``kind = "linear"``, in its reciprocal
    for ``"reciprocal"`` (a parameter the loop only divides by: 1/J is what A is polynomial in)."""
    (a, b), (c, d) = whole, part
    if kind == "reciprocal":
        a, b, c, d = 1.0 / b, 1.0 / a, 1.0 / d, 1.0 / c
    elif kind != "linear":
        raise ValueError(f"axis map {kind!r} is not 'linear' or 'reciprocal'")
    half = 0.5 * (b - a)
    if half == 0.0:  # a point: the polynomial does not vary along it
        return 0.0, 0.0
    return (0.5 * (c + d) - 0.5 * (a + b)) / half, 0.5 * (d - c) / half


def polynomial_values(coefficients, sigmas) -> np.ndarray:
    """``Σ C[j] σ^j`` at each point of ``sigmas`` (n_points, m), the polynomial's first m axes the
    variables': shape (n_points, ...) (one monomial table and one product)."""
    C = np.asarray(coefficients, dtype=float)
    S = np.atleast_2d(np.asarray(sigmas, dtype=float))
    m = S.shape[1]
    flat = C.reshape(int(np.prod(C.shape[:m])), -1)
    out = np.empty((S.shape[0], flat.shape[1]))
    for start in range(0, S.shape[0], 256):  # the monomial table in pieces: (points, monomials) stays small
        part = S[start:start + 256]
        table = np.ones((part.shape[0], 1))
        for axis in range(m):
            powers = part[:, axis:axis + 1] ** np.arange(C.shape[axis])[None, :]
            table = (table[:, :, None] * powers[:, None, :]).reshape(part.shape[0], -1)
        out[start:start + part.shape[0]] = table @ flat
    return out.reshape(S.shape[0], *C.shape[m:])


def reduced(coefficients, kept, scaling) -> np.ndarray:
    """The recorded states ``kept`` (indices) of a polynomial matrix, balanced: ``T⁻¹ A T`` with
    ``T = diag(scaling)`` (the coordinates a certificate's P is in)."""
    C = np.asarray(coefficients, dtype=float)
    s = np.asarray(scaling, dtype=float)
    k = np.asarray(kept, dtype=int)
    return C[..., k[:, None], k[None, :]] * ((1.0 / s)[:, None] * s[None, :])


LIFTED_INPUT = 3  # where the substeps' state w holds the command: after the plant's three states


def lifted_coordinates(kept) -> np.ndarray:
    """The substeps' states (indices into w = (plant states, command, memory)) of the loop's states
    ``kept`` (indices into the loop's states, the plant's three first and all kept)."""
    k = np.asarray(kept, dtype=int)
    return np.concatenate([np.arange(LIFTED_INPUT + 1), 1 + k[k >= LIFTED_INPUT]])


def lifted_reduced(stage, substep, kept, scaling, input_scaling: float) -> tuple[np.ndarray, np.ndarray]:
    """A lifted piece's two stages in a cell's coordinates: the controller's stage ``G`` (…, w, z)
    restricted to the states ``kept`` and their substeps' states, ``T_w⁻¹ G T_z``, and the whole
    substep ``T_w⁻¹ S T_w`` from its plant block ``substep`` (…, 4, 4) with the identity on the
    memory. ``T_z = diag(scaling)``; ``T_w`` the same on the plant and memory and
    ``input_scaling`` on the command."""
    G = np.asarray(stage, dtype=float)
    S4 = np.asarray(substep, dtype=float)
    k = np.asarray(kept, dtype=int)
    s_z = np.asarray(scaling, dtype=float)
    rows = lifted_coordinates(k)
    s_w = np.concatenate([s_z[:LIFTED_INPUT], [float(input_scaling)], s_z[LIFTED_INPUT:]])
    G = G[..., rows[:, None], k[None, :]] * ((1.0 / s_w)[:, None] * s_z[None, :])
    m = S4.ndim - 2
    S = np.zeros(S4.shape[:m] + (rows.size, rows.size))
    S[..., :LIFTED_INPUT + 1, :LIFTED_INPUT + 1] = S4
    origin = (0,) * m
    for i in range(LIFTED_INPUT + 1, rows.size):
        S[origin + (i, i)] = 1.0
    S = S * ((1.0 / s_w)[:, None] * s_w[None, :])
    return G, S


def lifted_selection(kept) -> np.ndarray:
    """E: the loop's kept states from the substeps' states (the command dropped), in cell
    coordinates (the scalings of a state and its substep state are the same)."""
    n = np.asarray(kept).size
    return np.delete(np.eye(n + 1), LIFTED_INPUT, axis=0)


def polynomial_product(left, right, variables: int) -> np.ndarray:
    """The matrix polynomial ``left(σ) @ right(σ)`` (coefficients on the first ``variables``
    axes, as :func:`polynomial_values` reads them): one product per non-zero coefficient of
    ``right`` (the controller's stage has a handful), added at its monomial's offset."""
    L, R = np.asarray(left, dtype=float), np.asarray(right, dtype=float)
    grid = tuple(a + b - 1 for a, b in zip(L.shape[:variables], R.shape[:variables]))
    out = np.zeros(grid + (L.shape[-2], R.shape[-1]))
    for index in np.ndindex(*R.shape[:variables]):
        if np.any(R[index]):
            out[tuple(slice(i, i + d) for i, d in zip(index, L.shape[:variables]))] += L @ R[index]
    return out


def lifted_values(stage, substep, substeps: int, sigmas) -> np.ndarray:
    """A = E S^n G at each point of ``sigmas`` from a lifted piece's stages in cell coordinates
    (:func:`lifted_reduced`)."""
    g = polynomial_values(stage, sigmas)
    s = polynomial_values(substep, sigmas)
    w = np.linalg.matrix_power(s, int(substeps)) @ g
    return np.delete(w, LIFTED_INPUT, axis=1)


def polynomial_at(coefficients, sigma: float) -> np.ndarray:
    """``Σ_j C_j σ^j`` (Horner)."""
    C = np.asarray(coefficients, dtype=float)
    out = np.zeros_like(C[0])
    for Cj in C[::-1]:
        out = out * sigma + Cj
    return out
