"""The range certificate's tunables: one typed settings object, its former module names, and the
digest that keeps a cached hint from being replayed under other code or settings."""

from __future__ import annotations

import dataclasses
import inspect
import json
import pickle
from pathlib import Path

import pytest

from fuzzimp.errors import SpecError
from fuzzimp.specs import load_spec
from fuzzimp.verify import range_certificate, range_hints, range_settings
from fuzzimp.verify.range_settings import DEFAULT_RANGE_SETTINGS, RangeCertificateSettings
from fuzzimp.verify.verdict import to_jsonable

ROOT = Path(__file__).resolve().parents[2]
FIELDS = [f.name for f in dataclasses.fields(RangeCertificateSettings)]

# The module constants of verify/range_certificate.py before its tunables moved into the settings:
# the defaults are those values, so a run with default settings finds the same cells.
FORMER = {
    "FIRST_CELLS": 8, "MAX_SOLVES": 1200, "DECAY_SOLVES": 400, "MAX_CELLS": 2000, "GROWTH": 1.3, "RECENT_PS": 4,
    "FIRST_POINTS": 16, "CARRIED_POINTS": 16, "MAX_ROUNDS": 12, "ADDED_PER_ROUND": 16, "SUBSTEP_FIRST_POINTS": 4,
    "AFFINE_FIRST": True, "SUBSTEP_ADDED_PER_ROUND": 8, "POINT_TEST_WIDTH": 0.05, "BOX_POINT_WIDTH": 0.1,
    "PLANT_SPLIT_WIDTH": 0.02, "MIN_CELL_WIDTH": 1e-6, "MIN_FACTOR_WIDTH": 1e-4, "PROGRESS_EVERY": 2.0,
    "HOLD_CHUNK": 1024, "SCAN_POINTS": 65, "SCAN_STIFFNESSES": 257, "SCAN_CORNER_STIFFNESSES": 33,
    "SCAN_DAMPINGS": 3, "INTERIOR_DAMPINGS": 31, "SWITCHING_WORD": 6, "SEGMENT_RTOL": 1e-9, "END_RTOL": 1e-9,
    "MAX_MONOMIALS": 60_000, "MAX_LIFTED_SUBSTEPS": 16, "NEARBY_LOOP": 0.25,
}


def _changed(name: str):
    """A valid value of the field other than its default."""
    value = getattr(DEFAULT_RANGE_SETTINGS, name)
    return (not value) if isinstance(value, bool) else value + 1 if isinstance(value, int) else value * 1.5


def test_every_former_constant_is_a_field_with_its_value_and_readable_by_its_old_name():
    assert sorted(FORMER) == sorted(name.upper() for name in FIELDS)
    for name, value in FORMER.items():
        assert getattr(DEFAULT_RANGE_SETTINGS, name.lower()) == value
        assert type(getattr(DEFAULT_RANGE_SETTINGS, name.lower())) is type(value)
        assert getattr(range_certificate, name) == value  # scripts and tests read them there
    assert pickle.loads(pickle.dumps(DEFAULT_RANGE_SETTINGS)) == DEFAULT_RANGE_SETTINGS


