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
          "marginal": bool,           # a goal passed within MARGINAL_FRACTION of its limit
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

from fuzzimp.design.display import FAIL, PASS, shorten, status_html, table_html

__all__ = ["Check", "Verdict", "SCHEMA", "to_jsonable", "MARGINAL_FRACTION", "is_marginal", "goal_check", "head_room",
           "UPPER_BOUNDS", "LOWER_BOUNDS"]

SCHEMA = "fimp.verdict/2"
_COMPARE = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}
MARGINAL_FRACTION = 0.01  # a goal met within this fraction of its limit passes, marked marginal


def is_marginal(passed: bool, value: float, limit: float, fraction: float = MARGINAL_FRACTION) -> bool:
    """A pass whose value is within ``fraction`` of a nonzero limit (a zero limit has no margin to
    speak of: the value is the limit or it fails)."""
    return bool(passed and limit != 0.0 and math.isfinite(value) and math.isfinite(limit)
                and abs(limit - value) <= fraction * abs(limit))


def goal_check(name: str) -> bool:
    """Whether a check judges a goal (``sweep_<goal>``, ``search_<goal>``): those can be marginal."""
    from fuzzimp.design.requirements import GOALS

    return any(name in (f"sweep_{g.name}", f"search_{g.name}") for g in GOALS)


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


UPPER_BOUNDS, LOWER_BOUNDS = ("<=", "<"), (">=", ">")


def head_room(value: float, limit: float, comparison: str) -> float:
    """Head-room between a check's value and its limit, positive inside the limit: ``limit − value``
    for an upper bound (``<=``, ``<``), ``value − limit`` for a lower one (``>=``, ``>``).
    Presentation only: pass/fail is the check's own.

    >>> head_room(0.8, 1.0, "<="), head_room(9.0, 6.0, ">=")
    (0.19999999999999996, 3.0)
    >>> head_room(1.0, 1.0, "==")
    Traceback (most recent call last):
    ...
    ValueError: comparison '==': expected one of <=, <, >=, >
    """
    if comparison in UPPER_BOUNDS:
        return limit - value
    if comparison in LOWER_BOUNDS:
        return value - limit
    raise ValueError(f"comparison {comparison!r}: expected one of {', '.join(UPPER_BOUNDS + LOWER_BOUNDS)}")


@dataclass(frozen=True, slots=True, repr=False)
class Check:
    """One verification check and its evidence.

    Its repr and notebook table show the decision (value, comparison, limit, unit, margin, worst
    case), never the evidence (``.evidence``, by key).
    """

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
    marginal: bool = False  # passed within MARGINAL_FRACTION of the limit (goals only: Check.decide(marginal=True))

    @property
    def value_text(self) -> str:
        """The value as shown to a reader: ``≥ v`` for a lower bound."""
        return ("≥ " if self.lower_bound else "") + f"{self.value:.6g}"

    @classmethod
    def decide(cls, name: str, title: str, value: float, limit: float, comparison: str, unit: str = "",
               worst_case: str = "", evidence: dict[str, Any] | None = None, reason: str = "",
               require: bool = True, lower_bound: bool = False, marginal: bool = False) -> "Check":
        """Build a check whose ``passed`` follows from ``value <comparison> limit``.

        ``require=False`` forces a fail (e.g. a solver that did not converge) with ``reason``;
        a non-finite value always fails. ``lower_bound`` marks a value the true one is at least
        (passing only with ``>``/``>=``, where a lower bound proves the claim). ``marginal=True``
        (the goals' checks) marks a pass within :data:`MARGINAL_FRACTION` of the limit
        (:func:`is_marginal`).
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
                   evidence=dict(evidence or {}), lower_bound=lower_bound,
                   marginal=marginal and is_marginal(ok, float(value), float(limit)))

    @property
    def margin(self) -> float:
        """Head-room between value and limit in the check's unit (:func:`head_room`): presentation only."""
        return head_room(self.value, self.limit, self.comparison)

    def margin_text(self) -> str:
        """The margin with its unit, and as a share of a nonzero limit: ``+0.0323 N m s (+64.6 %)``."""
        if not (math.isfinite(self.value) and math.isfinite(self.limit)):
            return "—"
        share = f" ({100.0 * self.margin / abs(self.limit):+.3g} %)" if self.limit else ""
        return f"{self.margin:+.4g}" + (f" {self.unit}" if self.unit else "") + share

    def row(self) -> tuple[Any, ...]:
        """The check as a row of :data:`CHECK_COLUMNS` (what the notebook's tables show)."""
        status = status_html(self.passed, "marginal" if self.passed and self.marginal else "")
        return (self.name, status, self.value_text, self.comparison, f"{self.limit:.6g}", self.unit,
                self.margin_text(), self.worst_case, self.reason)

    def __repr__(self) -> str:
        worst = f", worst case {shorten(self.worst_case, 80)}" if self.worst_case else ""
        reason = f", reason: {shorten(self.reason, 200)}" if self.reason else ""
        keys = shorten(", ".join(map(str, self.evidence)), 120) or "none"
        return (f"Check({self.name}: {PASS if self.passed else FAIL}{' (marginal)' if self.marginal else ''}, "
                f"{self.value_text} {self.comparison} {self.limit:.6g}{' ' + self.unit if self.unit else ''}, "
                f"margin {self.margin_text()}{worst}{reason}; evidence: {keys})")

    def _repr_html_(self) -> str:
        return table_html([self.row()], header=CHECK_COLUMNS, caption=f"Check {self.name}: {self.title}")

    def to_dict(self) -> dict[str, Any]:
        return to_jsonable({
            "name": self.name, "title": self.title, "passed": self.passed, "value": self.value,
            "limit": self.limit, "unit": self.unit, "comparison": self.comparison,
            "worst_case": self.worst_case, "reason": self.reason, "value_is_lower_bound": self.lower_bound,
            "marginal": self.marginal, "evidence": self.evidence,
        })


