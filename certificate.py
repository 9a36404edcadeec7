"""Re-check a verdict's Lyapunov certificate from verdict.json alone, with numpy alone.

``fimp certificate check RUN_DIR`` (or :func:`check_run`) reads the run folder's verdict.json
and re-verifies every inequality the LMI check (``lmi_common_lyapunov``, docs/verify.md) claims,
without CasADi, cvxpy or anything else of the toolkit: an auditor can run this file beside the
verdict, or read it, and need not trust the solver or the code that called it. (Its only imports of
the toolkit: :mod:`fuzzimp.certificate_loop`, numpy; :mod:`fuzzimp.errors` and the bounded JSON
reader of :mod:`fuzzimp.textfile`, the standard library.) A verdict whose values are not of the
types the checker reads them as (:func:`verdict_structure`) is refused before anything is checked.

**Nothing recorded about the loop is taken on trust.** The checker builds its own model of
the sampled contact loop from the spec the verdict records (:mod:`fuzzimp.certificate_loop`:
plant, transmission convention, RK4 substeps, PID with its filter, admittance, contact, delay,
force filter, in numpy, Jacobian by the complex step) and checks every inequality at its own
matrices; the recorded ones are tied to them (agreement to ``TIE_RTOL`` of the largest entry,
balanced), so a relabelled, scaled or foreign record is refused naming the object, the value found
and what the spec's loop gives. The stiffness points, vertex dampings, damping ends, the box's
factors and bounds and the number of substeps are the spec's, derived here, not labels read.
(A piece of too high a degree for the checker's own interpolation, eight substeps say, is stood in
for by the record, if that is tied at every point of the interpolation grid within a bound that
holds everywhere on its box: the grid's Lebesgue constant times the largest difference.)

For every stiffness point the verdict says is certified, with its recorded P, rate ρ, margin and
states with their balancing, the checker's own A_i (the loop's one-sample transition matrices at
the spec's grid stiffness and each of the spec's vertex dampings, in those balanced coordinates;
the dropped states must have zero columns in its own full matrices), each recorded vertex matrix
tied to its own:

1. P is a finite, symmetric m x m matrix, m the number of recorded states, as are the A_i;
2. normalised to largest eigenvalue 1, ``min eig P > margin``, the margin at least ``MIN_MARGIN``;
3. ``max eig (A_iᵀ P A_i - ρ² P) < -margin`` for every vertex, and ``0 <= ρ < 1``: then
   ``V(x) = xᵀ P x`` falls by at least ρ² per sample for every A_i, and (``A -> Aᵀ P A`` is
   convex) for every matrix in their convex hull, whatever the sequence;
4. the points cover what the check's title claims: the stiffnesses run from the spec's
   ``environment.stiffness_range`` low end to its high end (``verify.lmi_stiffness_points`` of
   them), and each point's vertex dampings from B_min to B_max of ``[fuzzy]`` (B_t alone with
   fixed damping), the spec being the one recorded in the verdict's provenance;
5. the check's verdict follows: it passed only if every point is certified, and its value is the
   largest rate.

The range certificate (``lmi_range_certificate``) is re-verified the same way, cell by cell, over
the box of the stiffness range × the ``[uncertainty]`` tolerance box. The verdict records the
loop's matrix A, per damping end, as a few exact polynomials (``pieces``, usually one for the
whole box): each in the coordinates σ ∈ [-1, 1]^m of its home box, axis 0 K_e, then each plant
factor (linear in the factor, or in its reciprocal for J and L: ``axes``), kept sparse as
``[flat index, value]`` terms. Each certified cell names its piece, its box, the states it keeps
(the others must feed nothing: their columns are zero in the piece) with their balancing, and its
P, rate and margin. For each piece the checker interpolates its own loop over the piece's box and
its cells' (a Chebyshev-Lobatto tensor grid, more points per axis than the larger of the recorded
degree and the loop's own bound, checked at random points), ties the recorded polynomial to the
loop on the piece's own box, re-expresses its *own* polynomial on each cell (:func:`substituted`,
the affine change of coordinates), computes the tensor Bernstein control points
(:func:`bernstein_tensor`: their convex hull holds A at every point of the cell) and checks:

6. every cell as in 1-3, at every control point of every damping end, and the cell's dampings
   span the law's range as in 4; the check's rate is at most the spec's decay requirement
   ``exp(-verify.min_decay_rate T_s)`` (or ``1 - 1e-6`` where that is looser), and the share of
   the box in cells whose own rate is within it (they prove the decay, the others stability) is
   the recorded ``decay_share``;
7. the cells cover the spec's box: the axes are K_e and every factor with a tolerance, each
   cell lies in [K_lo, K_hi] × [1 - t, 1 + t]..., and the union of the certified cells is the
   whole box (every elementary box of the grid their bounds make is inside one of them, the
   outer bounds being the spec's values exactly);
8. the check passed only if the cells cover the whole box, every one re-verified, nothing is
   recorded as uncertified, and its value (the uncovered share) is 0.

A loop with several RK4 substeps over a box is certified through the sample's stages (a
*lifted* cell, docs/verify.md): its piece holds the controller's stage G per damping end, one
substep's plant block and the number of substeps n (each tied to the checker's own, n to the
spec's), and the cell P and n - 1 forms Q. The checker builds, from its own G and S, the first
stage H = S G (:func:`polynomial_product`), the whole substep and the map E back
to the loop's states itself (:func:`lifted_reduced`), and checks 6 with ``HᵀQ_1H - ρ²P`` at every
control point of H and ``SᵀQ_jS - Q_{j-1}`` (``Q_n = EᵀPE``) at every control point of S, every
Q symmetric and positive definite.

That A at any damping in [B_min, B_max] lies on the segment between the two ends (a property of
the admittance's discretisation, docs/verify.md) is re-derived too, on the checker's own loop at
the box's centre and corners. Still taken on trust: the linearisation itself (the toolkit's
operating point, and what a linear loop leaves out: saturation, loss of contact) and the loop's
degree bound (tested at random points, not proved). What the point certificate proves is the
spec's points; the range certificate, the whole box (docs/verify.md says what is proved where). A
changed verdict.json that no longer matches the run's manifest.json is reported as such.

Exit codes: 0 every inequality re-verified; 1 one failed (each failure printed); 2 the folder or
the verdict cannot be read.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fuzzimp.certificate_loop import (LOOP_STATES, PLANT, RECIPROCAL_FACTORS, STAGE_ROWS, SampledLoop, box_parameters,
                                      degree_bound, interpolated, lobatto_nodes, sampled_loop)
from fuzzimp.errors import RunFolderError
from fuzzimp.textfile import MAX_JSON_BYTES, UnreadableFile, parse_json, read_json, read_text, shortened

__all__ = ["Finding", "axis_map", "bernstein_tensor", "bernstein_vertices", "check_run", "check_verdict", "covered",
           "lifted_coordinates", "lifted_reduced", "lifted_selection", "lifted_values", "polynomial_at",
           "polynomial_product", "polynomial_values", "reduced", "substituted", "verdict_structure"]

CHECK = "lmi_common_lyapunov"
RANGE_CHECK = "lmi_range_certificate"
SYMMETRY_TOL = 1e-12  # relative; P is written symmetric, so any asymmetry is an edit
RANGE_TOL = 1e-12  # relative agreement of recorded end points with the spec's
# The least margin a certificate may claim (the toolkit's own, verify.lmi.DEFAULT_MARGIN): below it
# the strict inequalities would stand on rounding (~ m eps |A|² |P| for the re-check's products).
MIN_MARGIN = 1e-9
STABILITY_RHO_GAP = 1e-6  # the range certificate's rate where the spec's decay requirement is looser: 1 - this
# A recorded matrix (a point's vertex, a piece's polynomial at a point of its box) is the spec's loop when it
# differs from the checker's own by at most this, relative to the matrix's largest entry: the toolkit's own
# demand of its polynomials against its loop (verify.range_certificate.END_RTOL). The two derivations agree
# to ~1e-15 on the shipped designs and examples (measured: tests/verify/test_certificate_rederive.py); every
# relabelling or scaling a reviewer tried moves a matrix by 1e-4 or more.
TIE_RTOL = 1e-9
TIE_RANDOM_POINTS = 16  # random points of a piece's box (seeded) beside its interpolation grid
BALANCE_SWEEPS = 50  # Osborne sweeps of a tie's balancing (it settles in a few on the loop's matrices)
SEGMENT_RTOL = 1e-9  # A (and a lifted piece's G) at interior dampings on the ends' segment, relative
SEGMENT_DAMPINGS = 5  # interior dampings the segment is checked at, at each of its points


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
    as one broadcast matrix product on C's own layout: a contiguous result, no axis moved and
    copied back (the range certificate's tensors are ~10 MB, and each cell takes a dozen of these)."""
    C = np.ascontiguousarray(C)
    shape = C.shape
    pre, post = math.prod(shape[:axis]), math.prod(shape[axis + 1:])
    return np.matmul(T, C.reshape(pre, shape[axis], post)).reshape(shape[:axis] + (T.shape[0],) + shape[axis + 1:])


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


