"""Stability proved for every stiffness of the range, every damping the law can reach and every
plant of the tolerance box.

The LMI check (:func:`fuzzimp.verify.checks.check_lmi`) certifies the loop at a few stiffness
points. This module proves the whole box: ``[K_lo, K_hi]`` of ``environment.stiffness_range``
× every plant factor of ``[uncertainty]`` in [1 - t, 1 + t] (J, b, K_T with K_em, R, L), with
B(k) switching arbitrarily inside [B_min, B_max] (B_t with fixed damping), by cutting the box
into cells and finding one quadratic Lyapunov function per cell. Two exact facts about the loop
make the cells few and their certificates free of any approximation margin:

1. **A is a polynomial on a cell.** K_e enters the contact step only through the contact torque
   ``K_e (θ − θ_e)`` that the plant's RK4 integrates and the sensor measures; b, K_T, K_em and
   R multiply states; J and L only divide (``(K_T i − b ω − T)/J``, ``(U − R i − K_em ω)/L``),
   so in 1/J and 1/L, whose boxes are the boxes of J and L, the step is polynomial too. Each
   entry of A is then an exact polynomial in the cell's coordinates σ ∈ [-1, 1]^m (degree 2 in
   K_e and 4 in each plant factor for one RK4 substep), computed by running the step graph's
   instructions on polynomials (:func:`fuzzimp.design.model.linear.box_cell`), nothing fitted,
   and checked against the loop's own A at 20 points of the cell. Its tensor-product
   **Bernstein control points** (:func:`fuzzimp.certificate.bernstein_tensor`) are matrices whose
   convex hull holds A at every point of the cell; the corners are A at the cell's corners.
2. **A lies on the segment between its two damping ends.** B enters only through the discrete
   admittance of eq. (20), whose entries are all (affine in B) / det(B) with one common
   det(B) = 1 + αhB/M + α²h²K/M; the step is affine in those entries (no two of them multiply),
   so A is affine in u = 1/det(B), which is monotone in B: every A(K_e, B), B in [B_min, B_max],
   is a convex combination of A(K_e, B_min) and A(K_e, B_max). Checked on each run at interior
   dampings (``damping_segment_residual``, to rounding); a structure that broke it would fail
   the check instead of being certified.

So every matrix the loop can have on a cell is in the convex hull of the control points of both
damping ends. One P with ``b_kᵀ P b_k − ρ² P < 0`` at every control point (the Schur form of that
inequality is linear in the matrix, hence it holds on the hull: :mod:`fuzzimp.verify.lmi`) proves
``V(x) = xᵀ P x`` falls at every sample, whatever sequence of dampings the law produces and even if
K_e wanders inside the cell. The P's of the last SDPs are tried first; then the SDP is solved on
the cell's 16 corners of largest spectral radius with the 16 control points that bound the last
certified cell's P most (an SDP's cost grows with its number of matrices), and the P it returns is checked at every control point (thousands with five plant factors); the
worst violators join the SDP until all pass. A cell without a certificate is split in two: at its geometric middle in K_e,
or, when it is already narrow and the box fails even at one of its end stiffnesses (or, proving
stability alone, when it is narrower than ``PLANT_SPLIT_WIDTH``), at the middle of the plant factor
along which A changes most; until every cell is certified, a matrix with
spectral radius >= 1 is found (the counterexample: the check fails with it), or the solve budget is
spent (the check fails, naming the uncovered cells). After the first cell that fails for good, the
remaining ones are tried once each without splitting (the check has failed; its uncertified share
is then an upper bound).

With several RK4 substeps A's degree grows by 4 per substep in every plant factor; past
``MAX_MONOMIALS`` a box's cells are certified through the sample's stages instead
(:mod:`fuzzimp.verify.lifted`: the controller's sample with the first substep, then each later
substep, one quadratic form per stage), whose polynomials are of one substep's degree.

What it does not prove: loops whose A is not polynomial on a cell (Coulomb friction or cosine
gravity linearised: the check then fails as not proved); plant parameters changing while the axis
runs (each cell has its own P; the plant is one point of the box) or stiffness changing between
cells; anything the linearisation leaves out (saturation, loss of contact: the whole-press
analysis of each run covers those). The Lyapunov inequalities themselves are re-verified with
numpy at the margin of :mod:`fuzzimp.verify.lmi` and again, from verdict.json alone, by ``fimp
certificate check``.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fuzzimp.certificate import (LIFTED_INPUT, axis_map, bernstein_tensor, covered, lifted_coordinates, lifted_reduced,
                                 lifted_selection,
                                 lifted_values,
                                 polynomial_product, polynomial_values, reduced, substituted)
from fuzzimp.design.model.linear import (
    LINEAR_STATES,
    box_cell,
    box_column,
    box_point,
    lifted_cell,
    RECIPROCAL_FACTORS,
    minimal_coordinates,
    operating_point,
    spectral_radii,
    transition_matrices,
)
from fuzzimp.design.model.polynomial import BranchSwitch, NotPolynomial
from fuzzimp.design.model.loop import FIXED_DAMPING, PARAMETERS, loop_parameters, loop_structure
from fuzzimp.design.requirements import PLANT_TOLERANCES, damping_extremes, decay_limit
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SolverFailure
from fuzzimp.textfile import read_json
from fuzzimp.verify.lifted import lifted_certificate, lifted_tops
from fuzzimp.verify.lmi import STABILITY_RHO_GAP, stability_certificate

__all__ = ["RangeCertificate", "certificate_key", "certify_range", "FIRST_CELLS", "MAX_SOLVES", "MIN_CELL_WIDTH"]

STABILITY_RATE = 1.0 - STABILITY_RHO_GAP  # the ρ a cell proves where the decay requirement is looser or unprovable
FIRST_CELLS = 8  # the stiffness range is first cut into this many log-equal cells (each the whole plant box)
MAX_SOLVES = 1200  # SDP solves before the check stops and fails (the shipped fuzzy design's box needs ~1,000)
DECAY_SOLVES = 400  # after this many solves new cells seek stability alone (the rest is left for it)
MAX_CELLS = 2000  # cells evaluated (each one polynomial evaluation of the step graph per damping)
GROWTH = 1.3  # a cell after a certified one is first tried this much wider (in log K_e) than it
RECENT_PS = 4  # P's of the last SDPs tried on a cell before its own SDP (each a check at every control point)
FIRST_POINTS = 16  # a cell's first SDP is on this many of its corners, those of the largest spectral radius,
CARRIED_POINTS = 16  # and the control points that bound the last certified cell's P most (same piece)
MAX_ROUNDS = 12  # SDP solves per cell: those corners, then the worst control points that P fails joining
ADDED_PER_ROUND = 16  # control points added to the SDP after a round whose P fails some
# through the stages, each substep point is one inequality per later substep (10 x 10 cones: the SDP's
# cost): a cell's first SDP is on the substep's 4 corners of largest spectral radius (with 16 of H's),
# 8 of its worst points join after a round. Measured once each on the designed harmonic-drive box:
# 16 / 16 264 s (18 cells, 78 solves), 4 / 4 138 s, 2 / 2 120 s, 1 / 4 156 s, 4 / 8 104 s (11, 43)
SUBSTEP_FIRST_POINTS = 4
# a lifted cell's SDP first asks for forms affine in the stage (Q_j = E'PE + (n - j) D: two inequalities per
# substep point, not n - 1), then, if they have none, for free ones (measured once each: the example's own box
# 85 s -> 40 s, 10 cells either way; the designed one 104 -> 102 s; affine alone left 0.4 % of it unproved)
AFFINE_FIRST = True
SUBSTEP_ADDED_PER_ROUND = 8
POINT_TEST_WIDTH = 0.05  # a failed cell narrower than this (in K_e) has its ends tried as points before a split
BOX_POINT_WIDTH = 0.1  # and narrower than this, its ends with the cell's plant box (else it is cut along K_e)
# a cell proving stability alone narrower than this is cut along the plant box without that test: on
# the shipped fuzzy design's box (K_e up to 100) cuts along K_e alone went on down to 0.06 % wide
# cells of the whole box (418 cells, 1,035 solves), cuts of the box below 1-3 % take 201-216 cells
# and 579-631 solves (the same decay share), below 5 % 245 and 669; below 10 % the box is cut where
# K_e is what matters and the budget is spent (docs/verify.md; measured once each, not a benchmark)
PLANT_SPLIT_WIDTH = 0.02
MIN_CELL_WIDTH = 1e-6  # a cell narrower than this (K_hi / K_lo - 1) is not split again along K_e
MIN_FACTOR_WIDTH = 1e-4  # nor a plant factor's interval narrower than this
PROGRESS_EVERY = 2.0  # seconds between certify_range's progress texts
HOLD_CHUNK = 1024  # control points per Cholesky batch when a P is checked on a cell (it stops at a failing batch)
SCAN_POINTS = 65  # stiffnesses per uncertified cell searched for a spectral radius >= 1
SCAN_STIFFNESSES = 257  # stiffnesses of the range scanned (nominal plant) for an unstable matrix before any cell
SCAN_CORNER_STIFFNESSES = 33  # stiffnesses scanned at every corner of the tolerance box
SCAN_DAMPINGS = 3  # dampings strictly between the ends in that scan
INTERIOR_DAMPINGS = 31  # dampings strictly inside the range searched for an unstable matrix
SWITCHING_WORD = 6  # damping sequences up to this length tried for an unstable switching cycle
SEGMENT_RTOL = 1e-9  # interior dampings must lie on the damping ends' segment to this
SOLVER_FAILED = "the SDP solver failed"  # a cell's reason when Clarabel itself failed (not refined)
END_RTOL = 1e-9  # the polynomial must reproduce the loop's own A at 20 points of the cell to this
MAX_MONOMIALS = 60_000  # monomials of A's polynomial over a cell the box certificate takes on (one substep,
# five factors: 3 x 5^5 = 9,375; two substeps would be 5 x 9^5 = 295,245, a third of a GB per damping);
# beyond, the cells are certified through the sample's stages (verify.lifted), of one substep's degree,
MAX_LIFTED_SUBSTEPS = 16  # up to this many substeps (each SDP holds one form per substep: 8 take ~2 min)


@dataclass
class RangeCertificate:
    """Outcome of :func:`certify_range` (``evidence()`` is what verdict.json records)."""

    stiffness_range: tuple[float, float]
    dampings: tuple[float, ...]
    degree: list[int] | None  # per coordinate (K_e, then each plant factor), the largest of the cells
    plant_box: tuple[tuple[str, float, float], ...] = ()  # (field, 1 - t, 1 + t) of each factor with a tolerance
    rate: float = STABILITY_RATE  # the ρ a cell proves where it can: ρ(A) < rate (certificate_rate)
    cells: list[dict] = field(default_factory=list)  # certified
    failed: list[dict] = field(default_factory=list)  # not certified, with why
    counterexample: dict | None = None
    segment_residual: float = 0.0
    solves: int = 0
    reason: str = ""
    wall_time: float = 0.0
    hints_reused: bool = False  # the cells and P's of an earlier run of the spec, every inequality re-verified
    first_cells: str = "log-equal"  # or "another loop's": the first cut the refinement started from
    pieces: list[dict] = field(default_factory=list, repr=False)  # {"home": _Box, "coefficients": [C per damping]}
    point_results: dict = field(default_factory=dict, repr=False)  # (K_e, plant box) -> certified at that K_e
    recent: dict = field(default_factory=dict, repr=False)  # piece index -> the last SDPs' P's (tried first)
    active: dict = field(default_factory=dict, repr=False)  # piece index -> control points of its last certified SDP
    failing: dict = field(default_factory=dict, repr=False)  # piece index -> where its last SDP's P failed most
    inherited: int = 0  # cells certified by a P of a neighbour or parent cell, without an SDP
    context: tuple = field(default=(), repr=False)  # (spec, structure) the cells are of
    progress: Any = field(default=None, repr=False)  # certify_range's progress callable
    said: float = field(default=0.0, repr=False)  # when it was last called (perf_counter)
    substeps: int = 1  # RK4 substeps per sample
    lifted: bool = False  # the box's cells are certified through the substeps (verify.lifted): A's polynomial is too big

    def tell(self, text: str | None = None) -> None:
        """``text`` (by default the cells so far and the share of the box they cover) to
        ``progress``, at most every ``PROGRESS_EVERY`` seconds."""
        now = time.perf_counter()
        if self.progress is None or now - self.said < PROGRESS_EVERY:
            return
        self.said = now
        if text is None:
            covered = min(1.0, math.fsum(self.share(c) for c in self.cells))
            text = (f"range certificate: {len(self.cells)} cells certified, {covered:.0%} of the "
                    f"{'stiffness range x tolerance box' if self.plant_box else 'stiffness range'}, "
                    f"{self.solves} SDP solves")
        self.progress(text)

    def share(self, cell: dict) -> float:
        """A cell's share of the whole box: of log K_e times each plant factor's interval."""
        lo, hi = self.stiffness_range
        a, b = cell["stiffness"]
        out = math.log(b / a) / math.log(hi / lo) if hi > lo else 1.0
        for name, f_lo, f_hi in self.plant_box:
            c_lo, c_hi = cell["plant_box"][name]
            out *= (c_hi - c_lo) / (f_hi - f_lo)
        return out

    @property
    def decay_share(self) -> float:
        """Share of the box covered by cells that prove the decay requirement (``rate``), not only
        stability: exactly 1 when the cells cover the box and every one proves it (a sum of their
        shares would round to 0.9999999999999999)."""
        decayed = [c for c in self.cells if c["decay_rate"] <= self.rate]
        if decayed and len(decayed) == len(self.cells) and not self.failed:
            return 1.0
        return min(1.0, math.fsum(self.share(c) for c in decayed))

    @property
    def uncertified_share(self) -> float:
        """Share of the box (log K_e × the tolerance box) not covered by a certified cell."""
        if not self.failed:
            return 0.0 if self.cells else 1.0
        if not self.cells:
            return 1.0
        return min(1.0, math.fsum(self.share(c) for c in self.failed))

    def evidence(self) -> dict:
        return {
            "method": "one common quadratic Lyapunov function per cell of the stiffness range x tolerance box, "
                      "over the Bernstein control points of A (exact polynomial in K_e, b, K_T, R, 1/J, 1/L) at "
                      "both damping ends (A is on their segment)" + (
                          f"; through the sample's stages (A = E S^{self.substeps} G: the controller's stage G and "
                          "one RK4 substep S, each over its own control points, with one quadratic form per "
                          "stage) where A's polynomial over the box is too large" if self.lifted else ""),
            "proves": ("stability (V(x) = x'Px falls at every sample) for " + (
                "every K_e in the range, every plant in the tolerance box and every B(k) in [B_min, B_max], "
                "switching arbitrarily" if self.plant_box else
                "every K_e in the range and every B(k) in [B_min, B_max], switching arbitrarily; nominal plant "
                "(no tolerance box)") + f"; on the share decay_share of it, by rho = {self.rate:.12g} or more per "
                "sample (the decay requirement; each cell's decay_rate says which)"),
            "rate": self.rate, "decay_share": self.decay_share, "substeps": self.substeps,
            "lifted": self.lifted,
            "stiffness_range": list(self.stiffness_range), "dampings": list(self.dampings),
            "plant_box": {name: [lo, hi] for name, lo, hi in self.plant_box},
            "degree": self.degree, "axes": _axes(self.plant_box), "states": list(LINEAR_STATES),
            "pieces": [_piece_record(piece) for piece in self.pieces],
            "cells": self.cells, "failed_cells": self.failed,
            "counterexample": self.counterexample, "damping_segment_residual": self.segment_residual,
            "solves": self.solves, "inherited": self.inherited,
            "first_cells": self.first_cells, "uncertified_share": self.uncertified_share, "wall_time": self.wall_time,
        }


@dataclass(frozen=True)
class _Box:
    """A cell: a stiffness interval and a plant sub-box ((field, lo, hi) per factor)."""

    a: float
    b: float
    factors: tuple[tuple[str, float, float], ...]
    rate: float | None = None  # the ρ to prove on it: STABILITY_RATE after a fallback; None, decided by _cell

    def record(self) -> dict:
        return {"stiffness": [self.a, self.b], "plant_box": {n: [lo, hi] for n, lo, hi in self.factors}}


def plant_box(spec: Spec) -> tuple[tuple[str, float, float], ...]:
    """(field, 1 - t, 1 + t) of every ``[uncertainty]`` factor with a tolerance t > 0, in
    :data:`~fuzzimp.design.requirements.PLANT_TOLERANCES` order."""
    u = spec.uncertainty
    return tuple((f, 1.0 - float(getattr(u, f)), 1.0 + float(getattr(u, f)))
                 for f in PLANT_TOLERANCES if getattr(u, f) > 0)


def certificate_rate(spec: Spec) -> float:
    """The ρ the range certificate proves in every cell: the spec's decay requirement
    ``exp(-verify.min_decay_rate T_s)`` (:func:`~fuzzimp.design.requirements.decay_limit`), or the
    stability rate :data:`STABILITY_RATE` where that requirement is looser."""
    return min(decay_limit(spec), STABILITY_RATE)


def certify_range(spec: Spec, progress=None) -> RangeCertificate:
    """Certify the stiffness range × the tolerance box × the law's damping range cell by cell
    (module docstring). ``progress``, if given, receives a short text at most every
    ``PROGRESS_EVERY`` seconds while cells are certified (a five-factor box takes about a minute):
    the cells certified so far and the share of the box they cover."""
    start = time.perf_counter()
    lo, hi = (float(v) for v in spec.environment.stiffness_range)
    dampings = tuple(sorted(set(damping_extremes(spec))))
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    parameters = []
    for b in dampings:
        p = loop_parameters(spec)
        p[PARAMETERS["impedance_damping"]] = b
        parameters.append(p)
    box = plant_box(spec) if spec.verify.box_certificate else ()
    out = RangeCertificate((lo, hi), dampings, None, box, rate=certificate_rate(spec))
    out.context = (spec, structure)
    out.progress, out.said = progress, start  # (the first text after PROGRESS_EVERY seconds of work)
    out.segment_residual = _damping_segment_residual(spec, structure, dampings, lo, hi)
    if not out.segment_residual <= SEGMENT_RTOL:
        out.reason = (f"not proved: A(K_e, B) at interior dampings is off the segment between B_min and B_max by "
                      f"{out.segment_residual:.3g} (relative), so the damping ends do not enclose the law's range")
        out.failed = [{**_Box(lo, hi, box).record(), "reason": "damping range not enclosed"}]
        out.wall_time = time.perf_counter() - start
        return out

    out.substeps = structure.substeps
    monomials = (2 * structure.substeps + 1) * (4 * structure.substeps + 1) ** len(box)
    # each RK4 substep raises A's degree by 4 in each plant factor: past MAX_MONOMIALS the box's cells
    # are certified through the substeps (verify.lifted), whose stages are of one substep's degree
    out.lifted = bool(box) and monomials > MAX_MONOMIALS
    if out.lifted:  # its cells take G's control points at the damping ends: G must be on their segment too
        out.segment_residual = max(out.segment_residual,
                                   _damping_segment_residual(spec, structure, dampings, lo, hi, stage=True))
        if not out.segment_residual <= SEGMENT_RTOL:
            out.reason = (f"not proved: the controller's stage G(K_e, B) at interior dampings is off the segment "
                          f"between B_min and B_max by {out.segment_residual:.3g} (relative), so the damping ends do "
                          "not enclose the law's range")
            out.failed = [{**_Box(lo, hi, box).record(), "reason": "damping range not enclosed"}]
            out.wall_time = time.perf_counter() - start
            return out
    out.counterexample = _scanned_counterexample(spec, structure, dampings, lo, hi, box, out.rate)
    if out.counterexample is not None:  # an unstable matrix of the loop: no certificate can exist
        out.failed = [{**_Box(lo, hi, box).record(), "reason": "not attempted: the loop is unstable in the box"}]
    elif out.lifted and structure.substeps > MAX_LIFTED_SUBSTEPS:  # each SDP would hold n - 1 forms
        out.reason = (f"not proved: with {structure.substeps} RK4 substeps the box is proved through the sample's "
                      f"stages, whose SDPs hold one 10 x 10 form per substep and grow with them (at most "
                      f"{MAX_LIFTED_SUBSTEPS} are taken on: 8 take about 2 minutes here); lower controller.substeps, "
                      "or set verify.box_certificate = false to prove the nominal plant (the box is then sampled "
                      "and searched)")
        out.failed = [{**_Box(lo, hi, box).record(), "reason": "too many substeps for the stages' SDPs"}]
        out.wall_time = time.perf_counter() - start
        return out
    if out.counterexample is None:
        try:  # A on the whole box, one polynomial if no branch switches there (each cell re-expresses it)
            out.pieces.append(_piece(spec, structure, parameters, _Box(lo, hi, box), out.lifted))
        except BranchSwitch:
            pass  # the cells make their own pieces
        except NotPolynomial as exc:
            out.failed = [{**_Box(lo, hi, box).record(), "reason": f"A is not a polynomial on the box: {exc}"}]
            out.reason = _not_polynomial(exc)
            out.wall_time = time.perf_counter() - start
            return out
    edges = np.geomspace(lo, hi, FIRST_CELLS + 1) if hi > lo else np.array([lo, hi])
    todo = [_Box(a, b, box) for a, b in zip(edges[:-1].tolist(), edges[1:].tolist())] \
        if out.counterexample is None else []
    if todo:  # the range's own end values, bit for bit
        todo[0], todo[-1] = _Box(lo, todo[0].b, box), _Box(todo[-1].a, hi, box)
        if len(todo) == 1:
            todo = [_Box(lo, hi, box)]
    if todo:
        _replayed_or_refined(spec, out, parameters, todo)
    out.reason = out.reason or _conclusion(out)
    out.wall_time = time.perf_counter() - start
    return out


# ----------------------------------------------------------------------------- hints of an earlier run
#
# The SDPs only search for P; the proof is the numpy check of each P at every control point. So the
# cells and P's of an earlier run of the same loop (certificate_key) are kept on disk as hints: a later run
# recomputes the polynomial, every cell's control points and every inequality, and only if all of
# them hold on cells covering the box (they did when stored) takes them without solving an SDP;
# otherwise it refines from scratch. The evidence says which ("hints_reused").

HINT_VERSION = 1


def _hint_dir() -> Path:
    from fuzzimp.design.simulation.native import cache_dir

    return cache_dir() / "range-certificates"


def _hint_path(spec: Spec) -> Path:
    return _hint_dir() / f"{certificate_key(spec)}.json"


def certificate_key(spec: Spec) -> str:
    """A key of everything the certificate depends on: the loop's parameters and structure,
    its operating point, the ranges and the box (not the grid, the goals or the scenario's length:
    runs that differ only there share their hints). A key too coarse would only cost time: a hint
    is re-verified, never trusted."""
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=float(spec.environment.stiffness_range[1]))
    x, r = operating_point(spec, 1.0)
    what = json.dumps({"version": HINT_VERSION, "parameters": loop_parameters(spec).tolist(),
                       "structure": repr(structure), "operating_point": [x.tolist(), r.tolist()],
                       "dampings": sorted(set(damping_extremes(spec))),
                       "range": list(spec.environment.stiffness_range), "rate": certificate_rate(spec),
                       "box": plant_box(spec) if spec.verify.box_certificate else []}, sort_keys=True)
    return hashlib.sha256(what.encode()).hexdigest()[:32]


def _replayed_or_refined(spec: Spec, out: RangeCertificate, parameters: list, todo: list) -> None:
    """The cells from the cache or refined from ``todo``. By default only a fresh run's own record
    is replayed (to the bit: :func:`_replayed`); with ``compute.certificate_hints`` any hint of the
    loop, and a near loop's cells as the first cut (both change which cells are recorded)."""
    hinted = spec.compute.certificate_hints
    hint = _load_hint(spec)
    if hint is not None and not (hinted or (hint.get("fresh") is True and hint.get("method") == _method())):
        hint = None
    if hint is not None and _replayed(out, parameters, hint):
        return
    if hint is not None:
        _reset(out)  # a replay that failed part-way leaves no piece or cell behind
    cut = _partition_of_another(out, _loop_signature(spec)) if hinted else None
    if cut is not None:
        todo, out.first_cells = cut, "another loop's"
    _refine(out, parameters, todo)
    if not out.failed:
        _store_hint(spec, out, fresh=out.first_cells == "log-equal")


