"""Hostile spec inputs: random TOML text, random mappings, random bytes in a file, random ``--set``.

The property everywhere: the loader returns a :class:`Spec` or raises :class:`SpecError` with a
one-line message; no other exception escapes. Plus the cross-field rule that the sample time
divides the scenario into a whole number (at least ``MIN_SAMPLES``) of samples.
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzimp.design.spec import (
    MIN_SAMPLES,
    Spec,
    apply_overrides,
    parse_override,
    spec_from_mapping,
    spec_to_mapping,
    spec_to_toml,
)
from fuzzimp.errors import SpecError
from fuzzimp.specs import load_spec, spec_from_toml

SPECS = Path(__file__).resolve().parents[2] / "specs"
DEFAULT = spec_to_mapping(Spec())
SECTIONS = sorted(DEFAULT)
KEYS = sorted({key for table in DEFAULT.values() for key in table})
FUZZ = settings(derandomize=True, deadline=None, max_examples=150)


def _loads_or_spec_error(call, *args):
    """``call(*args)``: a Spec, or SpecError with a one-line message; anything else fails the test."""
    try:
        spec = call(*args)
    except SpecError as exc:
        assert str(exc) and "\n" not in str(exc), repr(str(exc))
        return None
    assert isinstance(spec, Spec)
    return spec


# ---------------------------------------------------------------- strategies

huge_ints = st.one_of(st.integers(), st.integers(min_value=2**63, max_value=10**400).map(lambda v: v * (-1) ** v))
numbers = st.one_of(huge_ints, st.floats(allow_nan=True, allow_infinity=True), st.just(1e308), st.just(-0.0))
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=20), st.none())
json_like = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                         max_leaves=12)
keys = st.one_of(st.sampled_from(KEYS), st.text(max_size=12))
sections = st.one_of(st.sampled_from(SECTIONS), st.text(max_size=12))


def _with_known_values(section: str, table: dict) -> dict:
    """Half the time keep the section's valid defaults for the keys not drawn (deeper reach)."""
    return {**DEFAULT.get(section, {}), **table}


FIELDS = [(section, key) for section, table in DEFAULT.items() for key in table]
random_mappings = st.dictionaries(
    sections, st.one_of(st.dictionaries(keys, json_like, max_size=5), json_like), max_size=5,
).flatmap(lambda data: st.sampled_from([data, {s: _with_known_values(s, t) if isinstance(t, dict) else t
                                              for s, t in data.items()}]))
one_field = st.builds(lambda field, value: {field[0]: {field[1]: value}}, st.sampled_from(FIELDS),
                      st.one_of(json_like, huge_ints.map(lambda v: [v, v])))
mappings = st.one_of(random_mappings, one_field)

toml_values = st.one_of(
    st.sampled_from(["1", "-1", "0.5", "1e400", "-1e400", "nan", "+inf", "-inf", "1" + "0" * 400, "9" * 5000,
                     "true", "false", '"x"', "'text'", '"""multi\nline"""', "[]", "[1, 2.0]", "[1, [2]]",
                     '["a", 1]', "{a = 1}", "1979-05-27", "07:32:00", "0x1F", "1_000", "[" * 2000, "{",
                     '"\\ud800"', "0.001", "20", "1e-320", "100000"]),
    st.integers().map(str), st.floats().map(repr), st.text(max_size=10).map(lambda t: '"' + t + '"'),
)
toml_lines = st.one_of(
    st.builds(lambda s: f"[{s}]", sections.map(lambda s: s if s.isidentifier() else f'"{s}"')),
    st.builds(lambda k, v: f"{k} = {v}", keys.map(lambda k: k if k.isidentifier() else f'"{k}"'), toml_values),
    st.text(max_size=30),
)
toml_text = st.lists(toml_lines, max_size=12).map("\n".join)


# ---------------------------------------------------------------- fuzz tests


@FUZZ
@given(text=toml_text)
def test_random_toml_text_loads_or_raises_spec_error(text):
    _loads_or_spec_error(spec_from_toml, text)


@FUZZ
@given(data=mappings)
def test_random_mappings_build_a_spec_or_raise_spec_error(data):
    _loads_or_spec_error(spec_from_mapping, data)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(raw=st.one_of(st.binary(max_size=200), toml_text.map(lambda t: t.encode("utf-8")),
                     st.tuples(st.sampled_from(sorted(SPECS.glob("*.toml"))), st.integers(0, 2000), st.binary(
                         min_size=1, max_size=4)).map(lambda a: _spliced(a[0].read_bytes(), a[1], a[2]))))
def test_random_bytes_in_a_spec_file_load_or_raise_spec_error(raw):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "spec.toml"
        path.write_bytes(raw)
        _loads_or_spec_error(load_spec, path)
        _loads_or_spec_error(load_spec, str(path))


def _spliced(data: bytes, at: int, insert: bytes) -> bytes:
    at = at % (len(data) + 1)
    return data[:at] + insert + data[at + len(insert):]


overrides = st.one_of(
    st.builds(lambda s, k, v: f"{s}.{k}={v}", sections, keys, toml_values),
    st.builds(lambda s, k, v: f"{s}.{k}={v}", st.sampled_from(SECTIONS), st.sampled_from(KEYS),
              st.one_of(toml_values, st.text(max_size=15))),
    st.text(max_size=40),
)