@dataclass(frozen=True)
class Finding:
    """One re-verified (or failed) claim."""

    where: str
    ok: bool
    text: str

    def line(self) -> str:
        return f"{'ok  ' if self.ok else 'FAIL'} {self.where}: {self.text}"


def _matrix(value, name: str, size: int | None = None):
    A = np.asarray(value, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"{name} is not a square matrix (shape {A.shape})")
    if size is not None and A.shape[0] != size:
        raise ValueError(f"{name} is {A.shape[0]} x {A.shape[0]}, expected {size} x {size} (one per recorded state)")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} has a non-finite entry")
    return A


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= RANGE_TOL * max(abs(a), abs(b), 1e-300)


def _balancing(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal scalings (rows, columns) making the entries of a stack of matrices comparable: for a
    square stack the similarity T⁻¹ A T of Osborne's balancing of Σ|A| (powers of 2, rows and columns
    of equal norm), so a tie judges every entry near its own size, not only the largest state's
    (otherwise ones only: a substep's or a stage's rectangular block is compared as it is)."""
    n, m = matrices.shape[-2:]
    if n != m:
        return np.ones(n), np.ones(m)
    M = np.sum(np.abs(matrices.reshape(-1, n, n)), axis=0)
    s = np.ones(n)
    for _ in range(BALANCE_SWEEPS):
        done = True
        for i in range(n):
            B = M * (s[None, :] / s[:, None])
            c, r = float(np.sum(B[:, i]) - B[i, i]), float(np.sum(B[i, :]) - B[i, i])
            if c > 0 and r > 0:
                f = 2.0 ** round(0.5 * math.log2(r / c))
                if f != 1.0:
                    s[i] *= f
                    done = False
        if done:
            break
    return 1.0 / s, s


def _tie(recorded: np.ndarray, own: np.ndarray, rows=LOOP_STATES, columns=LOOP_STATES):
    """How far recorded matrices (points, r, c) are from the checker's own: the worst point's largest
    difference relative to its own largest entry, both balanced (:func:`_balancing` of the checker's
    own), that point's index and its worst entry's (row, column, recorded value, own value)."""
    left, right = _balancing(own)
    recorded_b, own_b = recorded * left[:, None] * right[None, :], own * left[:, None] * right[None, :]
    diff = np.abs(recorded_b - own_b)
    scale = np.maximum(np.max(np.abs(own_b), axis=(1, 2)), 1e-300)
    rel = np.max(diff, axis=(1, 2)) / scale
    p = int(np.argmax(rel))
    i, j = np.unravel_index(int(np.argmax(diff[p])), diff.shape[1:])
    return float(rel[p]), p, (rows[i], columns[j], float(recorded[p, i, j]), float(own[p, i, j]))


def _tie_text(deviation: float, entry: tuple) -> str:
    row, column, found, own = entry
    return (f"differs from the spec's loop by {deviation:.3g} relative to its largest entry, balanced (entry "
            f"{row} <- {column}: recorded {found:.10g}, the spec's loop {own:.10g}), more than TIE_RTOL = {TIE_RTOL:g}")


def _spec_points(spec: dict, loop: SampledLoop) -> tuple[np.ndarray, np.ndarray]:
    """The point certificate's stiffnesses and vertex dampings as the spec sets them: verify.lmi_stiffness_points
    log-spaced over the range (its ends included; one point: the geometric middle), verify.lmi_damping_points
    evenly over [B_min, B_max] (B_t alone with fixed damping)."""
    lo, hi = loop.stiffness_range
    n = int(spec["verify"]["lmi_stiffness_points"])
    if hi <= lo:
        grid = np.array([lo])
    elif n == 1:
        grid = np.array([math.sqrt(lo * hi)])
    else:
        grid = np.logspace(math.log10(lo), math.log10(hi), n)
    if len(loop.damping_ends) == 2:
        dampings = np.linspace(*loop.damping_ends, int(spec["verify"]["lmi_damping_points"]))
    else:
        dampings = np.array(loop.damping_ends)
    return grid, dampings


def _point(k: int, point: dict, loop: SampledLoop, env_stiffness: float, dampings: np.ndarray) -> list[Finding]:
    """A point's certificate, its inequalities at the checker's own matrices of the spec's loop at the
    spec's stiffness ``env_stiffness`` and vertex ``dampings``, and its recorded matrices tied to them."""
    where = f"point {k} (K_e = {point.get('env_stiffness')})"
    try:
        states = [str(s) for s in point["states"]]
        P = _matrix(point["P"], "P", len(states))
        vertices = [_matrix(A, f"vertex_matrices[{i}]", len(states)) for i, A in enumerate(point["vertex_matrices"])]
        rho, margin = float(point["decay_rate"]), float(point["margin"])
        damping = [float(b) for b in point["vertex_damping"]]
        scaling = np.asarray(point["state_scaling"], dtype=float)
        if scaling.shape != (len(states),) or not np.all(np.isfinite(scaling)) or not np.all(scaling > 0):
            raise ValueError(f"state_scaling is not {len(states)} positive finite numbers")
        unknown = [s for s in states if s not in LOOP_STATES]
        if unknown or len(set(states)) != len(states):
            raise ValueError(f"states {unknown or states} are not distinct states of the loop {list(LOOP_STATES)}")
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(where, False, f"malformed certificate: {exc}")]
    if not vertices or len(vertices) != len(damping):
        return [Finding(where, False, f"{len(vertices)} vertex matrices for {len(damping)} vertex dampings")]
    kept = [LOOP_STATES.index(s) for s in states]
    full = loop.transition(np.full(dampings.size, env_stiffness), dampings)
    out = [_damping_cover(where, damping, (loop.damping_ends[0], loop.damping_ends[-1]))]
    labelled = len(damping) == dampings.size and all(_close(a, b) for a, b in zip(damping, dampings))
    out.append(Finding(where, labelled, f"vertex dampings {[float(f'{b:.6g}') for b in damping]}" + (
        " are the spec's" if labelled else
        f", the spec's are {[float(f'{b:.6g}') for b in dampings]} (verify.lmi_damping_points over the law's range)")))
    feeding = [LOOP_STATES[i] for i in range(len(LOOP_STATES)) if i not in kept and np.any(full[:, :, i])]
    if feeding:
        return out + [Finding(where, False, f"states {feeding} are left out of P but feed the spec's loop (non-zero "
                                            "columns of its matrices): the kept states' certificate says nothing then")]
    own = reduced(full, kept, scaling)
    if labelled:
        deviation, p, entry = _tie(np.array(vertices), own, states, states)
        tied = deviation <= TIE_RTOL
        text = (f"the {len(vertices)} recorded vertex matrices are the spec's loop at K_e = {env_stiffness:.6g} to "
                f"{deviation:.2g} (<= TIE_RTOL = {TIE_RTOL:g})" if tied else
                f"vertex B = {dampings[p]:.6g}: the recorded matrix " + _tie_text(deviation, entry))
        out.append(Finding(where, tied, text))
    # the inequalities at the checker's own matrices: what is proved is the spec's loop, whatever was recorded
    return out + _lyapunov(where, P, rho, margin, [(f"vertex B = {b:.6g}", A) for b, A in zip(dampings, own)])


def _damping_cover(where: str, damping: list[float], expected: tuple[float, float]) -> Finding:
    lo, hi = expected
    covers = _close(min(damping), lo) and _close(max(damping), hi)
    return Finding(where, covers, f"vertex dampings span [{min(damping):.6g}, {max(damping):.6g}]"
                                  + ("" if covers else f", the law's range is [{lo:.6g}, {hi:.6g}]"))


