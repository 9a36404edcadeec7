"""The range certificate: stability proved for every stiffness of the range and every damping.

Oracles: the loop's own transition matrices (the simulation graph's Jacobian, each stiffness at its
own operating point, evaluated numerically by CasADi), independent of the polynomial evaluation
and of the Bernstein hull; numpy eigenvalues; and, for the failing cases, an instability or a
missing certificate shown by those matrices themselves.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fuzzimp.certificate import check_verdict
from fuzzimp.design.model.linear import (
    LINEAR_STATES,
    spectral_radii,
    stiffness_cell,
    transition_matrices,
)
from fuzzimp.design.model.loop import FIXED_DAMPING, loop_parameters, loop_structure
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.requirements import stiffness_grid
from fuzzimp.design.spec import spec_to_mapping
from fuzzimp.specs import load_spec
from fuzzimp.verify import range_certificate
from fuzzimp.verify.checks import check_lmi, check_range_certificate
from fuzzimp.verify.verdict import Verdict

ROOT = Path(__file__).resolve().parents[2]


def _design(toml: str, design: str, overrides=()):
    spec = load_spec(ROOT / "specs" / toml, list(overrides))
    return apply_design(spec, json.loads((ROOT / "specs" / design).read_text())["parameters"])


@pytest.fixture(scope="module")
def fuzzy_design():
    return _design("fuzzy.toml", "fuzzy.design.json")


@pytest.fixture(scope="module")
def fuzzy_check(fuzzy_design):
    return check_range_certificate(fuzzy_design)


@pytest.mark.parametrize("overrides", [
    [], ["controller.delay_samples=1", "controller.force_filter_cutoff=50"], ['impedance.flow="speed"'],
    ['impedance.discretization="backward_euler"'], ["environment.stiffness_range=[1, 3000]"],
], ids=["default", "delay_filter", "speed_flow", "backward_euler", "three_substeps"])
def test_the_cell_polynomial_is_the_loops_own_matrix_everywhere_in_the_cell(overrides):
    spec = load_spec(None, overrides)
    lo, hi = spec.environment.stiffness_range
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    a = lo * 1.3
    b = a * 1.5
    C = stiffness_cell(spec, structure, loop_parameters(spec), a, b)
    assert C.shape[0] - 1 <= 2 * structure.substeps  # two powers of K_e per RK4 substep, at most
    sigma = np.linspace(-1.0, 1.0, 9)
    own = transition_matrices(spec, 0.5 * (a + b) + 0.5 * (b - a) * sigma, structure=structure)
    for s, A in zip(sigma, own):
        poly = np.polynomial.polynomial.polyval(s, C)  # C[j] multiplies σ^j
        assert np.max(np.abs(poly - A)) <= 1e-11 * np.max(np.abs(A))


def test_a_damping_inside_the_range_is_on_the_segment_between_its_ends(fuzzy_design):
    s = fuzzy_design
    b_lo, b_hi = s.fuzzy.damping_min, s.fuzzy.damping_max
    dampings = np.linspace(b_lo, b_hi, 9)
    for k in (1.0, 7.0, 100.0):
        A = transition_matrices(s, [k] * dampings.size, dampings)
        step = A[-1] - A[0]
        lam = np.array([np.sum((M - A[0]) * step) / np.sum(step * step) for M in A])
        assert np.all(np.diff(lam) > 0) and abs(lam[0]) < 1e-12 and abs(lam[-1] - 1) < 1e-12
        off = max(np.max(np.abs(M - A[0] - t * step)) for M, t in zip(A, lam))
        assert off <= 1e-12 * np.max(np.abs(A))


def test_the_shipped_fuzzy_design_is_proved_over_the_whole_range(fuzzy_design, fuzzy_check):
    check = fuzzy_check
    assert check.passed and check.value == 0.0, check.reason
    cells = check.evidence["cells"]
    lo, hi = fuzzy_design.environment.stiffness_range
    assert cells[0]["stiffness"][0] == lo and cells[-1]["stiffness"][1] == hi
    assert all(c["stiffness"][1] == d["stiffness"][0] for c, d in zip(cells, cells[1:]))
    # Witness of the enclosure, independent of the hull: the loop's own A at random stiffnesses and
    # dampings (each from the graph at its own operating point) decreases each cell's recorded V.
    rng = np.random.default_rng(3)
    k_points = np.exp(rng.uniform(math.log(lo), math.log(hi), 240))
    b_points = rng.uniform(fuzzy_design.fuzzy.damping_min, fuzzy_design.fuzzy.damping_max, k_points.size)
    structure = loop_structure(fuzzy_design, FIXED_DAMPING, max_env_stiffness=hi)
    own = transition_matrices(fuzzy_design, k_points, b_points, structure=structure)
    worst = -math.inf
    for k, A in zip(k_points, own):
        cell = next(c for c in cells if c["stiffness"][0] <= k <= c["stiffness"][1])
        kept = [LINEAR_STATES.index(name) for name in cell["states"]]
        scale = np.array(cell["state_scaling"])
        Ar = A[np.ix_(kept, kept)] / scale[:, None] * scale[None, :]
        P, rho = np.array(cell["P"]), cell["decay_rate"]
        worst = max(worst, float(np.max(np.linalg.eigvalsh(Ar.T @ P @ Ar - rho * rho * P))))
    assert worst < 0.0
    # and the loop is stable there (a necessary condition the certificate implies)
    assert np.max(spectral_radii(own)) < 1.0


def test_the_fixed_damping_design_is_proved_and_its_point_check_agrees():
    spec = _design("default.toml", "default.design.json")
    check = check_range_certificate(spec)
    assert check.passed, check.reason
    assert check.evidence["dampings"] == [spec.impedance.damping]
    assert check_lmi(spec).passed  # the points the range covers are certified as points too


def test_an_instability_between_the_grid_points_is_found_with_its_stiffness():
    # The direct-drive example with a smaller derivative gain is unstable only for K_e in about
    # [4,400, 5,700] N m/rad, which falls between two points of a 9-point grid.
    spec = load_spec(ROOT / "specs" / "examples" / "direct_drive.toml", ["pid.kd=0.7", "verify.grid_points=9"])
    grid = stiffness_grid(spec, spec.verify.grid_points)
    assert np.max(spectral_radii(transition_matrices(spec, grid))) < 1.0  # the grid sees a stable loop
    check = check_range_certificate(spec)
    assert not check.passed and check.value > 0
    found = check.evidence["counterexample"]
    assert 4000 < found["env_stiffness"] < 6000, found
    own = transition_matrices(spec, [found["env_stiffness"]], [found["damping"]])
    assert spectral_radii(own)[0] >= 1.0  # the counterexample is the loop's own, re-derived
    assert "counterexample" in check.reason and f"{found['env_stiffness']:.6g}" in check.worst_case


def test_a_range_with_no_common_lyapunov_function_fails_without_claiming_instability():
    spec = load_spec(ROOT / "specs" / "fuzzy.toml", [])  # the seed's parameters under the fuzzy law
    check = check_range_certificate(spec)
    assert not check.passed and check.value > 0
    assert "no common quadratic Lyapunov function" in check.reason
    assert check.evidence["failed_cells"]


def test_a_loop_not_polynomial_in_the_stiffness_is_not_proved():
    spec = load_spec(None, ["loads.coulomb_friction=0.01"])
    check = check_range_certificate(spec)
    assert not check.passed and check.value == 1.0
    assert "not proved" in check.reason and "tanh" in check.reason


def test_a_linearisation_whose_branches_change_inside_a_cell_is_not_proved_rather_than_a_crash():
    # 100 N m of gravity: in the stiffer half of the range the RK4 stages of the operating point
    # leave contact within the sample, so the loop's own A is another polynomial there
    check = check_range_certificate(load_spec(None, ["loads.gravity_torque=100"]))
    assert not check.passed and 0 < check.value <= 1
    assert "takes other branches" in check.reason


def test_a_spent_budget_fails_the_check_and_names_the_cells_left(monkeypatch):
    monkeypatch.setattr(range_certificate, "MAX_SOLVES", 3)
    check = check_range_certificate(load_spec(None, []))
    assert not check.passed and 0 < check.value < 1
    assert any("budget" in c["reason"] for c in check.evidence["failed_cells"])


# ----------------------------------------------------------------------------- the numpy re-check

@pytest.fixture(scope="module")
def verdict(fuzzy_design, fuzzy_check) -> dict:
    spec = load_spec(ROOT / "specs" / "fuzzy.toml", ["verify.lmi_stiffness_points=2"])
    spec = apply_design(spec, json.loads((ROOT / "specs" / "fuzzy.design.json").read_text())["parameters"])
    checks = (check_lmi(spec), fuzzy_check)
    return json.loads(json.dumps(Verdict(checks=checks, provenance={"spec": spec_to_mapping(spec)}).to_dict()))


def _cells(v: dict) -> list[dict]:
    return next(c for c in v["checks"] if c["name"] == "lmi_range_certificate")["evidence"]["cells"]


def _failures(v: dict) -> list[str]:
    return [f.line() for f in check_verdict(v) if not f.ok]


def test_every_cell_is_re_verified_from_the_verdict_alone(verdict):
    findings = check_verdict(verdict)
    assert all(f.ok for f in findings), [f.line() for f in findings if not f.ok]
    cells = _cells(verdict)
    assert sum(f.where.startswith("cell ") and "max eig" in f.text for f in findings) == len(cells)
    assert sum(f.where.startswith("cells ") for f in findings) == len(cells) - 1  # every join


def _edit_P(v):
    P = np.array(_cells(v)[3]["P"])
    P[1, 1] *= 0.5
    _cells(v)[3]["P"] = P.tolist()


def _edit_bound(v):
    _cells(v)[5]["stiffness"][1] *= 1.01  # overlaps its neighbour: not where the next one starts


def _edit_range_end(v):
    _cells(v)[-1]["stiffness"][1] = 90.0  # claims to reach the range's end without doing so


def _edit_margin(v):
    _cells(v)[0]["margin"] = 1e-3


def _edit_coefficient(v):
    C = np.array(_cells(v)[2]["coefficients"])
    C[1, 1, 0, 0] += 1e-4  # the linear term at B_max: the polynomial no longer meets its neighbours
    _cells(v)[2]["coefficients"] = C.tolist()


def _edit_negative_rate(v):
    _cells(v)[1]["decay_rate"] = -2.0  # rho² = 4: A^T P A < 4 P holds for an unstable A


def _edit_tiny_margin(v):
    _cells(v)[1]["margin"] = 1e-300  # a strictness that stands on rounding


def _edit_range_sliver(v):
    _cells(v)[0]["stiffness"][0] = 1.0 + 1e-13  # leaves [1, 1 + 1e-13] uncovered


def _edit_malformed_bounds(v):
    _cells(v)[2]["stiffness"] = [1.0, 2.0, 3.0]


def _drop_cell(v):
    del _cells(v)[4]


def _edit_value(v):
    next(c for c in v["checks"] if c["name"] == "lmi_range_certificate")["passed"] = False


@pytest.mark.parametrize("edit, reason", [
    (_edit_P, "cell 3 ("),
    (_edit_bound, "a gap before cell 6"),
    (_edit_range_end, "the range is [1, 100]"),
    (_edit_margin, "is not > margin 0.001"),
    (_edit_coefficient, "they are not pieces of one A(K_e)"),
    (_drop_cell, "a gap before cell 4"),
    (_edit_negative_rate, "is not in [0, 1)"),
    (_edit_tiny_margin, "a certificate needs a margin in [1e-09, 1)"),
    (_edit_range_sliver, "the range is [1, 100]"),
    (_edit_malformed_bounds, "malformed cell: stiffness bounds"),
    (_edit_value, "the recorded verdict does not follow from its cells"),
], ids=lambda f: f.__name__ if callable(f) else "")
def test_each_kind_of_edit_to_a_cell_fails_the_re_check(verdict, edit, reason):
    edited = copy.deepcopy(verdict)
    edit(edited)
    failures = _failures(edited)
    assert any(reason in line for line in failures), failures


def test_the_cells_are_re_checked_with_casadi_cvxpy_and_scipy_unimportable(verdict, tmp_path):
    import subprocess
    import sys

    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "verdict.json").write_text(json.dumps(verdict))
    code = ("import sys; sys.modules['casadi'] = None; sys.modules['cvxpy'] = None; sys.modules['scipy'] = None\n"
            "from fuzzimp.cli import main\n"
            "print('CODE', main(['certificate', 'check', sys.argv[1]]))")
    result = subprocess.run([sys.executable, "-c", code, str(folder)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "CODE 0" in result.stdout and "every cell of the stiffness range" in result.stdout
    assert result.stdout.count("ok   cell ") >= len(_cells(verdict))


def test_dampings_off_the_segment_of_the_ends_fail_the_check(monkeypatch):
    # the witness of the damping segment (2e-16 on real loops) judged against a tolerance nothing meets
    monkeypatch.setattr(range_certificate, "SEGMENT_RTOL", -1.0)
    check = check_range_certificate(load_spec(None, ["fuzzy.enabled=true"]))
    assert not check.passed and check.value == 1.0
    assert "off the segment between B_min and B_max" in check.reason


def test_an_sdp_solver_that_fails_certifies_nothing(monkeypatch):
    from fuzzimp.errors import SolverFailure

    def broken(vertices):
        raise SolverFailure("the solver crashed", status="solver_error")

    monkeypatch.setattr(range_certificate, "stability_certificate", broken)
    check = check_range_certificate(load_spec(None, []))
    assert not check.passed and check.value > 0
    assert "the SDP solver failed" in check.reason
