"""The checks of the loop's stability and margins, from its linearisation and from eq. (22).

* :func:`check_eq22` — eq. (22) over the stiffness grid (the one check computed from a formula);
* :func:`check_exact_stability` — ρ(A) of the exact sampled loop at every grid point, with
  :func:`check_stiffness_margin`, the stability proved above the range;
* :func:`check_range_certificate` — stability proved over the whole range and tolerance box;
* :func:`check_inner_margins` — gain and phase margins of the inner position loop.

Each reads the controller from the same CasADi graph the simulator uses (its Jacobian,
:mod:`fuzzimp.design.model.linear`). The point LMI certificate
(:func:`fuzzimp.verify.checks.check_lmi`) stays beside the simulation checks in
:mod:`fuzzimp.verify.checks`; every check here is importable from there too.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fuzzimp.design.model.linear import (
    MARGIN_SCAN_POINTS,
    STIFFNESS_SEARCH_LIMIT,
    delay_tolerance,
    first_unstable_stiffness,
    inner_margins,
    loop_radii,
)
from fuzzimp.design.requirements import (
    RANGE_CHECK,
    damping_ends,
    damping_extremes,
    eq22_required,
    eq22_required_damping,
    lowest_damping,
)
from fuzzimp.design.spec import Spec
from fuzzimp.design.spec_sections import DELAY_SCAN_SAMPLES
from fuzzimp.verify.decision import decide, worst_on_grid
from fuzzimp.verify.range_certificate import certify_range
from fuzzimp.verify.verdict import Check

__all__ = [
    "MARGIN_GAP",
    "MARGIN_PROOF_FACTOR",
    "check_eq22",
    "check_exact_stability",
    "check_inner_margins",
    "check_range_certificate",
    "check_stiffness_margin",
]


def check_eq22(spec: Spec, grid: np.ndarray) -> Check:
    """Eq. (22) at every grid point; value = min B/B_required (>= 1 passes)."""
    imp = spec.impedance
    damping = lowest_damping(spec)
    required = eq22_required_damping(imp.mass, imp.stiffness, grid)
    ratio = damping / required
    value, where = worst_on_grid(grid, ratio, largest=False)
    xi = damping / (2 * math.sqrt(imp.stiffness * imp.mass)) if imp.stiffness > 0 else math.inf
    xi_min = 0.5 * (np.sqrt(1 + 2 * grid / imp.stiffness) - 1) if imp.stiffness > 0 else np.full(grid.size, math.inf)
    return decide(
        spec, "eq22_stability_bound", "Eq. (22) damping bound ξ ≥ ½(√(1+2k) − 1) over the stiffness range",
        value, where,
        evidence={"env_stiffness": grid, "damping": damping, "required_damping": required, "ratio": ratio,
                  "xi": xi, "xi_min": xi_min, "stable_by_eq22": ratio >= 1.0},
    )


def check_exact_stability(spec: Spec, grid: np.ndarray, eq22: Check) -> list[Check]:
    """ρ(A) of the exact sampled loop at every grid point, and the stiffness margin k_e,max."""
    dampings = list(damping_extremes(spec))
    radii, matrices = loop_radii(spec, grid)
    # Closed-loop poles (z-plane) at the ends and middle of the range, for the report's pole map.
    pole_points = sorted({0, grid.size // 2, grid.size - 1})
    poles = {f"{grid[i]:.4g}": np.linalg.eigvals(matrices[0][i]) for i in pole_points}
    value, where = worst_on_grid(grid, radii, largest=True)
    exact_ok = radii < 1.0
    eq22_ok = np.asarray(eq22.evidence["stable_by_eq22"], bool)
    evidence = {
        "env_stiffness": grid, "spectral_radius": radii, "dampings": dampings,
        "decay_rate": -np.log(np.maximum(radii, 1e-300)) / spec.controller.sample_time,
        "eq22_optimistic": grid[eq22_ok & ~exact_ok],  # eq. 22 says stable, exact loop is not
        "eq22_conservative": grid[~eq22_ok & exact_ok],  # eq. 22 says unstable, exact loop is stable
        # eq. 22 itself: a check of the verdict, or only this information (design.stability = "exact",
        # where a design may rely on eq. 22 being conservative: the eq22_conservative points)
        "eq22_required": eq22_required(spec), "eq22_ratio": eq22.evidence["ratio"], "eq22_min_ratio": eq22.value,
        "eq22_worst_case": eq22.worst_case,
        "poles": {k: {"real": v.real, "imag": v.imag} for k, v in poles.items()},
    }
    spectral = decide(
        spec, "exact_spectral_radius", "Spectral radius of the linearised sampled closed loop (plant, PID, "
        "admittance, ZOH, delay, filter)", value, where, evidence=evidence,
    )
    return [spectral, check_stiffness_margin(spec), check_delay_margin(spec, grid)]


DELAY_TITLE = ("Delay margin: samples of command delay beyond controller.delay_samples with which the linearised "
               "loop stays stable at every grid stiffness and fixed damping end (nominal plant; sampled)")


def check_delay_margin(spec: Spec, grid: np.ndarray) -> Check:
    """How many more samples of command delay than ``controller.delay_samples`` the loop tolerates.

    Every delay from 0 up to :data:`~fuzzimp.design.spec_sections.DELAY_SCAN_SAMPLES` is tried in turn
    (:func:`~fuzzimp.design.model.linear.delay_tolerance`: the loop's own transition matrices, broken
    at the command and closed through the delay line, exact), at the grid's stiffnesses and the law's
    fixed damping ends with the nominal plant, until one is unstable there (ρ(A) >= 1: a witness).
    The value is the largest delay with every shorter one stable, less the spec's own; it passes
    when it reaches ``verify.min_delay_margin``. Sampled, not proved: the spec's own delay is what
    ``lmi_range_certificate`` proves over the range and the box; a fieldbus whose delay jitters by a
    sample needs this margin. The force sensor's delay (``controller.force_delay_samples``) is kept.
    """
    own = spec.controller.delay_samples
    top = max(DELAY_SCAN_SAMPLES, own + spec.verify.min_delay_margin)
    dampings = [float(b) for b in damping_extremes(spec)]
    largest, first = delay_tolerance(spec, grid, dampings, top)
    if first is None:
        where = f"stable with every delay up to {top} samples (the scan's end), at every grid point"
    else:
        where = (f"stable with every delay up to {largest} samples; unstable with {first['delay']} at K_e = "
                 f"{first['env_stiffness']:.6g} N m/rad, B = {first['damping']:.6g} (rho = "
                 f"{first['spectral_radius']:.6g})")
    return decide(
        spec, "delay_margin", DELAY_TITLE, float(largest - own), where, lower_bound=first is None,
        evidence={"largest_stable_delay": largest, "own_delay": own, "force_delay": spec.controller.force_delay_samples,
                  "first_unstable": first, "scanned_up_to": top, "env_stiffness": grid, "dampings": dampings,
                  "sample_time": spec.controller.sample_time,
                  "largest_stable_delay_seconds": largest * spec.controller.sample_time,
                  "proves": "nothing over the range or the box: every delay from 0 to largest_stable_delay is "
                            "stable at the grid's stiffnesses and the fixed damping ends with the nominal plant "
                            "(sampled); first_unstable, if any, is a witness (an exact transition matrix with "
                            "spectral radius >= 1)"})


MARGIN_PROOF_FACTOR = 4.0  # the stiffness margin is proved up to this multiple of K_max (at least the required one)
# the proof aims this fraction below the first unstable K_e the scan found: its cells shrink as ρ -> 1
# there (measured on the direct-drive window of tests/verify/test_checks.py: 1 % short took 651 cells
# and the whole 1,200-solve budget, 17 s; 5 % short a fraction of that)
MARGIN_GAP = 0.05
MARGIN_DECAY_RATE = 1e-12  # [1/s] the margin's certificate proves stability alone (ρ < 1 - 1e-6 per sample)
MARGIN_TITLE = ("Stiffness margin: stability proved for every K_e from the range's end up to k_e,max and every B(k) "
                "in [B_min, B_max] (range certificate, nominal plant)")


def _margin_spec(spec: Spec, top: float) -> Spec:
    """The spec whose range certificate is the margin's proof: the stiffness range's end up to
    ``top``, the nominal plant (the box is the range check's)."""
    hi = float(spec.environment.stiffness_range[1])
    return dataclasses.replace(
        spec, environment=dataclasses.replace(spec.environment, stiffness_range=(hi, top),
                                              stiffness=min(max(spec.environment.stiffness, hi), top)),
        verify=dataclasses.replace(spec.verify, box_certificate=False, min_decay_rate=MARGIN_DECAY_RATE))


def _proved_from(cells: list[dict], start: float) -> float:
    """The end of the certified cells' union that runs without a gap from ``start``."""
    reach = start
    for lo, hi in sorted(tuple(c["stiffness"]) for c in cells):
        if lo > reach * (1.0 + 1e-12):
            break
        reach = max(reach, hi)
    return reach


def check_stiffness_margin(spec: Spec) -> Check:
    """How far above the range the loop is proved stable, and the first instability found above it.

    The range certificate (:func:`~fuzzimp.verify.range_certificate.certify_range`) on
    ``[K_max, f K_max]`` (f = max(:data:`MARGIN_PROOF_FACTOR`, ``verify.min_stiffness_margin``),
    nominal plant, every B(k) of the law's range switching) proves stability on the cells it
    certifies (up to :data:`MARGIN_GAP` below the first instability the scan found, if it is
    nearer); the value is the end of those cells' gapless union from K_max, a lower bound on
    the true margin, and passes when it reaches ``verify.min_stiffness_margin × K_max``. Beyond
    the proof, a scan of :data:`~fuzzimp.design.model.linear.MARGIN_SCAN_POINTS` log-spaced stiffnesses up to
    ``STIFFNESS_SEARCH_LIMIT × K_max`` reports the first unstable K_e it finds (sampled); an
    unstable window between the proof's end and that limit is named in ``worst_case``.
    """
    hi = float(spec.environment.stiffness_range[1])
    factor = max(MARGIN_PROOF_FACTOR, spec.verify.min_stiffness_margin)
    scan_top = hi * max(STIFFNESS_SEARCH_LIMIT, factor)
    found = first_unstable_stiffness(spec, hi, scan_top, list(damping_ends(spec)))
    first = None if found is None else found[1]
    # the proof stops short of a found instability (its cells would only end at the witness)
    top = factor * hi if first is None else min(factor * hi, first / (1.0 + MARGIN_GAP))
    cert = certify_range(_margin_spec(spec, top)) if top > hi * (1.0 + 1e-9) else None
    proved = hi if cert is None else _proved_from(cert.cells, hi)
    ce = None if cert is None else cert.counterexample
    unstable_ce = ce is not None and ce.get("spectral_radius", 0.0) >= 1.0
    if unstable_ce and (first is None or ce["env_stiffness"] < first):
        first = float(ce["env_stiffness"])  # the certificate's own counterexample (any damping of the range)
    if first is not None and first < proved:  # a proof and a witness cannot both hold: a bug, never a verdict
        raise RuntimeError(f"the stiffness margin's proof covers K_e = {first:.6g} N m/rad where A is unstable")
    if first is not None:
        where = (f"proved stable up to K_e = {proved:.6g} N m/rad ({proved / hi:.4g} x the range's end); "
                 f"unstable at K_e = {first:.6g} N m/rad ({first / hi:.4g} x)")
    else:
        where = (f"proved stable up to K_e = {proved:.6g} N m/rad ({proved / hi:.4g} x the range's end); no "
                 f"instability found by a scan of {MARGIN_SCAN_POINTS} stiffnesses up to {scan_top:.6g} N m/rad")
    reason = ""
    required = spec.verify.min_stiffness_margin * hi
    if proved < required and cert is not None and (first is None or first >= required) and cert.reason:
        reason = f"not proved above K_e = {proved:.6g} N m/rad: {cert.reason}"
    proof = {"target": top, "cells": 0, "failed_cells": 0, "solves": 0, "reason": "not run: the first unstable "
             "stiffness is within MARGIN_GAP of the range's end"} if cert is None else {
        "target": top, "cells": len(cert.cells), "failed_cells": len(cert.failed), "solves": cert.solves,
        "degree": cert.degree, "substeps": cert.substeps, "lifted": cert.lifted, "dampings": list(cert.dampings),
        "reason": cert.reason, "counterexample": ce}
    return decide(
        spec, "stiffness_margin", MARGIN_TITLE, proved, where, lower_bound=True, reason=reason,
        evidence={"k_e_max_proved": proved, "range_max": hi, "ratio": proved / hi,
                  "required_ratio": spec.verify.min_stiffness_margin, "proof": proof,
                  "first_unstable": first, "first_unstable_ratio": None if first is None else first / hi,
                  "scan": {"points": MARGIN_SCAN_POINTS, "up_to": scan_top, "dampings": "each end, fixed"},
                  "proves": "stability (a quadratic Lyapunov function per cell) for every K_e in [K_max, "
                            "k_e_max_proved] and every B(k) in [B_min, B_max], nominal plant; the scan above it "
                            "is sampled (a witness if it finds one, no proof if it does not)"},
    )


RANGE_TITLE = ("Stability proved for every K_e in the range, every plant in the tolerance box and arbitrary B(k) "
               "in [B_min, B_max], and the required decay rate where the evidence's decay_share says: one "
               "quadratic Lyapunov function per cell of the box")
RANGE_TITLE_NOMINAL = ("Stability proved for every K_e in the range and arbitrary B(k) in [B_min, B_max], and the "
                       "required decay rate where the evidence's decay_share says: one quadratic Lyapunov function "
                       "per stiffness cell (nominal plant: verify.box_certificate = false or no tolerance box)")


def check_range_certificate(spec: Spec, progress=None) -> Check:
    """The LMI over the whole stiffness range and tolerance box, cell by cell
    (:mod:`fuzzimp.verify.range_certificate`).

    Each cell proves ρ(A) < exp(-verify.min_decay_rate T_s) (the decay requirement of
    ``exact_spectral_radius``, there judged at the grid's points; 1 - 1e-6 where it is looser) or,
    where no certificate at that rate exists and no matrix decays slower, stability alone
    (``decay_share`` is the share proved at the rate). The value is the share of the box (log K_e
    × the plant factors) no certified cell covers: 0 passes. A counterexample (a matrix of the loop
    with spectral radius at or above the required rate, or a damping cycle that grows as fast) is
    named in ``worst_case`` with its plant and fails the check. ``progress``: see
    :func:`~fuzzimp.verify.range_certificate.certify_range`.
    """
    cert = certify_range(spec, progress)
    ce = cert.counterexample
    if ce is not None:
        where = f"K_e = {ce['env_stiffness']:.6g} N m/rad" + (
            f", B = {ce['damping']:.6g}" if ce.get("damping") is not None else "") + "".join(
            f", {name} x {factor:.6g}" for name, factor in (ce.get("plant_scale") or {}).items())
    elif cert.failed:
        first = cert.failed[0]["stiffness"]
        where = f"K_e in [{first[0]:.6g}, {first[1]:.6g}] N m/rad"
    else:
        where = f"{len(cert.cells)} cells, degrees {cert.degree} in K_e" + "".join(
            f", {name}" for name, _, _ in cert.plant_box) + (
            f", through the sample's stages ({cert.substeps} RK4 substeps)" if cert.lifted else "") + (
            f"; the decay rate proved on {cert.decay_share:.4g} of it")
    title = RANGE_TITLE if cert.plant_box else RANGE_TITLE_NOMINAL
    return decide(spec, RANGE_CHECK, title, cert.uncertified_share, where, evidence=cert.evidence(),
                  reason=cert.reason)


def check_inner_margins(spec: Spec) -> tuple[list[Check], dict]:
    """Gain and phase margins of the inner position loop, free and in contact.

    The loop is the graph's own linearisation (:func:`fuzzimp.design.model.linear.inner_loop`:
    the RK4 plant step and the controller step the simulation and the generated C run).
    """
    margins = inner_margins(spec)
    g_case, gm = margins.worst_gain
    p_case, pm = margins.worst_phase
    checks = [
        decide(spec, "inner_gain_margin", "Inner-loop gain margin (discrete PID × sampled plant, from the graph)",
               gm, g_case, evidence={"gain_margin_db": margins.gain_margin_db, "bode": margins.bode,
                                     "contact": margins.contact}),
        decide(spec, "inner_phase_margin", "Inner-loop phase margin (discrete PID × sampled plant, from the graph)",
               pm, p_case, evidence={"phase_margin_deg": margins.phase_margin_deg, "contact": margins.contact}),
    ]
    return checks, {"gain_margin_db": margins.gain_margin_db, "phase_margin_deg": margins.phase_margin_deg}
