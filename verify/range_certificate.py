"""Stability proved for every stiffness of the range and every damping the law can reach.

The LMI check (:func:`fuzzimp.verify.checks.check_lmi`) certifies the loop at a few stiffness
points. This module proves the whole interval ``[K_lo, K_hi]`` of ``environment.stiffness_range``
together with the whole damping range, B(k) switching arbitrarily inside [B_min, B_max] (B_t
with fixed damping), for the nominal plant, by cutting the stiffness range into cells and
finding one quadratic Lyapunov function per cell. Two exact facts about the loop make the cells
few and their certificates free of any approximation margin:

1. **A is a polynomial in K_e.** K_e enters the contact step only through the contact torque
   ``K_e (θ − θ_e)`` that the plant's RK4 integrates and the sensor measures, so each entry of
   ``A(K_e)`` is a polynomial of low degree (2 for one RK4 substep). The degree is proved, not
   fitted (:func:`fuzzimp.design.model.linear.stiffness_polynomial`: the next derivative of the
   step graph is structurally zero), and the Taylor coefficients about the cell's centre give
   the polynomial exactly. On a cell, written in σ ∈ [-1, 1], its **Bernstein control points**
   (:func:`fuzzimp.certificate.bernstein_vertices`) are d + 1 matrices whose convex hull holds
   A(K_e) for every K_e in the cell; the first and last are the end matrices themselves.
2. **A lies on the segment between its two damping ends.** B enters only through the discrete
   admittance of eq. (20), whose entries are all (affine in B) / det(B) with one common
   det(B) = 1 + αhB/M + α²h²K/M; the step is affine in those entries (no two of them multiply),
   so A is affine in u = 1/det(B), which is monotone in B: every A(K_e, B), B in [B_min, B_max],
   is a convex combination of A(K_e, B_min) and A(K_e, B_max). Checked on each run at interior
   dampings (``damping_segment_residual``, to rounding); a structure that broke it would fail
   the check instead of being certified.

So every matrix the loop can have on a cell, at any stiffness in it and any damping, is in the
convex hull of the 2 (d + 1) vertices ``b_k(B_min), b_k(B_max)``. One P with
``b_kᵀ P b_k − ρ² P < 0`` at every vertex (the Schur form of that inequality is linear in the
matrix, hence it holds on the hull: :mod:`fuzzimp.verify.lmi`) proves ``V(x) = xᵀ P x`` falls at
every sample, whatever sequence of dampings the law produces and even if K_e wanders inside the
cell. A cell without a certificate is split in two (geometric middle) until every cell is
certified, a matrix with spectral radius >= 1 is found (the counterexample: the check fails with
it), or the solve budget is spent (the check fails, naming the uncovered cells). After the first
cell that fails for good, the remaining ones are tried once each without splitting (the check has
failed; its uncertified share is then an upper bound).

What it does not prove: the plant's tolerance box (the nominal plant only; the Monte Carlo and
the searched worst cases sample and search the box); loops whose A is not polynomial in K_e
(Coulomb friction or cosine gravity linearised: the check then fails as not proved); stiffness
changing between cells (one P per cell: a contact's surface keeps its stiffness); anything the
linearisation leaves out (saturation, loss of contact: the whole-press analysis of each run
covers those). The Lyapunov inequalities themselves are re-verified with numpy at the margin of
:mod:`fuzzimp.verify.lmi` and again, from verdict.json alone, by ``fimp certificate check``.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from fuzzimp.certificate import bernstein_vertices, polynomial_at
from fuzzimp.design.model.linear import (
    LINEAR_STATES,
    minimal_coordinates,
    spectral_radii,
    stiffness_cell,
    transition_matrices,
)
from fuzzimp.design.model.polynomial import BranchSwitch, NotPolynomial
from fuzzimp.design.model.loop import FIXED_DAMPING, PARAMETERS, loop_parameters, loop_structure
from fuzzimp.design.requirements import damping_extremes
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SolverFailure
from fuzzimp.verify.lmi import stability_certificate

__all__ = ["RangeCertificate", "certify_range", "FIRST_CELLS", "MAX_SOLVES", "MIN_CELL_WIDTH"]

FIRST_CELLS = 8  # the range is first cut into this many log-equal cells
MAX_SOLVES = 400  # SDP solves before the check stops and fails (about 0.05 s each)
MAX_CELLS = 2000  # cells evaluated (each one polynomial evaluation of the step graph per damping)
POINT_TEST_WIDTH = 0.05  # a failed cell narrower than this has its ends tried as points before a split
MIN_CELL_WIDTH = 1e-6  # a cell narrower than this (K_hi / K_lo - 1) is not split again
SCAN_POINTS = 65  # stiffnesses per uncertified cell searched for a spectral radius >= 1
SCAN_STIFFNESSES = 257  # stiffnesses of the range scanned for an unstable matrix before any cell
SCAN_DAMPINGS = 3  # dampings strictly between the ends in that scan
INTERIOR_DAMPINGS = 31  # dampings strictly inside the range searched for an unstable matrix
SWITCHING_WORD = 6  # damping sequences up to this length tried for an unstable switching cycle
SEGMENT_RTOL = 1e-9  # interior dampings must lie on the damping ends' segment to this
END_RTOL = 1e-9  # the polynomial must reproduce the loop's own A at 5 points of the cell to this


@dataclass
class RangeCertificate:
    """Outcome of :func:`certify_range` (``evidence()`` is what verdict.json records)."""

    stiffness_range: tuple[float, float]
    dampings: tuple[float, ...]
    degree: int | None
    cells: list[dict] = field(default_factory=list)  # certified, in stiffness order
    failed: list[dict] = field(default_factory=list)  # not certified, with why
    counterexample: dict | None = None
    segment_residual: float = 0.0
    solves: int = 0
    reason: str = ""
    wall_time: float = 0.0
    point_results: dict = field(default_factory=dict, repr=False)  # K_e -> certified as a point
    context: tuple = field(default=(), repr=False)  # (spec, structure) the cells are of

    @property
    def uncertified_share(self) -> float:
        """Share of the stiffness range (in log K_e) not covered by a certified cell."""
        lo, hi = self.stiffness_range
        if self.reason and not self.failed and not self.cells:
            return 1.0
        if hi <= lo:
            return 0.0 if self.cells and not self.failed else 1.0
        missing = sum(math.log(c["stiffness"][1] / c["stiffness"][0]) for c in self.failed)
        return min(1.0, missing / math.log(hi / lo))

    def evidence(self) -> dict:
        return {
            "method": "one common quadratic Lyapunov function per stiffness cell over the Bernstein control "
                      "points of A(K_e) (exact polynomial) at both damping ends (A is on their segment)",
            "proves": "every K_e in the range and every B(k) in [B_min, B_max], switching arbitrarily; nominal plant",
            "stiffness_range": list(self.stiffness_range), "dampings": list(self.dampings),
            "degree": self.degree, "cells": self.cells, "failed_cells": self.failed,
            "counterexample": self.counterexample, "damping_segment_residual": self.segment_residual,
            "solves": self.solves, "uncertified_share": self.uncertified_share, "wall_time": self.wall_time,
        }


def certify_range(spec: Spec) -> RangeCertificate:
    """Certify ``environment.stiffness_range`` × the law's damping range cell by cell (module docstring)."""
    start = time.perf_counter()
    lo, hi = (float(v) for v in spec.environment.stiffness_range)
    dampings = tuple(sorted(set(damping_extremes(spec))))
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    parameters = []
    for b in dampings:
        p = loop_parameters(spec)
        p[PARAMETERS["impedance_damping"]] = b
        parameters.append(p)
    out = RangeCertificate((lo, hi), dampings, None)
    out.context = (spec, structure)
    out.segment_residual = _damping_segment_residual(spec, structure, dampings, lo, hi)
    if not out.segment_residual <= SEGMENT_RTOL:
        out.reason = (f"not proved: A(K_e, B) at interior dampings is off the segment between B_min and B_max by "
                      f"{out.segment_residual:.3g} (relative), so the damping ends do not enclose the law's range")
        out.failed = [{"stiffness": [lo, hi], "reason": "damping range not enclosed"}]
        out.wall_time = time.perf_counter() - start
        return out

    out.counterexample = _scanned_counterexample(spec, structure, dampings, lo, hi)
    if out.counterexample is not None:  # an unstable matrix of the loop: no certificate can exist
        out.failed = [{"stiffness": [lo, hi], "reason": "not attempted: the loop is unstable in the range"}]
    edges = np.geomspace(lo, hi, FIRST_CELLS + 1) if hi > lo else np.array([lo, hi])
    todo = list(zip(edges[:-1].tolist(), edges[1:].tolist())) if out.counterexample is None else []
    if todo:
        todo[0], todo[-1] = (lo, todo[0][1]), (todo[-1][0], hi)  # the range's own end values, bit for bit
    _refine(out, parameters, todo)
    out.reason = out.reason or _conclusion(out)
    out.wall_time = time.perf_counter() - start
    return out


