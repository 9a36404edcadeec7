"""The one formatting rule for numbers in the report (HTML and PDF use the same strings).

A number from ``verdict.json`` is shown with :func:`format_number` (``{:.6g}``, as the CLI's
verdict table), so ``float(shown)`` equals the file's value to six significant digits and
tests can parse it back. ``None`` (JSON ``null``, a non-finite value) is shown as
:data:`NOT_COMPUTABLE`.
"""

from __future__ import annotations

import math
from typing import Any

from fuzzimp.verify.verdict import LOWER_BOUNDS, UPPER_BOUNDS, head_room

__all__ = ["NOT_COMPUTABLE", "NO_VALUE", "format_number", "format_quantity", "format_stiffness",
           "format_margin", "format_margin_percent", "signed_margin", "format_value", "as_float"]

NOT_COMPUTABLE = "∞ / not computable"
NO_VALUE = "—"
SIGNIFICANT_DIGITS = 6


def as_float(value: Any) -> float | None:
    """``value`` as a finite float, or None (null, non-finite, non-numeric, bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def format_number(value: float | None) -> str:
    """A verdict number: ``{:.6g}``, or :data:`NOT_COMPUTABLE` for None / non-finite.

    Parameters
    ----------
    value : float or None
        A number from ``verdict.json`` (None = JSON null).

    Returns
    -------
    str
        E.g. ``"0.0712124"``, ``"10000"``, ``"∞ / not computable"``.
    """
    number = as_float(value)
    return NOT_COMPUTABLE if number is None else f"{number:.{SIGNIFICANT_DIGITS}g}"


def format_quantity(value: float | None, unit: str) -> str:
    """:func:`format_number` followed by the unit (omitted when empty or non-computable)."""
    text = format_number(value)
    return f"{text} {unit}" if unit and text != NOT_COMPUTABLE else text


def format_stiffness(value: float) -> str:
    """A grid stiffness K_e for labels, four significant digits."""
    return f"{value:.4g}"


def signed_margin(value: float | None, limit: float | None, comparison: str) -> float | None:
    """Head-room between value and limit, positive when the value is inside the limit.

    Parameters
    ----------
    value, limit : float or None
        The check's measured worst case and bound.
    comparison : str
        The check's comparison, ``<=``, ``<``, ``>=`` or ``>``.

    Returns
    -------
    float or None
        ``limit − value`` for upper bounds (``<=``, ``<``), ``value − limit`` for lower bounds
        (``>=``, ``>``); None when either number is missing or the comparison is unknown. This is
        presentation only: pass/fail always comes from the verdict file.
    """
    v, lim = as_float(value), as_float(limit)
    if v is None or lim is None or comparison not in UPPER_BOUNDS + LOWER_BOUNDS:
        return None
    return head_room(v, lim, comparison)


def format_margin(value: float | None, limit: float | None, comparison: str, unit: str = "") -> str:
    """Signed margin (:func:`signed_margin`) with its unit, e.g. ``+0.5 s``; ``—`` if undefined."""
    margin = signed_margin(value, limit, comparison)
    if margin is None:
        return NO_VALUE
    return f"{margin:+.{SIGNIFICANT_DIGITS - 2}g}" + (f" {unit}" if unit else "")


def format_margin_percent(value: float | None, limit: float | None, comparison: str) -> str:
    """Signed margin as a percentage of ``|limit|``, e.g. ``+16.7 %``; ``—`` if undefined or limit 0."""
    margin, lim = signed_margin(value, limit, comparison), as_float(limit)
    if margin is None or not lim:
        return NO_VALUE
    percent = 100.0 * margin / abs(lim)
    return f"{percent:+.0f} %" if abs(percent) >= 1000 else f"{percent:+.3g} %"


def format_value(value: Any, max_items: int = 6) -> str:
    """Any JSON value compactly: numbers via :func:`format_number`, lists shortened."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None or isinstance(value, (int, float)):
        if isinstance(value, int):
            return str(value)
        return format_number(value)
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        shown = ", ".join(format_value(v, max_items) for v in value[:max_items])
        more = f", … ({len(value)} items)" if len(value) > max_items else ""
        return f"[{shown}{more}]"
    if isinstance(value, dict):
        items = list(value.items())
        shown = ", ".join(f"{k}: {format_value(v, max_items)}" for k, v in items[:max_items])
        more = f", … ({len(items)} keys)" if len(items) > max_items else ""
        return "{" + shown + more + "}"
    return str(value)
