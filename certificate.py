"""Re-check a verdict's Lyapunov certificate from verdict.json alone, with numpy alone.

``fimp certificate check RUN_DIR`` (or :func:`check_run`) reads the run folder's verdict.json
and re-verifies every inequality the LMI check (``lmi_common_lyapunov``, docs/verify.md) claims,
without CasADi, cvxpy or anything else of the toolkit: an auditor can run this file beside the
verdict, or read it, and need not trust the solver or the code that called it.

For every stiffness point the verdict says is certified, with its recorded P, rate ρ, margin and
vertex matrices A_i (the loop's one-sample transition matrices at that stiffness and each vertex
damping, in the recorded balanced coordinates):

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

The range certificate (``lmi_range_certificate``) is re-verified the same way, cell by cell. Each
certified cell records, for each damping end, the polynomial ``A(σ) = Σ_j C_j σ^j`` that A is on
the cell's stiffness interval (σ = -1 at its low end, +1 at its high end), with its P, rate and
margin. The checker computes the polynomial's Bernstein control points itself
(:func:`bernstein_vertices`: their convex hull holds every A(σ), σ in [-1, 1]) and checks:

6. every cell as in 1-3, at every control point of every damping end, and the cell's dampings
   span the law's range as in 4;
7. the cells cover the spec's stiffness range: the first starts at its low end, the last ends at
   its high end, each starts where the one before ends;
8. neighbouring cells' polynomials meet: A at the end of one equals A at the start of the next
   (to ``JOIN_RTOL``, in the original state coordinates), so the pieces are one function;
9. the check passed only if the cells cover the whole range, every one re-verified, and its value
   (the uncovered share of the range in log K_e) follows.

Also reported, not re-derived: the matrices and polynomials come from the toolkit's
linearisation of the loop (re-deriving them needs the CasADi graph), and that A at any damping
in [B_min, B_max] lies on the segment between the two ends (a property of the admittance's
discretisation, docs/verify.md). What the point certificate proves is the recorded points; the
range certificate, the whole stiffness range (docs/verify.md says what is proved where). A
changed verdict.json that no longer matches the run's manifest.json is reported as such.

Exit codes: 0 every inequality re-verified; 1 one failed (each failure printed); 2 the folder or
the verdict cannot be read.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Finding", "bernstein_vertices", "check_run", "check_verdict", "polynomial_at"]

CHECK = "lmi_common_lyapunov"
RANGE_CHECK = "lmi_range_certificate"
JOIN_RTOL = 1e-8  # neighbouring cells' polynomials must agree at their common end to this (relative)
SYMMETRY_TOL = 1e-12  # relative; P is written symmetric, so any asymmetry is an edit
RANGE_TOL = 1e-12  # relative agreement of recorded end points with the spec's
# The least margin a certificate may claim (the toolkit's own, verify.lmi.DEFAULT_MARGIN): below it
# the strict inequalities would stand on rounding (~ m eps |A|² |P| for the re-check's products).
MIN_MARGIN = 1e-9


def bernstein_vertices(coefficients) -> np.ndarray:
    """Matrices whose convex hull holds ``A(σ) = Σ_j C_j σ^j`` for every σ in [-1, 1].

    ``coefficients`` is ``(C_0, ..., C_d)``, shape (d + 1, m, m). The result is the polynomial's
    Bernstein control points on [-1, 1], shape (d + 1, m, m): with σ = 2s - 1,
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
    d = C.shape[0] - 1
    # σ^j = (2s - 1)^j = Σ_i C(j, i) 2^i (-1)^(j-i) s^i: power coefficients in s
    power = np.zeros_like(C)
    for j in range(d + 1):
        for i in range(j + 1):
            power[i] += math.comb(j, i) * 2.0 ** i * (-1.0) ** (j - i) * C[j]
    # s^i = Σ_{k>=i} C(k, i) / C(d, i) B_k,d(s)
    out = np.zeros_like(C)
    for k in range(d + 1):
        for i in range(k + 1):
            out[k] += math.comb(k, i) / math.comb(d, i) * power[i]
    return out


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


