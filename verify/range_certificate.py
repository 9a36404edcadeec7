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
stability alone, when it is narrower than ``plant_split_width``), at the middle of the plant factor
along which A changes most; until every cell is certified, a matrix with
spectral radius >= 1 is found (the counterexample: the check fails with it), or the solve budget is
spent (the check fails, naming the uncovered cells). After the first cell that fails for good, the
remaining ones are tried once each without splitting (the check has failed; its uncertified share
is then an upper bound).

With several RK4 substeps A's degree grows by 4 per substep in every plant factor; past
``max_monomials`` a box's cells are certified through the sample's stages instead
(:mod:`fuzzimp.verify.lifted`: the controller's sample with the first substep, then each later
substep, one quadratic form per stage), whose polynomials are of one substep's degree.

What it does not prove: loops whose A is not polynomial on a cell (Coulomb friction or cosine
gravity linearised: the check then fails as not proved); plant parameters changing while the axis
runs (each cell has its own P; the plant is one point of the box) or stiffness changing between
cells; anything the linearisation leaves out (saturation, loss of contact: the whole-press
analysis of each run covers those). The Lyapunov inequalities themselves are re-verified with
numpy at the margin of :mod:`fuzzimp.verify.lmi` and again, from verdict.json alone, by ``fimp
certificate check``.

The rooms: this module holds the entry points (:func:`certify_range`, :func:`certificate_key`) and
the refinement loop (a cell certified, split or given up; its SDPs); :mod:`~fuzzimp.verify.range_pieces`
the polynomial pieces, the cells' control points and the numpy check of a P at them;
:mod:`~fuzzimp.verify.range_scan` the searches for a counterexample; :mod:`~fuzzimp.verify.range_hints`
the hints of an earlier run; :mod:`~fuzzimp.verify.range_result` the outcome and its evidence; and
:mod:`~fuzzimp.verify.range_settings` every tunable, typed (:class:`RangeCertificateSettings`). Each
tunable can also still be read and set here by its former module name, the field in capitals
(``range_certificate.MAX_MONOMIALS = 0`` proves every box through its stages): setting one replaces
that field of the settings :func:`certify_range` takes when it is given none.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import sys
import time
import types

import numpy as np

from fuzzimp.design.model.loop import FIXED_DAMPING, PARAMETERS, loop_parameters, loop_structure
from fuzzimp.design.model.polynomial import BranchSwitch, NotPolynomial
from fuzzimp.design.requirements import damping_ends
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SolverFailure
from fuzzimp.verify.lifted import lifted_certificate, lifted_tops
from fuzzimp.verify.lmi import stability_certificate
from fuzzimp.verify.range_hints import (_Hinted, _load_hint, _loop_signature, _method, _partition_of_another,
                                        _replayed, _reset, _store_hint, certificate_key)
from fuzzimp.verify.range_hints import _hint_path  # noqa: F401 - tests read a spec's hint file by it, here
from fuzzimp.verify.range_pieces import (STABILITY_RATE, _all_hold, _Box, _cell, _lifted_holds, _record, _piece,
                                         _tops, _violations, certificate_rate, plant_box)
from fuzzimp.verify.range_result import RangeCertificate, _conclusion
from fuzzimp.verify.range_scan import (_cell_radii, _corner_sigmas, _damping_segment_residual, _diagnosed,
                                       _scanned_counterexample, _unstable_point)
from fuzzimp.verify.range_settings import DEFAULT_RANGE_SETTINGS, RangeCertificateSettings

__all__ = ["RangeCertificate", "RangeCertificateSettings", "DEFAULT_RANGE_SETTINGS", "certificate_key",
           "certify_range"]

SOLVER_FAILED = "the SDP solver failed"  # a cell's reason when Clarabel itself failed (not refined)