def _normalised(where: str, P: np.ndarray, rho: float, margin: float, others=()) -> tuple[list[Finding], np.ndarray | None,
                                                                                      float]:
    """The claims every certificate's P makes before its inequalities: a margin in
    [MIN_MARGIN, 1), P (and each named matrix of ``others``, the same scale) symmetric, P with a
    positive eigenvalue and, normalised to largest eigenvalue 1, ``min eig P > margin``, and
    ``0 <= ρ < 1``. Returns the findings, the normalised P (None when it has no positive
    eigenvalue) and the largest eigenvalue it was divided by."""
    out = []
    if not (MIN_MARGIN <= margin < 1.0):
        out.append(Finding(where, False, f"margin = {margin!r}: a certificate needs a margin in [{MIN_MARGIN:g}, 1) "
                                         "(a smaller one would stand on rounding)"))
    for name, X in [("P", P), *others]:
        asymmetry = float(np.max(np.abs(X - X.T)))
        if not asymmetry <= SYMMETRY_TOL * float(np.max(np.abs(X))):
            out.append(Finding(where, False, f"{name} is not symmetric (max |{name} - {name}ᵀ| = {asymmetry:.3g})"))
    P = 0.5 * (P + P.T)
    eigs = np.linalg.eigvalsh(P)
    if not eigs[-1] > 0:
        return out + [Finding(where, False, f"P has no positive eigenvalue (largest {eigs[-1]:.3g})")], None, math.nan
    top = float(eigs[-1])
    P = P / top
    low = float(np.min(np.linalg.eigvalsh(P)))
    out.append(Finding(where, low > margin, f"min eig P = {low:.4g} {'>' if low > margin else 'is not >'} "
                                             f"margin {margin:g} (P normalised to largest eigenvalue 1)"))
    rate_ok = 0.0 <= rho < 1.0  # a negative rate would turn rho² P into a weaker bound than P
    out.append(Finding(where, rate_ok, f"rate rho = {rho!r} {'in [0, 1)' if rate_ok else 'is not in [0, 1)'}"))
    return out, P, top


def _lyapunov(where: str, P: np.ndarray, rho: float, margin: float, vertices: list[tuple[str, np.ndarray]],
              each: bool = True) -> list[Finding]:
    """P > 0 and AᵀPA - ρ²P < 0 with the margin, at every (label, A) of ``vertices``: one finding
    per vertex (``each``) or one for them all, naming the worst."""
    out, P, _ = _normalised(where, P, rho, margin)
    if P is None:
        return out
    stack = np.array([A for _, A in vertices])
    M = stack.transpose(0, 2, 1) @ (P @ stack) - rho * rho * P  # AᵀPA - ρ²P for all at once
    top = np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, -1]
    tops = [(float(t), name) for t, (name, _) in zip(top, vertices)]
    shown = tops if each else [max(tops)]
    for top, name in shown:
        ok = top < -margin
        label = name if each else f"{len(tops)} vertices, the worst {name}"
        out.append(Finding(where, ok, f"{label}: max eig(AᵀPA - rho² P) = {top:.4g} "
                                      f"{'<' if ok else 'is not <'} -margin {-margin:g}"))
    return out


# ----------------------------------------------------------------------------- the verdict's structure
#
# What the checker reads of verdict.json, by type: each value the re-check converts (a float, an int,
# a list of rows of numbers) is of that type, or the verdict is refused before anything is checked
# (RunFolderError naming the file, the field's path, the value shortened and what is allowed: exit 2,
# the verdict cannot be read). Sizes, shapes and values are claims, checked as findings (exit 1).

class _Kind:
    """A type of a verdict value: ``allowed`` for the message; a leaf's ``test``, a list's ``items``, an
    object's ``fields`` (key -> (kind, required)) or a mapping's ``values`` (every value of any key)."""

    def __init__(self, allowed: str, test=None, items=None, fields=None, values=None, nullable=False):
        self.allowed, self.test, self.items, self.fields, self.values = allowed, test, items, fields, values
        self.nullable = nullable

    def check(self, name: str, where: str, value) -> None:
        if value is None and self.nullable:
            return
        if self.items is not None:
            if not isinstance(value, list):
                raise _malformed(name, where, value, self.allowed)
            if self.items.test is not None and all(map(self.items.test, value)):
                return  # a row of numbers at C speed; the walk below only finds which entry is wrong
            for i, item in enumerate(value):
                self.items.check(name, f"{where}[{i}]", item)
        elif self.fields is not None or self.values is not None:
            if not isinstance(value, dict):
                raise _malformed(name, where, value, self.allowed)
            for key, (kind, required) in (self.fields or {}).items():
                if key in value:
                    kind.check(name, _field(where, key), value[key])
                elif required:
                    raise RunFolderError(f"{name}: {where or 'the verdict'} has no {key!r}; expected {kind.allowed} "
                                         "there, so the verdict cannot be re-checked")
            if self.values is not None:
                for key, item in value.items():
                    self.values.check(name, _field(where, key), item)
        elif not self.test(value):
            raise _malformed(name, where, value, self.allowed)


def _field(where: str, key: str) -> str:
    key = key if len(key) <= 40 else key[:39] + "…"
    return f"{where}.{key}" if where else key


def _malformed(name: str, where: str, value, allowed: str) -> RunFolderError:
    return RunFolderError(f"{name}: {where} = {shortened(value)} is not {allowed}, so the verdict cannot be "
                          "re-checked; re-run `fimp verify` to rewrite it")


def _is_number(value) -> bool:  # a float, or an int float() takes (the reader refuses larger ones in a file)
    return isinstance(value, float) or (isinstance(value, int) and not isinstance(value, bool)
                                        and abs(value) <= sys.float_info.max)


def _is_whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _leaf(allowed: str, test, nullable: bool = False) -> _Kind:
    return _Kind(allowed, test=test, nullable=nullable)


def _list(items: _Kind, allowed: str, nullable: bool = False) -> _Kind:
    return _Kind(allowed, items=items, nullable=nullable)


def _object(allowed: str, nullable: bool = False, values: _Kind | None = None, **fields) -> _Kind:
    return _Kind(allowed, fields=fields, values=values, nullable=nullable)


_NUMBER = _leaf("a number", _is_number)
_WHOLE = _leaf("a whole number", _is_whole)
_TRUTH = _leaf("true or false", lambda v: isinstance(v, bool))
_TEXT = _leaf("a string", lambda v: isinstance(v, str))
_ANY_OBJECT = _object("an object")
_NUMBERS = _list(_NUMBER, "a list of numbers")
_TEXTS = _list(_TEXT, "a list of strings")
_MATRIX = _list(_NUMBERS, "a matrix (a list of rows of numbers)")
_MATRICES = _list(_MATRIX, "a list of matrices (lists of rows of numbers)")
_BOX = _object("an object of plant factor -> [low, high] numbers", values=_NUMBERS)
_POLYNOMIAL = _object("a polynomial (an object with 'shape' and 'terms')", shape=(_list(_WHOLE, "a list of whole numbers"), True),
                      terms=(_list(_NUMBERS, "a list of [index, value] terms"), True))
_CERTIFICATE = dict(states=(_TEXTS, True), P=(_MATRIX, True), decay_rate=(_NUMBER, True), margin=(_NUMBER, True),
                    state_scaling=(_NUMBERS, True))
_POINT = _object("a point (an object)", env_stiffness=(_NUMBER, True), feasible=(_TRUTH, True))
_CERTIFIED_POINT = _object("a certified point (an object)", vertex_matrices=(_MATRICES, True),
                           vertex_damping=(_NUMBERS, True), **_CERTIFICATE)
_CELL = _object("a cell (an object)", stiffness=(_NUMBERS, True), plant_box=(_object(_BOX.allowed, nullable=True,
                values=_NUMBERS), False), dampings=(_NUMBERS, True), piece=(_WHOLE, True), lifted=(_TRUTH, False),
                **_CERTIFICATE)
_LIFTED_CELL = _object("a lifted cell (an object)", Q=(_MATRICES, True), input_scaling=(_NUMBER, True))
_PIECE = _object("a piece (an object)", polynomials=(_list(_POLYNOMIAL, "a list of polynomials"), True),
                 stiffness=(_NUMBERS, True), plant_box=(_BOX, True), substep=(_POLYNOMIAL, False))
_LIFTED_PIECE = _object("a lifted piece (an object)", substeps=(_WHOLE, True))
_CHECK_FIELDS = dict(passed=(_TRUTH, True), value=(_leaf("a number or null", _is_number, nullable=True), False))
_POINTS_CHECK = _object(f"the {CHECK} check (an object)", **_CHECK_FIELDS, evidence=(_object(
    "an object of the certificate's evidence", points=(_list(_POINT, "a list of points (objects)"), True)), True))
_RANGE_EVIDENCE = _object(
    "an object of the certificate's evidence", cells=(_list(_CELL, "a list of cells (objects)"), True),
    failed_cells=(_list(_ANY_OBJECT, "a list of objects", nullable=True), False),
    axes=(_list(_object("an axis (an object with 'name' and 'map')", name=(_TEXT, True), map=(_TEXT, True)),
                "a list of axes"), True),
    states=(_TEXTS, True), rate=(_NUMBER, True), decay_share=(_NUMBER, True),
    substeps=(_leaf("a whole number or null", _is_whole, nullable=True), False), lifted=(_TRUTH, False),
    stiffness_range=(_NUMBERS, False), dampings=(_NUMBERS, False), plant_box=(_object(_BOX.allowed, nullable=True,
                                                                                   values=_NUMBERS), False),
    pieces=(_list(_PIECE, "a list of pieces (objects)", nullable=True), False))