def _point(k: int, point: dict, expected_damping: tuple[float, float]) -> list[Finding]:
    where = f"point {k} (K_e = {point.get('env_stiffness')})"
    try:
        states = point["states"]
        P = _matrix(point["P"], "P", len(states))
        vertices = [_matrix(A, f"vertex_matrices[{i}]", len(states)) for i, A in enumerate(point["vertex_matrices"])]
        rho, margin = float(point["decay_rate"]), float(point["margin"])
        damping = [float(b) for b in point["vertex_damping"]]
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(where, False, f"malformed certificate: {exc}")]
    if not vertices or len(vertices) != len(damping):
        return [Finding(where, False, f"{len(vertices)} vertex matrices for {len(damping)} vertex dampings")]
    out = _lyapunov(where, P, rho, margin, [(f"vertex B = {b:.6g}", A) for b, A in zip(damping, vertices)])
    return out + [_damping_cover(where, damping, expected_damping)]


def _damping_cover(where: str, damping: list[float], expected: tuple[float, float]) -> Finding:
    lo, hi = expected
    covers = _close(min(damping), lo) and _close(max(damping), hi)
    return Finding(where, covers, f"vertex dampings span [{min(damping):.6g}, {max(damping):.6g}]"
                                  + ("" if covers else f", the law's range is [{lo:.6g}, {hi:.6g}]"))


def _lyapunov(where: str, P: np.ndarray, rho: float, margin: float, vertices: list[tuple[str, np.ndarray]],
              each: bool = True) -> list[Finding]:
    """P > 0 and AᵀPA - ρ²P < 0 with the margin, at every (label, A) of ``vertices``: one finding
    per vertex (``each``) or one for them all, naming the worst."""
    out = []
    if not (MIN_MARGIN <= margin < 1.0):
        out.append(Finding(where, False, f"margin = {margin!r}: a certificate needs a margin in [{MIN_MARGIN:g}, 1) "
                                         "(a smaller one would stand on rounding)"))
    scale = float(np.max(np.abs(P)))
    asymmetry = float(np.max(np.abs(P - P.T)))
    if not asymmetry <= SYMMETRY_TOL * scale:
        out.append(Finding(where, False, f"P is not symmetric (max |P - Pᵀ| = {asymmetry:.3g})"))
    P = 0.5 * (P + P.T)
    eigs = np.linalg.eigvalsh(P)
    if not eigs[-1] > 0:
        return out + [Finding(where, False, f"P has no positive eigenvalue (largest {eigs[-1]:.3g})")]
    P = P / eigs[-1]
    low = float(np.min(np.linalg.eigvalsh(P)))
    out.append(Finding(where, low > margin, f"min eig P = {low:.4g} {'>' if low > margin else 'is not >'} "
                                             f"margin {margin:g} (P normalised to largest eigenvalue 1)"))
    rate_ok = 0.0 <= rho < 1.0  # a negative rate would turn rho² P into a weaker bound than P
    out.append(Finding(where, rate_ok, f"rate rho = {rho!r} {'in [0, 1)' if rate_ok else 'is not in [0, 1)'}"))
    tops = []
    for name, A in vertices:
        M = A.T @ P @ A - rho * rho * P
        tops.append((float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T)))), name))
    shown = tops if each else [max(tops)]
    for top, name in shown:
        ok = top < -margin
        label = name if each else f"{len(tops)} vertices, the worst {name}"
        out.append(Finding(where, ok, f"{label}: max eig(AᵀPA - rho² P) = {top:.4g} "
                                      f"{'<' if ok else 'is not <'} -margin {-margin:g}"))
    return out


