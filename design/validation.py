"""Field validators shared by the frozen spec dataclasses.

Each validator raises :class:`fuzzimp.errors.SpecError` naming ``section.field``, the value and
what is allowed. Specs call them from ``__post_init__`` so an invalid spec cannot exist.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from fuzzimp.errors import SpecError

__all__ = [
    "field_name",
    "require_finite",
    "require_positive",
    "require_nonnegative",
    "require_choice",
    "require_interval",
    "require_int_range",
]


def field_name(obj: Any, name: str) -> str:
    """Dotted name ``section.field`` used in messages."""
    section = getattr(type(obj), "SECTION", type(obj).__name__)
    return f"{section}.{name}"


def _number(obj: Any, name: str) -> float:
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(field_name(obj, name), value, "a number")
    if not math.isfinite(value):
        raise SpecError(field_name(obj, name), value, "a finite number")
    return float(value)


def require_finite(obj: Any, *names: str) -> None:
    """Every named field is a finite real number."""
    for name in names:
        _number(obj, name)


def require_positive(obj: Any, *names: str) -> None:
    """Every named field is a finite number > 0."""
    for name in names:
        if _number(obj, name) <= 0.0:
            raise SpecError(field_name(obj, name), getattr(obj, name), "a finite number > 0")


def require_nonnegative(obj: Any, *names: str) -> None:
    """Every named field is a finite number >= 0."""
    for name in names:
        if _number(obj, name) < 0.0:
            raise SpecError(field_name(obj, name), getattr(obj, name), "a finite number >= 0")


def require_choice(obj: Any, name: str, choices: Iterable[str]) -> None:
    """The named field is one of ``choices``."""
    choices = tuple(choices)
    value = getattr(obj, name)
    if value not in choices:
        raise SpecError(field_name(obj, name), value, "one of " + ", ".join(repr(c) for c in choices))


def require_interval(obj: Any, name: str, *, positive: bool = False) -> None:
    """The named field is a pair ``(min, max)`` of finite numbers with ``min <= max``."""
    value = getattr(obj, name)
    fname = field_name(obj, name)
    if not isinstance(value, tuple) or len(value) != 2:
        raise SpecError(fname, value, "a list [min, max] of two numbers")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SpecError(fname, value, "a list [min, max] of two finite numbers")
    lo, hi = value
    if lo > hi:
        raise SpecError(fname, value, "min <= max", "swap the two values")
    if positive and lo <= 0:
        raise SpecError(fname, value, "0 < min <= max")


def require_int_range(obj: Any, name: str, lo: int, hi: int) -> None:
    """The named field is an integer in ``[lo, hi]``."""
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise SpecError(field_name(obj, name), value, f"an integer in [{lo}, {hi}]")