def _method() -> str:
    """What a fresh run's record depends on besides its spec: the code that finds and records the
    cells and its tunables as they are now (a test may change one), so a hint of another version
    or setting is never replayed as this one's fresh record."""
    digest = hashlib.sha256(_source_digest().encode())
    for module in _method_modules():
        digest.update(repr(sorted((k, v) for k, v in vars(module).items()
                                  if k.isupper() and isinstance(v, (bool, int, float, str)))).encode())
    return digest.hexdigest()[:32]


def _method_modules() -> list:
    from fuzzimp import certificate
    from fuzzimp.design.model import linear, polynomial
    from fuzzimp.verify import lifted, lmi

    return [sys.modules[__name__], lifted, lmi, linear, polynomial, certificate]


@functools.cache
def _source_digest() -> str:
    """The version and the source of :func:`_method_modules` (read once: it does not change while
    the process runs)."""
    import inspect

    from fuzzimp.version import __version__

    digest = hashlib.sha256(__version__.encode())
    for module in _method_modules():
        digest.update(inspect.getsource(module).encode())
    return digest.hexdigest()


def _load_hint(spec: Spec) -> dict | None:
    try:
        hint = read_json(_hint_path(spec))  # bounded; any refusal (a ValueError) is a cache miss
        return hint if hint.get("version") == HINT_VERSION and isinstance(hint.get("cells"), list) else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _reset(out: RangeCertificate) -> None:
    """The certificate's search state as a fresh run starts it."""
    out.cells, out.failed, out.pieces, out.solves, out.inherited = [], [], [], 0, 0
    out.point_results, out.recent, out.active, out.failing = {}, {}, {}, {}
    out.hints_reused, out.degree = False, None


