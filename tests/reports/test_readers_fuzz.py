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
import re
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
from fuzzimp.reports.design_file import read_design, validate_design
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


# ----------------------------------------------------------------------------- design.json texts no value makes

@settings(derandomize=True, deadline=None, max_examples=15)
@given(data=st.data())
def test_a_design_record_with_unparseable_text_at_any_path_is_refused_naming_it(data):
    from tests.reports.test_run_inputs_fuzz import HOSTILE, HOSTILE_REASON, _with_text_at

    name = data.draw(st.sampled_from(DESIGNS), label="design")
    record = json.loads((SHIPPED / name).read_text(encoding="utf-8"))
    path = data.draw(st.sampled_from([p for p, _ in _paths(record, first_only=True)]), label="path")
    kind = data.draw(st.sampled_from(sorted(HOSTILE)), label="kind")
    with tempfile.TemporaryDirectory() as folder:
        path_on_disk = Path(folder) / "design.json"
        path_on_disk.write_text(_with_text_at(record, path, HOSTILE[kind]), encoding="utf-8")
        with pytest.raises(RunFolderError, match=HOSTILE_REASON[kind]) as err:
            read_design(path_on_disk, require_feasible=False)
        assert str(err.value).startswith(f"{path_on_disk}: ") and "\n" not in str(err.value)


@pytest.mark.parametrize("edit, fragment", [
    (lambda r: r["parameters"].update({"pid.kp": 10 ** 400}), "parameters.pid.kp = 1000"),
    (lambda r: r["parameters"].update({"pid.kp": "150"}), 'parameters.pid.kp = "150" is not a finite number'),
    (lambda r: r["parameters"].update({"pid.kp": [1.0]}), "parameters.pid.kp = [1.0] is not a finite number"),
    (lambda r: r.update(feasible=False, violated=[1, 2]), "violated = [1, 2] is not a list of goal names"),
    (lambda r: r["goals"][0]["goals"]["iae"].update(value=10 ** 400), "goals[0].goals.iae.value = 1000"),
])
def test_a_design_record_built_in_memory_is_checked_the_same_way(tmp_path, edit, fragment):
    record = json.loads((SHIPPED / "default.design.json").read_text(encoding="utf-8"))
    edit(record)
    with pytest.raises(RunFolderError, match=re.escape(fragment)) as err:
        validate_design(tmp_path / "design.json", record)
    assert len(str(err.value)) < 300  # the 401-digit value is shortened


@pytest.mark.parametrize("text, fragment", [
    (None, "the integer 10000000000000000000… (401 digits) is too large"),
    ("[" * 200_000 + "]" * 200_000, "nested 200000 deep; at most 64 levels"),
], ids=["parameter-10**400", "deep"])
def test_fimp_export_refuses_the_design_with_exit_2_naming_it(tmp_path, capsys, text, fragment):
    from fuzzimp import cli

    shipped = (SHIPPED / "default.design.json").read_text(encoding="utf-8")
    if text is None:  # the reproduction: pid.kp written as an integer literal of 401 digits
        record = json.loads(shipped)
        text = shipped.replace(json.dumps(record["parameters"]["pid.kp"]), "1" + "0" * 400, 1)
        assert text != shipped
    design = tmp_path / "design.json"
    design.write_text(text, encoding="utf-8")
    assert cli.main(["export", "--design", str(design), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {design}: ") and fragment in err and err.count("\n") == 1, err
    assert not (tmp_path / "c").exists()


def test_a_pareto_json_nested_200000_deep_is_refused_naming_it(tmp_path):
    from fuzzimp.reports.pareto import PARETO_FILE, read_pareto

    (tmp_path / PARETO_FILE).write_text("[" * 200_000 + "]" * 200_000, encoding="utf-8")
    with pytest.raises(RunFolderError, match=re.escape(f"{tmp_path / PARETO_FILE}: nested 200000 deep; at most 64")):
        read_pareto(tmp_path)
