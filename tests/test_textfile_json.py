"""The one JSON reader (:func:`fuzzimp.textfile.read_json` / ``parse_json``): every text is a value or
one :class:`UnreadableJson` line naming the file, never RecursionError, OverflowError or ValueError."""

from __future__ import annotations

import json
import math
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzimp.errors import RunFolderError
from fuzzimp.textfile import MAX_JSON_DEPTH, UnreadableFile, UnreadableJson, nesting_depth, parse_json, read_json

VALUES = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False)
                      | st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=12),
                      lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
                      max_leaves=25)


def _depth(value) -> int:
    if isinstance(value, dict):
        return 1 + max(map(_depth, value.values()), default=0)
    if isinstance(value, list):
        return 1 + max(map(_depth, value), default=0)
    return 0


@settings(derandomize=True, deadline=None, max_examples=100)
@given(value=VALUES, indent=st.sampled_from([None, 1]))
def test_what_the_toolkit_writes_reads_back_as_json_loads_does(value, indent):
    text = json.dumps(value, indent=indent, allow_nan=False)
    assert nesting_depth(text) == _depth(value)  # brackets inside strings are not counted
    if _depth(value) <= MAX_JSON_DEPTH:
        assert parse_json(text, "x.json") == json.loads(text)


@settings(derandomize=True, deadline=None, max_examples=30)
@given(depth=st.one_of(st.integers(1, 2 * MAX_JSON_DEPTH), st.integers(MAX_JSON_DEPTH + 1, 200_000), st.just(200_000)),
       opener=st.sampled_from(["[", '{"k":']), inner=st.sampled_from(["1", '"[[["', "[]", "{}"]))
def test_nesting_is_refused_beyond_the_bound_before_json_recurses(depth, opener, inner):
    closer = "]" if opener == "[" else "}"
    text = opener * depth + inner + closer * depth
    expected = depth + (inner in ("[]", "{}"))
    if expected <= MAX_JSON_DEPTH:
        assert _depth(parse_json(text, "x.json")) == expected
        return
    with pytest.raises(UnreadableJson, match=rf"^x\.json: nested {expected} deep; at most {MAX_JSON_DEPTH} levels"):
        parse_json(text, "x.json")


@settings(derandomize=True, deadline=None, max_examples=60)
@given(literal=st.one_of(
    st.integers(310, 6000).map(lambda n: "1" + "0" * (n - 1)),  # 310 to 6000 digits (Python's own limit is 4300)
    st.integers(309, 400).flatmap(lambda e: st.sampled_from([f"1e{e}", f"-2E+{e}", f"9.5e{e}"])),
    st.sampled_from(["NaN", "Infinity", "-Infinity"])), sign=st.sampled_from(["", "-"]))
def test_numbers_beyond_a_finite_float_and_non_finite_literals_are_refused(literal, sign):
    literal = sign + literal if literal[0].isdigit() else literal
    for text in (f'{{"parameters": {{"pid.kp": {literal}}}}}', f"[1, {literal}]", literal):
        with pytest.raises(UnreadableJson, match=r"^design\.json: .*(too large|overflows to infinity|is not JSON)") as err:
            parse_json(text, "design.json")
        assert "\n" not in str(err.value) and len(str(err.value)) < 300


@pytest.mark.parametrize("literal", [str(int(sys.float_info.max)), "-" + str(int(sys.float_info.max)), "1e308",
                                     "1.7976931348623157e308", "1e-400", "123456789012345678901234567890"])
def test_the_largest_finite_numbers_are_read(literal):
    value = parse_json(f"[{literal}]", "x.json")[0]
    assert math.isfinite(float(value))


@settings(derandomize=True, deadline=None, max_examples=300)
@given(raw=st.one_of(st.binary(max_size=60), st.text(alphabet='[]{}",:0123456789eE.+-\\ntruefalsNI ', max_size=80)))
def test_any_text_is_a_value_or_one_line_naming_the_file(tmp_path_factory, raw):
    path = tmp_path_factory.getbasetemp() / "random.json"
    path.write_bytes(raw if isinstance(raw, bytes) else raw.encode("utf-8"))
    try:
        read_json(path)
    except UnreadableJson as exc:
        assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
        assert isinstance(exc, RunFolderError) and isinstance(exc, UnreadableFile)  # the CLI's exit 2


def test_a_file_is_read_with_a_cap_on_its_size(tmp_path):
    path = tmp_path / "big.json"
    path.write_text("[" + "0," * 600 + "0]")
    assert len(read_json(path)) == 601
    with pytest.raises(UnreadableJson, match=r"big\.json: larger than 1000 bytes"):
        read_json(path, max_bytes=1000)
    with pytest.raises(UnreadableJson, match="no such file"):
        read_json(tmp_path / "missing.json")
    with pytest.raises(UnreadableJson, match="a folder, not a file"):
        read_json(tmp_path)