def _hinted_boxes(out: RangeCertificate, cells: list, cover: bool = True) -> list[_Box] | None:
    """A hint's cells as boxes of this certificate's plant factors, if they cover its whole box (a
    hint is a file in a cache: it must still cover the box; ``cover=False``: any boxes); else None."""
    boxes = [_Box(float(c["stiffness"][0]), float(c["stiffness"][1]),
                  tuple((n, float(c["plant_box"][n][0]), float(c["plant_box"][n][1])) for n, _, _ in out.plant_box
                        if cover or n in c["plant_box"]))  # (a piece's home may be a nominal point's)
             for c in cells]
    whole = [out.stiffness_range] + [(lo, hi) for _, lo, hi in out.plant_box]
    if not cover:
        return boxes
    return boxes if covered([[(c.a, c.b)] + [(lo, hi) for _, lo, hi in c.factors] for c in boxes], whole)[0] else None


# Another loop's cells are a first cut only if it is this one's near neighbour: every loop parameter
# and damping end within this fraction of this loop's. Measured once each on the fuzzy box: the
# shipped fuzzy design's cells cut a design 11 % off it in B_t from 604 solves to 483 (70 -> 53 s),
# but took the designed-widths design (K_i 90 % off, M 23 times) from 371 solves to 542 (49 -> 75 s).
NEARBY_LOOP = 0.25


def _loop_signature(spec: Spec) -> list[float]:
    """What a hint's loop is compared by: the loop parameters and the damping ends."""
    return loop_parameters(spec).tolist() + sorted(set(damping_extremes(spec)))


