"""How result objects show themselves in a notebook or a console: a short text and a small HTML table.

Both are pure strings built from the object's own fields: nothing is computed beyond how it is
shown. A field's unit is written once, in its metadata (:func:`quantity`); :func:`fields_repr`
shows a dataclass with them, ``Motor(inertia=0.01 kg m², ...)``. Every text placed in HTML goes
through :func:`html.escape` here (:func:`table_html`), so a name or reason from a user's file
can never become markup.

Examples
--------
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True, repr=False)
... class Arm:
...     length: float = quantity(0.5, "m")
...     name: str = "<a>"
...     __repr__ = fields_repr
>>> Arm()
Arm(length=0.5 m, name='<a>')
>>> unit_of(Arm, "length"), unit_of(Arm, "name")
('m', '')
>>> table_html([("length", Arm().length, "m"), ("name", Arm().name, "")], header=("field", "value", "unit"))
'<table class="fimp"><thead><tr><th>field</th><th>value</th><th>unit</th></tr></thead><tbody><tr><td>length</td><td>0.5</td><td>m</td></tr><tr><td>name</td><td>&lt;a&gt;</td><td></td></tr></tbody></table>'
"""

from __future__ import annotations

import dataclasses
import html
import math
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = ["UNIT", "DIGITS", "quantity", "unit_of", "number", "with_unit", "shorten", "describe", "fields_repr", "fields_html",
           "table_html", "status_html", "PASS", "FAIL"]

UNIT = "unit"  # the dataclass field metadata key of a field's unit
DIGITS = 6  # significant digits of a number shown (as the CLI's verdict table and the report)
PASS, FAIL = "PASS", "FAIL"
_STATUS_STYLE = {PASS: "color:#1e7d45;font-weight:bold", FAIL: "color:#b3261e;font-weight:bold"}


def quantity(default: Any = dataclasses.MISSING, unit: str = "") -> Any:
    """A dataclass field carrying its unit: ``field(default=default, metadata={"unit": unit})``.

    The metadata changes neither the field's default, its comparison nor any mapping built from
    ``dataclasses.fields`` (the spec's TOML and hash).
    """
    return dataclasses.field(default=default, metadata={UNIT: unit})


def unit_of(obj: Any, name: str) -> str:
    """The unit of dataclass field ``name`` of ``obj`` (a class or an instance), "" when it has none."""
    for f in dataclasses.fields(obj):
        if f.name == name:
            return f.metadata.get(UNIT, "")
    raise KeyError(name)


def number(value: Any, digits: int | None = DIGITS) -> str:
    """A field's value as text: floats to ``digits`` significant digits (``None``: ``repr``,
    every digit), tuples element-wise, strings quoted."""
    if isinstance(value, float):
        return repr(value) if digits is None or not math.isfinite(value) else f"{value:.{digits}g}"
    if isinstance(value, tuple):
        inner = ", ".join(number(v, digits) for v in value)
        return f"({inner},)" if len(value) == 1 else f"({inner})"
    return repr(value)


def with_unit(text: str, unit: str) -> str:
    """``text`` followed by its unit, when there is one."""
    return f"{text} {unit}" if unit else text


def shorten(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters, ending in an ellipsis when cut."""
    return text if len(text) <= limit else text[:limit - 1] + "…"


def describe(value: Any) -> str:
    """What a container holds, without its contents: ``array (3, 5000)``, ``12 entries: a, b, …``."""
    shape = getattr(value, "shape", None)
    if shape is not None:
        return f"array {tuple(shape)}"
    if isinstance(value, dict):
        return f"{len(value)} entries: " + shorten(", ".join(map(str, value)), 80)
    if isinstance(value, (list, tuple)):
        return f"{type(value).__name__} of {len(value)}"
    return type(value).__name__


def _shown(obj: Any) -> Iterable[dataclasses.Field]:
    return (f for f in dataclasses.fields(obj) if f.repr)


def fields_repr(obj: Any, digits: int | None = None) -> str:
    """``Name(field=value unit, ...)`` of a dataclass, every field ``repr`` shows, units from the
    metadata; floats exactly (``digits=None``) or to ``digits`` significant digits."""
    parts = (f"{f.name}={with_unit(number(getattr(obj, f.name), digits), f.metadata.get(UNIT, ''))}"
             for f in _shown(obj))
    return f"{type(obj).__name__}({', '.join(parts)})"


def fields_html(obj: Any, caption: str = "", digits: int | None = DIGITS) -> str:
    """A dataclass as a table of field, value, unit."""
    rows = [(f.name, number(getattr(obj, f.name), digits), f.metadata.get(UNIT, "")) for f in _shown(obj)]
    return table_html(rows, header=("field", "value", "unit"), caption=caption or type(obj).__name__)


def _cell(tag: str, value: Any) -> str:
    if isinstance(value, Markup):
        return f"<{tag}{value.attributes}>{value.text}</{tag}>"
    return f"<{tag}>{html.escape(str(value))}</{tag}>"


class Markup:
    """A table cell already escaped, with optional (escaped) inline style: :func:`status_html`."""

    __slots__ = ("text", "attributes")

    def __init__(self, text: str, style: str = "") -> None:
        self.text = html.escape(text)
        self.attributes = f' style="{html.escape(style)}"' if style else ""


def status_html(passed: bool, note: str = "") -> Markup:
    """A PASS (green) or FAIL (red) cell, with an optional note: ``PASS (marginal)``."""
    word = PASS if passed else FAIL
    return Markup(f"{word} ({note})" if note else word, _STATUS_STYLE[word])


def table_html(rows: Iterable[Sequence[Any]], header: Sequence[str] = (), caption: str = "") -> str:
    """An HTML table, every text escaped; cells are strings, numbers or :class:`Markup`."""
    parts = ['<table class="fimp">']
    if caption:
        parts.append(f"<caption>{html.escape(caption)}</caption>")
    if header:
        parts.append("<thead><tr>" + "".join(_cell("th", h) for h in header) + "</tr></thead>")
    parts.append("<tbody>" + "".join("<tr>" + "".join(_cell("td", c) for c in row) + "</tr>" for row in rows)
                 + "</tbody></table>")
    return "".join(parts)
