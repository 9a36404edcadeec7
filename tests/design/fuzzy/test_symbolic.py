"""CasADi transcriptions agree with the NumPy engine; the smooth path is small and differentiable."""

from __future__ import annotations

import dataclasses
import time

import casadi as ca
import numpy as np
import pytest

from fuzzimp.errors import SpecError
from fuzzimp.design.fuzzy import (
    FuzzySystem,
    evaluate,
    fis_function,
    membership_widths,
    with_membership_widths,
)
from tests.design.fuzzy.support import CASADI_ATOL, feature_rich_fis

#: Regression guard for "keep the smooth expression small" (measured: 211 for the default system).
SMOOTH_INSTRUCTION_BUDGET = 300
#: A 10,000-step mapaccum of the smooth path must evaluate in well under a second.
ROLLOUT_SECONDS = 1.0


def _batch(function: ca.Function, x: np.ndarray, *extra: np.ndarray) -> np.ndarray:
    mapped = function.map(len(x))
    args = [x.T] + [np.tile(np.asarray(e)[:, None], (1, len(x))) for e in extra]
    return np.array(mapped(*args)).T


@pytest.mark.parametrize("defuzzification", ["centroid", "bisector", "mom", "som", "lom"])
@pytest.mark.parametrize(
    ("and_method", "implication", "aggregation"),
    [("min", "min", "max"), ("prod", "prod", "max"), ("min", "min", "sum"), ("prod", "prod", "sum"), ("min", "prod", "probor")],
)
def test_matlab_method_equals_numpy_matlab_mode(fis: FuzzySystem, points: np.ndarray, defuzzification: str, and_method: str, implication: str, aggregation: str) -> None:
    system = dataclasses.replace(fis, defuzzification=defuzzification, and_method=and_method, implication=implication, aggregation=aggregation)
    x = points[:120]
    np.testing.assert_allclose(_batch(fis_function(system, method="matlab"), x), evaluate(system, x, "matlab"), rtol=0, atol=CASADI_ATOL)


def test_matlab_method_handles_not_dont_care_or_and_weights(tipper: FuzzySystem) -> None:
    x = np.random.default_rng(4).uniform(0, 10, (100, 2))
    for system in (tipper, dataclasses.replace(tipper, rules=tuple(dataclasses.replace(r, weight=0.7) for r in tipper.rules))):
        np.testing.assert_allclose(_batch(fis_function(system, method="matlab"), x), evaluate(system, x, "matlab"), atol=CASADI_ATOL)


def test_smooth_method_equals_numpy_exact_mode(smooth_fis: FuzzySystem, points: np.ndarray) -> None:
    np.testing.assert_allclose(_batch(fis_function(smooth_fis), points), evaluate(smooth_fis, points, "exact"), rtol=0, atol=CASADI_ATOL)


def test_symbolic_widths_reproduce_numeric_widths(smooth_fis: FuzzySystem, points: np.ndarray) -> None:
    widths = np.random.default_rng(5).uniform(0.05, 0.45, membership_widths(smooth_fis).size)
    changed = with_membership_widths(smooth_fis, widths)
    smooth = fis_function(smooth_fis, symbolic_widths=True)
    np.testing.assert_allclose(_batch(smooth, points, widths), evaluate(changed, points, "exact"), atol=CASADI_ATOL)
    grid = fis_function(smooth_fis, method="matlab", symbolic_widths=True)
    np.testing.assert_allclose(_batch(grid, points[:60], widths), evaluate(changed, points[:60], "matlab"), atol=CASADI_ATOL)


def test_functions_have_named_inputs_and_outputs(fis: FuzzySystem, smooth_fis: FuzzySystem) -> None:
    f = fis_function(smooth_fis, symbolic_widths=True)
    assert f.name_in() == ["x", "widths"] and f.name_out() == ["y"]
    assert f.size_in(0) == (2, 1) and f.size_in(1) == (21, 1) and f.size_out(0) == (1, 1)
    assert fis_function(fis, method="matlab").name_in() == ["x"]


def test_smooth_expression_stays_small(smooth_fis: FuzzySystem) -> None:
    assert fis_function(smooth_fis).n_instructions() < SMOOTH_INSTRUCTION_BUDGET


def test_smooth_derivatives_match_finite_differences(smooth_fis: FuzzySystem) -> None:
    f = fis_function(smooth_fis, symbolic_widths=True)
    x, w = ca.SX.sym("x", 2), ca.SX.sym("w", 21)
    jac = ca.Function("fis_jacobian", [x, w], [ca.jacobian(f(x, w), ca.vertcat(x, w))])
    rng = np.random.default_rng(6)
    for _ in range(3):
        x0, w0 = rng.uniform(-0.9, 0.9, 2), membership_widths(smooth_fis) * rng.uniform(0.7, 1.3, 21)
        analytic = np.array(jac(x0, w0)).ravel()
        step = 1e-6
        z0 = np.r_[x0, w0]
        numeric = [(float(f((z0 + step * e)[:2], (z0 + step * e)[2:])) - float(f((z0 - step * e)[:2], (z0 - step * e)[2:]))) / (2 * step) for e in np.eye(23)]
        np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-7)


def test_smooth_path_inside_a_10000_step_mapaccum(smooth_fis: FuzzySystem) -> None:
    # A first-order filter driven by the FIS output: the shape the closed loop will use.
    f = fis_function(smooth_fis)
    state, drive = ca.SX.sym("state"), ca.SX.sym("drive", 2)
    step = ca.Function("step", [state, drive], [0.99 * state + 0.01 * f(drive)], ["state", "drive"], ["state_next"])
    rollout = step.mapaccum("rollout", 10_000)
    drives = np.vstack([0.5 * np.sin(np.linspace(0, 20, 10_000)), 0.5 * np.cos(np.linspace(0, 20, 10_000))])
    start = time.perf_counter()
    states = np.array(rollout(0.0, drives)).ravel()
    assert time.perf_counter() - start < ROLLOUT_SECONDS
    expected = np.empty(10_000)
    outputs = evaluate(smooth_fis, drives.T, "exact")[:, 0]
    value = 0.0
    for k in range(10_000):
        value = 0.99 * value + 0.01 * outputs[k]
        expected[k] = value
    np.testing.assert_allclose(states, expected, atol=1e-12)


def test_smooth_method_rejects_non_smooth_systems(fis: FuzzySystem, smooth_fis: FuzzySystem) -> None:
    with pytest.raises(SpecError) as error:
        fis_function(fis)
    assert error.value.field == "fis.and_method"
    with pytest.raises(SpecError) as error:
        fis_function(dataclasses.replace(smooth_fis, aggregation="max"))
    assert error.value.field == "fis.aggregation"
    with pytest.raises(SpecError, match="method"):
        fis_function(fis, method="exact")


@pytest.mark.parametrize("defuzzification", ["centroid", "bisector", "som"])
def test_matlab_method_on_every_shape_and_two_outputs(defuzzification: str) -> None:
    system = dataclasses.replace(feature_rich_fis(), defuzzification=defuzzification)
    x = np.column_stack([np.random.default_rng(8).uniform(-1.2, 1.2, 150), np.random.default_rng(9).uniform(-2.7, 0.3, 150)])
    expected = evaluate(system, x, "matlab")
    assert expected.shape == (150, 2)
    np.testing.assert_allclose(_batch(fis_function(system, method="matlab"), x), expected, atol=CASADI_ATOL)
