"""FIS dataclasses: validation, the default system and its rule-table orientation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fuzzimp.errors import SpecError
from fuzzimp.design.fuzzy import (
    DAMPING_RULE_TABLE,
    SEVEN_TERMS,
    FuzzySystem,
    LinguisticVariable,
    MembershipFunction,
    Rule,
    default_fis,
    evaluate,
    membership_widths,
    rule_table,
    with_membership_widths,
    with_smooth_operators,
)


def _consequent(fis: FuzzySystem, e: str, ec: str) -> str:
    i, j = SEVEN_TERMS.index(e) + 1, SEVEN_TERMS.index(ec) + 1
    (rule,) = [r for r in fis.rules if r.antecedent == (i, j)]
    return fis.outputs[0].terms[rule.consequent[0] - 1].name


def test_rule_table_rows_are_force_error_columns_change_of_error(fis: FuzzySystem) -> None:
    assert fis.inputs[0].name == "force_error" and fis.inputs[1].name == "change_of_error"
    assert rule_table(fis) == DAMPING_RULE_TABLE
    assert rule_table(fis)[SEVEN_TERMS.index("ZO")] == SEVEN_TERMS  # E = ZO row reads NB..PB across EC
    assert _consequent(fis, "NB", "PB") == "ZO"
    assert _consequent(fis, "PB", "NB") == "ZO"
    assert _consequent(fis, "NS", "PM") == "PS"
    assert _consequent(fis, "PM", "NS") == "ZO"  # the transposed cell differs: orientation matters
    assert _consequent(fis, "NM", "PB") == "PS" and _consequent(fis, "PB", "NM") == "ZO"


def test_orientation_holds_in_evaluation(fis: FuzzySystem) -> None:
    # Narrow input terms make the rule at the evaluated term centres dominate, so the
    # output lands on that rule's consequent centre: E = NS (-1/3), EC = PM (+2/3) -> PS.
    sharp = with_membership_widths(fis, np.r_[np.full(14, 0.02), membership_widths(fis)[14:]])
    centres = {t: k / 3.0 for t, k in zip(SEVEN_TERMS, range(-3, 4))}
    y = evaluate(sharp, [[centres["NS"], centres["PM"]], [centres["PM"], centres["NS"]], [centres["NM"], centres["PB"]]], "exact")
    np.testing.assert_allclose(y[:, 0], [centres["PS"], centres["ZO"], centres["PS"]], atol=1e-6)


def test_default_fis_is_antisymmetric(fis: FuzzySystem) -> None:
    # The table satisfies T[-i][-j] = -T[i][j]; with symmetric universes F(-x) = -F(x).
    x = np.random.default_rng(3).uniform(-1, 1, (200, 2))
    np.testing.assert_allclose(evaluate(fis, -x, "exact"), -evaluate(fis, x, "exact"), atol=1e-12)


def test_default_terms_are_evenly_spaced_and_cross_at_half(fis: FuzzySystem) -> None:
    terms = fis.inputs[0].terms
    centres = [t.params[1] for t in terms]
    np.testing.assert_allclose(np.diff(centres), 1 / 3, rtol=1e-12)
    midpoint = 0.5 * (centres[2] + centres[3])
    np.testing.assert_allclose([terms[2](midpoint), terms[3](midpoint)], 0.5, rtol=1e-12)


def test_default_fis_ranges_and_widths_are_arguments() -> None:
    widths = np.linspace(0.05, 0.5, 21)
    fis = default_fis((-2.0, 2.0), (-5.0, 5.0), (-0.5, 0.5), widths=widths)
    assert fis.inputs[1].range == (-5.0, 5.0)
    assert fis.inputs[1].terms[-1].params[1] == 5.0
    np.testing.assert_array_equal(membership_widths(fis), widths)
    with pytest.raises(SpecError, match="widths"):
        default_fis(widths=np.ones(20))
    with pytest.raises(SpecError) as error:
        default_fis(widths=np.r_[np.ones(9), -1.0, np.ones(11)])
    assert error.value.field == "widths[9]"
    with pytest.raises(SpecError) as error:
        default_fis(error_range=(-1.0, 2.0))
    assert error.value.field == "error_range"


def test_width_vector_round_trip_and_order(fis: FuzzySystem) -> None:
    widths = np.arange(1, 22) / 40.0
    changed = with_membership_widths(fis, widths)
    np.testing.assert_array_equal(membership_widths(changed), widths)
    assert changed.inputs[1].terms[0].params == (widths[7], -1.0)  # input-major, then term
    assert changed.outputs[0].terms[6].params == (widths[20], 1.0)
    with pytest.raises(SpecError) as error:
        with_membership_widths(fis, np.r_[widths[:4], 0.0, widths[5:]])
    assert error.value.field == "widths[4]"


def test_smooth_operator_variant(fis: FuzzySystem) -> None:
    smooth = with_smooth_operators(fis)
    assert (smooth.and_method, smooth.or_method, smooth.implication, smooth.aggregation, smooth.defuzzification) == (
        "prod",
        "probor",
        "prod",
        "sum",
        "centroid",
    )
    assert smooth.rules == fis.rules


def test_specs_are_frozen(fis: FuzzySystem) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        fis.and_method = "prod"  # type: ignore[misc]


def _term(name: str = "A") -> MembershipFunction:
    return MembershipFunction(name, "gaussmf", (0.5, 0.0))


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: LinguisticVariable("v", (1.0, 1.0), (_term(),)), "v.range"),
        (lambda: LinguisticVariable("v", (0.0, float("inf")), (_term(),)), "v.range"),
        (lambda: LinguisticVariable("v", (0.0, 1.0), ()), "v.terms"),
        (lambda: LinguisticVariable("v", (0.0, 1.0), (_term(), _term())), "v.terms"),
        (lambda: LinguisticVariable("it's", (0.0, 1.0), (_term(),)), "variable.name"),
        (lambda: Rule((1, 1), (1,), weight=1.5), "rule.weight"),
        (lambda: Rule((1, 1), (1,), connective="xor"), "rule.connective"),
        (lambda: Rule((0, 0), (1,)), "rule.antecedent"),
        (lambda: Rule((1, 1), (0,)), "rule.consequent"),
        (lambda: Rule((1.5, 1), (1,)), "rule.antecedent"),
    ],
)
def test_invalid_specs_name_the_field(build, field: str) -> None:
    with pytest.raises(SpecError) as error:
        build()
    assert error.value.field == field


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"and_method": "max"}, "fis.and_method"),
        ({"or_method": "sum"}, "fis.or_method"),
        ({"implication": "sum"}, "fis.implication"),
        ({"aggregation": "min"}, "fis.aggregation"),
        ({"defuzzification": "wtaver"}, "fis.defuzzification"),
        ({"rules": (Rule((8, 1), (1,)),)}, "fis.rules[1].antecedent"),
        ({"rules": (Rule((1, 1), (-8,)),)}, "fis.rules[1].consequent"),
        ({"rules": (Rule((1,), (1,)),)}, "fis.rules[1].antecedent"),
        ({"outputs": ()}, "fis.outputs"),
    ],
)
def test_invalid_systems_name_the_field(fis: FuzzySystem, changes: dict, field: str) -> None:
    with pytest.raises(SpecError) as error:
        dataclasses.replace(fis, **changes)
    assert error.value.field == field


def test_rules_and_params_are_normalised_to_tuples() -> None:
    rule = Rule([1, -2], [3], weight=1)
    assert rule.antecedent == (1, -2) and rule.consequent == (3,) and rule.weight == 1.0
    term = MembershipFunction("A", "trimf", [0, 1, 2])
    assert term.params == (0.0, 1.0, 2.0)
