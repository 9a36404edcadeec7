"""MATLAB .fis files: lenient reading, exact round trip, and every malformed-file error."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzzimp.errors import FisFormatError
from fuzzimp.design.fuzzy import (
    FuzzySystem,
    MembershipFunction,
    Rule,
    default_fis,
    membership_widths,
    parse_fis,
    read_fis,
    with_membership_widths,
    write_fis,
)
from tests.design.fuzzy.support import PROPERTY, TIPPER_FIS, feature_rich_fis


def test_lenient_tipper_parses_like_matlab(tipper: FuzzySystem) -> None:
    assert tipper.name == "tipper"
    assert [t.name for t in tipper.inputs[0].terms] == ["poor", "good", "excellent"]  # MF3 came first
    assert tipper.rules[0] == Rule((1, 1), (1,), 1.0, "or")
    assert tipper.rules[1] == Rule((2, 0), (2,), 1.0, "and")
    assert tipper.rules[2].antecedent == (3, 2)  # "2.0" accepted
    assert tipper.outputs[0].terms[2] == MembershipFunction("generous", "trimf", (20.0, 25.0, 30.0))


@pytest.mark.parametrize("build", [default_fis, feature_rich_fis, lambda: parse_fis(TIPPER_FIS)], ids=["default", "everything", "tipper"])
def test_write_then_read_gives_an_equal_system(build) -> None:
    fis = build()
    text = write_fis(fis)
    assert parse_fis(text) == fis
    assert write_fis(parse_fis(text)) == text


@PROPERTY
@given(st.lists(st.floats(1e-3, 10.0), min_size=21, max_size=21), st.lists(st.floats(0.0, 1.0), min_size=49, max_size=49))
def test_round_trip_preserves_every_double(widths: list[float], weights: list[float]) -> None:
    fis = with_membership_widths(default_fis(), widths)
    fis = dataclasses.replace(fis, rules=tuple(dataclasses.replace(r, weight=w) for r, w in zip(fis.rules, weights)))
    again = parse_fis(write_fis(fis))
    assert again == fis
    np.testing.assert_array_equal(membership_widths(again), widths)


def test_read_fis_takes_a_path_or_text_by_keyword(tmp_path: Path, tipper: FuzzySystem, monkeypatch) -> None:
    path = tmp_path / "tipper.fis"
    path.write_text(TIPPER_FIS, encoding="utf-8")
    assert read_fis(path) == tipper
    monkeypatch.chdir(tmp_path)
    assert read_fis("tipper.fis") == tipper  # a str is a path, as load_spec's
    assert read_fis(text=TIPPER_FIS) == tipper
    with pytest.raises(FisFormatError, match=r"takes a file's path.*read_fis\(text=\.\.\.\)"):
        read_fis(TIPPER_FIS)  # contents are never guessed from a str: said
    with pytest.raises(FisFormatError, match="no such file"):
        read_fis("tipper=1.fis")
    with pytest.raises(FisFormatError, match="not both"):
        read_fis(path, text=TIPPER_FIS)
    path.write_text(TIPPER_FIS.replace("Type='mamdani'", "Type='sugeno'"), encoding="utf-8")
    with pytest.raises(FisFormatError, match=r"tipper\.fis:\d+: unsupported FIS type 'sugeno'"):
        read_fis(path)


def _line_of(text: str, needle: str) -> int:
    return text[: text.index(needle)].count("\n") + 1


# (old, new, where the error points, fragment of the message). "where" is "new" (the
# replaced text's first line, plus an optional offset) or a line of the original text.
MALFORMED = [
    ("[System]\n", "Name='x'\n[System]\n", ("new", 0), "expected a section header"),
    ("[Rules]", "[Rulez]", ("new", 0), "unknown section [Rulez]"),
    ("[Rules]", "[Input1]\n[Rules]", ("new", 0), "duplicate section [Input1]"),
    ("NumMFs=2\n", "NumMFs 2\n", ("new", 0), "expected 'Key=value'"),
    ("NumOutputs=1\n", "NumOutputs=1\nnumoutputs = 1\n", ("new", 1), "duplicate key numoutputs"),
    ("Type='mamdani'", "Type='sugeno'", ("new", 0), "unsupported FIS type 'sugeno'"),
    ("Type='mamdani'", "Type='mamdanitype2'", ("new", 0), "unsupported FIS type 'mamdanitype2'"),
    ("Type='mamdani'\n", "", "[System]", "missing key Type"),
    ("NumInputs=2.0", "NumInputs=1.5", ("new", 0), "NumInputs: expected an integer"),
    ("NumInputs=2.0", "NumInputs=0", ("new", 0), "NumInputs: expected at least 1"),
    ("AndMethod='min'", "AndMethod='myand'", ("new", 0), "unsupported AndMethod 'myand'"),
    ("OrMethod='max'", "OrMethod='bounded_sum'", ("new", 0), "unsupported OrMethod 'bounded_sum'"),
    ("AggMethod='max'", "AggMethod='bsum'", ("new", 0), "unsupported AggMethod 'bsum'"),
    ("DefuzzMethod='centroid'", "DefuzzMethod='wtaver'", ("new", 0), "unsupported DefuzzMethod 'wtaver'"),
    ("ImpMethod='min'\n", "", "[System]", "missing key ImpMethod"),
    ("NumInputs=2.0", "NumInputs=3", "[System]", "missing section [Input3]"),
    ("NumInputs=2.0", "NumInputs=1", "[Input2]", "unexpected section [Input2]: NumInputs=1"),
    ("Name='food'\n", "", "[Input2]", "missing key Name in [Input2]"),
    ("Range=[0 30]", "Range=[30 0]", ("new", 0), "Range: expected [min max] with min < max"),
    ("Range=[0 30]", "Range=[0]", ("new", 0), "Range: expected [min max]"),
    ("Range=[0 30]", "Range=[0 x]", ("new", 0), "Range: expected a number, got 'x'"),
    ("NumMFs=2\n", "NumMFs=0\n", ("new", 0), "NumMFs: expected at least 1"),
    ("MF2='average'", "MF4='average'", ("new", 0), "MF4: index outside 1..NumMFs=3"),
    ("MF2='average'", "MF1='average'", ("new", 0), "duplicate key MF1"),
    ("MF2='good':'gaussmf',[1.5 5]\n", "", "[Input1]", "missing MF2 in [Input1]"),
    ("'trimf',[20 25 30]", "'mymf',[20 25 30]", ("new", 0), "custom membership function 'mymf' is not supported"),
    ("'gaussmf',[1.5 0]", "'dsigmf',[1 2 3 4]", ("new", 0), "MATLAB membership function 'dsigmf' is not supported"),
    ("'trimf',[0 5 10]", "'trimf',[0 5]", ("new", 0), "3 numbers"),
    ("'gaussmf',[1.5 0]", "'gaussmf',[0 0]", ("new", 0), "sigma"),
    ("'trapmf',[0 0 1 3]", "'trapmf',[0 0 nan 3]", ("new", 0), "expected a finite number"),
    ("MF1='cheap':'trimf'", "MF1='cheap','trimf'", ("new", 0), "expected 'label':'type',[p1 p2 ...]"),
    ("MF2='good'", "MF2='poor'", "Name='service'", "distinct term names"),
    ("Name='service'\n", "Name='service'\nNumTerms=3\n", ("new", 1), "unsupported key NumTerms in [Input1]"),
    ("2 0, 2 (1) : 1", "2 0 2 1 1", ("new", 0), "expected a rule like"),
    ("2 0, 2 (1) : 1", "2, 2 (1) : 1", ("new", 0), "expected 2 term indices, got 1"),
    ("2 0, 2 (1) : 1", "1.5 0, 2 (1) : 1", ("new", 0), "rule antecedent index: expected an integer"),
    ("2 0, 2 (1) : 1", "4 0, 2 (1) : 1", ("new", 0), "index 4 outside +-3 for 'service'"),
    ("2 0, 2 (1) : 1", "2 0, -4 (1) : 1", ("new", 0), "index -4 outside +-3 for 'tip'"),
    ("2 0, 2 (1) : 1", "2 0, 2 (1.5) : 1", ("new", 0), "rule weight: expected a number in [0, 1]"),
    ("2 0, 2 (1) : 1", "2 0, 2 (1) : 3", ("new", 0), "rule connective: expected 1 (AND) or 2 (OR)"),
    ("2 0, 2 (1) : 1", "0 0, 2 (1) : 1", ("new", 0), "rule antecedent: at least one non-zero"),
    ("2 0, 2 (1) : 1", "2 0, 0 (1) : 1", ("new", 0), "rule consequent: at least one non-zero"),
    ("NumRules=3", "NumRules=4", ("new", 0), "NumRules=4 but [Rules] holds 3"),
    ("Name='food'", "Name='service'", "[System]", "distinct variable names"),
]


@pytest.mark.parametrize(("old", "new", "where", "fragment"), MALFORMED, ids=[m[3] for m in MALFORMED])
def test_malformed_file_names_line_and_expectation(old: str, new: str, where, fragment: str) -> None:
    assert TIPPER_FIS.count(old) == 1, "mutation anchor must be unique"
    text = TIPPER_FIS.replace(old, new)
    if isinstance(where, tuple):
        line = _line_of(text, new) + where[1] if new else None
    else:
        line = _line_of(TIPPER_FIS, where)
    with pytest.raises(FisFormatError) as error:
        parse_fis(text, path="tipper.fis")
    assert fragment in str(error.value)
    assert error.value.line == line
    assert str(error.value).startswith(f"tipper.fis:{line}: ")


def test_missing_system_section_is_reported() -> None:
    with pytest.raises(FisFormatError, match="missing \\[System\\] section"):
        parse_fis("[Rules]\n1 1, 1 (1) : 1\n")


def test_comment_characters_inside_quotes_are_not_comments() -> None:
    # '%' is a legal character inside a quoted MATLAB value; only unquoted ones start comments.
    text = TIPPER_FIS.replace("Name = 'tipper'", "Name = 'tipper' % the classic example")
    assert parse_fis(text).name == "tipper"
    with pytest.raises(FisFormatError, match="fis.name = 'tip%per' is invalid"):  # kept, then rejected by the spec
        parse_fis(TIPPER_FIS.replace("Name = 'tipper'", "Name = 'tip%per'"))
