"""Numeric CSV inputs read by column name (``fimp fis eval --csv``, ``fimp identify --data``).

A file's size is charged against the run's ``memory_gib`` before it is read, and its rows, counted
in the text, before their array is allocated (:func:`fuzzimp.limits.charge_array`): a log of 10^8
rows stops with the limit's name instead of filling the memory. The rows are converted as they are
parsed, so no Python object per cell outlives its row.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence

import numpy as np

from fuzzimp.errors import SpecError
from fuzzimp.limits import charge_array
from fuzzimp.textfile import UnreadableFile, read_text

__all__ = ["read_named_columns", "read_columns", "TEXT_BYTES_PER_BYTE"]

# Bytes held per byte of the file while its text is parsed: the file's bytes, their decoded str and
# the csv reader's UCS-4 buffer of it (io.StringIO), 1 + 1 + 4
TEXT_BYTES_PER_BYTE = 6


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def read_named_columns(path: str | os.PathLike[str], names: Sequence[str], *, header: bool = True,
                       field: str = "csv") -> np.ndarray:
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
    rows, at, count = _rows(path, field)
    expected = ", ".join(names)
    order = list(range(len(names)))
    if header:
        line, found = _header(rows, at, field, path, expected)
        missing = [n for n in names if n not in found]
        _refuse_header(at, found, f"each of {expected} once, in any order", missing,
                       [c for c in found if c not in names])
        order = [found.index(n) for n in names]
    data, _ = _numbers(rows, at, len(names), expected, count)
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
    rows, at, count = _rows(path, field)
    expected = ", ".join(allowed)
    _, found = _header(rows, at, field, path, expected)
    _refuse_header(at, found, f"column names among {expected}, each once", [],
                   [c for c in found if c not in allowed])
    data, lines = _numbers(rows, at, len(found), ", ".join(found), count)
    return {name: data[:, k].copy() for k, name in enumerate(found)}, lines


def _rows(path, field: str):
    """The file's non-blank rows, lazily, as (line, cells); the label of its messages; an upper
    bound of its rows (line ends counted in the text, before any row is parsed)."""
    where = str(path)
    try:
        size = os.stat(path).st_size
    except (OSError, ValueError):  # read_text names the reason
        size = 0
    charge_array(f"reading {field} {where}", (size,), TEXT_BYTES_PER_BYTE,
                 sizes=f"{size:,} bytes of text x {TEXT_BYTES_PER_BYTE} (the file, its text and the CSV reader's copy)",
                 advice="decimate or split the file")
    try:
        text = read_text(path, encoding="utf-8-sig")
    except UnreadableFile as exc:
        raise SpecError(field, where, "a readable UTF-8 CSV file", exc.reason) from None
    lines = max(text.count("\n"), text.count("\r")) + 1  # LF, CRLF or CR line ends
    rows = ((k, row) for k, row in enumerate(csv.reader(io.StringIO(text, newline="")), start=1)
            if any(cell.strip() for cell in row))
    return rows, f"{field} {where}", lines  # every message names the file


def _header(rows, at: str, field: str, path, expected: str) -> tuple[int, list[str]]:
    """Take and return the header row; a missing header or one of numbers is refused."""
    first_row = next(rows, None)
    if first_row is None:
        raise SpecError(field, str(path), f"a header row naming the columns {expected}")
    line, first = first_row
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


def _numbers(rows, at: str, width: int, expected: str, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The rows as an (n, width) float array and their file lines; a bad cell names its line.

    ``count`` (at least the rows left) sizes the arrays, charged against ``memory_gib`` first."""
    charge_array(f"the rows of {at}", (count, width + 1),
                 sizes=f"{count:,} rows (lines of the file) x ({width} columns + the line number)",
                 advice="decimate or split the file")
    data = np.empty((count, width))
    lines = np.empty(count, dtype=int)
    n = 0
    for line, row in rows:
        values = [_number(cell.strip()) for cell in row]
        if len(row) != width or any(v is None or not math.isfinite(v) for v in values):
            raise SpecError(f"{at} line {line}", row, f"{width} finite numbers ({expected})")
        if n == len(data):  # more rows than line ends (a file with mixed ones): grow
            data, lines = np.resize(data, (2 * n + 1, width)), np.resize(lines, 2 * n + 1)
        data[n] = values
        lines[n] = line
        n += 1
    return data[:n], lines[:n]