def _refine(out: RangeCertificate, parameters: list, todo: list[tuple[float, float]]) -> None:
    """Certify, split or give up on each cell in stiffness order (splits go to the front)."""
    evaluated = 0
    while todo:
        a, b = todo.pop(0)
        if out.counterexample is not None or out.solves >= MAX_SOLVES or evaluated >= MAX_CELLS:
            why = "not attempted: a counterexample was found" if out.counterexample else (
                f"not attempted: the budget of {MAX_SOLVES} SDP solves or {MAX_CELLS} cells was spent")
            out.failed.append({"stiffness": [a, b], "reason": why})
            continue
        evaluated += 1
        try:
            halves = _attempt(out, parameters, a, b)
        except NotPolynomial as exc:
            out.failed += [{"stiffness": [a, b], "reason": f"A is not a polynomial in K_e: {exc}"}] + [
                {"stiffness": [c, d], "reason": "not attempted: A is not a polynomial in K_e"} for c, d in todo]
            out.reason = (f"not proved: the contact loop's A is not a polynomial in K_e ({exc}; Coulomb friction "
                          "or cosine gravity, linearised, put K_e inside a tanh or a cosine), so no cell can "
                          "enclose it; exact_spectral_radius and lmi_common_lyapunov still judge the grid's points")
            return
        todo[:0] = halves


