"""The range certificate's outcome (:mod:`fuzzimp.verify.range_certificate`):
:class:`RangeCertificate`, what :func:`~fuzzimp.verify.range_certificate.certify_range` returns,
with the search state the refinement carries from cell to cell, the shares of the box its cells
cover, the evidence verdict.json records and the sentence that concludes it (:func:`_conclusion`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from fuzzimp.design.model.linear import LINEAR_STATES, linear_states
from fuzzimp.verify.range_control import ControlPoints
from fuzzimp.verify.range_pieces import STABILITY_RATE, _axes, _piece_record, _plant_text
from fuzzimp.verify.range_settings import DEFAULT_RANGE_SETTINGS, RangeCertificateSettings

__all__ = ["RangeCertificate"]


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
    control: ControlPoints = field(default_factory=ControlPoints, repr=False)  # the cells' control points, shared passes
    inherited: int = 0  # cells certified by a P of a neighbour or parent cell, without an SDP
    context: tuple = field(default=(), repr=False)  # (spec, structure) the cells are of
    progress: Any = field(default=None, repr=False)  # certify_range's progress callable
    said: float = field(default=0.0, repr=False)  # when it was last called (perf_counter)
    substeps: int = 1  # RK4 substeps per sample
    lifted: bool = False  # the box's cells are certified through the substeps (verify.lifted): A's polynomial is too big
    settings: RangeCertificateSettings = field(default=DEFAULT_RANGE_SETTINGS, repr=False)  # how the cells are found

    def tell(self, text: str | None = None) -> None:
        """``text`` (by default the cells so far and the share of the box they cover) to
        ``progress``, at most every ``settings.progress_every`` seconds."""
        now = time.perf_counter()
        if self.progress is None or now - self.said < self.settings.progress_every:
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
            "degree": self.degree, "axes": _axes(self.plant_box), "states": list(linear_states(self.context[1])) if self.context else list(LINEAR_STATES),
            "pieces": [_piece_record(piece) for piece in self.pieces],
            "cells": self.cells, "failed_cells": self.failed,
            "counterexample": self.counterexample, "damping_segment_residual": self.segment_residual,
            "solves": self.solves, "inherited": self.inherited,
            "first_cells": self.first_cells, "uncertified_share": self.uncertified_share, "wall_time": self.wall_time,
        }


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


def _box_text(cell_box: dict | None, whole) -> str:
    """The plant factors on which the cell is narrower than the tolerance box."""
    full = {name: [lo, hi] for name, lo, hi in whole}
    return "".join(f", {name} x [{lo:.6g}, {hi:.6g}]" for name, (lo, hi) in (cell_box or {}).items()
                   if [lo, hi] != full.get(name))