_RANGE_CHECK = _object(f"the {RANGE_CHECK} check (an object)", **_CHECK_FIELDS, evidence=(_RANGE_EVIDENCE, True))


def _counts(low: int, high: int) -> _Kind:
    return _leaf(f"a whole number from {low} to {high}", lambda v: _is_whole(v) and low <= v <= high)


# The spec's values the checker reads itself (sampled_loop reads the rest, and names what it refuses):
# the ranges of design.spec.VerifyConfig, 1 stiffness point allowed (a degenerate range's one point).
_SPEC = _object("the verified spec (an object)", environment=(_object(
    "an object", stiffness_range=(_list(_NUMBER, "a list of two numbers [low, high]"), True)), True),
    verify=(_object("an object", lmi_stiffness_points=(_counts(1, 200), True), lmi_damping_points=(_counts(1, 50), True),
                    min_decay_rate=(_leaf("a number >= 0", lambda v: _is_number(v) and v >= 0), False),
                    box_certificate=(_TRUTH, False)), True))
_RANGE_SPEC = _object("the verified spec (an object)", verify=(_object(
    "an object", min_decay_rate=(_leaf("a number >= 0", lambda v: _is_number(v) and v >= 0), True)), True),
    controller=(_object("an object", sample_time=(_leaf("a number > 0", lambda v: _is_number(v) and v > 0), True)),
                True))
_CHECKS = _object("a verdict (a JSON object)", checks=(_list(_object(
    "a check (an object with a 'name')", name=(_TEXT, True)), "a list of checks (objects)"), True))
_PROVENANCE = _object("a verdict (a JSON object)", provenance=(_object("an object", spec=(_SPEC, True)), True))


def verdict_structure(verdict, name: str = "verdict.json") -> None:
    """Raise RunFolderError unless every value the checker reads of ``verdict`` has the type it is read
    as (``name``, the file, for the message: the field's path, the value shortened, what is allowed).

    Examples
    --------
    >>> verdict_structure({"checks": {"a": 1}, "provenance": {}}, "run/verdict.json")
    Traceback (most recent call last):
    ...
    fuzzimp.errors.RunFolderError: run/verdict.json: checks = {"a": 1} is not a list of checks (objects), so the verdict cannot be re-checked; re-run `fimp verify` to rewrite it
    """
    if not isinstance(verdict, dict):
        raise RunFolderError(f"{name}: holds a JSON {type(verdict).__name__}, expected an object (a verdict)")
    _CHECKS.check(name, "", verdict)
    if not any(check["name"] == CHECK for check in verdict["checks"]):
        raise RunFolderError(f"{name}: has no {CHECK} check: there is no certificate to re-check")
    _PROVENANCE.check(name, "", verdict)
    for i, check in enumerate(verdict["checks"]):
        where = f"checks[{i}]"
        if check["name"] == CHECK:
            _POINTS_CHECK.check(name, where, check)
            for k, point in enumerate(check["evidence"]["points"]):
                if point["feasible"]:
                    _CERTIFIED_POINT.check(name, f"{where}.evidence.points[{k}]", point)
        elif check["name"] == RANGE_CHECK:
            _RANGE_CHECK.check(name, where, check)
            _RANGE_SPEC.check(name, "provenance.spec", verdict["provenance"]["spec"])
            for k, cell in enumerate(check["evidence"]["cells"]):
                if cell.get("lifted"):
                    _LIFTED_CELL.check(name, f"{where}.evidence.cells[{k}]", cell)
            for k, piece in enumerate(check["evidence"].get("pieces") or []):
                if "substep" in piece:
                    _LIFTED_PIECE.check(name, f"{where}.evidence.pieces[{k}]", piece)


def check_verdict(verdict: dict, name: str = "verdict.json") -> list[Finding]:
    """Every claim of the verdict's LMI certificate, re-verified (see the module docstring).

    Raises
    ------
    RunFolderError
        A value the checker reads is not of the type it is read as (:func:`verdict_structure`; ``name``
        is the file for the message), or the verdict has no certificate to re-check.
    """
    verdict_structure(verdict, name)
    try:
        check = next(c for c in verdict["checks"] if c.get("name") == CHECK)
        evidence = check["evidence"]
        points = evidence["points"]
        spec = verdict["provenance"]["spec"]
        k_lo, k_hi = (float(v) for v in spec["environment"]["stiffness_range"])
        int(spec["verify"]["lmi_stiffness_points"]), int(spec["verify"]["lmi_damping_points"])
    except (KeyError, TypeError, ValueError, StopIteration) as exc:
        raise RunFolderError(f"{name}: has no readable {CHECK} check with its evidence and spec ({exc!r})") from None
    try:
        loop = sampled_loop(spec)
    except (ValueError, TypeError, OverflowError) as exc:  # OverflowError: an int float() cannot take (in memory)
        return [Finding("spec", False, f"the checker cannot build the loop of the verdict's spec ({exc}): nothing "
                                       "recorded can be tied to it")]
    ends = [float(f"{b:.6g}") for b in loop.damping_ends]
    findings: list[Finding] = [Finding("spec", True, f"the checker's own loop of the verdict's spec: {loop.substeps} "
                                                     f"RK4 substep(s) per sample, damping ends {ends}")]
    grid, dampings = _spec_points(spec, loop)
    stiffness = [float(p.get("env_stiffness", math.nan)) for p in points]
    n_points = grid.size  # verify.lmi_stiffness_points, or the one value of a degenerate range
    covers = (len(points) == n_points and stiffness == sorted(stiffness) and len(stiffness) > 0
              and _close(stiffness[0], k_lo) and _close(stiffness[-1], k_hi))
    findings.append(Finding("stiffness points", covers,
                            f"{len(points)} points from K_e = {min(stiffness, default=math.nan):.6g} to "
                            f"{max(stiffness, default=math.nan):.6g}" + ("" if covers else
                            f"; the spec asks for {n_points} from {k_lo:.6g} to {k_hi:.6g}")))
    off_grid = [(k, s, float(g)) for k, (s, g) in enumerate(zip(stiffness, grid)) if not _close(s, float(g))]
    on_grid = len(stiffness) == grid.size and not off_grid
    grid_text = "every point is at its K_e of the spec's grid" if on_grid else (
        f"point {off_grid[0][0]} records K_e = {off_grid[0][1]!r}, the spec's grid (verify.lmi_stiffness_points "
        f"log-spaced over the range) has {off_grid[0][2]!r} there" if off_grid else
        f"{len(stiffness)} points, the spec's grid has {grid.size}")
    findings.append(Finding("stiffness points", on_grid, grid_text))
    findings.append(_segment(loop, [(k_lo, k_hi)], [], "A", "damping segment (points)"))
    certified = []
    for k, point in enumerate(points):
        if not point.get("feasible"):
            findings.append(Finding(f"point {k} (K_e = {point.get('env_stiffness')})", True,
                                    f"recorded as not certified ({point.get('reason', '')}): nothing to re-check"))
            certified.append(False)
            continue
        at = float(grid[k]) if k < grid.size else float(point.get("env_stiffness", math.nan))
        point_findings = _point(k, point, loop, at, dampings)
        findings += point_findings
        certified.append(all(f.ok for f in point_findings))
    rates = [float(p["decay_rate"]) if p.get("feasible") else math.inf for p in points]
    value = float(check.get("value") if check.get("value") is not None else math.inf)
    passed = bool(check.get("passed"))
    consistent = (passed == (all(certified) and bool(points))) and (not passed or value == max(rates))
    findings.append(Finding("verdict", consistent,
                            f"check {'passed' if passed else 'failed'} with value {value!r}; "
                            f"{sum(certified)} of {len(points)} points re-verified, largest rate {max(rates, default=math.nan)!r}"
                            + ("" if consistent else ": the recorded verdict does not follow from its points")))
    return findings + _range_findings(verdict, loop)


