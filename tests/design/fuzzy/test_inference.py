"""NumPy evaluation: MATLAB golden values, operator semantics, exact-mode accuracy, batching."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fuzzimp.errors import SpecError
from fuzzimp.design.fuzzy import (
    EXACT_FALLBACK_POINTS,
    FisEvaluator,
    FuzzySystem,
    LinguisticVariable,
    MembershipFunction,
    Rule,
    aggregated_membership,
    evaluate,
    firing_strengths,
    with_membership_widths,
)
from tests.design.fuzzy.oracles import simpful_evaluate
from tests.design.fuzzy.support import EXACT_CENTROID_ATOL, MATLAB_DOC_ATOL, TIPPER_MATLAB, feature_rich_fis


def test_matlab_mode_reproduces_evalfis_on_tipper(tipper: FuzzySystem) -> None:
    inputs = np.array([p for p, _ in TIPPER_MATLAB])
    expected = np.array([v for _, v in TIPPER_MATLAB])
    np.testing.assert_allclose(evaluate(tipper, inputs, "matlab")[:, 0], expected, atol=MATLAB_DOC_ATOL)


def test_matlab_mode_equals_simpful_discrete_centroid(fis: FuzzySystem) -> None:
    # simpful's Mamdani centroid is the same 101-point sum: an independent implementation.
    x = np.random.default_rng(11).uniform(-1, 1, (15, 2))
    for system in (fis, dataclasses.replace(fis, and_method="prod")):
        np.testing.assert_allclose(evaluate(system, x, "matlab")[:, 0], simpful_evaluate(system, x), atol=1e-12)


def _one_input(terms: tuple[MembershipFunction, ...], rules: tuple[Rule, ...], out_terms: tuple[MembershipFunction, ...], out_range=(-10.0, 10.0), **ops) -> FuzzySystem:
    return FuzzySystem(
        "probe",
        (LinguisticVariable("u", (-1.0, 1.0), terms),),
        (LinguisticVariable("y", out_range, out_terms),),
        rules,
        **ops,
    )


def test_mom_som_lom_follow_matlab_defuzzification_example() -> None:
    # MathWorks "Defuzzification Methods": max(0.5 mf2, 0.9 mf1, 0.1 mf3) has its plateau on
    # [-8, -2]; MATLAB reports mom = -5, som = -2 (smallest |y|), lom = -8 (largest |y|).
    everywhere = (MembershipFunction("all", "trapmf", (-2.0, -2.0, 2.0, 2.0)),)
    outputs = (
        MembershipFunction("mf1", "trapmf", (-10.0, -8.0, -2.0, 2.0)),
        MembershipFunction("mf2", "trapmf", (-5.0, -3.0, 2.0, 4.0)),
        MembershipFunction("mf3", "trapmf", (2.0, 3.0, 8.0, 9.0)),
    )
    rules = (Rule((1,), (1,), 0.9), Rule((1,), (2,), 0.5), Rule((1,), (3,), 0.1))
    expected = {"mom": -5.0, "som": -2.0, "lom": -8.0}
    for method, value in expected.items():
        system = _one_input(everywhere, rules, outputs, implication="prod", defuzzification=method)
        for mode in ("matlab", "exact"):
            assert evaluate(system, [[0.0]], mode)[0, 0] == pytest.approx(value, abs=1e-9)


def test_discrete_centroid_and_bisector_on_a_known_set() -> None:
    # One rule at full strength: the aggregate is the triangle [0, 2, 10] on [0, 10].
    system = _one_input((MembershipFunction("all", "trapmf", (-2.0, -2.0, 2.0, 2.0)),), (Rule((1,), (1,)),), (MembershipFunction("t", "trimf", (0.0, 2.0, 10.0)),), out_range=(0.0, 10.0))
    y = np.linspace(0, 10, 101)
    mu = np.interp(y, [0, 2, 10], [0, 1, 0])
    assert evaluate(system, [[0.0]], "matlab")[0, 0] == pytest.approx(mu @ y / mu.sum(), abs=1e-12)
    assert evaluate(system, [[0.0]], "exact")[0, 0] == pytest.approx(4.0, abs=1e-12)  # (0 + 2 + 10)/3
    bisector = dataclasses.replace(system, defuzzification="bisector")
    index = np.argmax(np.cumsum(mu) >= mu.sum() / 2)
    assert evaluate(bisector, [[0.0]], "matlab")[0, 0] == pytest.approx(y[index], abs=1e-12)
    assert evaluate(bisector, [[0.0]], "exact")[0, 0] == pytest.approx(10.0 - np.sqrt(40.0), abs=1e-6)  # area 5 splits at 10 - sqrt(40)


def test_and_or_not_dont_care_and_weights() -> None:
    a = MembershipFunction("a", "trimf", (-1.0, 0.0, 1.0))
    b = MembershipFunction("b", "trimf", (0.0, 1.0, 2.0))
    out = (MembershipFunction("o", "trimf", (0.0, 0.5, 1.0)),)
    rules = (Rule((1, 1), (1,)), Rule((1, 2), (1,), connective="or"), Rule((-1, 0), (1,), weight=0.5), Rule((0, 2), (1,)))
    base = FuzzySystem("ops", (LinguisticVariable("u", (-1, 2), (a, b)), LinguisticVariable("v", (-1, 2), (a, b))), (LinguisticVariable("y", (0, 1), out),), rules)
    x = np.array([[0.25, 0.6]])  # mu_a(u) = 0.75, mu_b(v) = 0.6, mu_a(v) = 0.4
    np.testing.assert_allclose(firing_strengths(base, x), [[0.4, 0.75, 0.5 * 0.25, 0.6]])
    product = dataclasses.replace(base, and_method="prod", or_method="probor")
    np.testing.assert_allclose(firing_strengths(product, x), [[0.75 * 0.4, 0.75 + 0.6 - 0.75 * 0.6, 0.125, 0.6]])


def _two_rule_system(**ops: str) -> FuzzySystem:
    terms = (MembershipFunction("lo", "gaussmf", (0.3, -0.5)), MembershipFunction("hi", "gaussmf", (0.3, 0.5)))
    return FuzzySystem("agg", (LinguisticVariable("u", (-1, 1), terms),), (LinguisticVariable("y", (-1, 1), terms),), (Rule((1,), (1,)), Rule((2,), (2,)), Rule((2,), (1,))), **ops)


@pytest.mark.parametrize(("implication", "aggregation"), [("min", "max"), ("prod", "max"), ("min", "sum"), ("prod", "sum"), ("min", "probor"), ("prod", "probor")])
def test_implication_and_aggregation_semantics(implication: str, aggregation: str) -> None:
    system = _two_rule_system(implication=implication, aggregation=aggregation)
    x = np.array([[0.1]])
    w = firing_strengths(system, x)[0]
    y, agg = aggregated_membership(system, x, points=401)
    lo, hi = system.outputs[0].terms
    imp = np.minimum if implication == "min" else np.multiply
    implied = [imp(w[0], lo(y)), imp(w[1], hi(y)), imp(w[2], lo(y))]
    expected = {"max": np.max(implied, axis=0), "sum": np.sum(implied, axis=0), "probor": 1 - np.prod(1 - np.array(implied), axis=0)}[aggregation]
    np.testing.assert_allclose(agg[0], expected, atol=1e-15)


def test_no_rule_fired_gives_middle_of_range(fis: FuzzySystem) -> None:
    shifted = dataclasses.replace(fis, outputs=(dataclasses.replace(fis.outputs[0], range=(-1.0, 3.0)),))
    far = np.array([[1e3, 1e3], [-1e3, 0.0]])  # every Gaussian underflows to exactly 0 for E
    for mode in ("matlab", "exact"):
        np.testing.assert_array_equal(evaluate(shifted, far, mode)[:, 0], [1.0, 1.0])


def _reference(system: FuzzySystem, x: np.ndarray, points: int = 1_000_001) -> np.ndarray:
    """Centroid by a trapezoid rule on a very fine grid, independent of the closed forms."""
    y, agg = aggregated_membership(system, x, points=points)
    w = np.full(y.size, y[1] - y[0])
    w[[0, -1]] *= 0.5
    return (agg @ (w * y)) / (agg @ w)


@pytest.mark.parametrize(
    "changes",
    [{}, {"implication": "prod"}, {"and_method": "prod"}, {"implication": "prod", "aggregation": "sum", "and_method": "prod"}],
    ids=["min-max", "prod-max", "prodAND-min-max", "smooth"],
)
def test_exact_closed_forms_match_fine_quadrature(fis: FuzzySystem, changes: dict) -> None:
    widths = np.random.default_rng(7).uniform(0.06, 0.5, 21)
    system = dataclasses.replace(with_membership_widths(fis, widths), **changes)
    x = np.random.default_rng(8).uniform(-1.1, 1.1, (8, 2))
    np.testing.assert_allclose(evaluate(system, x, "exact")[:, 0], _reference(system, x), atol=EXACT_CENTROID_ATOL)


def test_exact_fallback_grid_is_within_its_documented_bound(fis: FuzzySystem) -> None:
    # probor aggregation has no closed form here: the 20,001-point trapezoid rule is used.
    system = dataclasses.replace(fis, aggregation="probor")
    x = np.random.default_rng(9).uniform(-1, 1, (6, 2))
    h = 2.0 / (EXACT_FALLBACK_POINTS - 1)
    bound = 2.0 * 2e-7  # docstring bound is below 2e-7 of the output range (width 2)
    error = np.abs(evaluate(system, x, "exact")[:, 0] - _reference(system, x, 400_001))
    assert error.max() < bound
    assert error.max() > 1e-3 * h**2  # really a discretisation, not a closed form by accident


def test_exact_bisector_matches_fine_cumulative_area(fis: FuzzySystem) -> None:
    x = np.random.default_rng(10).uniform(-1, 1, (10, 2))
    for changes in ({}, {"implication": "prod", "aggregation": "sum", "and_method": "prod"}):
        system = dataclasses.replace(fis, defuzzification="bisector", **changes)
        y, agg = aggregated_membership(system, x, points=1_000_001)
        cumulative = np.cumsum(agg, axis=1)
        reference = y[np.argmax(cumulative >= 0.5 * cumulative[:, -1:], axis=1)]
        np.testing.assert_allclose(evaluate(system, x, "exact")[:, 0], reference, atol=4e-6)


def test_the_gap_between_modes_is_the_peers_discretisation_gap(fis: FuzzySystem) -> None:
    """simpful (a peer) with 101 subdivisions is MATLAB's discrete centroid, with 10,001 nearly
    the converged one: the two modes differ from each other as the peer's two answers do."""
    x = np.random.default_rng(12).uniform(-1, 1, (3, 2))
    coarse, fine = simpful_evaluate(fis, x, subdivisions=101), simpful_evaluate(fis, x, subdivisions=10_001)
    matlab, exact = evaluate(fis, x, "matlab")[:, 0], evaluate(fis, x, "exact")[:, 0]
    np.testing.assert_allclose(matlab, coarse, atol=1e-12)
    # A discrete centroid over N points weighs the range's ends fully: an O(range/N) bias, 1.5e-5
    # at N = 10,001 (measured 7.6e-6 at 20,001), which bounds how close the peer can come.
    np.testing.assert_allclose(exact, fine, atol=5e-5)
    np.testing.assert_allclose(matlab - exact, coarse - fine, atol=5e-5)
    assert np.max(np.abs(matlab - exact)) > 1e-3  # the gap is 20x that: real, not the peer's bias