def check_verdict(verdict: dict) -> list[Finding]:
    """Every claim of the verdict's LMI certificate, re-verified (see the module docstring)."""
    try:
        check = next(c for c in verdict["checks"] if c.get("name") == CHECK)
        evidence = check["evidence"]
        points = evidence["points"]
        spec = verdict["provenance"]["spec"]
        k_lo, k_hi = (float(v) for v in spec["environment"]["stiffness_range"])
        n_points = int(spec["verify"]["lmi_stiffness_points"])
        fuzzy = spec["fuzzy"]
        damping = ((float(fuzzy["damping_min"]), float(fuzzy["damping_max"])) if fuzzy["enabled"]
                   else (float(spec["impedance"]["damping"]),) * 2)
    except (KeyError, TypeError, ValueError, StopIteration) as exc:
        raise ValueError(f"verdict.json has no readable {CHECK} check with its evidence and spec ({exc!r})") from None
    findings: list[Finding] = []
    stiffness = [float(p.get("env_stiffness", math.nan)) for p in points]
    covers = (len(points) == n_points and stiffness == sorted(stiffness) and len(stiffness) > 0
              and _close(stiffness[0], k_lo) and _close(stiffness[-1], k_hi))
    findings.append(Finding("stiffness points", covers,
                            f"{len(points)} points from K_e = {min(stiffness, default=math.nan):.6g} to "
                            f"{max(stiffness, default=math.nan):.6g}" + ("" if covers else
                            f"; the spec asks for {n_points} from {k_lo:.6g} to {k_hi:.6g}")))
    certified = []
    for k, point in enumerate(points):
        if not point.get("feasible"):
            findings.append(Finding(f"point {k} (K_e = {point.get('env_stiffness')})", True,
                                    f"recorded as not certified ({point.get('reason', '')}): nothing to re-check"))
            certified.append(False)
            continue
        point_findings = _point(k, point, damping)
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
    return findings + _range_findings(verdict, (k_lo, k_hi), damping)


def _cell(k: int, cell: dict, expected_damping: tuple[float, float]) -> tuple[list[Finding], dict | None]:
    """Findings for one certified cell, and its end matrices in original coordinates (None if malformed)."""
    try:
        lo, hi = (float(v) for v in cell["stiffness"])
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(f"cell {k}", False, f"malformed cell: stiffness bounds {exc!r}")], None
    where = f"cell {k} (K_e in [{lo:.6g}, {hi:.6g}])"
    try:
        states = list(cell["states"])
        m = len(states)
        P = _matrix(cell["P"], "P", m)
        rho, margin = float(cell["decay_rate"]), float(cell["margin"])
        damping = [float(b) for b in cell["dampings"]]
        scaling = np.asarray(cell["state_scaling"], dtype=float)
        polys = [np.asarray(C, dtype=float) for C in cell["coefficients"]]
        if scaling.shape != (m,) or not np.all(np.isfinite(scaling)) or not np.all(scaling > 0):
            raise ValueError(f"state_scaling is not {m} positive finite numbers")
        for i, C in enumerate(polys):
            if C.ndim != 3 or C.shape[1:] != (m, m) or C.shape[0] < 1 or not np.all(np.isfinite(C)):
                raise ValueError(f"coefficients[{i}] is not finite of shape (degree + 1, {m}, {m})")
        if not lo < hi and not lo == hi:
            raise ValueError(f"stiffness bounds [{lo!r}, {hi!r}] are not an interval")
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(where, False, f"malformed cell: {exc}")], None
    if not polys or len(polys) != len(damping):
        return [Finding(where, False, f"{len(polys)} polynomials for {len(damping)} dampings")], None
    vertices = [(f"control point {j} at B = {b:.6g}", V) for b, C in zip(damping, polys)
                for j, V in enumerate(bernstein_vertices(C))]
    out = _lyapunov(where, P, rho, margin, vertices, each=False) + [_damping_cover(where, damping, expected_damping)]
    # the end matrices in the original coordinates (A = T A' T^-1), for the join with the neighbours
    unscale = scaling[:, None] / scaling[None, :]
    ends = {"states": states, "low": [polynomial_at(C, -1.0) * unscale for C in polys],
            "high": [polynomial_at(C, 1.0) * unscale for C in polys], "dampings": damping}
    return out, ends


def _joined(k: int, before: dict, after: dict) -> Finding:
    """Cell k - 1's polynomials at its high end equal cell k's at its low end, on their common states."""
    where = f"cells {k - 1}-{k}"
    common = [s for s in before["states"] if s in after["states"]]
    if before["dampings"] != after["dampings"] or not common:
        return Finding(where, False, "the neighbouring cells have different dampings or no state in common")
    i = [before["states"].index(s) for s in common]
    j = [after["states"].index(s) for s in common]
    worst = 0.0
    for A, B in zip(before["high"], after["low"]):
        a, b = A[np.ix_(i, i)], B[np.ix_(j, j)]
        worst = max(worst, float(np.max(np.abs(a - b))) / max(float(np.max(np.abs(a))), 1e-300))
    ok = worst <= JOIN_RTOL
    return Finding(where, ok, f"the polynomials meet at the common end to {worst:.2g} (relative)"
                              + ("" if ok else f", more than {JOIN_RTOL:g}: they are not pieces of one A(K_e)"))