def _segment(loop: SampledLoop, whole: list, names: list, stage: str, where: str) -> Finding:
    """That A (``stage`` "A") or the controller's stage G ("G") at dampings strictly between the law's ends
    lies on the segment between its values at the ends, at the centre and every corner of the box ``whole``
    (K_e, then the factors ``names``): what lets a certificate at the ends hold for every damping between
    (docs/verify.md). Measured on the checker's own loop, relative to the matrices' largest entry."""
    if len(loop.damping_ends) < 2 or loop.damping_ends[0] == loop.damping_ends[1]:
        return Finding(where, True, "one damping (fixed, or B_min = B_max): nothing between the ends to enclose")
    m = len(whole)
    sigmas = np.array([(0.0,) * m] + list(itertools.product((-1.0, 1.0), repeat=m)))
    k, factors = box_parameters(names, whole, sigmas)
    lo, hi = loop.damping_ends
    inner = lo + (hi - lo) * np.arange(1, SEGMENT_DAMPINGS + 1) / (SEGMENT_DAMPINGS + 1)

    def at(b):
        return loop.transition(k, b, factors) if stage == "A" else loop.stages(k, b, factors)[0]

    a_lo, a_hi = at(lo), at(hi)
    d = (a_hi - a_lo).reshape(len(k), -1)
    worst = 0.0
    for b in inner:
        v = (at(b) - a_lo).reshape(len(k), -1)
        lam = np.einsum("ij,ij->i", v, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
        residual = np.max(np.abs(v - lam[:, None] * d), axis=1)
        scale = np.maximum(np.max(np.abs(a_lo.reshape(len(k), -1)), axis=1), 1e-300)
        worst = max(worst, float(np.max(residual / scale)))
    ok = worst <= SEGMENT_RTOL
    return Finding(where, ok, f"{'A' if stage == 'A' else 'the controller stage G'} at {SEGMENT_DAMPINGS} dampings "
                              f"inside [{lo:.6g}, {hi:.6g}] lies on the ends' segment to {worst:.2g} at the centre "
                              f"and {2 ** m} corners of the box" + (
                                  f" (<= {SEGMENT_RTOL:g})" if ok else
                                  f", more than {SEGMENT_RTOL:g}: certificates at the two ends do not cover the "
                                  "dampings between"))


# Entries of one piece's dense polynomial (degrees + 1 per axis x the matrix): the shipped ones hold ~10^5
# (3490 terms), a degree-8 tensor over six axes of 13 x 12 matrices 8.3 x 10^7; beyond, a shape is refused.
MAX_DENSE = 2 ** 27
MAX_ELEMENTARY = 2_000_000  # elementary boxes x cells the cover check may test (beyond: reported, not checked)


def _pieces(evidence: dict, names: list, all_states: list, loop: SampledLoop, cells: list) -> tuple[list, list, list]:
    """Each recorded piece re-derived: the checker's own polynomial of the spec's loop over the piece's box
    (per damping end of the spec), which the cells are then checked with, and the recorded one tied to it.
    Returns (per piece ``(home, own polynomials, own stages)`` or None when unreadable; per piece whether
    the record is the spec's loop; the findings)."""
    out, tied, findings = [], [], []
    order = [LOOP_STATES.index(s) for s in all_states if s in LOOP_STATES]
    if sorted(order) != list(range(len(LOOP_STATES))) or len(all_states) != len(LOOP_STATES):
        findings.append(Finding(f"{RANGE_CHECK} states", False,
                                f"the evidence's states {all_states} are not the loop's {list(LOOP_STATES)} "
                                "(in some order)"))
        pieces = evidence.get("pieces") or []
        return [None] * len(pieces), [False] * len(pieces), findings
    n_states = len(all_states)
    ends = tuple(sorted(set(loop.damping_ends)))
    for i, piece in enumerate(evidence.get("pieces") or []):
        try:
            lifted = "substep" in piece
            rows = n_states + 1 if lifted else n_states  # a lifted piece's G: substep states x loop states
            polys = [_dense(poly, 1 + len(names), (rows, n_states)) for poly in piece["polynomials"]]
            stages = None
            if lifted:
                substeps = piece["substeps"]
                if not isinstance(substeps, int) or isinstance(substeps, bool) or substeps < 1:
                    raise ValueError(f"substeps {substeps!r} is not a positive whole number")
                stages = (_dense(piece["substep"], 1 + len(names), (LIFTED_INPUT + 1,) * 2), substeps)
                if list(all_states[:PLANT]) != list(LOOP_STATES[:PLANT]):
                    raise ValueError(f"the evidence's first states {all_states[:PLANT]} are not the plant's "
                                     f"{list(LOOP_STATES[:PLANT])} (the substep acts on them)")
            home = (float(piece["stiffness"][0]), float(piece["stiffness"][1]),
                    {k: (float(v[0]), float(v[1])) for k, v in piece["plant_box"].items()})
            if sorted(home[2]) != sorted(names):
                raise ValueError(f"plant box {sorted(home[2])} is not the factors {names}")
            box = [(home[0], home[1])] + [home[2][n] for n in names]
            if not all(0 < a <= b and math.isfinite(b) for a, b in box):
                raise ValueError(f"bounds {box} are not positive intervals")
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            findings.append(Finding(f"piece {i}", False, f"malformed piece: {exc}"))
            out.append(None)
            tied.append(False)
            continue
        where = f"piece {i} (K_e in [{home[0]:.6g}, {home[1]:.6g}]" + "".join(
            f", {n} x [{a:.6g}, {b:.6g}]" for n, (a, b) in zip(names, box[1:])) + ")"
        if len(polys) != len(ends):
            findings.append(Finding(where, False, f"{len(polys)} polynomials, one per damping end, but the spec's law "
                                                  f"has {len(ends)}: {[float(f'{b:.6g}') for b in ends]}"))
            out.append(None)
            tied.append(False)
            continue
        hull = [list(c) for c in box]  # the piece and every cell re-expressed from it (a polynomial extends)
        for cell in cells:
            try:
                if int(cell["piece"]) == i:
                    bounds = [cell["stiffness"]] + [cell["plant_box"][n] for n in names]
                    for interval, (a, b) in zip(hull, bounds):
                        if 0 < float(a) <= float(b) and math.isfinite(float(b)):
                            interval[0], interval[1] = min(interval[0], float(a)), max(interval[1], float(b))
            except (KeyError, TypeError, ValueError, AttributeError):
                continue  # a malformed cell fails on its own
        hull = [tuple(c) for c in hull]
        own, piece_findings = _own_piece(where, loop, names, box, hull, ends, order, polys, stages)
        if own[2]:  # the record, tied on its own box, stands in for the checker's polynomial there only
            hull = box
        home = (hull[0][0], hull[0][1], dict(zip(names, hull[1:])), own[2])  # the cells re-express the checker's own
        findings += piece_findings
        out.append((home, *own[:2]))
        tied.append(all(f.ok for f in piece_findings))
    return out, tied, findings


def _own_piece(where: str, loop: SampledLoop, names: list, box: list, hull: list, ends: tuple, order: list,
               polys: list, stages) -> tuple[tuple, list[Finding]]:
    """The checker's own polynomials over ``hull`` (the piece's box ``box`` and its cells'; interpolated
    from its loop at a tensor grid of Chebyshev-Lobatto points, more per axis than the larger of the
    recorded degree and the loop's own bound, the corners among them) and the findings tying the recorded
    ones to the loop: at the same grid over the piece's own box and at TIE_RANDOM_POINTS random points of
    it; and the own polynomial against the loop at random points of the hull (that the loop is the
    polynomial of those degrees there)."""
    m = 1 + len(names)
    rng = np.random.default_rng(20180)  # seeded: the same points on every check of the same record
    random = rng.uniform(-1.0, 1.0, (TIE_RANDOM_POINTS, m))
    stage_rows = [STAGE_ROWS.index(s) for s in (*[LOOP_STATES[j] for j in order[:PLANT]], "held_command",
                                                 *[LOOP_STATES[j] for j in order[PLANT:]])]

    def values(kind: str, damping: float, over: list):
        def evaluate(sigmas):
            k, factors = box_parameters(names, over, sigmas)
            if kind == "A":
                return loop.transition(k, damping, factors)[:, order][:, :, order]
            G, S = loop.stages(k, damping, factors)
            return G[:, stage_rows][:, :, order] if kind == "G" else S
        return evaluate

    findings, confined, own_box = [], False, []  # own_box: on the piece's own box (what a confined piece holds)
    objects = [("A" if stages is None else "G", b, C) for b, C in zip(ends, polys)]
    if stages is not None:
        objects.append(("S", ends[0], stages[0]))  # one substep: the plant does not see the damping
    own = []
    labels = {"A": "A", "G": "the controller stage G", "S": "the RK4 substep S"}
    for kind, b, recorded in objects:
        bound = degree_bound(loop, kind, m - 1)
        degrees = tuple(max(int(d) - 1, e) for d, e in zip(recorded.shape[:m], bound))
        evaluate = values(kind, b, box)
        home_own, grid_values = interpolated(evaluate, degrees)
        if hull == box:
            mine, whole = home_own, evaluate
        else:
            whole = values(kind, b, hull)
            mine, _ = interpolated(whole, degrees)
        own.append(mine)
        own_box.append(home_own)
        rec_grid = recorded
        for axis, d in enumerate(degrees):
            x = lobatto_nodes(d)
            rec_grid = _along(x[:, None] ** np.arange(recorded.shape[axis])[None, :], rec_grid, axis)
        at_random = np.asarray(evaluate(random))
        rows = STAGE_ROWS if kind == "G" else ("position", "speed", "current", "held_command") if kind == "S" \
            else tuple(LOOP_STATES[j] for j in order)
        columns = ("position", "speed", "current", "held_command") if kind == "S" else \
            tuple(LOOP_STATES[j] for j in order)
        n_grid = math.prod(d + 1 for d in degrees)
        shape = grid_values.shape[m:]
        grid_dev, p, entry = _tie(rec_grid.reshape((-1,) + shape), grid_values.reshape((-1,) + shape), rows, columns)
        rand_dev, q, r_entry = _tie(polynomial_values(recorded, random), at_random, rows, columns)
        own_dev, _, _ = _tie(polynomial_values(mine, random), np.asarray(whole(random)), rows, columns)
        label = f"{labels[kind]}" + ("" if kind == "S" else f" at B = {b:.6g}")
        if grid_dev > TIE_RTOL or rand_dev > TIE_RTOL:
            worst, at, entry = (grid_dev, _grid_sigma(degrees, p), entry) if grid_dev >= rand_dev else \
                (rand_dev, random[q], r_entry)
            k, factors = box_parameters(names, box, np.atleast_2d(at))
            place = f"K_e = {float(k[0]):.6g}" + "".join(f", {n} x {float(v[0]):.6g}" for n, v in factors.items())
            findings.append(Finding(where, False, f"{label}: the recorded polynomial at {place} "
                                    + _tie_text(worst, entry)))
        else:
            findings.append(Finding(where, True, f"{label}: the recorded polynomial is the spec's loop at {n_grid} "
                                                 f"grid points (degrees {list(degrees)}: one more point per axis, the "
                                                 f"corners among them) and {TIE_RANDOM_POINTS} random points of the "
                                                 f"box, to {max(grid_dev, rand_dev):.2g} (<= TIE_RTOL = {TIE_RTOL:g})"))
        if own_dev > TIE_RTOL:  # the monomial basis of a high degree (8 substeps: 32) interpolates badly
            spread = math.prod(_lebesgue(d) for d in degrees) * grid_dev
            if grid_dev <= TIE_RTOL and rand_dev <= TIE_RTOL and spread <= TIE_RTOL:
                own_box[-1], confined = recorded, True  # tied at every grid point: within `spread` of the loop
                findings.append(Finding(where, True, f"{label}: the checker's own interpolation of degrees "
                                                     f"{list(degrees)} misses its loop by {own_dev:.2g} (monomials "
                                                     "of that degree); the recorded polynomial, tied at the grid, is "
                                                     f"within {spread:.2g} of the loop everywhere on the piece's box "
                                                     "(the grid's Lebesgue constant times the largest difference), "
                                                     "and its cells, which must lie in that box, are checked with it"))
            else:
                findings.append(Finding(where, False, f"{label}: the spec's loop is not one polynomial of degrees "
                                                      f"{list(degrees)} over the box (the checker's interpolation "
                                                      f"misses it by {own_dev:.3g} at random points, and the record "
                                                      "is no closer): a branch or a non-polynomial term (Coulomb "
                                                      "friction, cosine gravity) is in it"))
    if stages is not None:  # (the substeps' finding)
        ok = stages[1] == loop.substeps
        findings.append(Finding(where, ok, f"records {stages[1]} RK4 substeps per sample" + (
            ", the spec's" if ok else f", the spec's loop takes {loop.substeps} (controller.substeps, or the fewest "
                                      "keeping h |λ|max <= 0.25 on the stiffest surface)")))
    own = own_box if confined else own
    if stages is not None:
        return (own[:-1], (own[-1], stages[1], loop.substeps), confined), findings
    return (own, None, confined), findings


@functools.lru_cache(maxsize=64)
def _lebesgue(degree: int) -> float:
    """The Lebesgue constant of :func:`lobatto_nodes` (max of Σ_k |ℓ_k| over [-1, 1], on 64 points per
    node interval, x 1.01 for what falls between them): how much a polynomial of that degree can exceed,
    anywhere on the interval, its largest value at the nodes."""
    if degree == 0:
        return 1.0
    x = lobatto_nodes(degree)
    t = np.linspace(-1.0, 1.0, 64 * degree + 1)
    total = np.zeros_like(t)
    for k in range(x.size):
        others = np.delete(x, k)
        total += np.abs(np.prod((t[:, None] - others[None, :]) / (x[k] - others[None, :]), axis=1))
    return 1.01 * float(np.max(total))


def _grid_sigma(degrees, flat: int) -> np.ndarray:
    """The σ of point ``flat`` of the interpolation grid of ``degrees``."""
    index = np.unravel_index(flat, tuple(d + 1 for d in degrees))
    return np.array([lobatto_nodes(d)[i] for d, i in zip(degrees, index)])


def _dense(poly: dict, n_axes: int, matrix: tuple[int, int]) -> np.ndarray:
    """A sparse polynomial of the evidence (``shape``, ``terms``) as its dense coefficient tensor."""
    shape = tuple(int(v) for v in poly["shape"])
    if len(shape) != n_axes + 2 or shape[-2:] != matrix or min(shape) < 1:
        raise ValueError(f"shape {shape} is not {n_axes} degrees + 1 and {matrix[0]} x {matrix[1]}")
    if math.prod(shape) > MAX_DENSE:  # exact (Python ints): a hostile shape must not ask for terabytes
        raise ValueError(f"shape {shape} has {math.prod(shape):.3g} entries, more than MAX_DENSE = {MAX_DENSE:g}")
    terms = np.asarray(poly["terms"], dtype=float).reshape(-1, 2)
    flat = np.zeros(int(np.prod(shape)))
    index = terms[:, 0]
    if not np.all(np.isfinite(terms)) or np.any(index != np.round(index)) or np.any(index < 0) or \
            np.any(index >= flat.size) or np.unique(index).size != index.size:
        raise ValueError("a term's index is not a distinct entry of the shape, or a value is not finite")
    flat[index.astype(int)] = terms[:, 1]
    return flat.reshape(shape)


def _cell(k: int, cell: dict, expected_damping: tuple[float, float], pieces: list, tied: list, axes: list,
          all_states: list) -> tuple[list[Finding], tuple | None]:
    """Findings for one certified cell and its box as ((lo, hi) per axis) (None if malformed): its
    inequalities at the control points of the checker's own polynomial of its piece's box, re-expressed
    on the cell, at the spec's damping ends (``expected_damping``)."""
    try:
        lo, hi = (float(v) for v in cell["stiffness"])
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(f"cell {k}", False, f"malformed cell: stiffness bounds {exc!r}")], None
    where = f"cell {k} (K_e in [{lo:.6g}, {hi:.6g}]"
    try:
        factors = {str(n): (float(v[0]), float(v[1])) for n, v in dict(cell.get("plant_box") or {}).items()}
        where += "".join(f", {n} x [{a:.6g}, {b:.6g}]" for n, (a, b) in factors.items()) + ")"
        names = [a["name"] for a in axes[1:]]
        if sorted(factors) != sorted(names):
            raise ValueError(f"plant box {sorted(factors)} is not the factors {names}")
        states = list(cell["states"])
        m = len(states)
        P = _matrix(cell["P"], "P", m)
        rho, margin = float(cell["decay_rate"]), float(cell["margin"])
        damping = [float(b) for b in cell["dampings"]]
        scaling = np.asarray(cell["state_scaling"], dtype=float)
        if scaling.shape != (m,) or not np.all(np.isfinite(scaling)) or not np.all(scaling > 0):
            raise ValueError(f"state_scaling is not {m} positive finite numbers")
        kept = [all_states.index(name) for name in states]
        if len(set(kept)) != m:
            raise ValueError("a state is recorded twice")
        index = int(cell["piece"])
        if not 0 <= index < len(pieces) or pieces[index] is None:
            raise ValueError(f"piece {cell['piece']!r} is not a readable piece of the evidence")
        (h_lo, h_hi, h_box, confined), polys, stages = pieces[index]
        if bool(cell.get("lifted")) != (stages is not None):
            raise ValueError(f"the cell is {'' if cell.get('lifted') else 'not '}lifted but piece {index} is "
                             f"{'' if stages is not None else 'not '}(the sample's stages)")
        box = [(lo, hi)] + [factors[n] for n in names]
        home = [(h_lo, h_hi)] + [h_box[n] for n in names]
        if not all(0 < a <= b and math.isfinite(b) for a, b in box):  # 1/J, 1/L and log K_e divide by them
            raise ValueError(f"bounds {box} are not positive intervals")
    except (KeyError, TypeError, ValueError, IndexError) as exc:  # IndexError: an interval of one number
        return [Finding(where, False, f"malformed cell: {exc}")], None
    if not polys or len(polys) != len(damping):
        return [Finding(where, False, f"{len(polys)} polynomials for {len(damping)} dampings")], None
    outside = [(i, c, w) for i, (c, w) in enumerate(zip(box, home))
               if c[0] < w[0] * (1 - RANGE_TOL) or c[1] > w[1] * (1 + RANGE_TOL)]
    if confined and outside:
        i, c, w = outside[0]
        return [Finding(where, False, f"reaches outside its piece {index}'s box along {axes[i]['name']} ([{c[0]!r}, "
                                      f"{c[1]!r}] is not in [{w[0]!r}, {w[1]!r}]), where the piece stands for the "
                                      "loop only inside it")], None
    piece_tie = Finding(where, tied[index], f"its piece {index} is the spec's loop" if tied[index] else
                        f"its piece {index} is not the spec's loop (the piece's findings say where); the cell is "
                        "checked with the checker's own polynomial")
    ends = sorted(set(expected_damping))
    damping = ends if len(ends) == len(polys) else damping  # the labels of the spec's ends the polynomials are at
    maps = [axis_map("reciprocal" if a["name"] in RECIPROCAL_FACTORS else "linear", w, c)
            for a, w, c in zip(axes, home, box)]
    if stages is not None:
        return [piece_tie] + _lifted_cell(where, cell, P, rho, margin, damping, expected_damping, polys, stages, kept,
                                          scaling, maps, all_states), tuple(box)
    dropped = [i for i in range(len(all_states)) if i not in kept]
    feeding = [all_states[i] for i in dropped if any(np.any(C[..., :, i]) for C in polys)]
    if feeding:
        return [Finding(where, False, f"states {feeding} are left out of P but feed the loop (non-zero columns "
                                      "in the piece): the kept states' certificate says nothing then")], None
    vertices = []
    for b, C in zip(damping, polys):
        control = bernstein_tensor(substituted(reduced(C, kept, scaling), maps), len(axes))
        vertices += [(f"control point {j} at B = {b:.6g}", V) for j, V in enumerate(control.reshape(-1, m, m))]
    out = _lyapunov(where, P, rho, margin, vertices, each=False) + [
        _damping_cover(where, [float(b) for b in cell["dampings"]], expected_damping)]
    return [piece_tie] + out, tuple(box)


