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
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fuzzimp import cli
from fuzzimp.certificate import check_verdict
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.spec import spec_to_mapping
from fuzzimp.specs import load_spec
from fuzzimp.verify.checks import check_lmi
from fuzzimp.verify.verdict import Verdict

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