def _attempt(out: RangeCertificate, parameters: list, a: float, b: float) -> list[tuple[float, float]]:
    """One cell: certified (recorded), failed (recorded, diagnosed) or split (its halves returned)."""
    spec, structure = out.context
    # once one cell has failed for good the check fails: the rest are tried without refinement, so
    # the uncertified share reported is then an upper bound and a failing design fails fast
    splittable = b / a - 1.0 > MIN_CELL_WIDTH and not out.failed
    try:
        cell = _cell(spec, structure, parameters, out.dampings, a, b)
    except BranchSwitch as exc:  # a branch of the graph switches inside: narrower cells may decide it
        if splittable:
            return _halves(a, b)
        out.failed.append({"stiffness": [a, b], "reason": f"a branch of the loop switches here: {exc}"})
        return []
    out.degree = max(out.degree or 0, cell["degree"])
    unstable = _unstable_point(cell, (-1.0, 0.0, 1.0))
    if unstable is not None:
        out.counterexample = unstable
        out.failed.append({"stiffness": [a, b], "reason": "a matrix of the loop in this cell is unstable"})
        return []
    out.solves += 1
    try:
        cert = stability_certificate(list(cell["vertices"]))
    except SolverFailure as exc:
        cert, note = None, f"the SDP solver failed: {exc}"
    else:
        note = cert.reason
    if cert is not None and cert.feasible:
        out.cells.append(_record(cell, cert))
        return []
    narrow = b / a - 1.0 < POINT_TEST_WIDTH  # only then ask whether an end fails as a point
    if splittable and out.solves < MAX_SOLVES and not (
            narrow and _point_fails(out, parameters, a, b)):
        return _halves(a, b)
    if out.failed:  # the check has failed already: the first failure was searched for a counterexample
        out.failed.append({"stiffness": [a, b], "reason": f"no common quadratic Lyapunov function on the cell "
                                                          f"(not refined after the first failure): {note}"})
    else:
        out.failed.append(_diagnosed(cell, note, out))
    return []


def _conclusion(out: RangeCertificate) -> str:
    """The check's reason: the counterexample, or the first cell left uncertified ("" when proved)."""
    if not out.failed:
        return ""
    ce = out.counterexample
    if ce is not None:
        return (f"counterexample: spectral radius {ce['spectral_radius']:.9g} >= 1 at K_e = "
                f"{ce['env_stiffness']:.6g} N m/rad" + (f", {ce['where']}" if ce.get("where") else
                                                        f", B = {ce['damping']:.6g}"))
    first = out.failed[0]
    return (f"{len(out.failed)} cell(s) not certified, first K_e in [{first['stiffness'][0]:.6g}, "
            f"{first['stiffness'][1]:.6g}]: {first['reason']}")


