"""Hostile design.json and CSV files: no reader lets anything but its documented error escape.

design.json: the shipped design record with each value in turn replaced by a value of another
type; the reader either refuses it (:class:`RunFolderError`, naming the file) or returns a record
that the consumers -- applying its parameters, the report's design sections -- accept or refuse
with a documented error. CSV: random bytes and random cells; :class:`SpecError` or an array.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.spec import spec_from_mapping
from fuzzimp.errors import RunFolderError, SpecError
from fuzzimp.design.csv_input import read_named_columns
from fuzzimp.reports.design_file import read_design
from fuzzimp.reports.design_section import design_parameters, optimisation_section, parameters_section
from tests.reports.test_run_inputs_fuzz import WRONG, _paths, _replaced

SHIPPED = Path(__file__).resolve().parents[2] / "specs"
DESIGNS = ("default.design.json", "fuzzy.design.json")


@dataclasses.dataclass
class _Run:  # what the design sections read of a run folder
    design: dict
    spec: dict
    fuzzy: dict | None = None
    checks: tuple = ()

    def check(self, name):
        return None


def _consume(record: dict) -> None:
    spec = spec_from_mapping(record["spec"])
    try:
        apply_design(spec, record["parameters"])
    except SpecError:
        pass
    design_parameters(record)
    run = _Run(design=record, spec=record["spec"])
    parameters_section(run)
    optimisation_section(run)


@pytest.mark.parametrize("name", DESIGNS)
def test_every_value_of_a_design_record_replaced_by_a_wrong_type(tmp_path, name):
    original = (SHIPPED / name).read_text(encoding="utf-8")
    paths = [p for p, _ in _paths(json.loads(original), first_only=True) if p and p[0] != "spec"]
    assert len(paths) > 30
    path_on_disk = tmp_path / "design.json"
    for number, path in enumerate(paths):
        for wrong in (WRONG[number % len(WRONG)], WRONG[(number + 2) % len(WRONG)]):
            path_on_disk.write_text(json.dumps(_replaced(json.loads(original), path, wrong)), encoding="utf-8")
            try:
                record = read_design(path_on_disk, require_feasible=False)
            except RunFolderError as exc:
                assert str(path_on_disk) in str(exc) and "\n" not in str(exc), (path, exc)
                continue
            _consume(record)


def test_the_reproduced_design_record_is_refused_by_name(tmp_path):
    record = json.loads((SHIPPED / "default.design.json").read_text(encoding="utf-8"))
    record["goals"] = [{"goals": 5}]
    path = tmp_path / "design.json"
    path.write_text(json.dumps(record), encoding="utf-8")
    with pytest.raises(RunFolderError, match=r"goals\[0\] must be an object with a 'goals' object"):
        read_design(path)


CELLS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers().map(str),
                  st.text(max_size=6), st.just(""), st.just("1e400"), st.just("nan"), st.just('"1"'))


@settings(derandomize=True, deadline=None, max_examples=150)
@given(raw=st.one_of(
    st.binary(max_size=200),
    st.lists(st.lists(CELLS, min_size=0, max_size=4), max_size=5).map(
        lambda rows: "\n".join(",".join(r) for r in [["force_error", "change_of_error"], *rows]).encode("utf-8")),
))
def test_random_csv_files_read_or_raise_spec_error(raw):
    names = ("force_error", "change_of_error")
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "in.csv"
        path.write_bytes(raw)
        for header in (True, False):
            try:
                rows = read_named_columns(path, names, header=header)
            except SpecError as exc:
                assert "\n" not in str(exc) and str(path) in str(exc)
                continue
            assert rows.ndim == 2 and rows.shape[1] == 2 and np.all(np.isfinite(rows))
            assert not math.isnan(float(rows.sum()))