def test_every_field_is_validated_and_a_bad_value_is_refused_naming_it():
    validated = set(range_settings._LEAST) | set(range_settings._POSITIVE) | set(range_settings._NON_NEGATIVE)
    assert validated | {"affine_first"} == set(FIELDS)
    bad = {**{name: least - 1 for name, least in range_settings._LEAST.items()},
           **{name: 0.0 for name in range_settings._POSITIVE}, **{name: -1e-9 for name in range_settings._NON_NEGATIVE},
           "affine_first": 1}
    for name, value in bad.items():
        with pytest.raises(SpecError, match=rf"range_settings\.{name} = "):
            RangeCertificateSettings(**{name: value})
    with pytest.raises(SpecError, match="an integer"):
        RangeCertificateSettings(max_solves=12.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_RANGE_SETTINGS.max_solves = 3


def test_setting_a_former_name_replaces_that_field_of_the_default_settings_and_undoes(monkeypatch):
    monkeypatch.setattr(range_certificate, "MAX_SOLVES", 3)
    assert range_certificate.MAX_SOLVES == 3 and range_certificate._default_settings.max_solves == 3
    assert dataclasses.replace(range_certificate._default_settings, max_solves=1200) == DEFAULT_RANGE_SETTINGS
    with pytest.raises(SpecError, match="range_settings.hold_chunk"):
        range_certificate.HOLD_CHUNK = 0  # validated as any settings
    monkeypatch.undo()
    assert range_certificate._default_settings == DEFAULT_RANGE_SETTINGS
    with pytest.raises(AttributeError, match="MAX_SOLVE"):
        range_certificate.MAX_SOLVE  # noqa: B018 - a misspelt name is an error, not a default


@pytest.mark.parametrize("name", FIELDS)
def test_the_hints_digest_changes_with_every_setting(name):
    other = dataclasses.replace(DEFAULT_RANGE_SETTINGS, **{name: _changed(name)})
    assert range_hints._method(other) != range_hints._method(DEFAULT_RANGE_SETTINGS)
    assert range_hints._method(dataclasses.replace(other, **{name: getattr(DEFAULT_RANGE_SETTINGS, name)})) == \
        range_hints._method(DEFAULT_RANGE_SETTINGS)


_DIGESTED = ([f"fuzzimp.verify.{p.stem}" for p in sorted((ROOT / "verify").glob("range_*.py"))]
             + [f"fuzzimp.{p.stem}" for p in sorted(ROOT.glob("certificate*.py"))])  # the cells call the checker


def test_the_hints_digest_reads_every_range_and_checker_module():
    names = {m.__name__ for m in range_hints._method_modules()}
    assert len(_DIGESTED) >= 13 and set(_DIGESTED) <= names


@pytest.mark.parametrize("edited", _DIGESTED)
def test_editing_a_range_or_checker_modules_source_changes_the_hints_digest(edited, monkeypatch):
    before = range_hints._method(DEFAULT_RANGE_SETTINGS)
    real = inspect.getsource
    monkeypatch.setattr(inspect, "getsource", lambda m: real(m) + ("\n# edited" if m.__name__ == edited else ""))
    range_hints._source_digest.cache_clear()
    try:
        assert range_hints._method(DEFAULT_RANGE_SETTINGS) != before
    finally:
        monkeypatch.undo()
        range_hints._source_digest.cache_clear()
    assert range_hints._method(DEFAULT_RANGE_SETTINGS) == before


def test_settings_passed_or_set_by_a_former_name_run_the_same_and_a_hint_of_other_settings_is_not_replayed(
        monkeypatch, tmp_path):
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path))
    spec = load_spec(None, ["verify.box_certificate=false"])
    first = range_certificate.certify_range(spec, settings=DEFAULT_RANGE_SETTINGS)
    assert not first.hints_reused and not first.failed and first.solves > 0
    again = range_certificate.certify_range(spec)  # the same settings: its fresh record replayed, to the bit
    assert again.hints_reused and _same(again, first)
    other = dataclasses.replace(DEFAULT_RANGE_SETTINGS, max_rounds=13)
    refined = range_certificate.certify_range(spec, settings=other)
    assert not refined.hints_reused and refined.solves > 0
    monkeypatch.setattr(range_certificate, "MAX_ROUNDS", 13)  # the same settings by the former name
    assert range_certificate.certify_range(spec).hints_reused  # (refined stored its record under them)
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path / "empty"))
    assert _same(range_certificate.certify_range(spec), refined)


def _same(a, b) -> bool:
    """Whether two certificates record the same evidence, to the bit (their wall times aside)."""
    ea, eb = ({k: v for k, v in c.evidence().items() if k != "wall_time"} for c in (a, b))
    return json.dumps(to_jsonable(ea), sort_keys=True) == json.dumps(to_jsonable(eb), sort_keys=True)
