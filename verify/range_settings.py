"""Every tunable of the range certificate (:mod:`fuzzimp.verify.range_certificate`), typed, in one
place, with the measurement or the reason that chose it.

The spec says *what* is proved (the stiffness range, the tolerance box, the decay rate); these
settings say *how* the cells are found: budgets, how a cell's SDP starts and grows, where a cell
is cut, how the loop is scanned for a counterexample. Most change only the time a proof takes
and which cells it records; the tolerances (``end_rtol``, ``segment_rtol``) decide what is taken
as the loop's own polynomial. They are part of the digest a cached hint is keyed by, so a hint
left under other settings is never replayed as this run's fresh record.
``certify_range(spec, settings=dataclasses.replace(DEFAULT_RANGE_SETTINGS, max_monomials=0))``
proves a box through the sample's stages without touching a module global.

Examples
--------
>>> settings = RangeCertificateSettings()
>>> settings.max_solves, settings.first_cells, settings.end_rtol
(1200, 8, 1e-09)
>>> RangeCertificateSettings(hold_chunk=0)
Traceback (most recent call last):
...
fuzzimp.errors.SpecError: range_settings.hold_chunk = 0 is invalid: expected an integer >= 1
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from fuzzimp.errors import SpecError

__all__ = ["RangeCertificateSettings", "DEFAULT_RANGE_SETTINGS"]

# the least value each integer field takes ("an integer >= n"): 0 where 0 is a meaningful setting
# (no budget for the decay, nothing carried, no polynomial taken on), 1 where the code needs one
_LEAST = {
    "first_cells": 1, "max_solves": 0, "decay_solves": 0, "max_cells": 0, "recent_ps": 0, "first_points": 1,
    "carried_points": 0, "max_rounds": 1, "added_per_round": 0, "substep_first_points": 1,
    "substep_added_per_round": 0, "hold_chunk": 1, "max_monomials": 0, "max_lifted_substeps": 1,
    "scan_stiffnesses": 1, "scan_corner_stiffnesses": 1, "scan_dampings": 0, "scan_points": 1,
    "interior_dampings": 1, "switching_word": 0,
}
_POSITIVE = ("growth", "min_cell_width", "min_factor_width")  # numbers > 0
_NON_NEGATIVE = ("point_test_width", "box_point_width", "plant_split_width", "end_rtol", "segment_rtol",
                 "nearby_loop", "progress_every")  # numbers >= 0


@dataclass(frozen=True, slots=True)
class RangeCertificateSettings:
    """How the range certificate searches for its cells (docs/verify.md measures the choices).

    Attributes
    ----------
    first_cells : int
        The stiffness range is first cut into this many log-equal cells, each the whole plant box:
        few enough that a loop certified by one P per octave takes few SDPs, enough that the first
        SDPs are not on cells far too wide.
    max_solves : int
        [SDP solves] the budget: when it is spent the check stops and fails, naming the cells left.
        The shipped fuzzy design's whole box needs about 600 (1,035 before plant cuts).
    decay_solves : int
        [SDP solves] after this many, new cells seek stability alone (ρ < 1 − 10⁻⁶), leaving the
        rest of the budget for stability.
    max_cells : int
        [cells] cells evaluated before the check stops and fails (each costs one polynomial
        evaluation of the step graph per damping end).
    growth : float
        A cell after a certified neighbour is first tried this many times as wide (in log K_e)
        as it, instead of the whole remainder: 56 solves to 44 on the shipped design.
    recent_ps : int
        P's of the last SDPs on the same piece tried on a cell before its own SDP (each one check
        at every control point): a neighbour's P often holds on the next cell of a march.
    first_points : int
        A cell's first SDP is on this many of its corners, those of the largest spectral radius
        (an SDP's cost grows with its matrices: 2.47x faster than all corners on the shipped fixed
        design's box). Also the first points of H of a lifted cell's SDP.
    carried_points : int
        ... with the control points that bound the last certified cell's P most (same piece).
    max_rounds : int
        [SDP solves per cell] the corners, then the worst control points the answer fails joining.
    added_per_round : int
        Control points added to the SDP after a round whose P fails some.
    substep_first_points : int
        A lifted cell's first SDP takes this many points of the substep S (its corners of largest
        spectral radius; each is one 10 x 10 cone per later substep). Measured once each on the
        designed harmonic-drive box: 16 / 16 took 264 s (18 cells, 78 solves), 4 / 4 138 s,
        2 / 2 120 s, 1 / 4 156 s, 4 / 8 104 s (11 cells, 43 solves).
    substep_added_per_round : int
        Points of S added after a round whose answer fails some (the 4 / 8 above).
    affine_first : bool
        A lifted cell's SDP first asks for stage forms affine in the stage
        (Q_j = E'PE + (n − j) D: two inequalities per substep point, not n − 1), then, if none,
        for free ones. Measured once each: the example's own box 85 s -> 40 s (10 cells either
        way), the designed one 104 -> 102 s; affine alone left 0.4 % of it unproved.
    hold_chunk : int
        [control points] per Cholesky batch when a P is checked on a cell: the check stops at the
        first failing batch, and most P's tried fail at a few points.
    point_test_width : float
        (K_hi / K_lo − 1) a failed cell narrower than this has its ends tried as points of the
        nominal plant before a split (a cell whose ends fail there stops the refinement).
    box_point_width : float
        (K_hi / K_lo − 1) and narrower than this, its ends with the cell's plant box: if that
        fails even at one stiffness no cut along K_e can help, and the cell is cut along the plant
        factor across which A changes most (the shipped fuzzy design at K_e = 100).
    plant_split_width : float
        (K_hi / K_lo − 1) a cell proving stability alone narrower than this is cut along the plant
        box without that test. On the shipped fuzzy design's box cuts along K_e alone went down to
        0.06 % wide cells of the whole box (418 cells, 1,035 solves); cuts of the box below 1-3 %
        take 201-216 cells and 579-631 solves (the same decay share), below 5 % 245 and 669, below
        10 % the box is cut where K_e is what matters and the budget is spent (measured once each).
    min_cell_width : float
        (K_hi / K_lo − 1) a cell narrower than this is not split again along K_e.
    min_factor_width : float
        A plant factor's interval (of the factor, 1 = nominal) narrower than this is not split again.
    end_rtol : float
        (relative to A's largest entry) the cell's polynomial must reproduce the loop's own A at
        its 20 check points to this, else the cell is split: honest polynomials meet it with six
        orders to spare; ``fimp certificate check`` ties records with the same tolerance.
    segment_rtol : float
        (relative) A, and a lifted cell's G, at interior dampings must lie on the damping ends'
        segment to this (measured 2e-16): else the ends do not enclose the law's range.
    max_monomials : int
        Monomials of A's polynomial over a cell the certificate takes on: one substep with five
        factors is 3 x 5^5 = 9,375; two substeps would be 5 x 9^5 = 295,245, a third of a GB per
        damping. Beyond, the cells are certified through the sample's stages (verify.lifted), of
        one substep's degree; 0 takes every box through its stages.
    max_lifted_substeps : int
        [RK4 substeps] the stages are taken on up to this many (each SDP holds one form per
        substep: 8 take about 2 minutes); beyond, the check fails as not proved, saying what to do.
    scan_stiffnesses : int
        Log-spaced stiffnesses of the range scanned (nominal plant, at the damping ends and
        ``scan_dampings`` between) for an unstable matrix before any cell.
    scan_corner_stiffnesses : int
        Stiffnesses scanned at every corner of the tolerance box in that scan.
    scan_dampings : int
        Dampings strictly between the ends in that scan.
    scan_points : int
        Stiffnesses per uncertified cell searched for a matrix at or above the rate (each at the
        box's corners and centre).
    interior_dampings : int
        Dampings strictly inside the range searched for such a matrix (ρ is not convex along the
        damping segment).
    switching_word : int
        [samples] damping sequences up to this length are tried for a cycle that grows.
    nearby_loop : float
        With ``compute.certificate_hints``, another loop's cells are the first cut only if every
        loop parameter and damping end is within this fraction of this loop's. Measured once each
        on the fuzzy box: the shipped fuzzy design's cells cut a design 11 % off it in B_t from 604
        solves to 483 (70 -> 53 s), but took the designed-widths design (K_i 90 % off, M 23 times)
        from 371 solves to 542 (49 -> 75 s).
    progress_every : float
        [s] between ``certify_range``'s progress texts (``fimp verify`` prints each).
    """

    first_cells: int = 8
    max_solves: int = 1200
    decay_solves: int = 400
    max_cells: int = 2000
    growth: float = 1.3
    recent_ps: int = 4
    first_points: int = 16
    carried_points: int = 16
    max_rounds: int = 12
    added_per_round: int = 16
    substep_first_points: int = 4
    substep_added_per_round: int = 8
    affine_first: bool = True
    hold_chunk: int = 1024
    point_test_width: float = 0.05
    box_point_width: float = 0.1
    plant_split_width: float = 0.02
    min_cell_width: float = 1e-6
    min_factor_width: float = 1e-4
    end_rtol: float = 1e-9
    segment_rtol: float = 1e-9
    max_monomials: int = 60_000
    max_lifted_substeps: int = 16
    scan_stiffnesses: int = 257
    scan_corner_stiffnesses: int = 33
    scan_dampings: int = 3
    scan_points: int = 65
    interior_dampings: int = 31
    switching_word: int = 6
    nearby_loop: float = 0.25
    progress_every: float = 2.0

    def __post_init__(self) -> None:
        p = "range_settings."
        for name, least in _LEAST.items():
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= least):
                raise SpecError(p + name, value, f"an integer >= {least}")
        if not isinstance(self.affine_first, bool):
            raise SpecError(p + "affine_first", self.affine_first, "true or false")
        for names, allowed, ok in ((_POSITIVE, "a number > 0", lambda v: v > 0),
                                   (_NON_NEGATIVE, "a number >= 0", lambda v: v >= 0)):
            for name in names:
                value = getattr(self, name)
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not ok(value):
                    raise SpecError(p + name, value, allowed)

    def digest_text(self) -> str:
        """Every field and its value, as the hint cache's digest takes them.

        Examples
        --------
        >>> RangeCertificateSettings().digest_text().split("), (")[:2]
        ["[('added_per_round', 16", "'affine_first', True"]
        """
        return repr(sorted((f.name, getattr(self, f.name)) for f in dataclasses.fields(self)))


DEFAULT_RANGE_SETTINGS = RangeCertificateSettings()