def _lifted_cell(where: str, cell: dict, P: np.ndarray, rho: float, margin: float, damping: list,
                 expected_damping: tuple[float, float], polys: list, stages: tuple, kept: list, scaling: np.ndarray,
                 maps: list, all_states: list) -> list[Finding]:
    """A cell certified through the sample's stages (docs/verify.md): ``A = E S^n G`` with G the
    controller's stage per damping and S one RK4 substep, the first stage ``H = S G`` (their
    polynomial product); P on the loop's kept states, Q_1 .. Q_{n-1} on the substeps' states,
    ``Q_n = Eᵀ P E``. Checked: P as in 1-2; every Q_j symmetric and positive definite (so each
    stage's inequality, convex in its matrix, holds on the hull of its control points);
    ``max eig(Hᵀ Q_1 H - ρ² P) < -margin`` at every control point of H at every damping end and
    ``max eig(Sᵀ Q_j S - Q_{j-1}) < -margin`` at every control point of S for j = 2 .. n. Then
    ``V(z) = zᵀ P z`` falls by ρ² per sample through the n substeps."""
    substep, substeps, spec_substeps = stages
    m = P.shape[0]
    try:
        Q = [_matrix(q, f"Q[{j}]", m + 1) for j, q in enumerate(cell["Q"])]
        input_scaling = float(cell["input_scaling"])
        if len(Q) != substeps - 1:
            raise ValueError(f"{len(Q)} stage forms Q for {substeps} substeps (one fewer: Q_n = EᵀPE)")
        if len(Q) != spec_substeps - 1:
            raise ValueError(f"{len(Q)} stage forms Q, but the spec's loop takes {spec_substeps} substeps")
        if not (math.isfinite(input_scaling) and input_scaling > 0):
            raise ValueError(f"input_scaling {input_scaling!r} is not a positive finite number")
        if list(kept[:LIFTED_INPUT]) != list(range(LIFTED_INPUT)):  # in order: the substep's block is theirs
            raise ValueError(f"the plant's states {all_states[:LIFTED_INPUT]} are not all kept first, in order (a "
                             "lifted cell keeps them: the substep acts on them)")
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(where, False, f"malformed lifted cell: {exc}")]
    rows = lifted_coordinates(kept)
    dropped = [i for i in range(len(all_states)) if i not in kept]
    feeding = [all_states[i] for i in dropped if any(np.any(G[..., rows, i]) for G in polys)]
    if feeding:
        return [Finding(where, False, f"states {feeding} are left out of P but the kept states read them (non-zero "
                                      "columns of the controller's stage): the kept states' certificate says "
                                      "nothing then")]
    found, P, top = _normalised(where, P, rho, margin, [(f"Q[{j}]", q) for j, q in enumerate(Q)])
    out = [_damping_cover(where, [float(b) for b in cell["dampings"]], expected_damping)] + found
    if P is None:
        return out
    Q = [0.5 * (q + q.T) / top for q in Q]
    q_low = min((float(np.linalg.eigvalsh(q)[0]) for q in Q), default=math.inf)
    out.append(Finding(where, q_low > 0, f"the {len(Q)} stage forms Q are positive definite (smallest eigenvalue "
                                         f"{q_low:.4g})" if q_low > 0 else
                       f"a stage form Q is not positive definite (smallest eigenvalue {q_low:.4g})"))
    E = lifted_selection(kept)
    h_top, s_top = -math.inf, -math.inf
    S = None
    forms = [*Q, E.T @ P @ E]  # Q_1 .. Q_n
    for G in polys:
        g, st = lifted_reduced(G, substep, kept, scaling, input_scaling)
        g, st = substituted(g, maps), substituted(st, maps)
        H = bernstein_tensor(polynomial_product(st, g, len(maps)), len(maps)).reshape(-1, m + 1, m)
        if S is None:
            S = bernstein_tensor(st, len(maps)).reshape(-1, m + 1, m + 1)
        M = H.transpose(0, 2, 1) @ (forms[0] @ H) - rho * rho * P
        h_top = max(h_top, float(np.max(np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, -1])))
    for j in range(1, len(forms)):
        M = S.transpose(0, 2, 1) @ (forms[j] @ S) - forms[j - 1]
        s_top = max(s_top, float(np.max(np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, -1])))
    out.append(Finding(where, h_top < -margin, f"controller sample and first substep, {len(damping)} damping(s): "
                                               f"max eig(HᵀQ_1H - rho² P) = {h_top:.4g} "
                                               f"{'<' if h_top < -margin else 'is not <'} -margin"))
    if substeps > 1:
        out.append(Finding(where, s_top < -margin, f"{substeps - 1} later substeps at {S.shape[0]} control points: "
                                                   f"max eig(SᵀQ_jS - Q_j-1) = {s_top:.4g} "
                                                   f"{'<' if s_top < -margin else 'is not <'} -margin"))
    return out