@FUZZ
@given(texts=st.lists(overrides, max_size=4))
def test_random_overrides_apply_or_raise_spec_error(texts):
    for text in texts:
        try:
            section, key, _ = parse_override(text)
        except SpecError as exc:
            assert "\n" not in str(exc)
        else:
            assert isinstance(section, str) and isinstance(key, str) and section and key
    _loads_or_spec_error(lambda: spec_from_mapping(apply_overrides(DEFAULT, texts)))
    _loads_or_spec_error(load_spec, None, texts)


# ---------------------------------------------------------------- targeted regressions


@pytest.mark.parametrize(("text", "fragment"), [
    ("[pid]\nkp = 1" + "0" * 400, "±1.8e308"),
    ("[verify]\nseed = " + "9" * 5000, "4300 digits"),
    ("[pid]\nkp = " + "[" * 3000, "nested too deeply"),
    ("[motor]\n\"in\\nertia\" = 1.0", "'in\\nertia'"),
])
def test_numbers_python_cannot_convert_and_deep_nesting_are_spec_errors(text, fragment):
    with pytest.raises(SpecError) as info:
        spec_from_toml(text)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_a_huge_integer_in_a_mapping_is_a_spec_error():
    limit = sys.get_int_max_str_digits()
    for data in ({"verify": {"seed": 10 ** (limit + 10)}}, {"pid": {"kp": 10 ** (limit + 10)}},
                 {"environment": {"stiffness_range": [1, 10 ** (limit + 10)]}}):
        with pytest.raises(SpecError, match="too long to print"):
            spec_from_mapping(data)


def test_override_with_a_second_key_is_refused():
    with pytest.raises(SpecError, match="one TOML value"):
        parse_override("pid.kp=1\nki = 2")
    with pytest.raises(SpecError, match="a string"):
        parse_override(5)
    with pytest.raises(SpecError, match="not one string"):
        apply_overrides({}, "pid.kp=1")


def test_unreadable_spec_sources_are_spec_errors(tmp_path):
    (tmp_path / "latin1.toml").write_bytes(b"[motor]\n# caf\xe9\n")
    cases = {tmp_path / "latin1.toml": "not UTF-8 text (byte 13", tmp_path: "a folder, not a file",
             tmp_path / "missing.toml": "no such file", "a\x00b": "not a usable file name"}
    for source, fragment in cases.items():
        with pytest.raises(SpecError) as info:
            load_spec(source)
        assert fragment in str(info.value) and "\n" not in str(info.value)


# ---------------------------------------------------------------- sample time divides the scenario


@pytest.mark.parametrize(("sample_time", "duration", "fragment"), [
    (20.0, 10.0, "10 / 20 = 0.5 samples"),
    (0.3, 10.0, "33.33333333 samples, not a whole number: use scenario.duration = 9.9 s or "
                "controller.sample_time = 0.303030303 s"),
    (1.0, 9.5, "not a whole number: use scenario.duration = 10 s or controller.sample_time = 0.95 s"),
    (0.5, 4.0, "4 / 0.5 = 8 samples, too few: use controller.sample_time <= 0.4 s"),
    (1e-320, 10.0, "more than can be counted"),
])
def test_sample_time_must_divide_the_scenario_into_enough_samples(sample_time, duration, fragment):
    with pytest.raises(SpecError) as info:
        spec_from_mapping({"controller": {"sample_time": sample_time}, "scenario": {"duration": duration}})
    message = str(info.value)
    assert info.value.field == "controller.sample_time" and info.value.value == sample_time
    assert f"a divisor of scenario.duration = {duration:g} s giving at least {MIN_SAMPLES} samples" in message
    assert fragment in message


@pytest.mark.parametrize(("sample_time", "duration"), [
    (0.001, 10.0), (0.001, 2.6), (0.5, 5.0), (1.0, 10.0), (0.002, 0.02), (0.1, 3.0), (1 / 3, 10 / 3),
    (0.001, 105.151), (0.003, 9.999),
])
def test_sample_times_dividing_the_scenario_are_accepted(sample_time, duration):
    spec = spec_from_mapping({"controller": {"sample_time": sample_time}, "scenario": {"duration": duration}})
    assert spec.controller.sample_time == sample_time
    assert round(duration / sample_time) >= MIN_SAMPLES


def test_the_sample_time_rule_holds_for_overrides_and_replace():
    with pytest.raises(SpecError, match="controller.sample_time"):
        load_spec(None, ["controller.sample_time=20"])
    with pytest.raises(SpecError, match="controller.sample_time"):
        load_spec(None, ["scenario.duration=0.005"])  # 5 samples of the default 1 ms
    import dataclasses

    with pytest.raises(SpecError, match="controller.sample_time"):
        dataclasses.replace(Spec(), scenario=dataclasses.replace(Spec().scenario, duration=10.0005))


def test_shipped_specs_and_recorded_design_specs_still_load():
    import json

    for path in sorted(SPECS.glob("*.toml")):
        spec = load_spec(path)
        assert math.isclose(spec.scenario.duration / spec.controller.sample_time,
                            round(spec.scenario.duration / spec.controller.sample_time), rel_tol=1e-9)
    designs = sorted(SPECS.glob("*.design.json"))
    assert designs
    for path in designs:
        spec = spec_from_mapping(json.loads(path.read_text(encoding="utf-8"))["spec"])
        assert spec_from_toml(spec_to_toml(spec)) == spec
