"""Hostile .fis files: random mutations of files written by write_fis, and random bytes on disk.

The property: :func:`parse_fis` / :func:`read_fis` return a :class:`FuzzySystem` that writes back
to a file reading to the same system, or raise :class:`FisFormatError` (one line, naming the
file); nothing else escapes, and nothing hangs on absurd counts such as ``NumMFs=1e300``.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzimp.design.fuzzy import FuzzySystem, default_fis, parse_fis, read_fis, write_fis
from fuzzimp.errors import FisFormatError
from tests.design.fuzzy.support import TIPPER_FIS, feature_rich_fis

SOURCES = (write_fis(default_fis()), write_fis(feature_rich_fis()), TIPPER_FIS)
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e-?\d+)?")
ODD_NUMBERS = ("1e300", "-1e300", "1e400", "nan", "inf", "-0", "0", "0.5", "1.5", "-1", "2", "99", "1e-320",
               "9" * 30, "1" * 5000, "1.0", "7.0000001", "")
ODD_LINES = ("[System]", "[Input1]", "[Input3]", "[Output2]", "[Rules]", "[Input0]", "[Input1234567890]",
             "MF1234567890='a':'trimf',[0 1 2]", "NumMFs=1e300", "NumInputs=1e300", "NumRules=1e300",
             "MF1='$x^{$':'trimf',[0 0.5 1]", "Type='sugeno'", "1 1, 1 (1) : 1", "0 0, 0 (1) : 1", "%", "'",
             "Range=[1 0]", "MF8='x':'gaussmf',[1 0]")
ODD_VALUES = ("[0 1]", "[1 0]", "[0 0]", "[nan 1]", "[0 1e400]", "[]", "[0 1 2]", "'x'", "''", "'min'", "'prod'",
              "'probor'", "'sum'", "'bisector'", "'mom'", "'wtaver'", "'a':'trimf',[0 1 2]", "'a':'gaussmf',[0 1]",
              "'a':'gaussmf',[-1 0]", "'a':'trapmf',[3 2 1 0]", "'a':'dsigmf',[1 2 3 4]", "'a':'b'", "'$x^{$'")
KEY_LINE = re.compile(r"^\w+=")
FUZZ = settings(derandomize=True, deadline=None, max_examples=600)


def _system_or_fis_error(call, *args) -> FuzzySystem | None:
    try:
        fis = call(*args)
    except FisFormatError as exc:
        assert str(exc) and "\n" not in str(exc), repr(str(exc))
        return None
    assert isinstance(fis, FuzzySystem)
    assert parse_fis(write_fis(fis)) == fis  # anything accepted is a system this engine can write back
    return fis


@st.composite
def mutated_fis(draw) -> str:
    """A valid file with a few random edits: lines dropped, repeated, swapped or replaced; numbers changed."""
    lines = draw(st.sampled_from(SOURCES)).splitlines()
    for _ in range(draw(st.integers(1, 4))):
        if not lines:
            break
        at = draw(st.integers(0, len(lines) - 1))
        edit = draw(st.sampled_from(("drop", "duplicate", "swap", "replace", "insert", "number", "value", "value",
                                     "value", "text")))
        if edit == "value":  # a Key=value line of [System] or a variable, the value replaced
            keyed = [k for k, line in enumerate(lines) if KEY_LINE.match(line)]
            at = draw(st.sampled_from(keyed)) if keyed else at
            key = KEY_LINE.match(lines[at])
            new = draw(st.sampled_from(ODD_NUMBERS + ODD_VALUES) if draw(st.booleans()) else st.text(max_size=12))
            lines[at] = (key.group(0) if key else "") + new
        elif edit == "drop":
            del lines[at]
        elif edit == "duplicate":
            lines.insert(at, lines[at])
        elif edit == "swap":
            other = draw(st.integers(0, len(lines) - 1))
            lines[at], lines[other] = lines[other], lines[at]
        elif edit in ("replace", "insert"):
            new = draw(st.one_of(st.sampled_from(ODD_LINES), st.text(max_size=30)))
            lines[at:at + (edit == "replace")] = [new]
        elif edit == "number":
            spans = [m.span() for m in NUMBER.finditer(lines[at])]
            if spans:
                start, end = draw(st.sampled_from(spans))
                value = draw(st.one_of(st.sampled_from(ODD_NUMBERS), st.floats().map(repr),
                                       st.integers().map(str)))
                lines[at] = lines[at][:start] + value + lines[at][end:]
        else:
            position = draw(st.integers(0, len(lines[at])))
            lines[at] = lines[at][:position] + draw(st.text(max_size=5)) + lines[at][position:]
    return "\n".join(lines) + draw(st.sampled_from(("\n", "", "\r\n")))


@FUZZ
@given(text=mutated_fis())
def test_mutated_fis_files_parse_or_raise_fis_format_error(text):
    _system_or_fis_error(parse_fis, text)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(raw=st.one_of(st.binary(max_size=300), mutated_fis().map(lambda t: t.encode("utf-8")),
                     st.tuples(mutated_fis(), st.integers(0, 5000), st.binary(min_size=1, max_size=3))
                     .map(lambda a: _spliced(a[0].encode("utf-8"), a[1], a[2]))))
def test_random_bytes_in_a_fis_file_read_or_raise_fis_format_error(raw):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "random.fis"
        path.write_bytes(raw)
        fis = _system_or_fis_error(read_fis, path)
        if fis is not None:
            assert fis == parse_fis(raw.decode("utf-8"))


def _spliced(data: bytes, at: int, insert: bytes) -> bytes:
    at = at % (len(data) + 1)
    return data[:at] + insert + data[at:]


@pytest.mark.parametrize(("old", "new", "fragment"), [
    ("NumMFs=7", "NumMFs=1e300", "missing MF8"),
    ("NumInputs=2", "NumInputs=1e300", "missing section [Input3]"),
    ("NumRules=49", "NumRules=1e300", "NumRules"),
    ("MF1='NB'", "MF1234567890='NB'", "MF1234567890: index outside 1..NumMFs=7"),
    ("[Input2]", "[Input1234567890]", "unexpected section [Input1234567890]: NumInputs=2"),
])
def test_absurd_counts_and_indices_fail_fast(old, new, fragment):
    text = write_fis(default_fis())
    assert old in text
    with pytest.raises(FisFormatError, match=re.escape(fragment)):
        parse_fis(text.replace(old, new, 1))


def test_unreadable_files_are_fis_format_errors(tmp_path):
    (tmp_path / "latin1.fis").write_bytes(write_fis(default_fis()).replace("NB", "N\u00e9").encode("latin-1"))
    for path, fragment in ((tmp_path / "latin1.fis", "not UTF-8 text (byte"), (tmp_path, "a folder, not a file"),
                           (tmp_path / "missing.fis", "no such file")):
        with pytest.raises(FisFormatError) as info:
            read_fis(path)
        assert fragment in str(info.value) and str(path) in str(info.value)
    with pytest.raises(FisFormatError, match="expected the path of a .fis file"):
        read_fis(b"[System]")