def covered(boxes: list, whole: list[tuple[float, float]]) -> tuple[bool, str]:
    """Whether the union of ``boxes`` (each (lo, hi) per axis) is the box ``whole``: they lie in
    it, their outer bounds are its own, and every elementary box of their bounds' grid is inside
    one of them (the cells' faces are grid lines, so a cell holding an elementary box's centre
    holds all of it)."""
    if not boxes:
        return False, "no certified cell"
    B = np.array(boxes, dtype=float)  # (cells, axes, 2)
    W = np.array(whole, dtype=float)
    if np.any(B[:, :, 0] < W[:, 0]) or np.any(B[:, :, 1] > W[:, 1]):
        return False, "a cell reaches outside the box"
    grids = [np.unique(B[:, i, :]) for i in range(W.shape[0])]
    for i, g in enumerate(grids):
        if g[0] != W[i, 0] or g[-1] != W[i, 1]:
            return False, (f"the cells' bounds along axis {i} run from {float(g[0])!r} to {float(g[-1])!r}, not "
                           f"{float(W[i, 0])!r} to {float(W[i, 1])!r}")
    counts = [max(g.size - 1, 1) for g in grids]
    if int(np.prod(counts)) * B.shape[0] > MAX_ELEMENTARY:
        return False, f"the cells make {int(np.prod(counts))} elementary boxes: too many to check the cover"
    centres = [0.5 * (g[:-1] + g[1:]) if g.size > 1 else g for g in grids]
    for point in itertools.product(*centres):
        c = np.array(point)
        if not np.any(np.all((B[:, :, 0] <= c) & (c <= B[:, :, 1]), axis=1)):
            return False, f"the point {tuple(float(v) for v in c)} is in no certified cell"
    return True, ""


def _share(box: tuple, whole: list[tuple[float, float]]) -> float:
    """A cell's share of the whole box: of log K_e (the first axis) times each plant factor's interval."""
    (a, b), (lo, hi) = box[0], whole[0]
    out = math.log(b / a) / math.log(hi / lo) if hi > lo else 1.0
    for (c_lo, c_hi), (w_lo, w_hi) in zip(box[1:], whole[1:]):
        out *= (c_hi - c_lo) / (w_hi - w_lo)
    return out