def nearby(a: list[float], b: list[float], fraction: float = NEARBY_LOOP) -> bool:
    """Whether every entry of two loop signatures differs by at most ``fraction`` of the larger.

    Examples
    --------
    >>> nearby([1.0, 0.0, 100.0], [1.2, 0.0, 90.0]), nearby([1.0, 0.0], [1.0, 0.01]), nearby([1.0], [1.0, 2.0])
    (True, False, False)
    """
    if len(a) != len(b):
        return False
    return all(abs(x - y) <= fraction * max(abs(x), abs(y)) for x, y in zip(a, b))


def _partition_of_another(out: RangeCertificate, signature: list[float]) -> list[_Box] | None:
    """The cells of the newest hint over exactly this range and box, left by a nearby loop
    (:func:`nearby`), as boxes."""
    try:
        files = sorted(_hint_dir().glob("*.json"), key=lambda f: f.stat().st_mtime)
        for path in reversed(files[-32:]):
            hint = read_json(path)
            if not nearby(hint.get("loop") or [], signature):
                continue
            if hint.get("range") == list(out.stiffness_range) and hint.get("box") == [list(b) for b in out.plant_box]:
                boxes = _hinted_boxes(out, hint["cells"])
                if boxes is not None:
                    return boxes
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError):
        pass
    return None


def _store_hint(spec: Spec, out: RangeCertificate, fresh: bool) -> None:
    """Keep the certified cells' bounds and P's, the homes of their pieces in order and what the run
    counted (written whole or not at all; a failure is ignored: a hint only saves time). ``fresh``:
    the run started from log-equal cells and no hint, so its record is the one any run writes."""
    cells = [{"stiffness": c["stiffness"], "plant_box": c["plant_box"], "states": c["states"],
              "P": np.asarray(c["P"]).tolist(), "decay_rate": c["decay_rate"], "margin": c["margin"],
              **({"Q": [np.asarray(q).tolist() for q in c["Q"]]} if c.get("lifted") else {})}
             for c in out.cells]
    try:
        path = _hint_path(spec)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"version": HINT_VERSION, "range": list(out.stiffness_range),
                                   "box": [list(b) for b in out.plant_box], "loop": _loop_signature(spec),
                                   "fresh": fresh, "method": _method(), "solves": out.solves,
                                   "inherited": out.inherited,
                                   "homes": [p["home"].record() for p in out.pieces],
                                   "cells": cells}), "utf-8")
        os.replace(tmp, path)
    except OSError:
        pass


@dataclass(frozen=True)
class _Hinted:
    """A P of an earlier run, re-verified here (what :func:`_record` reads of a certificate)."""

    P: np.ndarray
    decay_rate: float
    margin: float
    Q: tuple | None = None  # a lifted cell's stage forms


def _replayed(out: RangeCertificate, parameters, whole: dict) -> bool:
    """Whether every hinted cell is certified here by its hinted P (then they are ``out.cells``).
    A fresh run's hint is replayed as that run: its pieces' homes first, in its order (so every
    cell takes the piece it took), its P's recorded as it recorded them, its counts kept."""
    hint = whole["cells"]
    memo = whole.get("fresh") is True
    try:
        cells = _hinted_boxes(out, hint)
        if cells is None:
            return False
        if memo:
            spec, structure = out.context
            homes = _hinted_boxes(out, whole["homes"], cover=False)
            out.pieces = [_piece(spec, structure, parameters, home, out.lifted and bool(home.factors))
                          for home in homes]
        certified = []
        for record, cell_box in zip(hint, cells):
            out.tell(f"range certificate: re-verifying an earlier run's cells, {len(certified)} of {len(cells)}")
            cell = _cell(out, parameters, cell_box)
            if [LINEAR_STATES[i] for i in cell["kept"]] != list(record["states"]):
                return False
            P = np.array(record["P"], float)
            rho, margin = float(record["decay_rate"]), float(record["margin"])
            if P.shape != (cell["kept"].size,) * 2 or not np.all(np.isfinite(P)) or not 0.0 <= rho < 1.0:
                return False
            as_recorded = P
            P = 0.5 * (P + P.T)
            eigs = np.linalg.eigvalsh(P)
            if not (eigs[-1] > 0 and eigs[0] / eigs[-1] > margin):
                return False
            P = P / eigs[-1]
            if cell.get("lifted"):
                Q = [np.array(q, float) / eigs[-1] for q in record["Q"]]
                if len(Q) != cell["substeps"] - 1 or any(q.shape != (P.shape[0] + 1,) * 2 or not np.all(np.isfinite(q))
                                                     for q in Q):
                    return False
                hinted = _Hinted(P, rho, margin, tuple(0.5 * (q + q.T) for q in Q))
                if not _lifted_holds(cell, hinted):
                    return False
                if memo:
                    hinted = _Hinted(as_recorded, rho, margin, tuple(np.array(q, float) for q in record["Q"]))
            elif not _all_hold(cell["vertices"], P, rho, margin):
                return False
            else:
                hinted = _Hinted(as_recorded if memo else P, rho, margin)
            certified.append(_record(cell, hinted))
    except (NotPolynomial, KeyError, TypeError, ValueError, IndexError):
        return False
    out.cells = certified
    if memo:
        out.solves, out.inherited = int(whole["solves"]), int(whole["inherited"])
    out.hints_reused = True
    out.degree = [int(d) for d in np.max([c["degree"] for c in certified], axis=0)]
    return True


def _refine(out: RangeCertificate, parameters: list, todo: list[_Box]) -> None:
    """Certify, split or give up on each cell in turn (splits go to the front)."""
    evaluated = 0
    while todo:
        cell = todo.pop(0)
        if out.counterexample is not None or out.solves >= MAX_SOLVES or evaluated >= MAX_CELLS:
            why = "not attempted: a counterexample was found" if out.counterexample else (
                f"not attempted: the budget of {MAX_SOLVES} SDP solves or {MAX_CELLS} cells was spent")
            out.failed.append({**cell.record(), "reason": why})
            continue
        last = out.cells[-1] if out.cells else None
        if last is not None and last["stiffness"][1] == cell.a and last["plant_box"] == cell.record()["plant_box"]:
            # the certified neighbour's width (log K_e) says how wide a cell here can be: march on at
            # GROWTH times it instead of trying the whole remainder and halving down again
            width = GROWTH * math.log(last["stiffness"][1] / last["stiffness"][0])
            if math.log(cell.b / cell.a) > 1.5 * width:
                middle = cell.a * math.exp(width)
                todo[:0] = [_Box(cell.a, middle, cell.factors, cell.rate), _Box(middle, cell.b, cell.factors, cell.rate)]
                continue
        evaluated += 1
        out.tell()
        try:
            halves = _attempt(out, parameters, cell)
        except NotPolynomial as exc:
            out.failed += [{**cell.record(), "reason": f"A is not a polynomial on the cell: {exc}"}] + [
                {**c.record(), "reason": "not attempted: A is not a polynomial on the cells"} for c in todo]
            out.reason = _not_polynomial(exc)
            return
        todo[:0] = halves


def _not_polynomial(exc: Exception) -> str:
    return (f"not proved: the contact loop's A is not a polynomial on the cells ({exc}; Coulomb friction or "
            "cosine gravity, linearised, put K_e inside a tanh or a cosine), so no cell can enclose it; "
            "exact_spectral_radius and lmi_common_lyapunov still judge the grid's points")


def _attempt(out: RangeCertificate, parameters: list, box: _Box) -> list[_Box]:
    """One cell: certified (recorded), failed (recorded, diagnosed) or split (its halves returned)."""
    spec, structure = out.context
    # once one cell has failed for good the check fails: the rest are tried without refinement, so
    # the uncertified share reported is then an upper bound and a failing design fails fast
    axes = _splittable(box) if not out.failed else []
    try:
        cell = _cell(out, parameters, box)
    except BranchSwitch as exc:  # a branch of the graph switches inside: narrower cells may decide it
        if axes and axes[0] == 0:  # (the branches depend on the stiffness: the contact, the operating point)
            return _split(box, 0)
        out.failed.append({**box.record(), "reason": f"a branch of the loop switches here: {exc}"})
        return []
    out.degree = list(np.maximum(out.degree, cell["degree"])) if out.degree else list(cell["degree"])
    out.degree = [int(d) for d in out.degree]
    unstable = _unstable_point(cell, _corner_sigmas(cell), out.rate)
    if unstable is not None:
        out.counterexample = unstable
        out.failed.append({**box.record(), "reason": "a matrix of the loop in this cell is unstable"})
        return []
    cert, note = _certify_cell(out, cell)
    if cert is not None:
        out.cells.append(_record(cell, cert))
        return []
    if note.startswith(SOLVER_FAILED):  # not a matter of the cell's size: no split can help
        out.failed.append({**box.record(), "reason": note})
        return []
    narrow = box.b / box.a - 1.0 < POINT_TEST_WIDTH  # only then ask whether an end fails as a point
    decay = cell["rate"] < STABILITY_RATE
    # at the decay rate, a cell whose plant box has no certificate even at one of its end stiffnesses
    # falls back at once (no cut along K_e can help there, and the decay is not pursued into the box;
    # a nominal cell is cut as before: its point tests are the narrow ones below)
    hopeless = decay and bool(box.factors) and not out.failed and any(
        _point_fails(out, parameters, k, box.factors, cell["rate"]) for k in (box.a, box.b))
    if axes and out.solves < MAX_SOLVES and not hopeless and not (
            narrow and any(_point_fails(out, parameters, k, (), cell["rate"]) for k in (box.a, box.b))):
        axis = _split_axis(out, parameters, cell, axes)
        if axis == 0 or not decay:  # (the decay is not pursued into the plant box: it falls back here)
            return _split(box, axis)
    if decay and not out.failed and out.solves < MAX_SOLVES:
        # the decay requirement cannot be proved on this cell (nor on a narrower one in K_e): search it
        # for a matrix that decays slower (a counterexample: the check fails), else prove stability
        # alone on it
        record = _diagnosed(cell, note, out)
        if out.counterexample is not None:
            out.failed.append(record)
            return []
        return [_Box(box.a, box.b, box.factors, STABILITY_RATE)]
    if out.failed:  # the check has failed already: the first failure was searched for a counterexample
        out.failed.append({**box.record(), "reason": f"no common quadratic Lyapunov function on the cell "
                                                     f"(not refined after the first failure): {note}"})
    else:
        out.failed.append(_diagnosed(cell, note, out))
    return []