def test_chunking_does_not_change_results(fis: FuzzySystem, points: np.ndarray) -> None:
    # Not bit-identical: NumPy's SIMD exp/log may round a vector body and its scalar tail
    # differently, so block boundaries move ulps.
    for mode in ("matlab", "exact"):
        whole = FisEvaluator(fis, mode)(points)
        np.testing.assert_allclose(FisEvaluator(fis, mode, chunk_size=7)(points), whole, rtol=0, atol=1e-12)


def test_threads_give_the_same_answer(fis: FuzzySystem, points: np.ndarray) -> None:
    # Same blocks, same arithmetic, only run concurrently: bit-identical.
    for mode in ("matlab", "exact"):
        np.testing.assert_array_equal(FisEvaluator(fis, mode, chunk_size=32, workers=2)(points), FisEvaluator(fis, mode, chunk_size=32)(points))
    with pytest.raises(SpecError, match="workers"):
        FisEvaluator(fis, workers=0)


def test_a_million_points_in_one_call(fis: FuzzySystem) -> None:
    x = np.random.default_rng(12).uniform(-1, 1, (1_000_000, 2))
    y = evaluate(fis, x, "matlab")
    assert y.shape == (1_000_000, 1) and np.isfinite(y).all()
    np.testing.assert_allclose(y[-5:], evaluate(fis, x[-5:], "matlab"), rtol=0, atol=1e-12)


