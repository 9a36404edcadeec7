"""The audit of a written verdict: it cannot contradict itself or the spec it verified.

:func:`audit_verdict` re-derives every limit from the verified spec recorded in the verdict's
provenance (through :func:`fuzzimp.design.requirements.requirements`, the table the checks
decide with) and every ``passed`` from ``value <comparison> limit``, and requires exactly the set
of checks the verification defines for that spec. A verdict.json that was edited (a ``passed``
flipped, a limit loosened, a check removed or added, a value nulled), or one whose spec does not
hash to its recorded hash, is therefore refused rather than signed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from fuzzimp.errors import SpecError
from fuzzimp.design.requirements import COMPARISONS, Requirement, requirements
from fuzzimp.design.spec import Spec, spec_from_mapping, spec_hash
from fuzzimp.verify.verdict import MARGINAL_FRACTION, goal_check, is_marginal

__all__ = ["audit_verdict", "LIMIT_RTOL"]

LIMIT_RTOL = 1e-12  # a written limit must equal the spec's to this (it is copied, not computed)


def _number(raw: Any) -> float | None:
    if raw is None:
        return None
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise TypeError
    return float(raw)


def audit_verdict(data: Mapping[str, Any]) -> list[str]:
    """Every way a parsed ``verdict.json`` contradicts itself or its spec (empty: consistent).

    Checked: the verified spec recorded in ``provenance.spec`` is a valid spec hashing to
    ``provenance.spec_hash``; the checks are exactly those :func:`requirements` defines for it
    (``design_feasible`` when ``provenance.design_verified``); each check's comparison and limit
    are the spec's; a check marked passed has a finite value that meets its limit; the top-level
    ``passed`` is the conjunction of the checks'.
    """
    problems: list[str] = []
    provenance = data.get("provenance")
    if not isinstance(provenance, Mapping):
        return ["'provenance' is missing: the verified spec cannot be known"]
    raw_spec = provenance.get("spec")
    if not isinstance(raw_spec, Mapping):
        return ["provenance.spec is missing: the verified spec cannot be known"]
    try:
        spec = spec_from_mapping(raw_spec)
    except (SpecError, TypeError, ValueError) as exc:
        return [f"provenance.spec is not a valid spec ({exc})"]
    if provenance.get("spec_hash") != spec_hash(spec):
        problems.append(f"provenance.spec_hash = {provenance.get('spec_hash')!r} is not the hash of provenance.spec "
                        f"({spec_hash(spec)})")
    design = provenance.get("design_verified")
    if not isinstance(design, bool):
        return problems + ["provenance.design_verified is missing (a verdict of an older fimp): re-run `fimp verify`"]
    checks = data.get("checks")
    if not isinstance(checks, list):
        return problems + ["'checks' is not a list"]
    by_name: dict[str, Mapping[str, Any]] = {}
    for k, check in enumerate(checks):
        if not isinstance(check, Mapping) or not isinstance(check.get("name"), str):
            problems.append(f"checks[{k}] is not a named check")
            continue
        if check["name"] in by_name:
            problems.append(f"check {check['name']!r} appears twice")
        by_name[check["name"]] = check
    required = requirements(spec, design=design)
    missing = [r.name for r in required if r.name not in by_name]
    extra = sorted(set(by_name) - {r.name for r in required})
    if missing:
        problems.append(f"checks missing: {', '.join(missing)} (a verification of this spec has {len(required)})")
    if extra:
        problems.append(f"checks this verification does not define: {', '.join(extra)}")
    for r in required:
        check = by_name.get(r.name)
        if check is None:
            continue
        problems += _audit_check(r, spec, check)
    if checks and not problems:
        all_passed = all(c.get("passed") is True for c in checks)
        if data.get("passed") is not all_passed:
            problems.append(f"'passed' = {data.get('passed')!r} contradicts its checks (all passed: {all_passed})")
    return problems


def _audit_check(r: Requirement, spec: Spec, check: Mapping[str, Any]) -> list[str]:
    name = r.name
    passed = check.get("passed")
    if not isinstance(passed, bool):
        return [f"{name}.passed = {passed!r} is not true/false"]
    try:
        value, limit = _number(check.get("value")), _number(check.get("limit"))
    except TypeError:
        return [f"{name}: value or limit is not a number or null"]
    problems = []
    marginal = check.get("marginal", False)
    if not isinstance(marginal, bool):
        problems.append(f"{name}.marginal = {marginal!r} is not true/false")
    else:
        should = goal_check(name) and value is not None and limit is not None and is_marginal(passed, value, limit)
        if marginal != should:
            problems.append(f"{name}.marginal = {str(marginal).lower()}, but its value and limit make it "
                            f"{str(should).lower()} (a goal met within {MARGINAL_FRACTION:.0%} of its limit)")
    if check.get("comparison") != r.comparison:
        problems.append(f"{name}.comparison = {check.get('comparison')!r}, the verification uses {r.comparison!r}")
    expected = r.limit_for(spec)
    if limit is None or not math.isclose(limit, expected, rel_tol=LIMIT_RTOL, abs_tol=0.0):
        problems.append(f"{name}.limit = {limit!r}, but the verified spec sets {expected!r}")
    if passed:
        if value is None or not math.isfinite(value):
            problems.append(f"{name} is marked passed with no finite value")
        elif not problems and not COMPARISONS[r.comparison](value, expected):
            problems.append(f"{name} is marked passed but its value {value:.6g} is not {r.comparison} {expected:.6g}")
    return problems