def _scanned_counterexample(spec: Spec, structure, dampings, lo: float, hi: float) -> dict | None:
    """First, a cheap search for an unstable matrix of the loop: ``SCAN_STIFFNESSES`` log-spaced
    stiffnesses at the damping ends and ``SCAN_DAMPINGS`` dampings between them. The worst one
    with spectral radius >= 1, if any (then no cell can be certified)."""
    k = np.geomspace(lo, hi, SCAN_STIFFNESSES) if hi > lo else np.array([lo])
    b = np.linspace(dampings[0], dampings[-1], SCAN_DAMPINGS + 2) if len(dampings) == 2 else np.array(dampings)
    K, B = np.meshgrid(k, b, indexing="ij")
    radii = spectral_radii(transition_matrices(spec, K.ravel(), B.ravel(), structure=structure))
    i = int(np.argmax(radii))
    if not radii[i] >= 1.0:
        return None
    return {"env_stiffness": float(K.ravel()[i]), "damping": float(B.ravel()[i]), "spectral_radius": float(radii[i]),
            "where": f"B = {B.ravel()[i]:.6g}, found by the scan of {radii.size} points before the cells"}


def _halves(a: float, b: float) -> list[tuple[float, float]]:
    middle = math.sqrt(a * b)
    return [(a, middle), (middle, b)]


def _point_fails(out: RangeCertificate, parameters, a: float, b: float) -> bool:
    """Whether an end of the cell has no certificate even as a point (then no split can help)."""
    spec, structure = out.context
    for k in (a, b):
        if k not in out.point_results:
            try:
                cell = _cell(spec, structure, parameters, out.dampings, k, k)
                out.solves += 1
                out.point_results[k] = stability_certificate(list(cell["vertices"])).feasible
            except (NotPolynomial, SolverFailure):
                out.point_results[k] = False
        if not out.point_results[k]:
            return True
    return False


def _damping_segment_residual(spec: Spec, structure, dampings, lo: float, hi: float) -> float:
    """Largest relative distance of A at interior dampings from the ends' segment (0 with one damping)."""
    if len(dampings) < 2:
        return 0.0
    b = np.linspace(*dampings, 5)  # the ends and three between
    worst = 0.0
    for k in sorted({lo, math.sqrt(lo * hi), hi}):
        matrices = transition_matrices(spec, [k] * b.size, b, structure=structure)
        ends, inner = matrices[[0, -1]], matrices[1:-1]
        step = ends[1] - ends[0]
        scale = max(float(np.max(np.abs(ends))), 1e-300)
        for A in inner:
            lam = float(np.sum((A - ends[0]) * step) / max(np.sum(step * step), 1e-300))
            off = float(np.max(np.abs(A - ends[0] - lam * step))) / scale
            if not -SEGMENT_RTOL <= lam <= 1.0 + SEGMENT_RTOL:
                off = max(off, abs(lam - min(max(lam, 0.0), 1.0)))
            worst = max(worst, off)
    return worst


def _cell(spec: Spec, structure, parameters, dampings, a: float, b: float) -> dict:
    """The cell's polynomial in σ ∈ [-1, 1] per damping, its Bernstein vertices, in balanced coordinates."""
    coefficients = []
    for p, damping in zip(parameters, dampings):
        C = stiffness_cell(spec, structure, p, a, b)
        # The branches are decided at the centre's operating point: the loop's own matrices, each at
        # its own operating point, must agree at the ends and inside (else they differ: split)
        sigmas = np.array([-1.0, -0.5, 0.0, 0.5, 1.0]) if b > a else np.array([0.0])
        own = transition_matrices(spec, 0.5 * (a + b) + 0.5 * (b - a) * sigmas, np.full(sigmas.size, damping),
                                  structure=structure)
        for sigma, A in zip(sigmas, own):
            error = float(np.max(np.abs(polynomial_at(C, sigma) - A)))
            if not error <= END_RTOL * max(float(np.max(np.abs(A))), 1e-300):
                raise BranchSwitch(f"the loop's own A at K_e = {0.5 * (a + b) + 0.5 * (b - a) * sigma:.6g} differs from "
                                   f"the cell's polynomial by {error:.3g} (its linearisation takes other branches there)")
        coefficients.append(C)
    degree = max(C.shape[0] for C in coefficients) - 1
    coefficients = [np.concatenate([C, np.zeros((degree + 1 - C.shape[0], *C.shape[1:]))]) for C in coefficients]
    stacked = np.concatenate([bernstein_vertices(C) for C in coefficients])
    vertices, kept, scale = minimal_coordinates(stacked)
    reduced = [C[:, kept][:, :, kept] * (1.0 / scale)[None, :, None] * scale[None, None, :] for C in coefficients]
    return {"stiffness": [a, b], "dampings": list(dampings), "coefficients": reduced, "vertices": vertices,
            "kept": kept, "scale": scale, "degree": degree}


