"""Membership functions: MATLAB semantics, [0, 1] range, scikit-fuzzy agreement, CasADi path."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import skfuzzy as fuzz
from hypothesis import given
from hypothesis import strategies as st

from fuzzimp.errors import SpecError
from fuzzimp.design.fuzzy import (
    MEMBERSHIP_SHAPES,
    MembershipFunction,
    gauss2mf,
    gaussmf,
    gbellmf,
    membership_value,
    pimf,
    sigmf,
    smf,
    trapmf,
    trimf,
    zmf,
)
from tests.design.fuzzy.support import PROPERTY

finite = st.floats(-10.0, 10.0, allow_nan=False)
positive = st.floats(0.01, 5.0)


@st.composite
def shape_and_params(draw: st.DrawFn) -> tuple[str, tuple[float, ...]]:
    shape = draw(st.sampled_from(sorted(MEMBERSHIP_SHAPES)))
    if shape in ("trimf", "trapmf", "pimf"):
        params = tuple(sorted(draw(st.lists(finite, min_size=len(MEMBERSHIP_SHAPES[shape]), max_size=len(MEMBERSHIP_SHAPES[shape])))))
    elif shape == "gaussmf":
        params = (draw(positive), draw(finite))
    elif shape == "gbellmf":
        params = (draw(positive), draw(positive), draw(finite))
    elif shape == "gauss2mf":
        params = (draw(positive), draw(finite), draw(positive), draw(finite))
    else:  # sigmf, smf, zmf: any finite pair (smf/zmf with a >= b are MATLAB steps)
        params = (draw(finite), draw(finite))
    return shape, params


@PROPERTY
@given(shape_and_params(), st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=30))
def test_grades_are_finite_and_within_unit_interval(case: tuple[str, tuple[float, ...]], xs: list[float]) -> None:
    shape, params = case
    grades = membership_value(shape, np.array(xs), MembershipFunction("t", shape, params).params)
    assert np.all(np.isfinite(grades))
    assert np.all((grades >= 0.0) & (grades <= 1.0))


@PROPERTY
@given(shape_and_params(), st.lists(finite, min_size=1, max_size=10))
def test_casadi_expression_equals_numpy(case: tuple[str, tuple[float, ...]], xs: list[float]) -> None:
    shape, params = case
    x = ca.SX.sym("x")
    f = ca.Function("mf", [x], [membership_value(shape, x, params)], ["x"], ["mu"])
    symbolic = np.array([float(f(v)) for v in xs])
    np.testing.assert_allclose(symbolic, membership_value(shape, np.array(xs), params), rtol=0, atol=1e-14)


@PROPERTY
@given(positive, finite)
def test_gaussmf_peaks_at_centre_and_is_symmetric(sigma: float, centre: float) -> None:
    assert gaussmf(centre, [sigma, centre]) == 1.0
    np.testing.assert_allclose(gaussmf([centre - sigma, centre + sigma], [sigma, centre]), np.exp(-0.5), rtol=1e-9)  # c +- sigma rounds
    offsets = np.linspace(0.0, 3.0 * sigma, 7)
    np.testing.assert_allclose(gaussmf(centre - offsets, [sigma, centre]), gaussmf(centre + offsets, [sigma, centre]), rtol=1e-12)


def test_trimf_matches_matlab_including_vertical_sides() -> None:
    x = np.array([-1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 3.0])
    np.testing.assert_allclose(trimf(x, [0, 1, 2]), [0, 0, 0.5, 1, 0.5, 0, 0])
    # a == b: MATLAB gives 1 at x == b and 0 left of it (vertical left side).
    np.testing.assert_allclose(trimf(x, [1, 1, 2]), [0, 0, 0, 1, 0.5, 0, 0])
    np.testing.assert_allclose(trimf(x, [0, 1, 1]), [0, 0, 0.5, 1, 0, 0, 0])
    np.testing.assert_allclose(trimf(x, [1, 1, 1]), [0, 0, 0, 1, 0, 0, 0])


def test_trapmf_smf_zmf_pimf_match_matlab() -> None:
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_allclose(trapmf(x, [1, 2, 4, 5]), [0, 0, 1, 1, 1, 0, 0])
    np.testing.assert_allclose(trapmf(x, [0, 0, 1, 3]), [1, 1, 0.5, 0, 0, 0, 0])  # tipper 'rancid'
    np.testing.assert_allclose(smf(x, [1, 5]), [0, 0, 0.125, 0.5, 0.875, 1, 1])
    np.testing.assert_allclose(zmf(x, [1, 5]), 1.0 - smf(x, [1, 5]), atol=1e-15)
    np.testing.assert_allclose(smf(x, [4, 2]), [0, 0, 0, 1, 1, 1, 1])  # a >= b: step at (a+b)/2
    np.testing.assert_allclose(zmf(x, [4, 2]), [1, 1, 1, 1, 0, 0, 0])
    np.testing.assert_allclose(pimf(x, [0, 2, 4, 6]), smf(x, [0, 2]) * zmf(x, [4, 6]))


def test_gbellmf_gauss2mf_sigmf_landmarks() -> None:
    assert gbellmf(3.0, [2, 4, 3]) == 1.0
    np.testing.assert_allclose(gbellmf([1.0, 5.0], [2, 4, 3]), 0.5)
    np.testing.assert_allclose(gauss2mf([1.0, 2.0, 3.0], [0.5, 1.0, 0.5, 3.0]), 1.0)  # plateau c1..c2
    np.testing.assert_allclose(gauss2mf(0.5, [0.5, 1.0, 0.5, 3.0]), np.exp(-0.5))
    assert sigmf(2.0, [3.0, 2.0]) == 0.5
    assert sigmf(3.0, [3.0, 2.0]) > 0.5 > sigmf(3.0, [-3.0, 2.0])


@pytest.mark.parametrize(
    ("ours", "theirs"),
    [
        (lambda x: gaussmf(x, [0.7, 0.3]), lambda x: fuzz.gaussmf(x, 0.3, 0.7)),
        (lambda x: trimf(x, [-1, 0.2, 1.5]), lambda x: fuzz.trimf(x, [-1, 0.2, 1.5])),
        (lambda x: trapmf(x, [-1.5, -0.5, 0.5, 2]), lambda x: fuzz.trapmf(x, [-1.5, -0.5, 0.5, 2])),
        (lambda x: gbellmf(x, [0.8, 2.5, 0.1]), lambda x: fuzz.gbellmf(x, 0.8, 2.5, 0.1)),
        (lambda x: gauss2mf(x, [0.4, -0.5, 0.9, 0.7]), lambda x: fuzz.gauss2mf(x, -0.5, 0.4, 0.7, 0.9)),
        (lambda x: sigmf(x, [4.0, 0.5]), lambda x: fuzz.sigmf(x, 0.5, 4.0)),
        (lambda x: smf(x, [-1.0, 1.2]), lambda x: fuzz.smf(x, -1.0, 1.2)),
        (lambda x: zmf(x, [-1.0, 1.2]), lambda x: fuzz.zmf(x, -1.0, 1.2)),
        (lambda x: pimf(x, [-2, -1, 0.5, 1.8]), lambda x: fuzz.pimf(x, -2, -1, 0.5, 1.8)),
    ],
    ids=["gaussmf", "trimf", "trapmf", "gbellmf", "gauss2mf", "sigmf", "smf", "zmf", "pimf"],
)
def test_agrees_with_scikit_fuzzy_away_from_breakpoints(ours, theirs) -> None:
    # Irrational offset keeps samples off breakpoints, where the libraries' tie rules differ.
    x = np.linspace(-2.5, 2.5, 401) + 1e-3 * np.sqrt(2.0)
    np.testing.assert_allclose(ours(x), theirs(x), rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("shape", "params", "field"),
    [
        ("gaussmf", (0.0, 1.0), "t.params.sigma"),
        ("gaussmf", (-0.2, 1.0), "t.params.sigma"),
        ("gaussmf", (float("nan"), 1.0), "t.params.sigma"),
        ("gaussmf", (0.1,), "t.params"),
        ("trimf", (0.0, 2.0, 1.0), "t.params"),
        ("trapmf", (0.0, 1.0, 3.0, 2.0), "t.params"),
        ("gbellmf", (1.0, 0.0, 0.0), "t.params.b"),
        ("gauss2mf", (1.0, 0.0, -1.0, 1.0), "t.params.sig2"),
        ("sigmf", (float("inf"), 0.0), "t.params.a"),
        ("cauchymf", (1.0, 0.0), "t.params.shape"),
    ],
)
def test_invalid_parameters_name_the_field(shape: str, params: tuple[float, ...], field: str) -> None:
    with pytest.raises(SpecError) as error:
        MembershipFunction("t", shape, params)
    assert error.value.field == field