def certify_range(spec: Spec, progress=None, settings: RangeCertificateSettings | None = None) -> RangeCertificate:
    """Certify the stiffness range × the tolerance box × the law's damping range cell by cell
    (module docstring). ``progress``, if given, receives a short text at most every
    ``settings.progress_every`` seconds while cells are certified (a five-factor box takes about a
    minute): the cells certified so far and the share of the box they cover. ``settings``: how the
    cells are found (:class:`~fuzzimp.verify.range_settings.RangeCertificateSettings`; by default
    :data:`DEFAULT_RANGE_SETTINGS` with any field set by its module name, below)."""
    start = time.perf_counter()
    settings = _default_settings if settings is None else settings
    lo, hi = (float(v) for v in spec.environment.stiffness_range)
    dampings = damping_ends(spec)
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    parameters = []
    for b in dampings:
        p = loop_parameters(spec)
        p[PARAMETERS["impedance_damping"]] = b
        parameters.append(p)
    box = plant_box(spec) if spec.verify.box_certificate else ()
    out = RangeCertificate((lo, hi), dampings, None, box, rate=certificate_rate(spec), settings=settings)
    out.context = (spec, structure)
    out.progress, out.said = progress, start  # (the first text after progress_every seconds of work)
    out.segment_residual = _damping_segment_residual(spec, structure, dampings, lo, hi, settings.segment_rtol)
    if not out.segment_residual <= settings.segment_rtol:
        out.reason = (f"not proved: A(K_e, B) at interior dampings is off the segment between B_min and B_max by "
                      f"{out.segment_residual:.3g} (relative), so the damping ends do not enclose the law's range")
        out.failed = [{**_Box(lo, hi, box).record(), "reason": "damping range not enclosed"}]
        out.wall_time = time.perf_counter() - start
        return out

    out.substeps = structure.substeps
    monomials = (2 * structure.substeps + 1) * (4 * structure.substeps + 1) ** len(box)
    # each RK4 substep raises A's degree by 4 in each plant factor: past max_monomials the box's cells
    # are certified through the substeps (verify.lifted), whose stages are of one substep's degree
    out.lifted = bool(box) and monomials > settings.max_monomials
    if out.lifted:  # its cells take G's control points at the damping ends: G must be on their segment too
        out.segment_residual = max(out.segment_residual,
                                   _damping_segment_residual(spec, structure, dampings, lo, hi, settings.segment_rtol,
                                                             stage=True))
        if not out.segment_residual <= settings.segment_rtol:
            out.reason = (f"not proved: the controller's stage G(K_e, B) at interior dampings is off the segment "
                          f"between B_min and B_max by {out.segment_residual:.3g} (relative), so the damping ends do "
                          "not enclose the law's range")
            out.failed = [{**_Box(lo, hi, box).record(), "reason": "damping range not enclosed"}]
            out.wall_time = time.perf_counter() - start
            return out
    out.counterexample = _scanned_counterexample(spec, structure, dampings, lo, hi, box, out.rate, settings)
    if out.counterexample is not None:  # an unstable matrix of the loop: no certificate can exist
        out.failed = [{**_Box(lo, hi, box).record(), "reason": "not attempted: the loop is unstable in the box"}]
    elif out.lifted and structure.substeps > settings.max_lifted_substeps:  # each SDP would hold n - 1 forms
        out.reason = (f"not proved: with {structure.substeps} RK4 substeps the box is proved through the sample's "
                      f"stages, whose SDPs hold one 10 x 10 form per substep and grow with them (at most "
                      f"{settings.max_lifted_substeps} are taken on: 8 take about 2 minutes here); lower "
                      "controller.substeps, or set verify.box_certificate = false to prove the nominal plant (the box "
                      "is then sampled and searched)")
        out.failed = [{**_Box(lo, hi, box).record(), "reason": "too many substeps for the stages' SDPs"}]
        out.wall_time = time.perf_counter() - start
        return out
    if out.counterexample is None:
        try:  # A on the whole box, one polynomial if no branch switches there (each cell re-expresses it)
            out.pieces.append(_piece(spec, structure, parameters, _Box(lo, hi, box), out.lifted,
                                     end_rtol=settings.end_rtol))
        except BranchSwitch:
            pass  # the cells make their own pieces
        except NotPolynomial as exc:
            out.failed = [{**_Box(lo, hi, box).record(), "reason": f"A is not a polynomial on the box: {exc}"}]
            out.reason = _not_polynomial(exc)
            out.wall_time = time.perf_counter() - start
            return out
    edges = np.geomspace(lo, hi, settings.first_cells + 1) if hi > lo else np.array([lo, hi])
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


def _replayed_or_refined(spec: Spec, out: RangeCertificate, parameters: list, todo: list) -> None:
    """The cells from the cache or refined from ``todo``. By default only a fresh run's own record
    is replayed (to the bit: :func:`_replayed`); with ``compute.certificate_hints`` any hint of the
    loop, and a near loop's cells as the first cut (both change which cells are recorded)."""
    hinted = spec.compute.certificate_hints
    hint = _load_hint(spec)
    if hint is not None and not (hinted or (hint.get("fresh") is True and hint.get("method") == _method(out.settings))):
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


