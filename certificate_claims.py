"""What the checker's findings are made of (:mod:`fuzzimp.certificate`, numpy only).

:class:`Finding`, one re-verified (or failed) claim, and what the point and the range re-checks
share: reading a recorded matrix (``_matrix``), comparing a recorded end point with the spec's
(``_close``), tying recorded matrices to the checker's own loop (``_tie``, balanced by
``_balancing``; ``_tie_text`` says how far off), the claims of a certificate's P and rate and its
Lyapunov inequality at a set of matrices (``_normalised``, ``_lyapunov``: claims 1-3 of
:mod:`fuzzimp.certificate`), the dampings a certificate spans (``_damping_cover``) and that A between
the law's damping ends lies on their segment (``_segment``), with the tolerances they judge by.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from fuzzimp.certificate_loop import LOOP_STATES, SampledLoop, box_parameters

SYMMETRY_TOL = 1e-12  # relative; P is written symmetric, so any asymmetry is an edit
RANGE_TOL = 1e-12  # relative agreement of recorded end points with the spec's
# The least margin a certificate may claim (the toolkit's own, verify.lmi.DEFAULT_MARGIN): below it
# the strict inequalities would stand on rounding (~ m eps |A|² |P| for the re-check's products).
MIN_MARGIN = 1e-9
# A recorded matrix (a point's vertex, a piece's polynomial at a point of its box) is the spec's loop when it
# differs from the checker's own by at most this, relative to the matrix's largest entry: the toolkit's own
# demand of its polynomials against its loop (verify.range_certificate.END_RTOL). The two derivations agree
# to ~1e-15 on the shipped designs and examples (measured: tests/verify/test_certificate_rederive.py); every
# relabelling or scaling a reviewer tried moves a matrix by 1e-4 or more.
TIE_RTOL = 1e-9
BALANCE_SWEEPS = 50  # Osborne sweeps of a tie's balancing (it settles in a few on the loop's matrices)
SEGMENT_RTOL = 1e-9  # A (and a lifted piece's G) at interior dampings on the ends' segment, relative
SEGMENT_DAMPINGS = 5  # interior dampings the segment is checked at, at each of its points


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
    if not each:
        stack = np.array([A for _, A in vertices])
        return _lyapunov_stack(where, P, rho, margin, stack, lambda i: vertices[i][0])
    out, P, _ = _normalised(where, P, rho, margin)
    if P is None:
        return out
    stack = np.array([A for _, A in vertices])
    M = stack.transpose(0, 2, 1) @ (P @ stack) - rho * rho * P  # AᵀPA - ρ²P for all at once
    top = np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, -1]
    for t, (name, _) in zip(top.tolist(), vertices):
        ok = t < -margin
        out.append(Finding(where, ok, f"{name}: max eig(AᵀPA - rho² P) = {t:.4g} "
                                      f"{'<' if ok else 'is not <'} -margin {-margin:g}"))
    return out


def _lyapunov_stack(where: str, P: np.ndarray, rho: float, margin: float, stack: np.ndarray, label) -> list[Finding]:
    """:func:`_lyapunov` with one finding for a whole stack (n, m, m) of matrices, naming the worst
    by ``label(index)``: its largest ``max eig(AᵀPA - ρ²P)`` (:func:`_largest_top`)."""
    out, P, _ = _normalised(where, P, rho, margin)
    if P is None:
        return out
    top, worst = _largest_top(stack, P, rho, margin)
    ok = top < -margin
    out.append(Finding(where, ok, f"{stack.shape[0]} vertices, the worst {label(worst)}: max eig(AᵀPA - rho² P) = "
                                  f"{top:.4g} {'<' if ok else 'is not <'} -margin {-margin:g}"))
    return out


def _largest_top(stack: np.ndarray, P: np.ndarray, rho: float, margin: float) -> tuple[float, int]:
    """The largest ``max eig(AᵀPA - ρ²P)`` over a stack of matrices and where it is: the
    eigenvalues of the candidates only. A lower bound L comes from the eigenvalues of a sample of
    the stack (every ``len // SAMPLE``-th matrix) and the largest diagonal entry of all (a lower
    bound of each one's largest eigenvalue); every matrix whose ``(L - margin/1000) I - M`` has a
    Cholesky factor has all its eigenvalues below L, hence below the largest, and is dropped (a
    factorisation costs a seventh of the eigenvalues). The largest is then that of the rest
    (the sample's best among them), exactly the maximum over the whole stack."""
    n = stack.shape[0]
    M = stack.transpose(0, 2, 1) @ (P @ stack) - rho * rho * P
    M = 0.5 * (M + M.transpose(0, 2, 1))
    sample = np.unique(np.concatenate([np.arange(0, n, max(1, n // SAMPLE)), [n - 1]]))
    sampled = np.linalg.eigvalsh(M[sample])[:, -1]
    low = max(float(np.max(sampled)), float(np.max(np.diagonal(M, axis1=1, axis2=2))))
    shifted = (low - 1e-3 * margin) * np.eye(M.shape[-1]) - M
    candidates = [int(sample[np.argmax(sampled)])] + np.flatnonzero(~_positive_definite(shifted)).tolist()
    candidates = np.unique(np.array(candidates, dtype=int))
    tops = np.linalg.eigvalsh(M[candidates])[:, -1]
    k = int(np.argmax(tops))
    return float(tops[k]), int(candidates[k])


SAMPLE = 256  # matrices of a stack whose eigenvalues give _largest_top its first lower bound


def _positive_definite(M: np.ndarray) -> np.ndarray:
    """Whether each symmetric matrix of a stack (n, m, m) has a Cholesky factor (every pivot > 0),
    column by column over the whole stack at once."""
    n, m, _ = M.shape
    L = np.zeros_like(M)
    ok = np.ones(n, dtype=bool)
    for j in range(m):
        pivot = M[:, j, j] - np.einsum("ik,ik->i", L[:, j, :j], L[:, j, :j])
        ok &= pivot > 0.0
        L[:, j, j] = np.sqrt(np.where(pivot > 0.0, pivot, 1.0))
        if j + 1 < m:
            L[:, j + 1:, j] = (M[:, j + 1:, j] - np.einsum("irk,ik->ir", L[:, j + 1:, :j], L[:, j, :j])) / L[:, j, j, None]
    return ok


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

