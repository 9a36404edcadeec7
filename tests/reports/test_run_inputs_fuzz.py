"""Hostile run folders: a real verification's verdict.json with one value replaced by random JSON.

The property: building the report either works or raises :class:`RunFolderError` naming the
file; no other exception escapes (the report is the last reader of files a user may have edited).
Figures are built but not rasterised (``_png`` stubbed), so an example costs a fraction of a second.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fuzzimp.reports.plots as plots
from fuzzimp.errors import RunFolderError
from fuzzimp.reports.content import build_document
from fuzzimp.reports.rundir import MANIFEST
from fuzzimp.reports.run_inputs import read_run_folder
from fuzzimp.reports.verdict_files import write_verification
from fuzzimp.specs import load_spec
from fuzzimp.verify import verify

SMALL = ["verify.grid_points=4", "verify.monte_carlo_samples=3", "scenario.duration=5", "fuzzy.enabled=true",
         "fuzzy.operators=smooth"]
JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False)
                    | st.text(max_size=30),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                    max_leaves=12)


@pytest.fixture(scope="module")
def verdict_folder(tmp_path_factory) -> Path:
    folder = write_verification(tmp_path_factory.mktemp("fuzz") / "run", verify(load_spec(None, SMALL)))
    (folder / MANIFEST).unlink()  # the examples edit verdict.json: a manifest would refuse every one
    return folder


def _paths(value, prefix=(), first_only=False):
    """Every (path, value) inside a JSON document, containers included (with ``first_only``, of a
    list of numbers or lists only its first element; every element of a list of objects)."""
    yield prefix, value
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        if first_only and isinstance(value, list) and key and not isinstance(item, dict):
            break
        yield from _paths(item, (*prefix, key), first_only)


def _replaced(document, path, new):
    if not path:
        return new
    target = document
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = new
    return document


def _report_or_run_folder_error(folder: Path, document: dict) -> None:
    (folder / "verdict.json").write_text(json.dumps(document), encoding="utf-8")
    try:
        build_document(read_run_folder(folder))
    except RunFolderError as exc:
        assert str(folder / "verdict.json") in str(exc) and "\n" not in str(exc)


WRONG = ("text", {"an": "object"}, [1, "mixed", None], -1.5, None)
SWEPT_PATHS = 154


@pytest.mark.slow
@pytest.mark.acceptance
def test_every_field_and_evidence_entry_replaced_by_a_wrong_type(verdict_folder, tmp_path, monkeypatch):
    """The verdict's top level, every check's fields and evidence entries (paths of depth <= 4):
    154 paths spread evenly over them, each replaced by a value of another type (rotating through
    :data:`WRONG`). The full sweep (all 462 paths x 3 wrong types, 1,386 variants, when it was
    written) ran clean as well; it takes minutes, so the suite holds a fixed-size deterministic
    spread (a third of the paths then), which does not grow as checks add evidence."""
    monkeypatch.setattr(plots, "_png", lambda fig: (plots.plt.close(fig), b"")[1])
    folder = shutil.copytree(verdict_folder, tmp_path / "run")
    original = (verdict_folder / "verdict.json").read_text(encoding="utf-8")
    paths = [p for p, _ in _paths(json.loads(original), first_only=True) if p and "spec" not in p and len(p) <= 4]
    assert len(paths) > 200
    chosen = [paths[i] for i in np.linspace(0, len(paths) - 1, SWEPT_PATHS).round().astype(int)]
    for number, path in enumerate(chosen):
        _report_or_run_folder_error(folder, _replaced(json.loads(original), path, WRONG[number % len(WRONG)]))


@pytest.mark.parametrize(("check", "key", "value", "fragment"), [
    ("lmi_common_lyapunov", "joint", [1, 2], "evidence.joint = [1, 2] is not an object"),
    ("lmi_common_lyapunov", "points", "text", 'evidence.points = "text" is not a list of objects'),
    ("monte_carlo", "values", {"max_overshoot_pct": [1, "x"]}, "is not an object of lists of numbers or nulls"),
])
def test_evidence_the_report_reads_as_structure_is_checked_on_reading(verdict_folder, tmp_path, check, key, value,
                                                                     fragment):
    """The three shapes a sweep of wrong types crashed the report with before they were declared."""
    document = json.loads((verdict_folder / "verdict.json").read_text(encoding="utf-8"))
    (target,) = [c for c in document["checks"] if c["name"] == check]
    target["evidence"][key] = value
    folder = shutil.copytree(verdict_folder, tmp_path / "run")
    (folder / "verdict.json").write_text(json.dumps(document), encoding="utf-8")
    with pytest.raises(RunFolderError, match=re.escape(fragment)):
        read_run_folder(folder)


@pytest.mark.slow
@settings(derandomize=True, deadline=None, max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_verdict_with_any_value_replaced_reports_or_raises_run_folder_error(verdict_folder, tmp_path, data,
                                                                               monkeypatch):
    monkeypatch.setattr(plots, "_png", lambda fig: (plots.plt.close(fig), b"")[1])
    document = json.loads((verdict_folder / "verdict.json").read_text(encoding="utf-8"))
    paths = [p for p, _ in _paths(document) if p and "spec" not in p]
    path = data.draw(st.sampled_from(paths), label="path")
    edited = _replaced(document, path, data.draw(JSON, label="value"))
    folder = tmp_path / "random"
    if not folder.exists():
        shutil.copytree(verdict_folder, folder)
    _report_or_run_folder_error(folder, edited)


# ----------------------------------------------------------------------------- texts no JSON value makes
#
# Nesting 200,000 deep (json.loads recurses once per level), an integer literal of 401 digits, 1e400,
# NaN: written as text into the real verdict (json.dumps cannot write them), at random paths.

HOSTILE = {"deep": "[" * 200_000 + "]" * 200_000, "deep-objects": '{"a":' * 70 + "1" + "}" * 70,
           "huge-integer": "1" + "0" * 400, "overflowing-float": "1e400", "nan": "NaN", "infinity": "-Infinity"}
HOSTILE_REASON = {"deep": r": nested 2000\d\d deep; at most 64 levels", "deep-objects": r": nested 7\d deep",
                  "huge-integer": r"\(401 digits\) is too large", "overflowing-float": "overflows to infinity",
                  "nan": "NaN is not JSON", "infinity": "-Infinity is not JSON"}  # regular expressions


def _with_text_at(document, path, text: str) -> str:
    """``document`` as JSON with the raw ``text`` at ``path``."""
    return json.dumps(_replaced(document, path, "\u0000HOSTILE\u0000")).replace('"\\u0000HOSTILE\\u0000"', text)


@settings(derandomize=True, deadline=None, max_examples=12, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_verdict_with_unparseable_text_at_any_path_is_refused_naming_it(verdict_folder, tmp_path, data):
    document = json.loads((verdict_folder / "verdict.json").read_text(encoding="utf-8"))
    path = data.draw(st.sampled_from([p for p, _ in _paths(document, first_only=True)]), label="path")
    kind = data.draw(st.sampled_from(sorted(HOSTILE)), label="kind")
    folder = tmp_path / "hostile"
    if not folder.exists():
        shutil.copytree(verdict_folder, folder)
    (folder / "verdict.json").write_text(_with_text_at(document, path, HOSTILE[kind]), encoding="utf-8")
    with pytest.raises(RunFolderError, match=HOSTILE_REASON[kind]) as err:
        read_run_folder(folder)
    assert str(err.value).startswith(f"{folder / 'verdict.json'}: ") and "\n" not in str(err.value)


@pytest.mark.parametrize("name", ["verdict.json", "design.json", "fuzzy.json"])
def test_fimp_report_refuses_a_file_nested_200000_deep_with_exit_2_naming_it(verdict_folder, tmp_path, capsys, name):
    from fuzzimp import cli

    folder = shutil.copytree(verdict_folder, tmp_path / "run")
    (folder / name).write_text(HOSTILE["deep"], encoding="utf-8")
    assert cli.main(["report", "--run", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {folder / name}: nested 200000 deep") and err.count("\n") == 1, err


def test_checks_that_are_not_a_list_are_refused_as_such(verdict_folder, tmp_path):
    document = json.loads((verdict_folder / "verdict.json").read_text(encoding="utf-8"))
    folder = shutil.copytree(verdict_folder, tmp_path / "run")
    (folder / "verdict.json").write_text(json.dumps({**document, "checks": {"a": 1}}), encoding="utf-8")
    with pytest.raises(RunFolderError, match=re.escape('checks = {"a": 1} is not a list of checks (objects)')):
        read_run_folder(folder)