def _range_findings(verdict: dict, loop: SampledLoop) -> list[Finding]:
    """Every claim of the range certificate (module docstring, 6-8), on the checker's own loop."""
    stiffness_range, damping = loop.stiffness_range, (loop.damping_ends[0], loop.damping_ends[-1])
    check = next((c for c in verdict["checks"] if c.get("name") == RANGE_CHECK), None)
    if check is None:
        return [Finding(RANGE_CHECK, True, "not in this verdict (written before the range certificate): only "
                                           "the points are re-verified")]
    try:
        evidence = check["evidence"]
        cells = list(evidence["cells"])
        failed = list(evidence.get("failed_cells") or [])
        axes = [{"name": str(a["name"]), "map": str(a["map"])} for a in evidence["axes"]]
        all_states = [str(s) for s in evidence["states"]]
        boxed = verdict["provenance"]["spec"]["verify"].get("box_certificate", True) is not False
        required = min(math.exp(-float(verdict["provenance"]["spec"]["verify"]["min_decay_rate"])
                                * float(verdict["provenance"]["spec"]["controller"]["sample_time"])),
                       1.0 - STABILITY_RHO_GAP)
        rate = float(evidence["rate"])
        recorded_share = float(evidence["decay_share"])
        recorded_substeps = evidence.get("substeps")
        lifted = bool(evidence.get("lifted"))
        # the box is the plant factors with a tolerance (the law's tolerances do not move A: B is frozen)
        spec_box = {f: (1.0 - t, 1.0 + t) for f, t in loop.tolerances.items()} if boxed else {}
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(RANGE_CHECK, False, f"malformed evidence: {exc!r}")]
    names = [a["name"] for a in axes[1:]]
    facts = [a["map"] == ("reciprocal" if a["name"] in RECIPROCAL_FACTORS else "linear") for a in axes]
    axes_ok = bool(axes) and axes[0]["name"] == "env_stiffness" and sorted(names) == sorted(spec_box) and all(facts)
    findings = [Finding(f"{RANGE_CHECK} rate", rate <= required,
                        f"every cell proves rho(A) < {rate!r}" + (
                            "" if rate <= required else
                            f", not the spec's decay requirement exp(-min_decay_rate T_s) = {required!r}")),
                Finding(f"{RANGE_CHECK} axes", axes_ok,
                        f"coordinates K_e and {names or 'no plant factor'}" + (
                            "" if axes_ok else f"; the spec's tolerance box has {sorted(spec_box)}" + (
                                "" if all(facts) else ", and A is polynomial in the reciprocal of J and L, in the "
                                                      "others' values")))]
    labels = _evidence_labels(evidence, loop, spec_box)
    findings.append(Finding(f"{RANGE_CHECK} labels", not labels, "the evidence's range, damping ends and box are the "
                                                                 "spec's" if not labels else "; ".join(labels)))
    substeps_ok = recorded_substeps == loop.substeps
    findings.append(Finding(f"{RANGE_CHECK} substeps", substeps_ok,
                            f"{recorded_substeps!r} RK4 substeps per sample recorded" + (
                                ", the spec's loop's" if substeps_ok else f", the spec's loop takes {loop.substeps}")))
    if axes_ok:
        whole_box = [tuple(stiffness_range)] + [spec_box[n] for n in names]
        findings.append(_segment(loop, whole_box, names, "A", f"{RANGE_CHECK} damping segment"))
        if lifted:
            findings.append(_segment(loop, whole_box, names, "G", f"{RANGE_CHECK} damping segment"))
    pieces, tied, piece_findings = _pieces(evidence, names, all_states, loop, cells) if axes_ok else ([], [], [])
    findings += piece_findings
    boxes, decayed, certified = [], [], axes_ok
    for k, cell in enumerate(cells):
        cell_findings, box = _cell(k, cell if isinstance(cell, dict) else {}, damping, pieces, tied, axes, all_states)
        findings += cell_findings
        certified = certified and all(f.ok for f in cell_findings)
        if box is not None:
            boxes.append(box)
            if all(f.ok for f in cell_findings) and float(cell["decay_rate"]) <= rate:
                decayed.append(box)
    whole = [tuple(stiffness_range)] + [spec_box.get(n, (math.nan, math.nan)) for n in names]
    covers, why = covered(boxes, whole) if axes_ok else (False, "the axes are not the spec's")
    findings.append(Finding(f"{RANGE_CHECK} cover", covers or not check.get("passed"),
                            f"{len(boxes)} certified cells" + (" cover the box" if covers else f": {why}")))
    if covers and decayed and len(decayed) == len(cells) and not failed:  # every cell, the whole box: exactly 1
        share = 1.0
    else:
        share = min(1.0, math.fsum(_share(b, whole) for b in decayed)) if axes_ok else 0.0
    shares_ok = abs(share - recorded_share) <= 1e-9
    findings.append(Finding(f"{RANGE_CHECK} decay share", shares_ok,
                            f"cells proving rho < {rate!r} (the decay requirement) cover {share:.6g} of the box"
                            + ("" if shares_ok else f", not the recorded decay_share {recorded_share!r}")))
    value = check.get("value")
    value = math.inf if value is None else float(value)
    passed = bool(check.get("passed"))
    consistent = passed == (covers and certified and not failed and rate <= required) and (not passed or value == 0.0)
    findings.append(Finding(f"{RANGE_CHECK} verdict", consistent,
                            f"check {'passed' if passed else 'failed'} with value {value!r}; {len(cells)} cells, "
                            f"{len(failed)} recorded as not certified"
                            + ("" if consistent else ": the recorded verdict does not follow from its cells")))
    return findings


def _evidence_labels(evidence: dict, loop: SampledLoop, spec_box: dict) -> list[str]:
    """What the range certificate's evidence says it covers (its stiffness range, damping ends and
    tolerance box) where that is not the spec's: each as the recorded value and the spec's."""
    out = []
    try:
        recorded = [float(v) for v in evidence.get("stiffness_range", [])]
        if len(recorded) != 2 or not all(_close(a, b) for a, b in zip(recorded, loop.stiffness_range)):
            out.append(f"stiffness_range {recorded}, the spec's {list(loop.stiffness_range)}")
        ends = sorted(set(loop.damping_ends))
        dampings = [float(b) for b in evidence.get("dampings", [])]
        if len(dampings) != len(ends) or not all(_close(a, b) for a, b in zip(dampings, ends)):
            out.append(f"dampings {dampings}, the spec's damping ends {ends}")
        box = {str(k): [float(v[0]), float(v[1])] for k, v in (evidence.get("plant_box") or {}).items()}
        want = {k: [lo, hi] for k, (lo, hi) in spec_box.items()}
        if sorted(box) != sorted(want) or not all(_close(a, b) for k in box for a, b in zip(box[k], want[k])):
            out.append(f"plant_box {box}, the spec's tolerance box {want}")
    except (TypeError, ValueError, IndexError, AttributeError) as exc:
        out.append(f"unreadable labels ({exc!r})")
    return out


def check_run(run_dir: str | Path) -> list[Finding]:
    """:func:`check_verdict` on ``RUN_DIR/verdict.json``, plus its manifest hash if there is one."""
    folder = Path(run_dir)
    path = folder / "verdict.json"
    try:  # the toolkit's bounded reader: the file's size, nesting, number sizes, NaN (fuzzimp.textfile)
        text = read_text(path, max_bytes=MAX_JSON_BYTES)
        raw = text.encode("utf-8")  # the file's bytes (valid UTF-8 round-trips), for the manifest's hash
        verdict = parse_json(text, str(path))
    except UnreadableFile as exc:
        raise RunFolderError(f"{path}: cannot read a verdict: {exc.reason}") from None
    findings = []
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        findings.append(Finding("manifest.json", True, "not in the folder: whether verdict.json is the one its run "
                                                       "wrote is not checked"))
    else:
        try:
            recorded = read_json(manifest)["files"]["verdict.json"]["sha256"]
            if not isinstance(recorded, str):
                raise TypeError(f"files.verdict.json.sha256 is {shortened(recorded)}, not a hex digest")
        except UnreadableFile as exc:
            findings.append(Finding("manifest.json", False, f"unreadable: {exc.reason}"))
        except (KeyError, TypeError) as exc:
            findings.append(Finding("manifest.json", False, f"no SHA-256 of verdict.json in it ({exc})"))
        else:
            actual = hashlib.sha256(raw).hexdigest()
            findings.append(Finding("manifest.json", actual == recorded,
                                    "verdict.json matches its recorded SHA-256" if actual == recorded else
                                    f"verdict.json has changed since the run wrote it (SHA-256 {actual[:12]}…, "
                                    f"recorded {recorded[:12]}…)"))
    return findings + check_verdict(verdict, str(path))