def _refine(out: RangeCertificate, parameters: list, todo: list[_Box]) -> None:
    """Certify, split or give up on each cell in turn (splits go to the front)."""
    settings = out.settings
    evaluated = 0
    while todo:
        cell = todo.pop(0)
        if out.counterexample is not None or out.solves >= settings.max_solves or evaluated >= settings.max_cells:
            why = "not attempted: a counterexample was found" if out.counterexample else (
                f"not attempted: the budget of {settings.max_solves} SDP solves or {settings.max_cells} cells was spent")
            out.failed.append({**cell.record(), "reason": why})
            continue
        last = out.cells[-1] if out.cells else None
        if last is not None and last["stiffness"][1] == cell.a and last["plant_box"] == cell.record()["plant_box"]:
            # the certified neighbour's width (log K_e) says how wide a cell here can be: march on at
            # settings.growth times it instead of trying the whole remainder and halving down again
            width = settings.growth * math.log(last["stiffness"][1] / last["stiffness"][0])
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
    axes = _splittable(box, out.settings) if not out.failed else []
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
    narrow = box.b / box.a - 1.0 < out.settings.point_test_width  # only then ask whether an end fails as a point
    decay = cell["rate"] < STABILITY_RATE
    # at the decay rate, a cell whose plant box has no certificate even at one of its end stiffnesses
    # falls back at once (no cut along K_e can help there, and the decay is not pursued into the box;
    # a nominal cell is cut as before: its point tests are the narrow ones below)
    hopeless = decay and bool(box.factors) and not out.failed and any(
        _point_fails(out, parameters, k, box.factors, cell["rate"]) for k in (box.a, box.b))
    if axes and out.solves < out.settings.max_solves and not hopeless and not (
            narrow and any(_point_fails(out, parameters, k, (), cell["rate"]) for k in (box.a, box.b))):
        axis = _split_axis(out, parameters, cell, axes)
        if axis == 0 or not decay:  # (the decay is not pursued into the plant box: it falls back here)
            return _split(box, axis)
    if decay and not out.failed and out.solves < out.settings.max_solves:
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
    settings = out.settings
    points = cell["vertices"]
    corners = cell["corners"]  # the SDP starts on the corners nearest instability (its cost grows with its matrices)
    radii = np.max(np.abs(np.linalg.eigvals(points[corners])), axis=1)
    active = np.sort(corners[np.argsort(-radii, kind="stable")[:settings.first_points]])
    before = out.active.get(cell["piece"]) if settings.carried_points else None
    if before is not None and before.max(initial=-1) < points.shape[0]:
        active = np.union1d(active, before)
    # where a P is checked first: those points and where the last P on this piece failed
    failed_before = out.failing.get(cell["piece"], np.zeros(0, dtype=int))
    likely = np.union1d(active, failed_before[failed_before < points.shape[0]])
    recent = out.recent.setdefault(cell["piece"], []) if cell["piece"] is not None else []
    for earlier in reversed(recent):
        if earlier.P.shape == points.shape[1:] and earlier.decay_rate <= cell["rate"] and _all_hold(
                points, earlier.P, earlier.decay_rate, earlier.margin, likely, settings.hold_chunk):
            out.inherited += 1
            return _Hinted(earlier.P, earlier.decay_rate, earlier.margin), ""
    note = "no solve"
    for _ in range(settings.max_rounds):
        if out.solves >= settings.max_solves:
            return None, f"the budget of {settings.max_solves} SDP solves was spent"
        out.solves += 1
        try:  # (a point cell's control points repeat along K_e: each distinct matrix once)
            cert = stability_certificate(list(np.unique(points[active], axis=0)), rho=cell["rate"])
        except SolverFailure as exc:
            return None, f"{SOLVER_FAILED}: {exc}"
        if not cert.feasible:
            return None, cert.reason
        recent[:] = ([*recent, _Hinted(cert.P, cert.decay_rate, cert.margin)][-settings.recent_ps:]
                     if settings.recent_ps else [])
        bad, tops = _violations(points, cert.P, cert.decay_rate, cert.margin, settings.hold_chunk)
        if bad.size == 0:
            if cell["piece"] is not None:  # the points that bound P most start the next cell's SDP
                tight = _tops(points[active], cert.P, cert.decay_rate)
                out.active[cell["piece"]] = np.sort(active[np.argsort(-tight, kind="stable")[:settings.carried_points]])
            return cert, ""
        new = bad[np.argsort(-tops, kind="stable")]
        if cell["piece"] is not None:
            out.failing[cell["piece"]] = new[:settings.added_per_round]
        new = new[~np.isin(new, active)][:settings.added_per_round]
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
    settings = out.settings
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
    worst = np.sort(order[:settings.first_points])
    s_active = (cell["s_corners"][order[:settings.substep_first_points]] if cell["substeps"] > 1
                else np.zeros(0, dtype=int))
    h_active = np.concatenate([cell["h_corners"][worst + j * len(sigmas)] for j in range(radii.shape[0])])
    note = "no solve"
    affine = settings.affine_first and cell["substeps"] > 2  # (with two substeps the forms are the same)
    for _ in range(settings.max_rounds):
        if out.solves >= settings.max_solves:
            return None, f"the budget of {settings.max_solves} SDP solves was spent"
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
        recent[:] = [*recent, cert][-settings.recent_ps:] if settings.recent_ps else []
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
        h_new = h_new[~np.isin(h_new, h_active)][:settings.added_per_round]
        s_new = s_new[~np.isin(s_new, s_active)][:settings.substep_added_per_round]
        if h_new.size == 0 and s_new.size == 0:
            return None, note
        h_active, s_active = np.union1d(h_active, h_new), np.union1d(s_active, s_new)
    return None, note


