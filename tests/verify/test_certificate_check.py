"""``fimp certificate check``: the numpy-only re-check of a verdict's LMI certificate.

The verdict is built from the real LMI check (cvxpy + Clarabel) on the shipped fuzzy design and
written by the verdict's own serialiser, exactly as ``fimp verify`` writes it. The checker must
accept it, run without CasADi or cvxpy importable, and fail on each kind of edit: a P entry, a
recorded bound of what is covered, the margin, the rate, a vertex matrix (no longer the spec's loop's)
and the verdict's own conclusion.
"""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzzimp import cli
from fuzzimp.certificate import check_verdict
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.spec import spec_to_mapping
from fuzzimp.errors import RunFolderError
from fuzzimp.textfile import shortened
from fuzzimp.specs import load_spec
from fuzzimp.verify.checks import check_lmi
from fuzzimp.verify.verdict import Verdict
from tests.reports.test_run_inputs_fuzz import JSON, WRONG, _paths, _replaced

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def verdict() -> dict:
    spec = load_spec(ROOT / "specs" / "fuzzy.toml", ["verify.lmi_stiffness_points=3"])
    spec = apply_design(spec, json.loads((ROOT / "specs" / "fuzzy.design.json").read_text())["parameters"])
    check = check_lmi(spec)
    assert check.passed  # the shipped design is certified at these points
    return json.loads(json.dumps(Verdict(checks=(check,), provenance={"spec": spec_to_mapping(spec)}).to_dict()))


def _failures(verdict: dict) -> list[str]:
    return [f.line() for f in check_verdict(verdict) if not f.ok]


def _points(verdict: dict) -> list[dict]:
    return next(c for c in verdict["checks"] if c["name"] == "lmi_common_lyapunov")["evidence"]["points"]


def test_the_toolkits_certificate_is_re_verified(verdict):
    findings = check_verdict(verdict)
    assert all(f.ok for f in findings), [f.line() for f in findings if not f.ok]
    # every vertex of every point was looked at: 3 points x 3 dampings (verify.lmi_damping_points)
    assert sum("max eig(AᵀPA" in f.text for f in findings) == 9


def _edit_P_diagonal(v):
    P = np.array(_points(v)[1]["P"])
    P[0, 0] *= 0.5  # still symmetric: the inequalities themselves must catch it
    _points(v)[1]["P"] = P.tolist()


def _edit_P_off_diagonal(v):
    _points(v)[0]["P"][0][1] += 1e-3


def _edit_damping_bound(v):
    for p in _points(v):
        p["vertex_damping"][-1] *= 0.9  # claims to cover less than the law's range


def _edit_stiffness_bound(v):
    _points(v)[-1]["env_stiffness"] = 50.0  # the range's top end is not among the points


def _edit_margin(v):
    _points(v)[2]["margin"] = 1e-3  # a stricter claim than the certificate supports


def _edit_rate(v):
    _points(v)[2]["decay_rate"] = 0.99  # faster decay than any P can give at this stiffness


def _edit_vertex_matrix(v):
    # the vertex scaled by 1.001: no longer the spec's loop's matrix there (the checker derives its own,
    # and proves with those: tests/verify/test_certificate_rederive.py forges certifiable scalings too)
    A = 1.001 * np.array(_points(v)[0]["vertex_matrices"][1])
    _points(v)[0]["vertex_matrices"][1] = A.tolist()


def _edit_verdict_value(v):
    next(c for c in v["checks"] if c["name"] == "lmi_common_lyapunov")["value"] = 0.5


@pytest.mark.parametrize("edit, reason", [
    (_edit_P_diagonal, "point 1 (K_e = 10.0): vertex B = 0.443658: max eig"),
    (_edit_P_off_diagonal, "P is not symmetric"),
    (_edit_damping_bound, "the law's range is"),
    (_edit_stiffness_bound, "the spec asks for 3 from 1 to 100"),
    (_edit_margin, "is not > margin 0.001"),
    (_edit_rate, "point 2 (K_e = 100.0): vertex B"),
    (_edit_vertex_matrix, "point 0 (K_e = 1.0): vertex B = 2.27765: the recorded matrix differs from the spec's loop"),
    (_edit_verdict_value, "the recorded verdict does not follow from its points"),
], ids=lambda f: f.__name__[6:] if callable(f) else "")
def test_each_kind_of_edit_fails_the_check_for_its_reason(verdict, edit, reason):
    edited = copy.deepcopy(verdict)
    edit(edited)
    failures = _failures(edited)
    assert any(reason in line for line in failures), failures


