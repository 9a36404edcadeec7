"""Numeric CSV inputs read by column name (``fimp fis eval --csv``, ``fimp identify --data``)."""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence

import numpy as np

from fuzzimp.errors import SpecError
from fuzzimp.textfile import UnreadableFile, read_text

__all__ = ["read_named_columns", "read_columns"]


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
    rows, at = _rows(path, field)
    expected = ", ".join(names)
    order = list(range(len(names)))
    if header:
        line, found = _header(rows, at, field, path, expected)
        missing = [n for n in names if n not in found]
        _refuse_header(at, found, f"each of {expected} once, in any order", missing,
                       [c for c in found if c not in names])
        order = [found.index(n) for n in names]
    data, _ = _numbers(rows, at, len(names), expected)
    return data[:, order] if len(data) else data.reshape(0, len(names))


def read_columns(path: str | os.PathLike[str], allowed: Sequence[str], *,
                 field: str) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The columns a CSV's header names, each a subset of ``allowed``, and each row's file line.

    The header may name any of ``allowed``, each once, in any order; which are required is the
    caller's rule (it knows what the columns mean). Same cells and messages as
    :func:`read_named_columns`.

    Raises
    ------
    SpecError
        As :func:`read_named_columns`, and for a header naming a column outside ``allowed``.
    """
    rows, at = _rows(path, field)
    expected = ", ".join(allowed)
    _, found = _header(rows, at, field, path, expected)
    _refuse_header(at, found, f"column names among {expected}, each once", [],
                   [c for c in found if c not in allowed])
    data, lines = _numbers(rows, at, len(found), ", ".join(found))
    return {name: data[:, k].copy() for k, name in enumerate(found)}, lines


def _rows(path, field: str):
    where = str(path)
    try:
        text = read_text(path, encoding="utf-8-sig")
    except UnreadableFile as exc:
        raise SpecError(field, where, "a readable UTF-8 CSV file", exc.reason) from None
    rows = [(k, row) for k, row in enumerate(csv.reader(io.StringIO(text, newline="")), start=1)
            if any(cell.strip() for cell in row)]
    return rows, f"{field} {where}"  # every message names the file


def _header(rows: list, at: str, field: str, path, expected: str) -> tuple[int, list[str]]:
    """Pop and return the header row; a missing header or one of numbers is refused."""
    if not rows:
        raise SpecError(field, str(path), f"a header row naming the columns {expected}")
    line, first = rows.pop(0)
    found = [cell.strip() for cell in first]
    if all(_number(cell) is not None for cell in found):
        raise SpecError(f"{at} line {line}", first, f"a header naming the columns {expected}",
                        "the first row is numbers; add the header, or pass --no-header for columns in that order")
    return line, found


def _refuse_header(at: str, found: list[str], allowed_text: str, missing: list[str], unknown: list[str]) -> None:
    repeated = sorted({c for c in found if found.count(c) > 1})
    problems = []
    if missing:
        problems.append("missing " + ", ".join(missing))
    if unknown:
        problems.append("unknown " + ", ".join(repr(c) for c in unknown))
    if repeated:
        problems.append("repeated " + ", ".join(repeated))
    if problems:
        raise SpecError(f"{at} header", found, allowed_text, "; ".join(problems))


def _numbers(rows: list, at: str, width: int, expected: str) -> tuple[np.ndarray, np.ndarray]:
    """The rows as an (n, width) float array and their file lines; a bad cell names its line."""
    data, lines = [], []
    for line, row in rows:
        values = [_number(cell.strip()) for cell in row]
        if len(row) != width or any(v is None or not math.isfinite(v) for v in values):
            raise SpecError(f"{at} line {line}", row, f"{width} finite numbers ({expected})")
        data.append(values)
        lines.append(line)
    return np.array(data, dtype=float).reshape(-1, width), np.array(lines, dtype=int)
