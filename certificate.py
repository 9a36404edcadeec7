"""Re-check a verdict's Lyapunov certificate from verdict.json alone, with numpy alone.

``fimp certificate check RUN_DIR`` (or :func:`check_run`) reads the run folder's verdict.json
and re-verifies every inequality the LMI check (``lmi_common_lyapunov``, docs/verify.md) claims,
without CasADi, cvxpy or anything else of the toolkit: an auditor can run this file beside the
verdict, or read it, and need not trust the solver or the code that called it. (Its only imports of
the toolkit: :mod:`fuzzimp.certificate_loop`, numpy; :mod:`fuzzimp.errors` and the bounded JSON
reader of :mod:`fuzzimp.textfile`, the standard library.) A verdict whose values are not of the
types the checker reads them as (:func:`verdict_structure`) is refused before anything is checked.
A ``fimp commission`` folder's tolerance box is re-derived too, from its identify.json
(:mod:`fuzzimp.certificate_identify`: the box's arithmetic, tied to the verified spec).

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

Where each part of the checker lives (sibling modules of this one, numpy only): the verdict's
structure, :mod:`fuzzimp.certificate_records`; a finding and what every certificate is checked by
(1-3), :mod:`fuzzimp.certificate_claims`; the points (1-5), :mod:`fuzzimp.certificate_points`; the
polynomial algebra, :mod:`fuzzimp.certificate_polynomials`; the range certificate's pieces,
:mod:`fuzzimp.certificate_pieces`, and its cells, cover and verdict (6-8),
:mod:`fuzzimp.certificate_cells`; the loop, :mod:`fuzzimp.certificate_loop`. This module reads the
run folder and puts them together; the parts' public names are re-exported here.

Exit codes: 0 every inequality re-verified; 1 one failed (each failure printed); 2 the folder or
the verdict cannot be read.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from fuzzimp.certificate_cells import covered, range_findings
from fuzzimp.certificate_claims import Finding
from fuzzimp.certificate_loop import sampled_loop
from fuzzimp.certificate_points import point_findings
from fuzzimp.certificate_polynomials import (LIFTED_INPUT, axis_map, bernstein_tensor, bernstein_vertices,
                                             lifted_coordinates, lifted_reduced, lifted_selection, lifted_values,
                                             polynomial_at, polynomial_product, polynomial_values, reduced,
                                             substituted)
from fuzzimp.certificate_records import CHECK, verdict_structure
from fuzzimp.errors import RunFolderError
from fuzzimp.textfile import MAX_JSON_BYTES, UnreadableFile, parse_json, read_json, read_text, shortened

# LIFTED_INPUT too: the toolkit's range certificate imports it from here
__all__ = ["LIFTED_INPUT", "Finding", "axis_map", "bernstein_tensor", "bernstein_vertices", "check_run",
           "check_verdict", "covered", "lifted_coordinates", "lifted_reduced", "lifted_selection", "lifted_values",
           "polynomial_at", "polynomial_product", "polynomial_values", "reduced", "substituted", "verdict_structure"]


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
    return findings + point_findings(check, points, spec, loop, (k_lo, k_hi)) + range_findings(verdict, loop)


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
    return findings + check_verdict(verdict, str(path)) + _identification(folder, verdict)


def _identification(folder: Path, verdict: dict) -> list[Finding]:
    """A commissioned folder's box re-derived from identify.json (:mod:`fuzzimp.certificate_identify`),
    the file tied to the manifest's hash; nothing for any other folder."""
    from fuzzimp.certificate_identify import SCHEMA, identification_findings

    path = folder / "identify.json"
    if not path.is_file():
        return []
    try:
        text = read_text(path, max_bytes=MAX_JSON_BYTES)
        data = parse_json(text, str(path))
    except UnreadableFile as exc:
        return [Finding("identify.json", False, f"unreadable: {exc.reason}")]
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        return []  # an identification of fimp identify's own, not a commissioned box
    findings = []
    try:
        recorded = read_json(folder / "manifest.json")["files"]["identify.json"]["sha256"]
        actual = hashlib.sha256(text.encode("utf-8")).hexdigest()
        findings.append(Finding("manifest.json", actual == recorded, "identify.json matches its recorded SHA-256"
                                if actual == recorded else "identify.json has changed since the run wrote it"))
    except (UnreadableFile, KeyError, TypeError):
        findings.append(Finding("manifest.json", False, "no SHA-256 of identify.json in a readable manifest"))
    return findings + identification_findings(data, verdict)