def _certify_cell(out: RangeCertificate, cell: dict):
    """A P verified at every control point of the cell (the SDP on its corners, then on the worst
    points P fails too), or (None, why not).

    The P's of the last SDPs on cells of the same piece (same states and balancing) are tried
    first: a cell's P often holds on the next cell of a march, and the P of a cell that failed on
    a few control points on either of its halves. Each is checked at every control point like an
    SDP's; only the search for P is skipped (``inherited`` counts them)."""
    if cell.get("lifted"):
        return _certify_lifted(out, cell)
    points = cell["vertices"]
    corners = cell["corners"]  # the SDP starts on the corners nearest instability (its cost grows with its matrices)
    radii = np.max(np.abs(np.linalg.eigvals(points[corners])), axis=1)
    active = np.sort(corners[np.argsort(-radii, kind="stable")[:FIRST_POINTS]])
    before = out.active.get(cell["piece"]) if CARRIED_POINTS else None
    if before is not None and before.max(initial=-1) < points.shape[0]:
        active = np.union1d(active, before)
    # where a P is checked first: those points and where the last P on this piece failed
    failed_before = out.failing.get(cell["piece"], np.zeros(0, dtype=int))
    likely = np.union1d(active, failed_before[failed_before < points.shape[0]])
    recent = out.recent.setdefault(cell["piece"], []) if cell["piece"] is not None else []
    for earlier in reversed(recent):
        if earlier.P.shape == points.shape[1:] and earlier.decay_rate <= cell["rate"] and _all_hold(
                points, earlier.P, earlier.decay_rate, earlier.margin, likely):
            out.inherited += 1
            return _Hinted(earlier.P, earlier.decay_rate, earlier.margin), ""
    note = "no solve"
    for _ in range(MAX_ROUNDS):
        if out.solves >= MAX_SOLVES:
            return None, f"the budget of {MAX_SOLVES} SDP solves was spent"
        out.solves += 1
        try:  # (a point cell's control points repeat along K_e: each distinct matrix once)
            cert = stability_certificate(list(np.unique(points[active], axis=0)), rho=cell["rate"])
        except SolverFailure as exc:
            return None, f"{SOLVER_FAILED}: {exc}"
        if not cert.feasible:
            return None, cert.reason
        recent[:] = [*recent, _Hinted(cert.P, cert.decay_rate, cert.margin)][-RECENT_PS:] if RECENT_PS else []
        bad, tops = _violations(points, cert.P, cert.decay_rate, cert.margin)
        if bad.size == 0:
            if cell["piece"] is not None:  # the points that bound P most start the next cell's SDP
                tight = _tops(points[active], cert.P, cert.decay_rate)
                out.active[cell["piece"]] = np.sort(active[np.argsort(-tight, kind="stable")[:CARRIED_POINTS]])
            return cert, ""
        new = bad[np.argsort(-tops, kind="stable")]
        if cell["piece"] is not None:
            out.failing[cell["piece"]] = new[:ADDED_PER_ROUND]
        new = new[~np.isin(new, active)][:ADDED_PER_ROUND]
        note = (f"P of the SDP on {active.size} control points fails at {bad.size} of the cell's {points.shape[0]} "
                f"(largest max eig(AᵀPA - rho² P) {float(np.max(tops)):.3g})")
        if new.size == 0:
            return None, note
        active = np.union1d(active, new)
    return None, note


def _certify_lifted(out: RangeCertificate, cell: dict):
    """:func:`_certify_cell` for a lifted cell (:mod:`fuzzimp.verify.lifted`): P and the stages'
    Q's, from an SDP on the cell's corners of largest spectral radius, then on the control points
    of either stage the answer fails most, until it holds at every one."""
    h_points, s_points, E = cell["h_vertices"], cell["s_vertices"], cell["E"]
    recent = out.recent.setdefault(cell["piece"], []) if cell["piece"] is not None else []
    for earlier in reversed(recent):
        if isinstance(getattr(earlier, "Q", None), tuple) and earlier.P.shape == (E.shape[0],) * 2 and len(earlier.Q) == cell[
                "substeps"] - 1 and earlier.decay_rate <= cell["rate"] and _lifted_holds(cell, earlier):
            out.inherited += 1
            return earlier, ""
    m = 1 + len(cell["box"].factors)
    sigmas = list(itertools.product((-1.0, 1.0), repeat=m))  # the corners, in _corner_indices' order
    radii = _cell_radii(cell, sigmas)  # (dampings, corners)
    order = np.argsort(-radii.max(axis=0), kind="stable")  # corners, least stable first
    worst = np.sort(order[:FIRST_POINTS])
    s_active = cell["s_corners"][order[:SUBSTEP_FIRST_POINTS]] if cell["substeps"] > 1 else np.zeros(0, dtype=int)
    h_active = np.concatenate([cell["h_corners"][worst + j * len(sigmas)] for j in range(radii.shape[0])])
    note = "no solve"
    affine = AFFINE_FIRST and cell["substeps"] > 2  # (with two substeps the forms are the same)
    for _ in range(MAX_ROUNDS):
        if out.solves >= MAX_SOLVES:
            return None, f"the budget of {MAX_SOLVES} SDP solves was spent"
        out.solves += 1
        try:
            cert = lifted_certificate(h_points[h_active], s_points[s_active], E, cell["substeps"], cell["rate"],
                                      affine=affine)
        except Exception as exc:  # noqa: BLE001 - Clarabel's own errors (panics) are not its status
            return None, f"{SOLVER_FAILED}: {exc}"
        if not cert.feasible and affine:  # the forms affine in the stage are a restriction: free them
            affine = False
            continue
        if not cert.feasible:
            return None, cert.reason
        recent[:] = [*recent, cert][-RECENT_PS:] if RECENT_PS else []
        h_tops, s_tops = lifted_tops(cert.P, cert.Q, E, h_points, s_points, cert.decay_rate)
        h_bad, s_bad = np.flatnonzero(~(h_tops < -cert.margin)), np.flatnonzero(~(s_tops < -cert.margin))
        if cell["substeps"] == 1:
            s_bad = np.zeros(0, dtype=int)
        if h_bad.size == 0 and s_bad.size == 0:
            return cert, ""
        note = (f"P and Q of the SDP on {h_active.size} + {s_active.size} control points fail at {h_bad.size} + "
                f"{s_bad.size} of the cell's {h_points.shape[0]} + {s_points.shape[0]} (largest max eig "
                f"{max(float(np.max(h_tops)), float(np.max(s_tops))):.3g})")
        h_new = h_bad[np.argsort(-h_tops[h_bad], kind="stable")]
        s_new = s_bad[np.argsort(-s_tops[s_bad], kind="stable")]
        h_new = h_new[~np.isin(h_new, h_active)][:ADDED_PER_ROUND]
        s_new = s_new[~np.isin(s_new, s_active)][:SUBSTEP_ADDED_PER_ROUND]
        if h_new.size == 0 and s_new.size == 0:
            return None, note
        h_active, s_active = np.union1d(h_active, h_new), np.union1d(s_active, s_new)
    return None, note


def _lifted_holds(cell: dict, cert) -> bool:
    """Whether a lifted cell's inequalities hold at every control point for ``cert``'s P and Q's."""
    h, s = lifted_tops(cert.P, cert.Q, cell["E"], cell["h_vertices"], cell["s_vertices"], cert.decay_rate)
    return bool(np.all(h < -cert.margin) and (cell["substeps"] == 1 or np.all(s < -cert.margin)))


def _all_hold(points: np.ndarray, P: np.ndarray, rho: float, margin: float, first=None) -> bool:
    """``max eig(VᵀPV - ρ²P) < -margin`` at every control point V, by a Cholesky factorisation of
    each ``ρ²P - VᵀPV - margin I`` (a few times faster than their eigenvalues; the certificate
    checker computes those).

    Most P's tried on a cell fail (the earlier cells' P's, an SDP's on a few of its points), and
    usually at a few points: the points ``first`` (indices: those likeliest to fail, see
    :func:`_certify_cell`) are checked first, then all of them ``HOLD_CHUNK`` at a time, so a P that
    fails is rejected after a fraction of the work. The answer is the same as one factorisation of
    them all (each matrix's is its own)."""
    return next(_failing(points, P, rho, margin, first), None) is None