def test_a_malformed_certificate_is_a_failure_not_a_crash(verdict):
    edited = copy.deepcopy(verdict)
    _points(edited)[0]["P"] = [[1.0, 2.0]]
    assert any("malformed" in line for line in _failures(edited))
    with pytest.raises(ValueError, match="lmi_common_lyapunov"):
        check_verdict({"checks": []})


def _write_run(folder: Path, verdict: dict) -> Path:
    folder.mkdir(parents=True)
    (folder / "verdict.json").write_text(json.dumps(verdict))
    return folder


def test_the_cli_runs_with_casadi_and_cvxpy_unimportable(verdict, tmp_path):
    good = _write_run(tmp_path / "good", verdict)
    bad_verdict = copy.deepcopy(verdict)
    _edit_margin(bad_verdict)
    bad = _write_run(tmp_path / "bad", bad_verdict)
    code = ("import sys; sys.modules['casadi'] = None; sys.modules['cvxpy'] = None; sys.modules['scipy'] = None\n"
            "from fuzzimp.cli import main\n"
            "codes = [main(['certificate', 'check', d]) for d in sys.argv[1:]]\n"
            "assert 'casadi' not in sys.modules or sys.modules['casadi'] is None\n"
            "print('CODES', codes)")
    result = subprocess.run([sys.executable, "-c", code, str(good), str(bad), str(tmp_path / "missing")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "CODES [0, 1, 2]" in result.stdout
    assert "CERTIFICATE RE-VERIFIED" in result.stdout and "CERTIFICATE CHECK FAILED" in result.stdout


def test_a_verdict_changed_after_its_run_is_reported(tmp_path, capsys):
    folder = tmp_path / "run"
    assert cli.main(["verify", "--out", str(folder), "--set", "verify.grid_points=3", "--set",
                     "verify.monte_carlo_samples=2", "--set", "verify.search_starts=0", "--set",
                     "verify.lmi_stiffness_points=2", "--set", "scenario.duration=3"]) in (0, 1)
    assert cli.main(["certificate", "check", str(folder)]) == 0  # the toolkit's own verdict re-verifies
    first = capsys.readouterr().out
    assert "ok   manifest.json" in first
    text = (folder / "verdict.json").read_text()
    (folder / "verdict.json").write_text(text.replace('"schema"', ' "schema"', 1))
    assert cli.main(["certificate", "check", str(folder)]) == 1
    assert "FAIL manifest.json: verdict.json has changed" in capsys.readouterr().out


# ----------------------------------------------------------------------------- a verdict of the wrong structure
#
# A value the checker reads as a number, a matrix, a list of objects... of another type: the verdict is
# refused (RunFolderError, the CLI's exit 2) naming the field's path, the value and what is allowed;
# never an AttributeError, TypeError or KeyError from deep inside the re-check.

def _range_check() -> dict:
    """A range certificate of the right types (and wrong content: it fails as findings)."""
    cell = {"stiffness": [1.0, 100.0], "plant_box": {}, "states": ["x"], "P": [[1.0]], "decay_rate": 0.5,
            "margin": 1e-9, "dampings": [0.2, 1.0], "state_scaling": [1.0], "piece": 0}
    piece = {"polynomials": [{"shape": [1, 12, 12], "terms": [[0, 1.0]]}], "stiffness": [1.0, 100.0], "plant_box": {}}
    return {"name": "lmi_range_certificate", "passed": False, "value": None, "evidence": {
        "cells": [cell], "failed_cells": [], "axes": [{"name": "env_stiffness", "map": "linear"}], "states": ["x"],
        "rate": 0.9, "decay_share": 1.0, "substeps": 1, "lifted": False, "pieces": [piece]}}


def _with_range(v):
    v["checks"].append(_range_check())
    return v["checks"][-1]["evidence"]


def _set(path: str, value):
    """An edit setting the value at ``path`` (dotted keys, [i] indices; from the verdict's root)."""
    import re as _re

    keys = [int(k[1:-1]) if k.startswith("[") else k for k in _re.findall(r"\[\d+\]|[^.\[\]]+", path)]

    def edit(v):
        target = v
        for key in keys[:-1]:
            target = target[key]
        if value is _DELETE:
            del target[keys[-1]]
        else:
            target[keys[-1]] = value
    return edit


_DELETE = object()
_E = "checks[0].evidence"


WRONG_TYPES = [
    ("checks", {"a": 1}, 'checks = {"a": 1} is not a list of checks (objects)'),
    ("checks", ["text"], 'checks[0] = "text" is not a check (an object with a \'name\')'),
    ("checks[0].name", 7, "checks[0].name = 7 is not a string"),
    ("checks[0].evidence", _DELETE, "checks[0] has no 'evidence'; expected an object of the certificate's evidence"),
    ("checks[0].passed", "yes", 'checks[0].passed = "yes" is not true or false'),
    ("checks[0].value", "0.5", 'checks[0].value = "0.5" is not a number or null'),
    (f"{_E}.points", "text", f'{_E}.points = "text" is not a list of points (objects)'),
    (f"{_E}.points[1]", [1, 2], f"{_E}.points[1] = [1, 2] is not a point (an object)"),
    (f"{_E}.points[1].P[2][3]", "x", f'{_E}.points[1].P[2][3] = "x" is not a number'),
    (f"{_E}.points[1].P", [1.0, 2.0], f"{_E}.points[1].P[0] = 1.0 is not a list of numbers"),
    (f"{_E}.points[0].vertex_matrices", {"a": 1}, f'{_E}.points[0].vertex_matrices = {{"a": 1}} is not a list of '
                                                  "matrices"),
    (f"{_E}.points[0].vertex_matrices[1][0][0]", 10 ** 400, f"{_E}.points[0].vertex_matrices[1][0][0] = 1000"),
    (f"{_E}.points[2].decay_rate", "0.99", f'{_E}.points[2].decay_rate = "0.99" is not a number'),
    (f"{_E}.points[2].margin", None, f"{_E}.points[2].margin = null is not a number"),
    (f"{_E}.points[0].margin", _DELETE, f"{_E}.points[0] has no 'margin'"),
    (f"{_E}.points[0].feasible", "yes", f'{_E}.points[0].feasible = "yes" is not true or false'),
    (f"{_E}.points[0].states", "theta", f'{_E}.points[0].states = "theta" is not a list of strings'),
    (f"{_E}.points[0].env_stiffness", [1], f"{_E}.points[0].env_stiffness = [1] is not a number"),
    ("provenance", [], "provenance = [] is not an object"),
    ("provenance.spec.verify.lmi_stiffness_points", 10 ** 9,
     "provenance.spec.verify.lmi_stiffness_points = 1000000000 is not a whole number from 1 to 200"),
    ("provenance.spec.verify.lmi_damping_points", -3, "lmi_damping_points = -3 is not a whole number from 1 to 50"),
    ("provenance.spec.environment.stiffness_range", "1..100",
     'provenance.spec.environment.stiffness_range = "1..100" is not a list of two numbers'),
]


@pytest.mark.parametrize("path, value, fragment", WRONG_TYPES,
                         ids=[f"{p}={'deleted' if v is _DELETE else shortened(v, 12)}" for p, v, _ in WRONG_TYPES])
def test_a_value_of_the_wrong_type_is_refused_naming_its_path(verdict, path, value, fragment):
    edited = copy.deepcopy(verdict)
    _set(path, value)(edited)
    with pytest.raises(RunFolderError) as err:
        check_verdict(edited, "run/verdict.json")
    message = str(err.value)
    assert message.startswith("run/verdict.json: ") and fragment in message and "\n" not in message, message
    assert len(message) < 400  # the value is shortened (a 401-digit integer is not printed whole)


_R = "checks[1].evidence"


@pytest.mark.parametrize("edit, fragment", [
    (lambda e: e.update(cells="x"), f'{_R}.cells = "x" is not a list of cells (objects)'),
    (lambda e: e["cells"][0].update(P=[[1, "a"]]), f'{_R}.cells[0].P[0][1] = "a" is not a number'),
    (lambda e: e["cells"][0].update(piece=0.5), f"{_R}.cells[0].piece = 0.5 is not a whole number"),
    (lambda e: e["cells"][0].update(plant_box={"inertia": "wide"}), f'{_R}.cells[0].plant_box.inertia = "wide" is not '
                                                                     "a list of numbers"),
    (lambda e: e["cells"][0].update(lifted=True), f"{_R}.cells[0] has no 'Q'"),
    (lambda e: e["pieces"][0]["polynomials"][0].update(shape=[1.5, 12, 12]),
     f"{_R}.pieces[0].polynomials[0].shape[0] = 1.5 is not a whole number"),
    (lambda e: e["pieces"][0].update(substep={"shape": [1, 4, 4], "terms": []}), f"{_R}.pieces[0] has no 'substeps'"),
    (lambda e: e["axes"].__setitem__(0, "env_stiffness"), f'{_R}.axes[0] = "env_stiffness" is not an axis'),
    (lambda e: e.update(rate="0.9"), f'{_R}.rate = "0.9" is not a number'),
    (lambda e: e.pop("decay_share"), f"{_R} has no 'decay_share'"),
], ids=["cells", "cell-P", "cell-piece", "cell-plant_box", "lifted-cell-Q", "polynomial-shape", "piece-substeps",
        "axes", "rate", "decay_share"])
def test_a_range_certificate_value_of_the_wrong_type_is_refused_naming_its_path(verdict, edit, fragment):
    edited = copy.deepcopy(verdict)
    edit(_with_range(edited))
    with pytest.raises(RunFolderError, match=re.escape(fragment)):
        check_verdict(edited)


def test_a_range_certificate_of_the_right_types_and_wrong_content_fails_as_findings(verdict):
    edited = copy.deepcopy(verdict)
    _with_range(edited)
    failures = [f.line() for f in check_verdict(edited) if not f.ok]
    assert any("FAIL lmi_range_certificate axes" in line for line in failures), failures  # the spec's box has 5
    edited["checks"][1]["evidence"]["cells"][0]["plant_box"] = {"inertia": [0.9]}  # an interval of one number
    edited["checks"][1]["evidence"]["axes"].append({"name": "inertia", "map": "reciprocal"})
    assert [f for f in check_verdict(edited) if not f.ok]


def test_a_spec_value_float_cannot_take_is_a_finding_not_an_overflow(verdict):
    edited = copy.deepcopy(verdict)
    edited["provenance"]["spec"]["pid"]["output_limit"] = 10 ** 400  # only in memory: a file's is refused on reading
    (finding,) = check_verdict(edited)
    assert not finding.ok and "the checker cannot build the loop" in finding.text


@settings(derandomize=True, deadline=None, max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_value_replaced_by_another_type_is_a_finding_or_a_refusal(verdict, data):
    """A real verdict (the LMI check and a range certificate of the right types) with one value, at any
    path, replaced: the re-check returns its findings or refuses the verdict naming the file."""
    document = copy.deepcopy(verdict)
    _with_range(document)
    paths = [p for p, _ in _paths(document) if p]
    path = data.draw(st.sampled_from(paths), label="path")
    value = data.draw(st.one_of(st.sampled_from(WRONG + (10 ** 400, True, [], {})), JSON), label="value")
    try:
        findings = check_verdict(_replaced(document, path, value), "v/verdict.json")
    except RunFolderError as exc:
        assert str(exc).startswith("v/verdict.json: ") and "\n" not in str(exc)
    else:
        assert findings and all(isinstance(f.ok, bool) for f in findings)


@pytest.mark.parametrize("text, fragment", [
    ("[" * 200_000 + "]" * 200_000, "nested 200000 deep; at most 64 levels"),
    (None, 'checks = {"a": 1} is not a list of checks'),
    ('{"checks": [{"name": "lmi_common_lyapunov", "value": ' + "1" + "0" * 400 + "}]}", "(401 digits) is too large"),
    ('{"checks": NaN}', "NaN is not JSON"),
], ids=["deep", "checks-object", "huge-integer", "nan"])
def test_the_cli_refuses_an_unreadable_verdict_with_exit_2_naming_it(verdict, tmp_path, capsys, text, fragment):
    folder = _write_run(tmp_path / "run", verdict)
    if text is None:
        text = json.dumps({**verdict, "checks": {"a": 1}})
    (folder / "verdict.json").write_text(text)
    assert cli.main(["certificate", "check", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {folder / 'verdict.json'}: ") and fragment in err and err.count("\n") == 1, err


# ----------------------------------------------------------------------------- the checker's algebra

def test_substitution_bernstein_and_values_agree_with_numpy_on_a_random_box_polynomial():
    from fuzzimp.certificate import axis_map, bernstein_tensor, polynomial_values, substituted

    rng = np.random.default_rng(1)
    C = rng.normal(size=(3, 4, 2, 2, 2))  # degrees (2, 3, 1) of a 2 x 2 matrix
    sigmas = rng.uniform(-1.0, 1.0, (30, 3))
    want = np.array([[[np.polynomial.polynomial.polyval3d(*s, C[..., r, c]) for c in range(2)] for r in range(2)]
                     for s in sigmas])
    np.testing.assert_allclose(polynomial_values(C, sigmas), want, rtol=1e-12, atol=1e-12)
    # a sub-box: K in [2, 3] of [1, 4], a reciprocal factor [1.0, 1.05] of [0.95, 1.05], a linear one
    maps = [axis_map("linear", (1.0, 4.0), (2.0, 3.0)), axis_map("reciprocal", (0.95, 1.05), (1.0, 1.05)),
            axis_map("linear", (0.9, 1.1), (0.9, 1.0))]
    sub = substituted(C, maps)
    tau = rng.uniform(-1.0, 1.0, (30, 3))
    sigma = np.array([[a + b * t for (a, b), t in zip(maps, row)] for row in tau])
    np.testing.assert_allclose(polynomial_values(sub, tau), polynomial_values(C, sigma), rtol=1e-11, atol=1e-11)
    # the reciprocal map: τ = ±1 are the sub-box's ends in 1/factor, i.e. σ at 1/1.0 and 1/1.05
    u_lo, u_hi = 1.0 / 1.05, 1.0 / 0.95
    for t, factor in ((-1.0, 1.05), (1.0, 1.0)):
        assert abs(maps[1][0] + maps[1][1] * t - (1.0 / factor - 0.5 * (u_lo + u_hi)) / (0.5 * (u_hi - u_lo))) < 1e-12
    # the Bernstein hull holds every value: each entry lies between its control points' min and max
    control = bernstein_tensor(C, 3).reshape(-1, 2, 2)
    values = polynomial_values(C, rng.uniform(-1.0, 1.0, (500, 3)))
    assert np.all(values >= control.min(axis=0) - 1e-12) and np.all(values <= control.max(axis=0) + 1e-12)
    corners = polynomial_values(C, np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]))
    np.testing.assert_allclose(corners, bernstein_tensor(C, 3)[[0, -1], [0, -1], [0, -1]], rtol=1e-12, atol=1e-12)


def test_a_manifest_nested_too_deep_is_a_failed_claim_not_a_crash(verdict, tmp_path, capsys):
    """The verdict's reader was bounded; the manifest's, read for verdict.json's hash, was not."""
    from fuzzimp.reports.rundir import run_transaction

    out = tmp_path / "run"
    with run_transaction(out, command="verify") as stage:
        (stage / "verdict.json").write_text(json.dumps(verdict))
    (out / "manifest.json").write_text("[" * 200_000 + "]" * 200_000)
    code = cli.main(["certificate", "check", str(out)])
    text = capsys.readouterr()
    assert code == 1 and "Traceback" not in text.err
    assert "manifest.json" in text.out and "nested 200000 deep" in text.out


@pytest.mark.parametrize("key, value", [("controller.substeps", 10**9), ("environment.stiffness", 1e301)])
def test_a_record_that_would_keep_the_checker_busy_for_hours_is_refused_at_once(verdict, key, value):
    """A hostile or edited spec (a billion substeps, or a surface so stiff the automatic substeps
    are astronomical) is refused with the reason, not re-derived for hours."""
    import time

    edited = copy.deepcopy(verdict)
    section, name = key.split(".")
    edited["provenance"]["spec"][section][name] = value
    started = time.perf_counter()
    try:
        failed = [f.line() for f in check_verdict(edited) if not f.ok]
    except ValueError as exc:  # refused as a malformed record
        failed = [str(exc)]
    assert any("RK4 substeps per sample" in line for line in failed), failed
    assert time.perf_counter() - started < 30
