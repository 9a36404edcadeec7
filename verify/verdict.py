"""Verdicts: immutable bundles of checks, each carrying the evidence that decided it.

``verdict.json`` schema (version 2)::

    {
      "schema": "fimp.verdict/2",
      "passed": bool,                 # all checks passed
      "checks": [
        {
          "name": str,                # stable identifier, e.g. "eq22_stability_bound"
          "title": str,               # one-line human description
          "passed": bool,
          "value": float | null,      # the measured worst case (null when not computable)
          "limit": float | null,      # the bound it is compared with
          "unit": str,
          "comparison": "<=" | ">=" | "<" | ">",  # passed iff value <comparison> limit
          "worst_case": str,          # where the worst case occurred, e.g. "K_e = 100 N m/rad"
          "reason": str,              # why it failed (or "" when passed)
          "value_is_lower_bound": bool,  # the true value is at least "value" (a search limit)
          "evidence": {...}           # arrays and numbers that decided it (JSON: lists/floats)
        }, ...
      ],
      "provenance": {...}             # tool version, spec (verified), spec hash, design_verified,
    }                                 # date, timings

A check's ``passed`` is computed from ``value``, ``limit`` and ``comparison`` in
:meth:`Check.decide`, never set by hand, so a pass cannot exist without the number behind it;
:func:`fuzzimp.verify.audit.audit_verdict` re-derives all of it from a written file.
Version 2 (whole-press goals, the audit, lower bounds) replaced version 1, whose steady state
and settling were judged on the simulated window only: files of version 1 are refused.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Check", "Verdict", "SCHEMA", "to_jsonable"]

SCHEMA = "fimp.verdict/2"
_COMPARE = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}


def to_jsonable(value: Any) -> Any:
    """numpy arrays/scalars to lists/floats, non-finite floats to None, recursively."""
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    return value


@dataclass(frozen=True, slots=True)
class Check:
    """One verification check and its evidence."""

    name: str
    title: str
    passed: bool
    value: float
    limit: float
    unit: str
    comparison: str
    worst_case: str = ""
    reason: str = ""
    evidence: dict[str, Any] = field(default_factory=dict)
    lower_bound: bool = False  # the true value is at least ``value`` (a search stopped at its limit)

    @property
    def value_text(self) -> str:
        """The value as shown to a reader: ``≥ v`` for a lower bound."""
        return ("≥ " if self.lower_bound else "") + f"{self.value:.6g}"

    @classmethod
    def decide(cls, name: str, title: str, value: float, limit: float, comparison: str, unit: str = "",
               worst_case: str = "", evidence: dict[str, Any] | None = None, reason: str = "",
               require: bool = True, lower_bound: bool = False) -> "Check":
        """Build a check whose ``passed`` follows from ``value <comparison> limit``.

        ``require=False`` forces a fail (e.g. a solver that did not converge) with ``reason``;
        a non-finite value always fails. ``lower_bound`` marks a value the true one is at least
        (passing only with ``>``/``>=``, where a lower bound proves the claim).
        """
        ok = bool(require and math.isfinite(value) and _COMPARE[comparison](value, limit))
        if not ok and not reason:
            suffix = f" {unit}" if unit else ""
            reason = f"{value:.6g}{suffix} is not {comparison} {limit:.6g}{suffix}"
            if worst_case:
                reason += f" at {worst_case}"
        if lower_bound and comparison not in (">", ">="):
            raise ValueError(f"{name}: a lower bound proves only a '>' or '>=' check")
        return cls(name=name, title=title, passed=ok, value=float(value), limit=float(limit), unit=unit,
                   comparison=comparison, worst_case=worst_case, reason="" if ok else reason,
                   evidence=dict(evidence or {}), lower_bound=lower_bound)

    def to_dict(self) -> dict[str, Any]:
        return to_jsonable({
            "name": self.name, "title": self.title, "passed": self.passed, "value": self.value,
            "limit": self.limit, "unit": self.unit, "comparison": self.comparison,
            "worst_case": self.worst_case, "reason": self.reason, "value_is_lower_bound": self.lower_bound,
            "evidence": self.evidence,
        })


@dataclass(frozen=True, slots=True)
class Verdict:
    """All checks of a verification run, failing checks first in :meth:`ordered`."""

    checks: tuple[Check, ...]
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return bool(self.checks) and all(c.passed for c in self.checks)

    def ordered(self) -> tuple[Check, ...]:
        return tuple(sorted(self.checks, key=lambda c: c.passed))

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        return {"schema": SCHEMA, "passed": self.passed, "checks": [c.to_dict() for c in self.checks],
                "provenance": to_jsonable(self.provenance)}
