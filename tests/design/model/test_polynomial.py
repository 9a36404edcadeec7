"""The polynomial evaluation of an SX graph: exact where it answers, refusing where it cannot.

Oracles: numpy's own polynomial arithmetic (the same expression built with numpy.polynomial) and
CasADi's numeric evaluation of the graph at points of the interval.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.polynomial import Polynomial

from fuzzimp.design.model.polynomial import BranchSwitch, NotPolynomial, polynomial_outputs


def _at(coefficients: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    return np.polynomial.polynomial.polyval(sigma, coefficients)


def test_products_sums_and_powers_are_the_polynomial_numpy_builds():
    k, a = ca.SX.sym("k"), ca.SX.sym("a")
    expr = ca.vertcat((k - a) ** 3 * (2 * k + 1) / 4 - k * k, (k * k) * a + ca.constpow(k, 2), a * 3.0)
    f = ca.Function("f", [k, a], [expr])
    centre, half, value_a = 2.5, 0.75, -1.25
    (out,) = polynomial_outputs(f, [0.0, value_a], (0, 0), centre, half)
    v = Polynomial([centre, half])  # k = centre + half σ
    oracle = [(v - value_a) ** 3 * (2 * v + 1) / 4 - v * v, v * v * value_a + v ** 2, Polynomial([3.0 * value_a])]
    for row, poly in enumerate(oracle):
        got = out[:, row, 0]
        want = np.zeros(out.shape[0])
        want[: poly.coef.size] = poly.coef
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-13)
    sigma = np.linspace(-1, 1, 11)
    numeric = np.array([np.array(f(centre + half * s, value_a)).ravel() for s in sigma])
    np.testing.assert_allclose(_at(out[:, :, 0], sigma).T, numeric, rtol=1e-13, atol=1e-13)


def test_branches_decided_over_the_interval_and_refused_where_they_switch():
    k = ca.SX.sym("k")
    f = ca.Function("f", [k], [ca.vertcat(ca.fmax(k - 1, 0) * k, ca.if_else(k > 3, k, -k), ca.fabs(k - 5))])
    (out,) = polynomial_outputs(f, [0.0], (0, 0), 4.0, 0.5)  # k in [3.5, 4.5]: every branch one-sided
    sigma = np.linspace(-1, 1, 9)
    numeric = np.array([np.array(f(4.0 + 0.5 * s)).ravel() for s in sigma])
    np.testing.assert_allclose(_at(out[:, :, 0], sigma).T, numeric, rtol=1e-14, atol=1e-14)
    for centre, half in ((3.0, 0.5), (1.0, 0.5), (5.0, 0.1)):  # one comparison changes inside each
        with pytest.raises(BranchSwitch):
            polynomial_outputs(f, [0.0], (0, 0), centre, half)


def test_a_transcendental_of_the_variable_is_refused_unless_multiplied_by_an_exact_zero():
    k, c = ca.SX.sym("k"), ca.SX.sym("c")
    f = ca.Function("f", [k, c], [k + c * ca.tanh(k)])  # Coulomb-friction-like: c T_c tanh(ω/ε)
    (out,) = polynomial_outputs(f, [0.0, 0.0], (0, 0), 1.0, 0.5)
    np.testing.assert_array_equal(out[:, 0, 0], [1.0, 0.5])
    with pytest.raises(NotPolynomial, match="tanh") as caught:
        polynomial_outputs(f, [0.0, 0.3], (0, 0), 1.0, 0.5)
    assert not isinstance(caught.value, BranchSwitch)  # no narrower interval can help
    g = ca.Function("g", [k], [k / (k + 1)])
    with pytest.raises(NotPolynomial, match="div"):
        polynomial_outputs(g, [0.0], (0, 0), 1.0, 0.5)


def test_an_expression_that_cannot_be_evaluated_is_refused_not_raised_as_a_float_error():
    k, c = ca.SX.sym("k"), ca.SX.sym("c")
    cases = [ca.Function("f", [k, c], [k * ca.log(c)]), ca.Function("g", [k, c], [k / c]),
             ca.Function("h", [k, c], [ca.if_else(c < ca.sqrt(c), k, 2 * k)])]
    for f, value in zip(cases, (-1.0, 0.0, float("nan"))):
        with pytest.raises(NotPolynomial):
            polynomial_outputs(f, [0.0, value], (0, 0), 1.0, 0.5)
    sparse = ca.Function("s", [ca.SX.sym("v", ca.Sparsity.lower(2))], [ca.SX(1.0)])
    with pytest.raises(TypeError, match="dense"):
        polynomial_outputs(sparse, [np.eye(2)], (0, 0), 1.0, 0.5)


# ----------------------------------------------------------------------------- several variables

from fuzzimp.design.model.polynomial import Reciprocal, polynomial_tensor  # noqa: E402


def test_several_variables_and_a_reciprocal_give_the_polynomial_numpy_evaluates():
    # f = (k x + 3) (x - j²) / J with k = 2 + σ_0, j = 1 - 0.5 σ_1 and 1/J = 0.5 + 0.25 σ_2
    k, x, j, J = (ca.SX.sym(n) for n in "kxjJ")
    f = ca.Function("f", [k, x, j, J], [(k * x + 3) * (x - j * j) / J])
    x_value = 0.7
    subs = {(0, 0): np.array([2.0, 1.0]).reshape(2, 1, 1), (2, 0): np.array([1.0, -0.5]).reshape(1, 2, 1),
            (3, 0): Reciprocal(np.array([0.5, 0.25]).reshape(1, 1, 2))}
    (out,) = polynomial_tensor(f, [0.0, x_value, 0.0, 0.0], subs, 3)
    rng = np.random.default_rng(0)
    for s in rng.uniform(-1.0, 1.0, (20, 3)):
        kk, jj, inv_J = 2.0 + s[0], 1.0 - 0.5 * s[1], 0.5 + 0.25 * s[2]
        numeric = float(f(kk, x_value, jj, 1.0 / inv_J))
        value = np.polynomial.polynomial.polyval3d(s[0], s[1], s[2], out[..., 0, 0])
        assert abs(value - numeric) <= 1e-13 * max(1.0, abs(numeric))
    assert out.shape[:3] == (2, 3, 2)  # degree 1 in k, 2 in j, 1 in 1/J


def test_a_reciprocal_used_other_than_as_a_divisor_is_refused():
    x, J = ca.SX.sym("x"), ca.SX.sym("J")
    subs = {(1, 0): Reciprocal(np.array([0.5, 0.25]))}
    for expr in (x * J, x + J, ca.sqrt(J)):
        with pytest.raises(NotPolynomial, match="reciprocal"):
            polynomial_tensor(ca.Function("f", [x, J], [expr]), [1.0, 0.0], subs, 1)
    (out,) = polynomial_tensor(ca.Function("g", [x, J], [x / (2 * J) + 0 * J]), [1.0, 0.0], subs, 1)
    np.testing.assert_allclose(out[:, 0, 0], [0.25, 0.125], rtol=1e-15)  # x q / 2