def _violations(points: np.ndarray, P: np.ndarray, rho: float, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The control points where :func:`_all_hold`'s inequality fails (indices, ascending) and their
    ``max eig(VᵀPV - ρ²P)``: the eigenvalues only of the batches whose factorisation fails (a P
    of an SDP on a few points usually fails at a few)."""
    bad, tops = [np.zeros(0, dtype=int)], [np.zeros(0)]
    for index, V in _failing(points, P, rho, margin):
        top = _tops(V, P, rho)
        where = np.flatnonzero(~(top < -margin))
        if where.size == 0:  # (the factorisation failed by a hair where the eigenvalues pass: still a failure)
            where = np.array([int(np.argmax(top))])
        bad.append(index[where])
        tops.append(top[where])
    return np.concatenate(bad), np.concatenate(tops)


def _failing(points: np.ndarray, P: np.ndarray, rho: float, margin: float, first=None):
    """(indices, matrices) of each batch of control points whose factorisation of
    ``ρ²P - VᵀPV - margin I`` fails: the points ``first``, then all of them ``HOLD_CHUNK`` at a
    time (a generator: :func:`_all_hold` stops at the first)."""
    n = points.shape[0]
    batches = [(np.asarray(first), points[first])] if first is not None and len(first) else []
    batches += [(np.arange(a, min(a + HOLD_CHUNK, n)), points[a:a + HOLD_CHUNK]) for a in range(0, n, HOLD_CHUNK)]
    identity = margin * np.eye(P.shape[0])
    for index, V in batches:
        M = rho * rho * P - V.transpose(0, 2, 1) @ (P @ V)
        M = 0.5 * (M + M.transpose(0, 2, 1)) - identity
        try:
            np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            yield index, V


def _tops(points: np.ndarray, P: np.ndarray, rho: float) -> np.ndarray:
    """``max eig(VᵀPV - ρ²P)`` at every control point V."""
    M = points.transpose(0, 2, 1) @ (P @ points) - rho * rho * P
    return np.linalg.eigvalsh(0.5 * (M + M.transpose(0, 2, 1)))[:, -1]


def _splittable(box: _Box) -> list[int]:
    """Coordinates the cell may still be split along: 0 for K_e, i for the i-th plant factor."""
    axes = [0] if box.b / box.a - 1.0 > MIN_CELL_WIDTH else []
    return axes + [i for i, (_, lo, hi) in enumerate(box.factors, start=1) if hi - lo > MIN_FACTOR_WIDTH]


def _split_axis(out: RangeCertificate, parameters, cell: dict, axes: list[int]) -> int:
    """Where to cut a cell that has no certificate: along K_e, unless the cell is already narrow
    in K_e and the plant box at one of its end stiffnesses has no certificate even there (then no
    cut along K_e can help: the box is too wide for one P, as on the shipped fuzzy design at
    K_e = 100), or the cell proves stability alone and is narrower than ``PLANT_SPLIT_WIDTH`` (cuts
    along K_e would help, but only down to cells a fraction of a per cent wide); then along the
    plant factor across which A changes most."""
    box = cell["box"]
    plant_axes = [a for a in axes if a > 0]
    if not plant_axes:
        return 0
    narrow = box.b / box.a - 1.0
    if 0 not in axes or (cell["rate"] >= STABILITY_RATE and narrow < PLANT_SPLIT_WIDTH) or (
            narrow < BOX_POINT_WIDTH and any(_point_fails(out, parameters, k, box.factors, cell["rate"])
                                             for k in (box.a, box.b))):
        return _widest(cell, plant_axes)
    return 0


def _point_fails(out: RangeCertificate, parameters, k: float, factors=(), rate: float | None = None) -> bool:
    """Whether the plant box ``factors`` (the nominal plant: ``()``) has no certificate even at
    the one stiffness ``k`` (then no cut along K_e can help). A nominal point is its own piece (the
    box's piece has the plant's coordinates) and is not kept in the evidence."""
    key = (k, factors, rate)
    if key not in out.point_results:
        try:
            cell = _cell(out, parameters, _Box(k, k, factors, rate), own_piece=not factors)
            out.point_results[key] = _certify_cell(out, cell)[0] is not None
        except NotPolynomial:
            out.point_results[key] = False
    return not out.point_results[key]


def _widest(cell: dict, axes: list[int]) -> int:
    """The coordinate (of ``axes``) along which A changes most across the cell: the largest
    difference between its control points at that coordinate's two ends."""
    change = []
    for axis in axes:
        worst = 0.0
        for B in cell["control"]:
            worst = max(worst, float(np.max(np.abs(np.take(B, -1, axis=axis) - np.take(B, 0, axis=axis)))))
        change.append(worst)
    return axes[int(np.argmax(change))]


def _split(box: _Box, axis: int) -> list[_Box]:
    if axis == 0:
        middle = math.sqrt(box.a * box.b)
        return [_Box(box.a, middle, box.factors, box.rate), _Box(middle, box.b, box.factors, box.rate)]
    name, lo, hi = box.factors[axis - 1]
    middle = 0.5 * (lo + hi)
    halves = []
    for part in ((lo, middle), (middle, hi)):
        factors = list(box.factors)
        factors[axis - 1] = (name, *part)
        halves.append(_Box(box.a, box.b, tuple(factors), box.rate))
    return halves


def _conclusion(out: RangeCertificate) -> str:
    """The check's reason: the counterexample, or the first cell left uncertified ("" when proved)."""
    if not out.failed:
        return ""
    ce = out.counterexample
    if ce is not None:
        what = (">= 1" if ce["spectral_radius"] >= 1.0 else
                f">= {out.rate:.9g}, slower than the decay verify.min_decay_rate requires,")
        return (f"counterexample: spectral radius {ce['spectral_radius']:.9g} {what} at K_e = "
                f"{ce['env_stiffness']:.6g} N m/rad" + _plant_text(ce.get("plant_scale"))
                + (f", {ce['where']}" if ce.get("where") else f", B = {ce['damping']:.6g}"))
    first = out.failed[0]
    return (f"{len(out.failed)} cell(s) not certified, first K_e in [{first['stiffness'][0]:.6g}, "
            f"{first['stiffness'][1]:.6g}]{_box_text(first.get('plant_box'), out.plant_box)}: {first['reason']}")


def _plant_text(scale: dict | None) -> str:
    return "".join(f", {name} x {factor:.6g}" for name, factor in (scale or {}).items())


def _box_text(cell_box: dict | None, whole) -> str:
    """The plant factors on which the cell is narrower than the tolerance box."""
    full = {name: [lo, hi] for name, lo, hi in whole}
    return "".join(f", {name} x [{lo:.6g}, {hi:.6g}]" for name, (lo, hi) in (cell_box or {}).items()
                   if [lo, hi] != full.get(name))


def _corner_columns(spec: Spec, dampings, k: np.ndarray, box) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """Stiffness, damping and parameter columns of every corner of the tolerance box at each K of
    ``k`` and each damping end, and the corners' factors."""
    corners = list(itertools.product((-1.0, 1.0), repeat=len(box)))
    base = loop_parameters(spec)
    K, B, columns, factors = [], [], [], []
    for b in dampings:
        for sigma in corners:
            for kk in k:
                K.append(kk)
                B.append(b)
                columns.append(box_column(base, (0.0, *sigma), box, float(kk)))
                factors.append(box_point((0.0, *sigma), box))
    return np.array(K), np.array(B), np.array(columns).T, factors


def _scanned_counterexample(spec: Spec, structure, dampings, lo: float, hi: float, box,
                            rate: float) -> dict | None:
    """First, a cheap search for an unstable matrix of the loop: ``SCAN_STIFFNESSES`` log-spaced
    stiffnesses of the nominal plant at the damping ends and ``SCAN_DAMPINGS`` dampings between,
    and ``SCAN_CORNER_STIFFNESSES`` at every corner of the tolerance box at the damping ends. The
    worst one with spectral radius >= ``rate``, if any (then no cell can be certified)."""
    k = np.geomspace(lo, hi, SCAN_STIFFNESSES) if hi > lo else np.array([lo])
    b = np.linspace(dampings[0], dampings[-1], SCAN_DAMPINGS + 2) if len(dampings) == 2 else np.array(dampings)
    K, B = np.meshgrid(k, b, indexing="ij")
    K, B = K.ravel(), B.ravel()
    radii = spectral_radii(transition_matrices(spec, K, B, structure=structure))
    factors = [{}] * K.size
    if box:
        k_corner = np.geomspace(lo, hi, SCAN_CORNER_STIFFNESSES) if hi > lo else np.array([lo])
        Kc, Bc, columns, corner_factors = _corner_columns(spec, dampings, k_corner, box)
        corner_radii = spectral_radii(transition_matrices(spec, Kc, Bc, structure=structure, parameters=columns))
        K, B = np.concatenate([K, Kc]), np.concatenate([B, Bc])
        radii, factors = np.concatenate([radii, corner_radii]), factors + corner_factors
    i = int(np.argmax(radii))
    if not radii[i] >= rate:
        return None
    return {"env_stiffness": float(K[i]), "damping": float(B[i]), "spectral_radius": float(radii[i]),
            "plant_scale": factors[i],
            "where": f"B = {B[i]:.6g}, found by the scan of {radii.size} points before the cells"}


def _damping_segment_residual(spec: Spec, structure, dampings, lo: float, hi: float, stage: bool = False) -> float:
    """Largest relative distance of A at interior dampings from the ends' segment (0 with one
    damping); with ``stage``, of the controller's stage G (:func:`lifted_cell`), which a lifted
    cell's control points take at the damping ends."""
    if len(dampings) < 2:
        return 0.0
    b = np.linspace(*dampings, 5)  # the ends and three between
    worst = 0.0
    for k in sorted({lo, math.sqrt(lo * hi), hi}):
        if stage:
            matrices = []
            for damping in b:
                p = loop_parameters(spec)
                p[PARAMETERS["impedance_damping"]] = damping
                G, _ = lifted_cell(spec, structure, p, k, k, ())
                matrices.append(polynomial_values(G, [[0.0]])[0])
            matrices = np.array(matrices)
        else:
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


def _check_sigmas(m: int, degenerate: bool) -> np.ndarray:
    """Points of the cell where the polynomial must equal the loop's own A: 5 stiffnesses (1 on a
    point cell) × the plant box's centre, its two extreme corners and an alternating corner."""
    ks = (0.0,) if degenerate else (-1.0, -0.5, 0.0, 0.5, 1.0)
    plants = [(0.0,) * (m - 1)]
    if m > 1:
        plants += [(-1.0,) * (m - 1), (1.0,) * (m - 1), tuple((-1.0) ** i for i in range(m - 1))]
    return np.array([(k, *pl) for k in ks for pl in plants])


def _axes(factors) -> list[dict]:
    """The box's coordinates as verdict.json names them: K_e, then each factor (and how A is
    polynomial in it: in the value, or in its reciprocal)."""
    return [{"name": "env_stiffness", "map": "linear"}] + [
        {"name": n, "map": "reciprocal" if n in RECIPROCAL_FACTORS else "linear"} for n, _, _ in factors]


def _maps(home: _Box, box: _Box) -> list[tuple[float, float]]:
    """(α, β) per coordinate taking the cell ``box``'s σ to the piece's ``home`` σ."""
    out = [axis_map("linear", (home.a, home.b), (box.a, box.b))]
    for (name, lo, hi), (_, c, d) in zip(home.factors, box.factors):
        out.append(axis_map("reciprocal" if name in RECIPROCAL_FACTORS else "linear", (lo, hi), (c, d)))
    return out


def _piece(spec: Spec, structure, parameters, box: _Box, lifted: bool = False) -> dict:
    """A on ``box`` per damping, straight from the step graph (its home), checked against the
    loop's own matrices at :func:`_check_sigmas`; with ``lifted`` (a box with several substeps),
    the sample's two stages instead (:func:`~fuzzimp.design.model.linear.lifted_cell`: the
    controller's per damping, one substep's for all: the plant does not see the damping)."""
    if lifted and box.factors:
        stages = [lifted_cell(spec, structure, p, box.a, box.b, box.factors) for p in parameters]
        piece = {"home": box, "coefficients": [G for G, _ in stages], "substep": stages[0][1],
                 "substeps": structure.substeps}
        kept, scale, input_scale = _lifted_coordinates(piece, 1 + len(box.factors))
        piece["home_stages"] = _lifted_reduced(piece, kept, scale, input_scale)  # (the new cell's own, if it is one)
        _agrees(spec, structure, parameters, box, piece["home_stages"], (kept, scale))
        return piece
    coefficients = [box_cell(spec, structure, p, box.a, box.b, box.factors) for p in parameters]
    _agrees(spec, structure, parameters, box, coefficients)
    return {"home": box, "coefficients": coefficients}


def _lifted_reduced(piece: dict, kept, scale, input_scale, maps=None) -> list:
    """A lifted piece in a cell's coordinates, per damping: (G, S, substeps), each re-expressed by
    ``maps`` if given."""
    out = []
    for G in piece["coefficients"]:
        g, st = lifted_reduced(G, piece["substep"], kept, scale, input_scale)
        if maps is not None:
            g, st = substituted(g, maps), substituted(st, maps)
        out.append((g, st, piece["substeps"]))
    return out


def _values(polynomial, sigmas) -> np.ndarray:
    """A at ``sigmas`` of one damping's polynomial (an A polynomial, or a lifted (G, S, n))."""
    if isinstance(polynomial, tuple):
        return lifted_values(*polynomial[:2], polynomial[2], sigmas)
    return polynomial_values(polynomial, sigmas)


def _agrees(spec: Spec, structure, parameters, box: _Box, coefficients, coordinates=None) -> None:
    """BranchSwitch unless each polynomial is the loop's own A (each stiffness at its own
    operating point, CasADi's numbers) at the cell's check points, to ``END_RTOL``; the
    polynomials in the ``coordinates`` (kept states, balancing) if given."""
    sigmas = _check_sigmas(1 + len(box.factors), box.b == box.a)
    centre, half = 0.5 * (box.a + box.b), 0.5 * (box.b - box.a)
    k = centre + half * sigmas[:, 0]
    for p, C in zip(parameters, coefficients):
        columns = np.array([box_column(p, sg, box.factors, float(kk)) for sg, kk in zip(sigmas, k)]).T
        own = transition_matrices(spec, k, np.full(k.size, p[PARAMETERS["impedance_damping"]]),
                                  structure=structure, parameters=columns)
        if coordinates is not None:
            dropped = np.setdiff1d(np.arange(own.shape[-1]), coordinates[0])
            if np.any(own[:, :, dropped]):
                raise BranchSwitch("a state the piece's coordinates drop (it feeds nothing there) feeds the loop "
                                   "in this cell")
            own = reduced(own, *coordinates)
        values = _values(C, sigmas)
        for sigma, A, V in zip(sigmas, own, values):
            error = float(np.max(np.abs(V - A)))
            if not error <= END_RTOL * max(float(np.max(np.abs(A))), 1e-300):
                raise BranchSwitch(f"the loop's own A at K_e = {centre + half * sigma[0]:.6g}"
                                   f"{_plant_text(box_point(sigma, box.factors))} differs from the cell's "
                                   f"polynomial by {error:.3g} (its linearisation takes other branches there)")


def _cell(out: RangeCertificate, parameters, box: _Box, own_piece: bool = False) -> dict:
    """The cell's polynomial per damping (a piece re-expressed on it, or a new piece), its
    Bernstein control points, in balanced coordinates: exactly what ``fimp certificate check``
    computes from the record (:mod:`fuzzimp.certificate`)."""
    spec, structure = out.context
    m = 1 + len(box.factors)
    lifted = out.lifted and bool(box.factors)
    index = None
    for i, piece in enumerate(out.pieces if not own_piece else []):
        if [n for n, _, _ in piece["home"].factors] != [n for n, _, _ in box.factors] or ("substep" in piece) != lifted:
            continue  # a piece of other coordinates (the box's, for a nominal cell) cannot be re-expressed
        maps = _maps(piece["home"], box)
        if lifted:
            kept, scale, input_scale = _lifted_coordinates(piece, m)
            candidate = _lifted_reduced(piece, kept, scale, input_scale, maps)
        else:
            kept, scale = _coordinates(piece, m)
            candidate = [substituted(reduced(C, kept, scale), maps) for C in piece["coefficients"]]
        try:
            _agrees(spec, structure, parameters, box, candidate, (kept, scale))
        except BranchSwitch:
            continue
        index, small = i, candidate
        break
    if index is None:
        piece = _piece(spec, structure, parameters, box, lifted)
        if lifted:
            kept, scale, input_scale = _lifted_coordinates(piece, m)
            small = piece["home_stages"]
        else:
            kept, scale = _coordinates(piece, m)
            small = [reduced(C, kept, scale) for C in piece["coefficients"]]
        if not own_piece:
            out.pieces.append(piece)
            index = len(out.pieces) - 1
    rate = box.rate if box.rate is not None else out.rate if out.solves < DECAY_SOLVES else STABILITY_RATE
    k = kept.size
    common = {"box": box, "rate": rate, "dampings": list(out.dampings), "piece": index, "coefficients": small,
              "kept": kept, "scale": scale}
    if lifted:  # the first stage H = S G per damping, the later substeps' S
        control = [bernstein_tensor(polynomial_product(st, g, m), m) for g, st, _ in small]
        substep = bernstein_tensor(small[0][1], m)
        grid = np.maximum(np.array(control[0].shape[:m]), np.array(substep.shape[:m]))
        return {**common, "lifted": True, "input_scale": input_scale, "substeps": small[0][2],
                "control": control + [substep], "E": lifted_selection(kept),
                "h_vertices": np.concatenate([B.reshape(-1, k + 1, k) for B in control]),
                "s_vertices": substep.reshape(-1, k + 1, k + 1),
                "h_corners": np.concatenate([_corner_indices(B.shape[:m]) + j * math.prod(B.shape[:m])
                                             for j, B in enumerate(control)]),
                "s_corners": _corner_indices(substep.shape[:m]), "degree": [int(d) - 1 for d in grid]}
    control = [bernstein_tensor(C, m) for C in small]
    grid = np.array(small[0].shape[:m])
    corner = _corner_indices(tuple(grid))
    corners = np.concatenate([corner + j * math.prod(grid) for j in range(len(small))])
    return {**common, "control": control, "vertices": np.concatenate([B.reshape(-1, k, k) for B in control]),
            "corners": corners, "degree": [int(d) - 1 for d in grid]}


def _corner_indices(grid) -> np.ndarray:
    """Flat indices of the corners of a control-point grid (its first and last along every axis)."""
    grid = np.array(grid)
    flat_index = np.indices(grid).reshape(grid.size, -1).T
    return np.flatnonzero(np.all((flat_index == 0) | (flat_index == grid - 1), axis=1))


def _coordinates(piece: dict, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The states kept and their balancing for every cell of a piece, from the control points on
    its home box (computed once)."""
    if "coordinates" not in piece:
        n = piece["coefficients"][0].shape[-1]
        full = [bernstein_tensor(C, m).reshape(-1, n, n) for C in piece["coefficients"]]
        _, kept, scale = minimal_coordinates(np.concatenate(full))
        piece["coordinates"] = (kept, scale)
    return piece["coordinates"]


def _lifted_coordinates(piece: dict, m: int) -> tuple[np.ndarray, np.ndarray, float]:
    """A lifted piece's kept states, their balancing and the command's scale (computed once):
    a memory state is dropped when no kept substep state reads it (zero columns of G there, every
    coefficient: the checker tests exactly that); the plant's states are always kept. The
    balancing is that of A at the home box's corners and centre; the command's scale the largest
    entry of its row of G on those states."""
    if "coordinates" not in piece:
        n = piece["coefficients"][0].shape[-1]
        keep = np.arange(n)
        while True:
            rows = lifted_coordinates(keep)
            alive = np.array([i < LIFTED_INPUT or any(np.any(G[..., rows, i]) for G in piece["coefficients"])
                              for i in keep])
            if alive.all():
                break
            keep = keep[alive]
        sigmas = np.array([(0.0,) * m] + list(itertools.product((-1.0, 1.0), repeat=m)))
        ones = np.ones(keep.size)
        matrices = np.concatenate([lifted_values(*lifted_reduced(G, piece["substep"], keep, ones, 1.0),
                                                 piece["substeps"], sigmas) for G in piece["coefficients"]])
        _, kept, scale = minimal_coordinates(matrices)
        if kept.size != keep.size:  # (a state A does not read although G does: kept, balancing over all of them)
            from scipy.linalg import matrix_balance

            _, (scale, _) = matrix_balance(np.sum(np.abs(matrices), axis=0) + 1e-300, permute=False, separate=True)
        g = np.concatenate([polynomial_values(G, sigmas)[:, LIFTED_INPUT, keep] for G in piece["coefficients"]])
        input_scale = float(np.max(np.abs(g * scale[None, :])))
        piece["coordinates"] = (keep, np.asarray(scale, float), input_scale if input_scale > 0 else 1.0)
    return piece["coordinates"]


def _piece_record(piece: dict) -> dict:
    """A piece as verdict.json keeps it: its home box and, per damping, its polynomial sparse, as
    ``shape`` and ``terms`` ``[flat index, value]`` for every non-zero coefficient (most of the
    tensor is zero: few entries of A depend on each factor)."""
    polynomials = [_sparse(C) for C in piece["coefficients"]]
    if "substep" in piece:  # lifted: the controller's stage per damping, one substep's plant block, n
        return {**piece["home"].record(), "polynomials": polynomials, "substep": _sparse(piece["substep"]),
                "substeps": piece["substeps"]}
    return {**piece["home"].record(), "polynomials": polynomials}


def _sparse(C: np.ndarray) -> dict:
    flat = C.ravel()
    nz = np.flatnonzero(flat)
    return {"shape": list(C.shape), "terms": [[int(i), float(flat[i])] for i in nz]}


def _corner_sigmas(cell: dict) -> list[tuple[float, ...]]:
    """The cell's corners and its centre, in σ."""
    m = 1 + len(cell["box"].factors)
    return [(0.0,) * m] + list(itertools.product((-1.0, 1.0), repeat=m))


def _cell_radii(cell: dict, sigmas) -> np.ndarray:
    """ρ of the loop's own matrices (not hull vertices) in the cell, shape (dampings, sigmas)."""
    return np.array([spectral_radii(_values(C, np.array(sigmas))) for C in cell["coefficients"]])


def _unstable_point(cell: dict, sigmas, limit: float, radii: np.ndarray | None = None) -> dict | None:
    """The least stable matrix of the loop itself in this cell at ``sigmas``, if its spectral radius
    is >= ``limit`` (the certificate's rate; ``radii``: :func:`_cell_radii` of those sigmas, when
    already computed)."""
    radii = _cell_radii(cell, sigmas) if radii is None else radii
    i, j = np.unravel_index(int(np.argmax(radii)), radii.shape)
    if not radii[i, j] >= limit:
        return None
    box = cell["box"]
    return {"env_stiffness": 0.5 * (box.a + box.b) + float(sigmas[j][0]) * 0.5 * (box.b - box.a),
            "damping": cell["dampings"][i], "spectral_radius": float(radii[i, j]),
            "plant_scale": box_point(sigmas[j], box.factors)}


def _diagnosed(cell: dict, note: str, out: RangeCertificate) -> dict:
    """An uncertified cell, searched for a counterexample: a dense scan (each stiffness at the box's
    corners and centre), dampings inside the range, then switching cycles."""
    box = cell["box"]
    m = 1 + len(box.factors)
    plants = [(0.0,) * (m - 1)] + list(itertools.product((-1.0, 1.0), repeat=m - 1)) if m > 1 else [()]
    scan = [(k, *pl) for k in np.linspace(-1.0, 1.0, SCAN_POINTS) for pl in plants]
    radii = _cell_radii(cell, scan)
    unstable = _unstable_point(cell, scan, out.rate, radii)
    record = {**box.record(), "reason": f"no common quadratic Lyapunov function on the cell: {note}",
              "max_spectral_radius_scanned": float(np.max(radii))}
    if unstable is None and len(cell["dampings"]) == 2:  # dampings inside the range, the loop's own matrices
        unstable = _unstable_inside(out, cell)
    if unstable is not None:
        out.counterexample = unstable
        return record
    if len(cell["coefficients"]) == 2:  # a damping sequence that diverges: a switching counterexample
        centre = (0.0,) * m
        ends = [_values(C, np.array([centre]))[0] for C in cell["coefficients"]]
        k = 0.5 * (box.a + box.b)
        for length in range(2, SWITCHING_WORD + 1):
            for word in itertools.product((0, 1), repeat=length):
                if len(set(word)) < 2:
                    continue
                product = np.eye(ends[0].shape[0])
                for index in word:
                    product = ends[index] @ product
                growth = float(np.max(np.abs(np.linalg.eigvals(product)))) ** (1.0 / length)
                if growth >= out.rate:
                    sequence = ", ".join(f"{cell['dampings'][i]:.4g}" for i in word)
                    out.counterexample = {"env_stiffness": k, "damping": None, "spectral_radius": growth,
                                          "plant_scale": box_point(centre, box.factors),
                                          "where": f"damping repeated in the cycle ({sequence}) grows by "
                                                   f"{growth:.9g} per sample"}
                    return record
    record["reason"] += (f"; no counterexample found (largest spectral radius at {len(scan)} points of the "
                         f"cell {record['max_spectral_radius_scanned']:.9g}, no unstable damping cycle up to "
                         f"{SWITCHING_WORD} samples)")
    return record


def _unstable_inside(out: RangeCertificate, cell: dict) -> dict | None:
    """The least stable of the loop's matrices at dampings between the ends (ρ is not convex along
    the segment), at the cell's stiffness ends and middle and its plant box's centre; a
    counterexample if one has ρ >= the certificate's rate."""
    box = cell["box"]
    dampings = np.linspace(*cell["dampings"], INTERIOR_DAMPINGS + 2)[1:-1]
    spec, structure = out.context
    base = loop_parameters(spec)
    centre = (0.0,) * (1 + len(box.factors))
    worst = None
    for k in sorted({box.a, math.sqrt(box.a * box.b), box.b}):
        column = box_column(base, centre, box.factors, k)
        columns = np.repeat(column[:, None], dampings.size, axis=1)
        radii = spectral_radii(transition_matrices(spec, [k] * dampings.size, dampings, structure=structure,
                                                   parameters=columns))
        i = int(np.argmax(radii))
        if radii[i] >= out.rate and (worst is None or radii[i] > worst["spectral_radius"]):
            worst = {"env_stiffness": k, "damping": float(dampings[i]), "spectral_radius": float(radii[i]),
                     "plant_scale": box_point(centre, box.factors)}
    return worst


def _record(cell: dict, cert) -> dict:
    """What verdict.json keeps of a certified cell: enough for ``fimp certificate check`` to
    re-verify it with the piece it names (the polynomial, re-expressed on the cell)."""
    out = {
        **cell["box"].record(), "piece": cell["piece"], "dampings": cell["dampings"], "degree": cell["degree"],
        "states": [LINEAR_STATES[i] for i in cell["kept"]], "state_scaling": cell["scale"],
        "P": cert.P, "decay_rate": cert.decay_rate, "margin": cert.margin,
    }
    if cell.get("lifted"):
        out.update(lifted=True, Q=list(cert.Q), input_scaling=cell["input_scale"])
    return out