def _cell_radii(cell: dict, sigmas) -> np.ndarray:
    """ρ of the loop's own matrices (not hull vertices) in the cell, shape (dampings, sigmas)."""
    return np.array([spectral_radii(np.array([polynomial_at(C, sigma) for sigma in sigmas]))
                     for C in cell["coefficients"]])


def _unstable_point(cell: dict, sigmas, radii: np.ndarray | None = None) -> dict | None:
    """The least stable matrix of the loop itself in this cell at ``sigmas``, if its spectral radius
    is >= 1 (``radii``: :func:`_cell_radii` of those sigmas, when already computed)."""
    radii = _cell_radii(cell, sigmas) if radii is None else radii
    i, j = np.unravel_index(int(np.argmax(radii)), radii.shape)
    if not radii[i, j] >= 1.0:
        return None
    a, b = cell["stiffness"]
    return {"env_stiffness": 0.5 * (a + b) + float(sigmas[j]) * 0.5 * (b - a), "damping": cell["dampings"][i],
            "spectral_radius": float(radii[i, j])}


def _diagnosed(cell: dict, note: str, out: RangeCertificate) -> dict:
    """An uncertified cell, searched for a counterexample: a dense scan, then switching cycles."""
    a, b = cell["stiffness"]
    scan = np.linspace(-1.0, 1.0, SCAN_POINTS)
    radii = _cell_radii(cell, scan)
    unstable = _unstable_point(cell, scan, radii)
    record = {"stiffness": [a, b], "reason": f"no common quadratic Lyapunov function on the cell: {note}",
              "max_spectral_radius_scanned": float(np.max(radii))}
    if unstable is None and len(cell["dampings"]) == 2:  # dampings inside the range, the loop's own matrices
        unstable = _unstable_inside(out, cell)
    if unstable is not None:
        out.counterexample = unstable
        return record
    if len(cell["coefficients"]) == 2:  # a damping sequence that diverges: a switching counterexample
        ends = [polynomial_at(C, 0.0) for C in cell["coefficients"]]
        k = 0.5 * (a + b)
        for length in range(2, SWITCHING_WORD + 1):
            for word in itertools.product((0, 1), repeat=length):
                if len(set(word)) < 2:
                    continue
                product = np.eye(ends[0].shape[0])
                for index in word:
                    product = ends[index] @ product
                growth = float(np.max(np.abs(np.linalg.eigvals(product)))) ** (1.0 / length)
                if growth >= 1.0:
                    sequence = ", ".join(f"{cell['dampings'][i]:.4g}" for i in word)
                    out.counterexample = {"env_stiffness": k, "damping": None, "spectral_radius": growth,
                                          "where": f"damping repeated in the cycle ({sequence}) grows by "
                                                   f"{growth:.9g} per sample"}
                    return record
    record["reason"] += (f"; no counterexample found (largest spectral radius at {SCAN_POINTS} stiffnesses of the "
                         f"cell {record['max_spectral_radius_scanned']:.9g}, no unstable damping cycle up to "
                         f"{SWITCHING_WORD} samples)")
    return record


def _unstable_inside(out: RangeCertificate, cell: dict) -> dict | None:
    """The least stable of the loop's matrices at dampings between the ends (ρ is not convex along
    the segment), at the cell's ends and middle; a counterexample if one has ρ >= 1."""
    a, b = cell["stiffness"]
    dampings = np.linspace(*cell["dampings"], INTERIOR_DAMPINGS + 2)[1:-1]
    spec, structure = out.context
    worst = None
    for k in sorted({a, math.sqrt(a * b), b}):
        radii = spectral_radii(transition_matrices(spec, [k] * dampings.size, dampings, structure=structure))
        i = int(np.argmax(radii))
        if radii[i] >= 1.0 and (worst is None or radii[i] > worst["spectral_radius"]):
            worst = {"env_stiffness": k, "damping": float(dampings[i]), "spectral_radius": float(radii[i])}
    return worst


def _record(cell: dict, cert) -> dict:
    """What verdict.json keeps of a certified cell: enough for ``fimp certificate check`` to re-verify it."""
    return {
        "stiffness": cell["stiffness"], "dampings": cell["dampings"], "coefficients": cell["coefficients"],
        "states": [LINEAR_STATES[i] for i in cell["kept"]], "state_scaling": cell["scale"],
        "P": cert.P, "decay_rate": cert.decay_rate, "margin": cert.margin,
    }
