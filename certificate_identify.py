"""The checker's re-check of a commissioned folder's tolerance box (:mod:`fuzzimp.certificate`).

A ``fimp commission`` folder claims that the box the range certificate proves is the one its
free-space fit supports (docs/identify.md, "The tolerance box from the estimate"). From
identify.json and verdict.json alone, with the standard library, this re-derives that arithmetic
and ties it to the verified spec:

1. every box row from the estimate has ``half_width_log = confidence_sigma × standard_error_log``
   and ``tolerance = exp(half_width_log) − 1``, its standard error the parameter's recorded
   relative error (the marginal one, √Σ_kk), and the parameter identified by a fit that fits;
2. the verified spec's ``[uncertainty]`` is the box's (a row from the spec: the value recorded),
   its motor values the estimates, and the stated coverage χ²_m(c²) for the m estimated rows;
3. the verified spec's ``environment.stiffness_range`` and ``stiffness`` are the contact fit's
   suggested range and all-presses stiffness.

The fit itself (IPOPT on the logs) is not re-run here: ``fimp verify --reproduce`` does that
from the folder's own logs and start spec.
"""

from __future__ import annotations

import math

from fuzzimp.certificate_claims import Finding
from fuzzimp.certificate_claims import _close as close

__all__ = ["identification_findings", "chi2_cdf"]

SCHEMA = "fuzzimp.commission-identify/1"
BOX_FIELDS = ("inertia", "damping", "torque_constant", "resistance", "inductance")  # [uncertainty]'s plant fields


def chi2_cdf(x: float, k: int) -> float:
    """P(χ²_k <= x) for a whole number of degrees of freedom k >= 1, by the closed forms
    (even k: a Poisson sum; odd k: erf plus a finite series).

    >>> round(chi2_cdf(9.0, 5), 6), round(chi2_cdf(9.0, 2), 6)
    (0.890936, 0.988891)
    """
    if x <= 0:
        return 0.0
    h = x / 2.0
    if k % 2 == 0:
        term, total = 1.0, 1.0
        for j in range(1, k // 2):
            term *= h / j
            total += term
        return 1.0 - math.exp(-h) * total
    term, total = math.sqrt(x), 0.0
    for j in range((k - 1) // 2):
        total += term
        term *= x / (2 * j + 3)
    return math.erf(math.sqrt(h)) - math.sqrt(2.0 / math.pi) * math.exp(-h) * total


def _close(a, b) -> bool:
    """Two recorded numbers agree as the checker's end points do (certificate_claims, RANGE_TOL: the
    toolkit writes them at full precision, so any difference is an edit); anything else does not."""
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (a, b))
    return numbers and close(float(a), float(b))


def identification_findings(identification: dict, verdict: dict) -> list[Finding]:
    """The claims 1-3 of the module docstring, each a :class:`Finding`."""
    where = "identify.json"
    try:
        motor = identification["free_space"]["free_space"]
        box = motor["uncertainty_box"]
        sigma, rows = float(box["confidence_sigma"]), list(box["fields"])
        estimates = {p["name"]: p for p in motor["parameters"]}
        spec = verdict["provenance"]["spec"]
        surface = identification["contact"]["contact"]
    except (KeyError, TypeError, ValueError) as exc:
        return [Finding(where, False, f"not a commissioned identification the checker reads ({exc!r})")]
    if identification.get("schema") != SCHEMA:
        return [Finding(where, False, f"schema {identification.get('schema')!r}, not {SCHEMA}")]
    findings = [Finding(where, box.get("built") is True and motor.get("model_fits") is True,
                        "the fit fits its log and built the box" if box.get("built") is True and motor.get(
                            "model_fits") is True else "the box was not built from a fit that fits: no box to prove")]
    fields = sorted(str(r.get("field")) for r in rows if isinstance(r, dict))
    findings.append(Finding(f"{where} box", fields == sorted(BOX_FIELDS),
                            f"rows for {fields}: every plant tolerance of the box, {sorted(BOX_FIELDS)}"))
    estimated = 0
    for row in rows:
        findings += _row_findings(row, sigma, estimates, spec)
        estimated += row.get("source") == "estimate"
    coverage = box.get("coverage_at_least")
    expected = chi2_cdf(sigma * sigma, estimated) if estimated else None
    ok = coverage is None if expected is None else (isinstance(coverage, float)
                                                    and math.isclose(coverage, expected, rel_tol=1e-9))
    findings.append(Finding(f"{where} coverage", ok, f"χ²_{estimated}({sigma:g}²) = {expected}, recorded {coverage}"))
    findings += _surface_findings(surface, spec)
    return findings


def _row_findings(row: dict, sigma: float, estimates: dict, spec: dict) -> list[Finding]:
    field, parameter, source = row.get("field"), row.get("parameter"), row.get("source")
    name = f"identify.json box {field}"
    verified_tol = (spec.get("uncertainty") or {}).get(field)
    out = [Finding(name, _close(verified_tol, row.get("tolerance")),
                   f"the verified spec's uncertainty.{field} = {verified_tol}, the box's {row.get('tolerance')}")]
    section, key = str(parameter).split(".", 1) if "." in str(parameter) else ("", "")
    verified_value = (spec.get(section) or {}).get(key)
    out.append(Finding(name, _close(verified_value, row.get("value")),
                       f"the verified spec's {parameter} = {verified_value}, the box's {row.get('value')}"))
    if source == "spec":
        return out
    if source != "estimate":
        return out + [Finding(name, False, f"source {source!r} is neither 'estimate' nor 'spec'")]
    se, width, tol = row.get("standard_error_log"), row.get("half_width_log"), row.get("tolerance")
    estimate = estimates.get(parameter) or {}
    ok = (_close(width, sigma * se if isinstance(se, (int, float)) else None)
          and _close(tol, math.expm1(width) if isinstance(width, (int, float)) else None))
    out.append(Finding(name, ok, f"half-width {width} = {sigma:g} x {se} and tolerance {tol} = exp(half-width) - 1"))
    tied = _close(se, estimate.get("relative_error")) and _close(row.get("value"), estimate.get("value"))
    out.append(Finding(name, tied and estimate.get("identified") in (True, False),
                       f"its standard error and value are {parameter}'s recorded estimate's "
                       f"({estimate.get('relative_error')}, {estimate.get('value')})"))
    return out


def _surface_findings(surface: dict, spec: dict) -> list[Finding]:
    environment = spec.get("environment") or {}
    suggested, verified = surface.get("suggested_stiffness_range"), environment.get("stiffness_range")
    ok = (isinstance(suggested, list) and isinstance(verified, list) and len(suggested) == len(verified) == 2
          and all(_close(a, b) for a, b in zip(suggested, verified)))
    stiffness = (surface.get("stiffness") or {}).get("value")
    return [Finding("identify.json contact", ok, f"the verified stiffness_range {verified} is the presses' "
                                                 f"suggested {suggested}"),
            Finding("identify.json contact", _close(stiffness, environment.get("stiffness")),
                    f"the verified environment.stiffness {environment.get('stiffness')} is the presses' {stiffness}")]
