"""Re-check a verdict's Lyapunov certificate from verdict.json alone, with numpy alone.

``fimp certificate check RUN_DIR`` (or :func:`check_run`) reads the run folder's verdict.json
and re-verifies every inequality the LMI check (``lmi_common_lyapunov``, docs/verify.md) claims,
without CasADi, cvxpy or anything else of the toolkit: an auditor can run this file beside the
verdict, or read it, and need not trust the solver or the code that called it.

For every stiffness point the verdict says is certified, with its recorded P, rate ρ, margin and
vertex matrices A_i (the loop's one-sample transition matrices at that stiffness and each vertex
damping, in the recorded balanced coordinates):

1. P is a finite, symmetric m x m matrix, m the number of recorded states, as are the A_i;
2. normalised to largest eigenvalue 1, ``min eig P > margin``;
3. ``max eig (A_iᵀ P A_i - ρ² P) < -margin`` for every vertex, and ``ρ < 1``: then
   ``V(x) = xᵀ P x`` falls by at least ρ² per sample for every A_i, and (``A -> Aᵀ P A`` is
   convex) for every matrix in their convex hull, whatever the sequence;
4. the points cover what the check's title claims: the stiffnesses run from the spec's
   ``environment.stiffness_range`` low end to its high end (``verify.lmi_stiffness_points`` of
   them), and each point's vertex dampings from B_min to B_max of ``[fuzzy]`` (B_t alone with
   fixed damping), the spec being the one recorded in the verdict's provenance;
5. the check's verdict follows: it passed only if every point is certified, and its value is the
   largest rate.

Also reported, not re-derived: the matrices themselves come from the toolkit's linearisation of
the loop (re-deriving them needs the CasADi graph), and the certificate is about the recorded
points, not the stiffness and damping intervals between them (docs/verify.md says what is
proved where). A changed verdict.json that no longer matches the run's manifest.json is
reported as such.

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

__all__ = ["Finding", "check_run", "check_verdict"]

CHECK = "lmi_common_lyapunov"
SYMMETRY_TOL = 1e-12  # relative; P is written symmetric, so any asymmetry is an edit
RANGE_TOL = 1e-12  # relative agreement of recorded end points with the spec's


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
    out = []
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
    if not (margin > 0 and math.isfinite(margin)):
        out.append(Finding(where, False, f"margin = {margin!r}: a certificate needs a positive finite margin"))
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
    out.append(Finding(where, rho < 1.0, f"rate rho = {rho!r} {'<' if rho < 1.0 else 'is not <'} 1"))
    for i, A in enumerate(vertices):
        M = A.T @ P @ A - rho * rho * P
        top = float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T))))
        ok = top < -margin
        out.append(Finding(where, ok, f"vertex B = {damping[i]:.6g}: max eig(AᵀPA - rho² P) = {top:.4g} "
                                      f"{'<' if ok else 'is not <'} -margin {-margin:g}"))
    lo, hi = expected_damping
    covers = _close(min(damping), lo) and _close(max(damping), hi)
    out.append(Finding(where, covers, f"vertex dampings span [{min(damping):.6g}, {max(damping):.6g}]"
                                      + ("" if covers else f", the law's range is [{lo:.6g}, {hi:.6g}]")))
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
    if manifest.is_file():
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