def test_bad_inputs_are_rejected_and_nan_propagates(fis: FuzzySystem) -> None:
    with pytest.raises(SpecError, match="inputs"):
        evaluate(fis, np.zeros(2))
    with pytest.raises(SpecError, match="inputs"):
        evaluate(fis, np.zeros((3, 3)))
    with pytest.raises(SpecError, match="mode"):
        evaluate(fis, np.zeros((1, 2)), mode="fast")
    y = evaluate(fis, [[np.nan, 0.0], [0.0, 0.0]])
    assert np.isnan(y[0, 0]) and np.isfinite(y[1, 0])


def test_every_shape_both_modes_and_an_empty_rule_base() -> None:
    system = feature_rich_fis()
    x = np.column_stack([np.linspace(-1, 1, 40), np.linspace(-2.5, 0.125, 40)])
    for changes in ({}, {"defuzzification": "centroid"}, {"defuzzification": "mom"}):
        variant = dataclasses.replace(system, **changes)
        matlab, exact = evaluate(variant, x, "matlab"), evaluate(variant, x, "exact")
        for o, variable in enumerate(variant.outputs):
            low, high = variable.range
            assert np.all((matlab[:, o] >= low) & (matlab[:, o] <= high))
            # Both modes defuzzify the same aggregate; they differ by discretisation only.
            assert np.abs(matlab[:, o] - exact[:, o]).max() < 0.1 * (high - low)
    empty = dataclasses.replace(system, rules=())
    for mode in ("matlab", "exact"):
        np.testing.assert_array_equal(evaluate(empty, x, mode), np.tile([0.0, 5e-4], (40, 1)))
