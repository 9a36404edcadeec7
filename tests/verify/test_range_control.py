"""The cells' control points (verify/range_control.py) against two oracles: the checker's own route
(substitution, then the Bernstein change of basis, one axis after another) and the polynomial's
values at the cell's corners summed monomial by monomial."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fuzzimp.certificate import bernstein_tensor, substituted
from fuzzimp.verify.range_control import ControlPoints, axis_matrix


def _polynomial(rng, grid, k):
    C = rng.normal(size=(*grid, k, k))
    C[tuple(slice(1, None) for _ in grid) + (0, 1)] = 0.0  # an entry constant along every axis but its first
    flat = C.reshape(-1, k, k)
    flat[1:, 2, 3] = 0.0  # a constant entry
    flat[:, 1, 0] = 0.0  # an entry that is zero everywhere
    return C


def _value(C, sigma):
    """Σ C[j] σ^j, monomial by monomial (no shared code with either route)."""
    m = len(sigma)
    out = np.zeros(C.shape[m:])
    for j in itertools.product(*(range(n) for n in C.shape[:m])):
        out += C[j] * np.prod([s ** e for s, e in zip(sigma, j)])
    return out


MAPS = [
    [(0.0, 1.0), (0.0, 1.0), (0.0, 1.0)],  # the home itself
    [(0.3, 0.2), (0.0, 1.0), (-0.5, 0.5)],  # a sub-box
    [(0.3, 0.0), (0.1, 0.9), (-0.5, 0.5)],  # a point in K_e
    [(-0.9, 0.05), (0.1, 0.9), (-0.5, 0.5)],  # the same plant box again, another K_e (a kept plant pass)
    [(-0.9, 0.05), (0.1, 0.9), (0.0, 0.0)],  # a point along a factor
]


@pytest.mark.parametrize("key", [None, ("piece", 0)])
def test_control_points_are_the_checkers_and_their_corners_the_polynomial(key):
    rng = np.random.default_rng(7)
    C = _polynomial(rng, (3, 5, 2), 4)
    control = ControlPoints()
    for maps in MAPS:
        ours = control.of(key, C, maps)
        theirs = bernstein_tensor(substituted(C, maps), 3).reshape(-1, 4, 4)
        assert np.max(np.abs(ours - theirs)) <= 1e-13 * np.max(np.abs(theirs))
        grid = ours.reshape(3, 5, 2, 4, 4)
        for corner in itertools.product((0, -1), repeat=3):  # the corners are A at the cell's corners
            tau = [1.0 if c == -1 else -1.0 for c in corner]
            sigma = [a + b * t for (a, b), t in zip(maps, tau)]
            expected = _value(C, sigma)
            assert np.allclose(grid[corner], expected, rtol=0, atol=1e-12 * np.max(np.abs(expected)))


def test_a_constant_entry_is_its_constant_at_every_control_point_exactly():
    rng = np.random.default_rng(3)
    C = _polynomial(rng, (3, 5, 2), 4)
    points = ControlPoints().of(None, C, MAPS[1])
    assert np.all(points[:, 2, 3] == C[0, 0, 0, 2, 3])
    assert np.all(points[:, 1, 0] == 0.0)


def test_the_polynomial_lies_in_the_hull_of_its_control_points():
    rng = np.random.default_rng(5)
    C = _polynomial(rng, (3, 4), 4)
    maps = [(0.2, 0.3), (-0.4, 0.5)]
    points = ControlPoints().of(None, C, maps)
    low, high = points.min(axis=0), points.max(axis=0)
    for tau in rng.uniform(-1.0, 1.0, size=(50, 2)):
        v = _value(C, [a + b * t for (a, b), t in zip(maps, tau)])
        assert np.all(v >= low - 1e-12) and np.all(v <= high + 1e-12)


def test_the_axis_matrix_is_the_substitution_then_the_bernstein_basis():
    # p(σ) = σ³ on the sub-interval σ = 0.25 + 0.5 τ is (s - 0.25)³ in s = (τ + 1) / 2; the Bernstein
    # coefficients of (s - c)³ on [0, 1] are its polar form at (0, .., 0, 1, .., 1): (-c)^(3-k) (1 - c)^k
    b = axis_matrix(3, 0.25, 0.5) @ np.array([0.0, 0.0, 0.0, 1.0])
    c = 0.25
    assert b == pytest.approx([(-c) ** (3 - k) * (1 - c) ** k for k in range(4)], abs=1e-15)
