"""scikit-fuzzy as an independent oracle for ``mode="exact"``.

scikit-fuzzy samples every membership function on its universe (spacing h) and treats
the samples as piecewise linear: input grades, clipped output terms and the aggregate
each err by at most the linear-interpolation bound ``delta = h^2 max|g''| / 8 =
h^2 / (8 sigma^2)`` for Gaussians. Centroid and bisector are smooth, bounded-gain
functionals of those grades, so its answers converge to the exact continuous ones as
O(h^2): we test (1) agreement within ``delta`` at h = 1e-3 and (2) the second-order
convergence itself. mom locates plateau ends and peaks on the sampled curve: O(h), and
we allow a few h. It implements only min implication and max aggregation.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fuzzimp.design.fuzzy import FuzzySystem, evaluate
from tests.design.fuzzy.oracles import skfuzzy_evaluate

UNIVERSE_POINTS = 2001

# scikit-fuzzy 0.5.0 calls np.maximum(a, b, out) positionally; harmless, not ours to fix.
pytestmark = pytest.mark.filterwarnings("ignore:Passing more than 2 positional arguments:DeprecationWarning")


def _delta(fis: FuzzySystem, universe_points: int) -> float:
    h = 2.0 / (universe_points - 1)
    sigma = min(t.params[0] for v in fis.inputs + fis.outputs for t in v.terms)
    return h**2 / (8.0 * sigma**2)


@pytest.mark.parametrize(
    "changes",
    [{}, {"and_method": "prod"}, {"defuzzification": "bisector"}, {"defuzzification": "bisector", "and_method": "prod"}],
    ids=["min-centroid", "prod-centroid", "min-bisector", "prod-bisector"],
)
def test_exact_mode_agrees_with_scikit_fuzzy(fis: FuzzySystem, changes: dict) -> None:
    system = dataclasses.replace(fis, **changes)
    x = np.random.default_rng(31).uniform(-1, 1, (8, 2))
    error = np.abs(evaluate(system, x, "exact")[:, 0] - skfuzzy_evaluate(system, x, UNIVERSE_POINTS))
    assert error.max() < _delta(system, UNIVERSE_POINTS)


def test_scikit_fuzzy_converges_to_exact_mode_at_second_order(fis: FuzzySystem) -> None:
    x = np.random.default_rng(32).uniform(-1, 1, (6, 2))
    exact = evaluate(fis, x, "exact")[:, 0]
    coarse = np.abs(skfuzzy_evaluate(fis, x, 401) - exact).max()
    fine = np.abs(skfuzzy_evaluate(fis, x, 1601) - exact).max()
    assert coarse / fine > 8.0  # h / 4 -> error / 16 for O(h^2); O(h) would give only 4


def test_mean_of_maximum_agrees_with_scikit_fuzzy_to_grid_resolution(fis: FuzzySystem) -> None:
    system = dataclasses.replace(fis, defuzzification="mom")
    x = np.random.default_rng(33).uniform(-1, 1, (8, 2))
    h = 2.0 / (UNIVERSE_POINTS - 1)
    error = np.abs(evaluate(system, x, "exact")[:, 0] - skfuzzy_evaluate(system, x, UNIVERSE_POINTS))
    assert error.max() < 4.0 * h
