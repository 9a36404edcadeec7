"""Numeric CSV inputs read by column name (``fimp fis eval --csv``)."""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence

import numpy as np

from fuzzimp.errors import SpecError
from fuzzimp.textfile import UnreadableFile, read_text

__all__ = ["read_named_columns"]


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def read_named_columns(path: str | os.PathLike[str], names: Sequence[str], *, header: bool = True,
                       field: str = "--csv") -> np.ndarray:
    """Rows of a CSV as an ``(n, len(names))`` array, columns in the order of ``names``.

    With ``header`` (the default) the first row must name every column of ``names``, each once,
    in any order, and nothing else; without it the columns are taken in the order of ``names``
    and a first row that is not numbers is refused. Blank lines are skipped; every other cell
    must be a finite number.

    Raises
    ------
    SpecError
        Unreadable or non-UTF-8 file, a missing, unknown or repeated column name, a first row of
        numbers where a header is expected, a row of the wrong length, a cell that is not a
        finite number; the message names the file, the line and what is allowed.
    """
    where = str(path)
    try:
        text = read_text(path, encoding="utf-8-sig")
    except UnreadableFile as exc:
        raise SpecError(field, where, "a readable UTF-8 CSV file", exc.reason) from None
    rows = [(k, row) for k, row in enumerate(csv.reader(io.StringIO(text, newline="")), start=1)
            if any(cell.strip() for cell in row)]
    expected = ", ".join(names)
    order = list(range(len(names)))
    at = f"{field} {where}"  # every message names the file
    if header:
        if not rows:
            raise SpecError(field, where, f"a header row naming the columns {expected}")
        line, first = rows.pop(0)
        found = [cell.strip() for cell in first]
        if all(_number(cell) is not None for cell in found):
            raise SpecError(f"{at} line {line}", first, f"a header naming the columns {expected}",
                            "the first row is numbers; add the header, or pass --no-header for columns in that order")
        missing = [n for n in names if n not in found]
        unknown = [c for c in found if c not in names]
        repeated = sorted({c for c in found if found.count(c) > 1})
        if missing or unknown or repeated:
            problems = []
            if missing:
                problems.append("missing " + ", ".join(missing))
            if unknown:
                problems.append("unknown " + ", ".join(repr(c) for c in unknown))
            if repeated:
                problems.append("repeated " + ", ".join(repeated))
            raise SpecError(f"{at} header", found, f"each of {expected} once, in any order", "; ".join(problems))
        order = [found.index(n) for n in names]
    data = []
    for line, row in rows:
        values = [_number(cell.strip()) for cell in row]
        if len(row) != len(names) or any(v is None or not math.isfinite(v) for v in values):
            raise SpecError(f"{at} line {line}", row, f"{len(names)} finite numbers ({expected})")
        data.append([values[k] for k in order])
    return np.array(data, dtype=float).reshape(-1, len(names))