def _splittable(box: _Box, settings: RangeCertificateSettings) -> list[int]:
    """Coordinates the cell may still be split along: 0 for K_e, i for the i-th plant factor."""
    axes = [0] if box.b / box.a - 1.0 > settings.min_cell_width else []
    return axes + [i for i, (_, lo, hi) in enumerate(box.factors, start=1) if hi - lo > settings.min_factor_width]


def _split_axis(out: RangeCertificate, parameters, cell: dict, axes: list[int]) -> int:
    """Where to cut a cell that has no certificate: along K_e, unless the cell is already narrow
    in K_e and the plant box at one of its end stiffnesses has no certificate even there (then no
    cut along K_e can help: the box is too wide for one P, as on the shipped fuzzy design at
    K_e = 100), or the cell proves stability alone and is narrower than ``settings.plant_split_width`` (cuts
    along K_e would help, but only down to cells a fraction of a per cent wide); then along the
    plant factor across which A changes most."""
    box = cell["box"]
    plant_axes = [a for a in axes if a > 0]
    if not plant_axes:
        return 0
    narrow, settings = box.b / box.a - 1.0, out.settings
    if 0 not in axes or (cell["rate"] >= STABILITY_RATE and narrow < settings.plant_split_width) or (
            narrow < settings.box_point_width and any(_point_fails(out, parameters, k, box.factors, cell["rate"])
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


# ----------------------------------------------------------------------------- the former module constants

_default_settings = DEFAULT_RANGE_SETTINGS  # what certify_range takes when it is given no settings


def _former_name(field_name: str) -> property:
    """The settings' field ``field_name`` as a module attribute: read from, and set into (a new
    settings object, validated), the settings :func:`certify_range` takes when it is given none."""

    def read(module: types.ModuleType):
        return getattr(module._default_settings, field_name)

    def write(module: types.ModuleType, value) -> None:
        module._default_settings = dataclasses.replace(module._default_settings, **{field_name: value})

    return property(read, write, doc=f"``{field_name}`` of the default settings (former module constant)")


# Each field of RangeCertificateSettings in capitals, as the module constant it was (module
# ``__class__`` assignment, as fuzzimp.verify does): a benchmark's ablation or a test's
# ``monkeypatch.setattr(range_certificate, "MAX_MONOMIALS", 0)`` still changes what certify_range
# runs with by default, and is undone exactly (a data descriptor: its old value is read, not looked
# up in the module's dict). New code passes ``settings=``.
sys.modules[__name__].__class__ = type("_RangeCertificateModule", (types.ModuleType,), {
    f.name.upper(): _former_name(f.name) for f in dataclasses.fields(RangeCertificateSettings)})