CHECK_COLUMNS = ("check", "result", "value", "comparison", "limit", "unit", "margin", "worst case", "reason")
REPR_CHECKS = 8  # failing checks a Verdict's repr lists one per line; the rest by name
REPR_NAMES = 600  # characters of the names of the other checks in a Verdict's repr


@dataclass(frozen=True, slots=True, repr=False)
class Verdict:
    """All checks of a verification run, failing checks first in :meth:`ordered`.

    Its repr is the overall verdict with the failing checks; its notebook table is every check
    (:data:`CHECK_COLUMNS`), failing first.
    """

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

    def summary(self) -> str:
        """``"FAIL: 6 of 21 checks fail"`` (``"PASS: all 21 checks pass"``)."""
        failed = sum(not c.passed for c in self.checks)
        if self.passed:
            return f"{PASS}: all {len(self.checks)} checks pass"
        return f"{FAIL}: {failed} of {len(self.checks)} checks fail" if self.checks else f"{FAIL}: no checks"

    def __repr__(self) -> str:
        failing = [c for c in self.checks if not c.passed]
        lines = [f"  {FAIL} {c.name}: {c.value_text} {c.comparison} {c.limit:.6g} {c.unit}".rstrip()
                 + (f" at {shorten(c.worst_case, 40)}" if c.worst_case else "") for c in failing[:REPR_CHECKS]]
        if len(failing) > REPR_CHECKS:
            lines.append(f"  and {len(failing) - REPR_CHECKS} more failing: "
                         + shorten(", ".join(c.name for c in failing[REPR_CHECKS:]), REPR_NAMES))
        passing = [c.name for c in self.checks if c.passed]
        if passing:
            lines.append(f"  {PASS} ({len(passing)}): " + shorten(", ".join(passing), REPR_NAMES))
        spec = str(self.provenance.get("spec_hash", "not recorded"))[:12]
        return f"Verdict({self.summary()}; spec hash {spec}\n" + "\n".join(lines) + ")"

    def _repr_html_(self) -> str:
        caption = f"Verdict {self.summary()}"
        return table_html([c.row() for c in self.ordered()], header=CHECK_COLUMNS, caption=caption)

    def to_dict(self) -> dict[str, Any]:
        return {"schema": SCHEMA, "passed": self.passed, "checks": [c.to_dict() for c in self.checks],
                "provenance": to_jsonable(self.provenance)}
