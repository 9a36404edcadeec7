"""The [uncertainty] box a free-space fit supports, Coulomb friction as the default suspect, and
the flag on an implausible damping (design/identify/box.py, design/identify/motor.py).

The oracles: the logs of tests/log_oracles.py (an exact or DOP853 simulation, not the toolkit's
RK4 graph) with their known truth; for the box's geometry, the ellipsoid's own extreme points
and random points on its surface, computed here from the covariance.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from fuzzimp.cli import main
from fuzzimp.design.identify.box import BOX_FIELDS, identified_box, with_box
from fuzzimp.design.spec import Spec, spec_from_mapping
from fuzzimp.specs import load_spec
from tests.log_oracles import write_free_space_log

HARMONIC = "specs/examples/harmonic_drive.toml"
HD_LINK = (0.05, 0.2)
HD_TRUTH = (1.81e-5 * 1.08, 1.86e-5 * 0.85, 0.0404 * 1.04, 0.573 * 0.93, 0.301e-3 * 1.07)
TEXTBOOK_TRUTH = (0.012, 0.085, 0.0105, 1.1, 0.45)
NAMES = tuple(BOX_FIELDS.values())  # motor.inertia, damping, torque_constant, resistance, inductance


def _random_covariance(rng, n=5):
    """A correlated covariance of log parameters: random correlations, standard errors of 0.3-3 %."""
    A = rng.normal(size=(n, n))
    C = A @ A.T + 0.05 * np.eye(n)
    d = np.sqrt(np.diag(C))
    s = rng.uniform(0.003, 0.03, n)
    return C / np.outer(d, d) * np.outer(s, s)


@pytest.mark.parametrize("seed", range(4))
def test_the_box_holds_the_whole_confidence_ellipsoid_and_a_conditional_box_would_cut_it(seed):
    rng = np.random.default_rng(seed)
    cov = _random_covariance(rng)
    sigma = Spec().identify.confidence_sigma
    box = identified_box(NAMES, np.ones(5), cov, np.zeros(5), Spec(), ("speed", "current"), True)
    assert box.built and [r.source for r in box.rows] == ["estimate"] * 5
    tol = np.array([r.tolerance for r in box.rows])
    # random points on the ellipsoid's surface, δ = c L z / |z| with Σ = L Lᵀ: every one inside the box
    L = np.linalg.cholesky(cov)
    z = rng.normal(size=(5, 20_000))
    delta = sigma * L @ (z / np.linalg.norm(z, axis=0))
    factors = np.exp(delta)
    assert np.all(factors <= 1 + tol[:, None] + 1e-12) and np.all(factors >= 1 - tol[:, None] - 1e-12)
    # each axis's extreme point of the ellipsoid, c Σ e_k / √Σ_kk, touches the box (it is the smallest)
    for k in range(5):
        extreme = sigma * cov[:, k] / math.sqrt(cov[k, k])
        assert math.expm1(extreme[k]) == pytest.approx(tol[k], rel=1e-12)
        # a box from the conditional errors 1/√(Σ⁻¹)_kk does not reach it: it would cut the ellipsoid
        conditional = sigma / math.sqrt(np.linalg.inv(cov)[k, k])
        assert conditional < extreme[k] * 0.999
    # the coverage stated is χ²_5 at c² (0.891 at c = 3), computed here by sampling the Gaussian
    draws = L @ rng.normal(size=(5, 200_000))
    inside = np.einsum("ij,ij->j", draws, np.linalg.solve(cov, draws)) <= sigma**2
    assert box.coverage == pytest.approx(inside.mean(), abs=0.005)
    assert np.mean(np.all(np.abs(np.expm1(draws)) <= tol[:, None], axis=0)) >= box.coverage - 0.005


def test_what_the_fit_cannot_bound_refuses_the_box_and_names_the_experiment():
    spec = Spec()
    cov = 1e-4 * np.eye(5)
    blind = np.array([0.0, 0.5, 0.5, 0.0, 0.0])  # b and K_T along a structural direction
    box = identified_box(NAMES, np.ones(5), cov, blind, spec, ("speed",), True)
    assert not box.built
    assert "motor.damping lies along a combination the measured signals do not see" in box.refused
    assert "log the motor current too" in box.refused
    wide = identified_box(NAMES, np.ones(5), np.diag([1e-4, 0.09, 1e-4, 1e-4, 1e-4]), np.zeros(5), spec,
                          ("speed", "current"), True)
    assert not wide.built and "motor.damping's tolerance at 3 standard errors would be +/-146 %" in wide.refused
    assert "a longer log or a richer command" in wide.refused
    misfit = identified_box(NAMES, np.ones(5), cov, np.zeros(5), spec, ("speed", "current"), False)
    assert not misfit.built and misfit.refused.startswith("the model does not fit the log")
    assert with_box(spec, misfit) is spec  # no box: the input's kept (identified.toml's header says so)


def test_parameters_not_estimated_keep_the_input_spec_tolerance_and_the_law_tolerances_stay():
    spec = load_spec(None, ["uncertainty.resistance=0.07", "uncertainty.inductance=0.2", "fuzzy.enabled=true",
                            "uncertainty.fuzzy_error_range=0.1"])
    names = ("motor.inertia", "motor.damping", "motor.torque_constant")
    box = identified_box(names, np.array([0.01, 0.1, 0.01]), 1e-6 * np.eye(3), np.zeros(3), spec,
                         ("speed", "current"), True)
    rows = {r.field: r for r in box.rows}
    assert rows["resistance"].source == "spec" and rows["resistance"].tolerance == 0.07
    assert rows["inductance"].tolerance == 0.2
    assert rows["inertia"].tolerance == pytest.approx(math.expm1(3e-3))
    boxed = with_box(spec, box)
    assert boxed.uncertainty.fuzzy_error_range == 0.1 and boxed.uncertainty.resistance == 0.07
    assert boxed.uncertainty.inertia == rows["inertia"].tolerance
    assert box.coverage == pytest.approx(0.9707, abs=1e-4)  # χ²_3(9)


def _fit(tmp_path, log, *args):
    out = tmp_path / "out"
    code = main(["identify", "--data", str(log), "--out", str(out), "--spec", HARMONIC, *args])
    data = json.loads((out / "identify.json").read_text()) if out.exists() else None
    return code, out, data


def test_the_example_logs_box_contains_the_true_motor_and_identified_toml_says_where_it_came_from(tmp_path):
    log = write_free_space_log(tmp_path / "hd.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=1500,
                               amplitude=3.0, hold=40, noise=5e-4, seed=7)
    code, out, data = _fit(tmp_path, log)
    assert code == 0
    motor = data["free_space"]
    box = motor["uncertainty_box"]
    assert box["built"] and box["confidence_sigma"] == 3
    spec = spec_from_mapping(tomllib.loads((out / "identified.toml").read_text()))
    for field, truth in zip(BOX_FIELDS, HD_TRUTH):
        value, tol = getattr(spec.motor, field), getattr(spec.uncertainty, field)
        assert value * (1 - tol) <= truth <= value * (1 + tol), (field, value, tol, truth)
        assert tol < 0.05
    header = (out / "identified.toml").read_text().split("[motor]")[0]
    assert "confidence ellipsoid at identify.confidence_sigma = 3 standard errors" in header
    assert all(f"uncertainty.{f} = " in header for f in BOX_FIELDS)
    # no friction in this log: tested (a joint with a reduction) and not detected
    assert motor["friction_test"]["tested"] and not motor["friction_test"]["detected"]
    assert spec.loads.coulomb_friction == 0.0 and motor["flags"] == []


def test_a_log_whose_truth_is_outside_a_naive_5_percent_box_is_inside_the_identified_one(tmp_path):
    """1 % noise on 1,500 rows: b_m is 14 % off (its log-space standard error 16 %); the other four
    are pinned to 0.1 %. A ±5 % box around the estimate misses the true damping; the identified box
    (±48 % on b_m, 0.3 % or less on the rest) holds every true parameter."""
    log = write_free_space_log(tmp_path / "hd.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=1500,
                               amplitude=3.0, hold=40, noise=0.01, seed=2)
    code, out, data = _fit(tmp_path, log)
    assert code == 0
    spec = spec_from_mapping(tomllib.loads((out / "identified.toml").read_text()))
    outside_naive = []
    for field, truth in zip(BOX_FIELDS, HD_TRUTH):
        value, tol = getattr(spec.motor, field), getattr(spec.uncertainty, field)
        assert value * (1 - tol) <= truth <= value * (1 + tol), (field, value, tol, truth)
        if not value * 0.95 <= truth <= value * 1.05:
            outside_naive.append(field)
    assert outside_naive == ["damping"]
    assert spec.uncertainty.damping > 0.2 and max(spec.uncertainty.inertia, spec.uncertainty.resistance) < 0.01


@pytest.fixture(scope="module")
def friction_log(tmp_path_factory):
    """0.4 N m of output-side Coulomb friction at 10 kHz: the log the viscous damping explains to its noise."""
    tmp = tmp_path_factory.mktemp("friction")
    return write_free_space_log(tmp / "f.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=2500, amplitude=3.0,
                                hold=40, noise=5e-4, seed=11, coulomb=(0.4, 0.01))


def test_coulomb_friction_is_the_default_suspect_on_a_joint_and_is_found(tmp_path, friction_log):
    code, out, data = _fit(tmp_path, friction_log)
    assert code == 0
    motor = data["free_space"]
    test = motor["friction_test"]
    assert test["tested"] and test["detected"], test
    assert test["estimate"] == pytest.approx(0.4, rel=0.01)
    spec = spec_from_mapping(tomllib.loads((out / "identified.toml").read_text()))
    assert spec.loads.coulomb_friction == test["estimate"]
    assert motor["uncertainty_box"]["estimated_outside_the_box"] == ["loads.coulomb_friction"]
    damping, tol = spec.motor.damping, spec.uncertainty.damping
    assert damping * (1 - tol) <= HD_TRUTH[1] <= damping * (1 + tol)
    assert motor["flags"] == []
    assert "loads.coulomb_friction tested" in (out / "identified.toml").read_text()


def test_without_the_friction_test_the_inflated_damping_is_flagged(tmp_path, friction_log, capsys):
    code, out, data = _fit(tmp_path, friction_log, "--set", 'identify.friction="fixed"')
    motor = data["free_space"]
    assert motor["friction_test"] == {"tested": False}
    (flag,) = motor["flags"]
    ratio = next(p for p in motor["parameters"] if p["name"] == "motor.damping")["value"] / 1.86e-5
    assert ratio > 3 and f"{ratio:.3g} times the spec's" in flag and "Coulomb friction" in flag
    assert "FLAGGED" in capsys.readouterr().out
    assert "# FLAGGED: motor.damping" in (out / "identified.toml").read_text()


def test_the_seed_motor_gets_no_box_and_is_told_what_would_resolve_it(tmp_path):
    """J, b and K move together by 1.38x at one standard error on the textbook motor's log: the box
    at 3 standard errors would exceed 100 %, so identified.toml keeps the input's and says why."""
    log = write_free_space_log(tmp_path / "tb.csv", TEXTBOOK_TRUTH, signals=("position", "speed", "current"),
                               rows=2000, seed=1)
    out = tmp_path / "out"
    assert main(["identify", "--data", str(log), "--out", str(out), "--set", "identify.multistart=1"]) == 0
    box = json.loads((out / "identify.json").read_text())["free_space"]["uncertainty_box"]
    assert not box["built"] and "motor.inertia's tolerance at 3 standard errors" in box["refused"]
    assert "a longer log or a richer command" in box["refused"]
    text = (out / "identified.toml").read_text()
    assert "[uncertainty] is the input spec's, NOT from the fit" in text
    assert spec_from_mapping(tomllib.loads(text)).uncertainty == Spec().uncertainty


@pytest.mark.parametrize("setting, expected", [
    ("identify.confidence_sigma=0.1", "identify.confidence_sigma = 0.1 is invalid"),
    ('identify.friction="maybe"', "identify.friction"),
    ("identify.max_damping_ratio=1.0", "identify.max_damping_ratio = 1.0 is invalid"),
])
def test_bad_box_and_friction_settings_are_refused_by_name(setting, expected):
    from fuzzimp.errors import SpecError

    with pytest.raises(SpecError, match=expected.replace("(", r"\(").replace(".", r"\.")):
        load_spec(None, [setting])
