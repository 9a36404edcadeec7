"""Reading a user's text file: one place that turns every way a read can fail into one reason.

Every reader of the toolkit (spec TOML, design.json, verdict.json, traces, fuzzy.json, CSV
inputs, ``.fis`` files) reads through :func:`read_text` and wraps :class:`UnreadableFile` in its
own error (SpecError, RunFolderError, FisFormatError), so a missing file, a folder, a file without
read permission, a NUL byte in a name and non-UTF-8 bytes each give one line naming the file and
the cause -- never a traceback.

Every JSON file of the toolkit (verdict.json, design.json, pareto.json, fuzzy.json, manifest.json,
the range certificate's hints) is read through :func:`read_json` (or :func:`parse_json`, for text
already read): the same, plus bounds on what a file may hold (see the JSON section below).
"""

from __future__ import annotations

import itertools
import json
import os
import stat
import re
import sys
from pathlib import Path
from typing import Any

from fuzzimp.errors import RunFolderError

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_DEPTH", "UnreadableFile", "UnreadableJson", "nesting_depth", "parse_json",
           "read_json", "read_text", "shortened"]


class UnreadableFile(ValueError):
    """A file cannot be read as UTF-8 text; ``reason`` says why (without the file name)."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


def read_text(path: str | os.PathLike[str], *, encoding: str = "utf-8", max_bytes: int | None = None) -> str:
    """The text of ``path`` decoded as ``encoding`` (``"utf-8-sig"`` also drops a BOM).

    ``max_bytes``: refuse a file longer than that, reading at most one byte more (a huge file, or a
    device such as /dev/zero, is never read whole); None (the default): no limit.

    Raises
    ------
    UnreadableFile
        Missing, a folder, unreadable, a bad file name, longer than ``max_bytes``, or bytes that
        are not UTF-8.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> (folder / "ok.txt").write_bytes("K_e = 1 N\\u00b7m/rad".encode())
    16
    >>> read_text(folder / "ok.txt")
    'K_e = 1 N·m/rad'
    >>> (folder / "latin1.txt").write_bytes(b"caf\\xe9 1")
    6
    >>> read_text(folder / "latin1.txt")
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableFile: ...latin1.txt: not UTF-8 text (byte 3: invalid continuation byte)
    >>> read_text(folder)
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableFile: ...: a folder, not a file
    >>> read_text(folder / "ok.txt", max_bytes=8)
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableFile: ...ok.txt: larger than 8 bytes, the most a file of this kind may hold
    """
    name = os.fsdecode(os.fspath(path))
    try:
        # never blocks (a FIFO) and never reads a device (/dev/zero): only a regular file's bytes,
        # at most its size (or max_bytes) and one more
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        try:
            info = os.fstat(fd)  # (before a file object: io refuses a folder's descriptor with its own words)
            if stat.S_ISDIR(info.st_mode):
                raise UnreadableFile(name, "a folder, not a file")
            if not stat.S_ISREG(info.st_mode):
                raise UnreadableFile(name, "not a regular file (a FIFO, socket or device is never read)")
            with os.fdopen(os.dup(fd), "rb") as stream:
                raw = stream.read((info.st_size if max_bytes is None else max_bytes) + 1)
        finally:
            os.close(fd)
        if max_bytes is None and len(raw) > info.st_size:
            raise UnreadableFile(name, "grew while it was read; read it again when it is complete")
    except UnreadableFile:
        raise
    except FileNotFoundError:
        raise UnreadableFile(name, "no such file") from None
    except OSError as exc:  # no permission, a name too long, a device error
        raise UnreadableFile(name, f"cannot be read ({exc.strerror or exc})") from None
    except ValueError as exc:  # a NUL byte in the name
        raise UnreadableFile(name, f"not a usable file name ({exc})") from None
    if max_bytes is not None and len(raw) > max_bytes:
        raise UnreadableFile(name, f"larger than {max_bytes} bytes, the most a file of this kind may hold")
    try:
        return raw.decode(encoding)
    except UnicodeDecodeError as exc:
        raise UnreadableFile(name, f"not UTF-8 text (byte {exc.start}: {exc.reason})") from None


# ----------------------------------------------------------------------------- JSON
#
# :func:`read_json` (a file) and :func:`parse_json` (text already read) are the one JSON reader of
# the toolkit's files (verdict.json, design.json, pareto.json, fuzzy.json, manifest.json, hints).
# Each refuses with :class:`UnreadableJson`, one line naming the file, what is wrong and what is
# allowed: a file over MAX_JSON_BYTES (read with that cap); nesting deeper than MAX_JSON_DEPTH,
# counted by a linear scan *before* json parses (its parser recurses once per level: 200,000
# levels are a RecursionError); a number beyond a finite float (an integer literal of 400 digits,
# 1e400: every number read then converts to a finite float); NaN and Infinity (not JSON: the
# toolkit writes a non-finite value as null); text that is not JSON.

# The deepest file the toolkit writes is a verdict with a range certificate: 10 levels (the root,
# checks, a check, its evidence, pieces, a piece, its polynomials, one, its terms, a term; measured
# over 796 JSON files: the shipped specs, the runs/ folders and the run folders of a day's tests). 64 leaves six times
# that for a future schema and is far below Python's recursion limit (1000) under any caller.
MAX_JSON_DEPTH = 64
# The largest file measured is 2.0 MB (a range-certificate verdict of 205 cells, ~3 kB each); the
# certificate's budget of 2000 cells (verify.range_certificate.MAX_CELLS), lifted with seven stage
# forms each, would write ~35 MB. 128 MiB is several times that and still parses in a few seconds.
MAX_JSON_BYTES = 128 * 1024 * 1024
_LARGEST = sys.float_info.max
_LARGEST_DIGITS = len(str(int(_LARGEST)))  # 309: an integer literal longer than that is beyond it

# A JSON string (escapes included), unrolled so that long strings cost no backtracking.
_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")
_STEP = {"[": 1, "{": 1, "]": -1, "}": -1}


class UnreadableJson(UnreadableFile, RunFolderError):
    """A JSON file (or text) cannot be read within the bounds; ``reason`` says why (without the name).

    An :class:`UnreadableFile` (a reader that wraps those wraps these the same way) and a
    :class:`~fuzzimp.errors.RunFolderError` (the CLI's exit 2, with its message, if none does)."""


class _Refused(ValueError):
    """Raised inside the decoder's hooks; turned into :class:`UnreadableJson` with the file's name."""


def shortened(value: Any, limit: int = 60) -> str:
    """``value`` as JSON (``repr`` where it is not JSON), at most ``limit`` characters (an ellipsis
    ends a shortened one): for messages that show a rejected value."""
    try:
        text = json.dumps(value, allow_nan=False)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def nesting_depth(text: str) -> int:
    """The deepest nesting of ``[`` and ``{`` in ``text`` outside JSON strings (a linear scan, no
    recursion). For text that is not JSON it is the depth of its brackets up to where a parser stops,
    or more, never less.

    >>> nesting_depth('{"a": [[1], "[[[["], "b": {}}')
    3
    """
    if text.count("[") + text.count("{") <= 1:
        return int("[" in text or "{" in text)
    brackets = _NOT_BRACKET.sub("", _STRING.sub("", text))
    return max(itertools.accumulate(map(_STEP.__getitem__, brackets)), default=0)


def _integer(literal: str) -> int:
    digits = literal.lstrip("-")
    if len(digits) <= _LARGEST_DIGITS:
        value = int(literal)
        if abs(value) <= _LARGEST:
            return value
    raise _Refused(f"the integer {literal[:20]}{'…' if len(literal) > 20 else ''} ({len(digits)} digits) is too "
                   f"large; numbers must be finite floats, at most {_LARGEST:.6e} in magnitude")


def _float(literal: str) -> float:
    value = float(literal)
    if value in (float("inf"), float("-inf")):
        raise _Refused(f"the number {literal[:20]}{'…' if len(literal) > 20 else ''} overflows to infinity; "
                       f"numbers must be finite floats, at most {_LARGEST:.6e} in magnitude")
    return value


def _constant(literal: str) -> Any:
    raise _Refused(f"{literal} is not JSON; a non-finite value is written as null")


_DECODER = json.JSONDecoder(parse_int=_integer, parse_float=_float, parse_constant=_constant)
# Most files hold no literal that could leave a finite float: no run of 300 digits, no exponent of
# three digits. They are parsed without the number hooks (a 1.4 MB verdict: 14 ms instead of 38).
_PLAIN = json.JSONDecoder(parse_constant=_constant)
_BIG_EXPONENT = re.compile(r"[eE]\+?\d{3,}(?=[\s,\]}]|\Z)")
_DIGITS_AS_ZERO = bytes.maketrans(b"123456789", b"000000000")
_LONG_DIGITS = b"0" * 300


def _suspect(text: str) -> bool:
    """False only if ``text`` holds no number beyond a finite float (no exponent of three digits, no run
    of 300 digits); True may be wrong (such a run inside a string): the hooked decoder then decides."""
    if _BIG_EXPONENT.search(text):
        return True
    return text.encode("utf-8", "surrogatepass").translate(_DIGITS_AS_ZERO).find(_LONG_DIGITS) >= 0  # C speed


def parse_json(text: str, name: str = "<json>", *, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """The JSON value of ``text`` (``name``: the file it came from, for the message).

    Raises
    ------
    UnreadableJson
        Nested deeper than ``max_depth``, a number beyond a finite float, NaN or Infinity, or not
        JSON; the message names ``name``, what is wrong and what is allowed.

    Examples
    --------
    >>> parse_json('{"a": [1, 2.5, null], "b": "[[["}', "x.json")
    {'a': [1, 2.5, None], 'b': '[[['}
    >>> parse_json("[" * 200000 + "]" * 200000, "x.json")
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableJson: x.json: nested 200000 deep; at most 64 levels of [ and { are allowed
    >>> parse_json('{"k": ' + "1" + "0" * 400 + "}", "x.json")
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableJson: x.json: the integer 10000000000000000000… (401 digits) is too large; numbers must be finite floats, at most 1.797693e+308 in magnitude
    >>> parse_json("[1e400]", "x.json")
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableJson: x.json: the number 1e400 overflows to infinity; numbers must be finite floats, at most 1.797693e+308 in magnitude
    >>> parse_json("[NaN]", "x.json")
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableJson: x.json: NaN is not JSON; a non-finite value is written as null
    >>> parse_json('{"a": 1,}', "x.json")
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableJson: x.json: is not valid JSON (line 1, column 9: Expecting property name enclosed in double quotes)
    """
    depth = nesting_depth(text)
    if depth > max_depth:
        raise UnreadableJson(name, f"nested {depth} deep; at most {max_depth} levels of [ and {{ are allowed")
    try:
        return (_DECODER if _suspect(text) else _PLAIN).decode(text)
    except json.JSONDecodeError as exc:
        raise UnreadableJson(name, f"is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except _Refused as exc:
        raise UnreadableJson(name, str(exc)) from None
    except RecursionError:  # not reached after the scan above; kept so that no caller ever sees one
        raise UnreadableJson(name, f"nested too deep; at most {max_depth} levels of [ and {{ are allowed") from None


def read_json(path: str | os.PathLike[str], *, max_depth: int = MAX_JSON_DEPTH, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """The JSON value of the file ``path``, read as UTF-8 (at most ``max_bytes`` of it).

    Raises
    ------
    UnreadableJson
        Missing, a folder, unreadable, not UTF-8, more than ``max_bytes`` bytes, or a text
        :func:`parse_json` refuses; the message names the file.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "deep.json"
    >>> _ = path.write_text("[" * 100 + "]" * 100)
    >>> read_json(path)
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableJson: ...deep.json: nested 100 deep; at most 64 levels of [ and { are allowed
    >>> read_json(path, max_bytes=10)
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableJson: ...deep.json: larger than 10 bytes, the most a file of this kind may hold
    """
    try:
        text = read_text(path, max_bytes=max_bytes)
    except UnreadableFile as exc:
        raise UnreadableJson(exc.path, exc.reason) from None
    return parse_json(text, os.fsdecode(os.fspath(path)), max_depth=max_depth)