def _range_findings(verdict: dict, stiffness_range: tuple[float, float], damping: tuple[float, float]) -> list[Finding]:
    """Every claim of the range certificate (module docstring, 6-9)."""
    check = next((c for c in verdict["checks"] if c.get("name") == RANGE_CHECK), None)
    if check is None:
        return [Finding(RANGE_CHECK, True, "not in this verdict (written before the range certificate): only "
                                           "the points are re-verified")]
    try:
        evidence = check["evidence"]
        cells = list(evidence["cells"])
        failed = list(evidence.get("failed_cells") or [])
    except (KeyError, TypeError) as exc:
        return [Finding(RANGE_CHECK, False, f"malformed evidence: {exc!r}")]
    findings, ends, certified = [], [], True
    for k, cell in enumerate(cells):
        cell_findings, cell_ends = _cell(k, cell if isinstance(cell, dict) else {}, damping)
        findings += cell_findings
        certified = certified and all(f.ok for f in cell_findings)
        if k and cell_ends is not None and ends[-1] is not None and \
                float(cells[k - 1]["stiffness"][1]) == float(cell["stiffness"][0]):
            joined = _joined(k, ends[-1], cell_ends)
            findings.append(joined)
            certified = certified and joined.ok
        ends.append(cell_ends)
    lo, hi = stiffness_range
    try:
        bounds = [(float(c["stiffness"][0]), float(c["stiffness"][1])) for c in cells]
    except (KeyError, TypeError, ValueError, IndexError):
        bounds = []
    gaps = [k for k in range(1, len(bounds)) if bounds[k][0] != bounds[k - 1][1]]
    # the certifier writes the range's own end values, bit for bit: nothing less is a cover
    covers = bool(bounds) and bounds[0][0] == lo and bounds[-1][1] == hi and not gaps
    findings.append(Finding(f"{RANGE_CHECK} cover", covers or not check.get("passed"),
                            f"{len(bounds)} certified cells" + (
                                f" from K_e = {bounds[0][0]:.6g} to {bounds[-1][1]:.6g}" if bounds else "")
                            + (f", a gap before cell {gaps[0]}" if gaps else "")
                            + ("" if covers else f"; the range is [{lo:.6g}, {hi:.6g}]")))
    value = check.get("value")
    value = math.inf if value is None else float(value)
    passed = bool(check.get("passed"))
    consistent = passed == (covers and certified and not failed) and (not passed or value == 0.0)
    findings.append(Finding(f"{RANGE_CHECK} verdict", consistent,
                            f"check {'passed' if passed else 'failed'} with value {value!r}; {len(cells)} cells, "
                            f"{len(failed)} recorded as not certified"
                            + ("" if consistent else ": the recorded verdict does not follow from its cells")))
    return findings


def check_run(run_dir: str | Path) -> list[Finding]:
    """:func:`check_verdict` on ``RUN_DIR/verdict.json``, plus its manifest hash if there is one."""
    folder = Path(run_dir)
    path = folder / "verdict.json"
    try:
        raw = path.read_bytes()
        verdict = json.loads(raw.decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read a verdict ({exc})") from None
    findings = []
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        findings.append(Finding("manifest.json", True, "not in the folder: whether verdict.json is the one its run "
                                                       "wrote is not checked"))
    else:
        try:
            recorded = json.loads(manifest.read_text("utf-8"))["files"]["verdict.json"]["sha256"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            findings.append(Finding("manifest.json", False, f"unreadable ({exc!r})"))
        else:
            actual = hashlib.sha256(raw).hexdigest()
            findings.append(Finding("manifest.json", actual == recorded,
                                    "verdict.json matches its recorded SHA-256" if actual == recorded else
                                    f"verdict.json has changed since the run wrote it (SHA-256 {actual[:12]}…, "
                                    f"recorded {recorded[:12]}…)"))
    return findings + check_verdict(verdict)
