"""The exact-stability rows of the design NLP (``design.stability = "exact"``).

Oracles: numpy's eigenvalues of the verification's own transition matrices (the smooth decay
must bound the slowest mode's decay from below, within ln(n)/s), and central finite differences
for the callback's Jacobian, on a matrix and through the loop graph's A(B).
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from fuzzimp.design.model.linear import spectral_radii, transition_matrices
from fuzzimp.design.optimisation.stability import DecayRate, smooth_decay, smooth_decay_gradient
from fuzzimp.design.spec import Spec

TS = 1e-3


def test_the_smooth_decay_bounds_the_slowest_mode_from_below_within_ln_n_over_s():
    spec = Spec()
    stiffness = [0.5, 5.0, 50.0, 500.0]
    for damping in (0.02, 0.1, 2.0):
        matrices = transition_matrices(spec, stiffness, [damping] * len(stiffness))
        slowest = -np.log(spectral_radii(matrices)) / TS  # numpy's ρ, as the verification takes it
        for A, true in zip(matrices, slowest):
            for s in (10.0, 1250.0):
                value = smooth_decay(A, TS, s)
                assert value <= true + 1e-9 * abs(true)
                assert value >= true - math.log(A.shape[0]) / s - 1e-9


def test_an_unstable_loop_has_a_negative_decay():
    A = np.array([[1.01, 0.2], [0.0, 0.5]])
    assert smooth_decay(A, TS, 1e3) < -math.log(1.01) / TS + 1e-9 < 0


def _finite_difference(f, A, h=1e-7):
    grad = np.zeros(A.shape)
    for j in range(A.shape[0]):
        for k in range(A.shape[1]):
            E = np.zeros(A.shape)
            E[j, k] = h
            grad[j, k] = (f(A + E) - f(A - E)) / (2 * h)
    return grad


def _slowest_pair_matrix():
    """5 x 5, its slowest mode a complex pair (|λ| = 0.9) next to a real 0.85, and faster ones."""
    rotation = 0.9 * np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    T = np.random.default_rng(3).standard_normal((5, 5)) + 3 * np.eye(5)  # a generic change of basis
    D = np.zeros((5, 5))
    D[:2, :2], D[2, 2], D[3, 3], D[4, 4] = rotation, 0.85, 0.3, -0.2
    return T @ D @ np.linalg.inv(T)


@pytest.mark.parametrize("sharpness", [0.5, 5.0, 50.0])
def test_the_gradient_is_the_finite_difference_one(sharpness):
    """At T_s = 1 the decay rates are 0.105 (the pair), 0.163, 1.2 and 1.6: with these sharpnesses
    the soft minimum weighs several modes, complex and real, so the weighting and the complex
    eigenvector path both enter the gradient."""
    A = _slowest_pair_matrix()
    lam = np.linalg.eigvals(A)
    slowest = lam[np.argmax(np.abs(lam))]
    assert abs(slowest.imag) > 0.1 and abs(abs(slowest) - 0.9) < 1e-9
    weights = np.exp(-sharpness * (-np.log(np.abs(lam))))
    assert np.sort(weights / weights.sum())[-3] > 1e-3  # more than the pair carries weight
    exact = smooth_decay_gradient(A, 1.0, sharpness)
    numeric = _finite_difference(lambda M: smooth_decay(M, 1.0, sharpness), A)
    np.testing.assert_allclose(exact, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())


def test_a_non_finite_matrix_is_a_failed_evaluation_not_an_exception():
    A = np.eye(3)
    A[0, 1] = np.nan
    assert math.isnan(smooth_decay(A, TS, 10.0)) and np.isnan(smooth_decay_gradient(A, TS, 10.0)).all()


def test_casadi_chains_the_callback_through_the_loop_graph():
    """d σ_smooth / d B through the CasADi callback on a symbolic A(B) equals the finite difference
    of the verification's own matrices at B ± h."""
    spec = Spec()
    n = transition_matrices(spec, [10.0]).shape[1]
    s = 1250.0
    decay = DecayRate("decay_test", n, TS, s)
    B = ca.MX.sym("B")
    # A's tangent in B at the point: CasADi's chain rule through the callback gives dσ/dA · dA/dB
    A0 = transition_matrices(spec, [10.0], [0.1])[0]
    h = 1e-6
    dA = (transition_matrices(spec, [10.0], [0.1 + h])[0] - transition_matrices(spec, [10.0], [0.1 - h])[0]) / (2 * h)
    sigma = decay(ca.vec(ca.DM(A0) + B * ca.DM(dA)))
    through_casadi = float(ca.Function("d", [B], [ca.jacobian(sigma, B)])(0.0))
    numeric = (smooth_decay(transition_matrices(spec, [10.0], [0.1 + h])[0], TS, s)
               - smooth_decay(transition_matrices(spec, [10.0], [0.1 - h])[0], TS, s)) / (2 * h)
    assert through_casadi == pytest.approx(numeric, rel=1e-4)
    assert float(ca.Function("v", [B], [sigma])(0.0)) == pytest.approx(smooth_decay(A0, TS, s), rel=1e-12)


def _row_values(spec, cases=()):
    """The NLP's exact-stability rows at the spec's own values (no design variables)."""
    from fuzzimp.design.optimisation.stability import decay_margins

    rows = decay_margins(spec, list(cases), {})
    values = ca.Function("rows", [], [ca.vertcat(*(m for _, m in rows))])()
    return [label for label, _ in rows], np.asarray(next(iter(values.values())).full()).ravel()


def test_on_the_direct_drive_axis_eq22_holds_where_the_exact_rows_refuse():
    """The direct-drive example meets eq. (22) at every stiffness (ratio 1.118) while its sampled
    loop is unstable above ~1,100 N m/rad: the "exact" rows are below 1 exactly there, and each row
    is the numpy decay rate of the verification's own matrix, to the soft minimum's 2 %."""
    from importlib import resources

    from fuzzimp.design.requirements import eq22_required_damping, lowest_damping, stiffness_grid
    from fuzzimp.specs import load_spec

    spec = load_spec(resources.files("fuzzimp.specs") / "examples" / "direct_drive.toml")
    grid = stiffness_grid(spec, spec.verify.grid_points)
    assert np.all(lowest_damping(spec) / eq22_required_damping(spec.impedance.mass, spec.impedance.stiffness, grid) > 1)
    labels, rows = _row_values(spec)
    assert len(rows) == grid.size and all(label.startswith("decay impedance_damping K_e=") for label in labels)
    rate = spec.verify.min_decay_rate
    oracle = -np.log(spectral_radii(transition_matrices(spec, grid))) / spec.controller.sample_time / rate
    assert np.all(rows <= oracle + 1e-9) and np.all(rows >= oracle - 0.02 - 1e-9)
    unstable = oracle < 0
    assert unstable.any() and not unstable.all() and np.all(rows[unstable] < 0) and grid[unstable].min() > 1000
    assert np.all(rows[grid < 1000] > 1)


def test_a_fuzzy_law_has_rows_at_both_ends_of_its_damping_and_cases_off_the_grid_get_their_own():
    from fuzzimp.design.requirements import PlantCase

    spec = Spec()
    spec = dataclasses.replace(spec, fuzzy=dataclasses.replace(spec.fuzzy, enabled=True))
    cases = [PlantCase(7.0, (("inertia", 1.05),), "vertex"), PlantCase(1.0)]  # K_e = 1 is on the grid
    labels, rows = _row_values(spec, cases)
    n = spec.verify.grid_points
    assert len(rows) == 2 * (n + 1)
    assert sum("damping_min" in label for label in labels) == n + 1 == sum("damping_max" in label for label in labels)
    frozen = transition_matrices(spec, [1.0, 1.0], [spec.fuzzy.damping_min, spec.fuzzy.damping_max])
    oracle = -np.log(spectral_radii(frozen)) / spec.controller.sample_time / spec.verify.min_decay_rate
    first = [rows[labels.index(f"decay {name} " + PlantCase(1.0, (), "grid").label)]
             for name in ("damping_min", "damping_max")]
    np.testing.assert_allclose(first, oracle, atol=0.02 * np.abs(oracle).max())


IMPEDANCE_ONLY = ['design.variables=["impedance.damping","impedance.mass","impedance.stiffness"]',
                  "design.lower=[0.01,0.001,0.0]", "design.upper=[5.0,0.1,1.0]"]


def test_eq22_refuses_what_the_exact_loop_certifies_and_exact_signs_it_off():
    """On the quick problem with the impedance alone to design, eq. (22) leaves no room: the NLP
    ends with the settling goal violated and B_t on the bound. Under "exact" the design goes to a
    third of eq. 22's damping, meets every goal, and its verification passes every check it
    requires — the exact loop, the stiffness margin and the LMI certificate; eq. 22 is only
    information, whose evidence names the grid points where the design relies on it being
    conservative. The same design judged under "eq22" fails eq. 22."""
    from importlib import resources

    from fuzzimp.design.optimisation.optimise import optimise
    from fuzzimp.specs import load_spec
    from fuzzimp.verify import verify
    from fuzzimp.verify.run import certify_design

    path = resources.files("fuzzimp.specs") / "quick.toml"
    by_eq22 = optimise(load_spec(path, [*IMPEDANCE_ONLY, 'design.stability="eq22"']))
    assert not by_eq22.feasible and "settling_time" in by_eq22.violated
    assert by_eq22.eq22_ratio == pytest.approx(1.005, rel=2e-3)  # on its bound
    exact = certify_design(optimise(load_spec(path, [*IMPEDANCE_ONLY, 'design.stability="exact"'])))
    assert exact.feasible, exact.violated
    assert exact.eq22_ratio < 0.5 and exact.objective < by_eq22.objective
    assert [c.name for c in exact.postchecks][-2:] == ["lmi_common_lyapunov", "lmi_range_certificate"]
    assert exact.postchecks[-1].passed and exact.postchecks[-2].passed
    run = verify(exact.spec)
    names = [c.name for c in run.verdict.checks]
    assert run.verdict.passed and "eq22_stability_bound" not in names
    assert {"exact_spectral_radius", "stiffness_margin", "lmi_common_lyapunov", "lmi_range_certificate"} <= set(names)
    evidence = run.verdict.check("exact_spectral_radius").evidence
    assert evidence["eq22_required"] is False and evidence["eq22_min_ratio"] == pytest.approx(exact.eq22_ratio, rel=0.05)
    assert len(evidence["eq22_conservative"]) == len(evidence["env_stiffness"])  # relied on at every grid point
    as_eq22 = verify(dataclasses.replace(exact.spec, design=dataclasses.replace(exact.spec.design, stability="eq22")))
    assert not as_eq22.verdict.passed and not as_eq22.verdict.check("eq22_stability_bound").passed


def test_a_certificate_that_fails_makes_an_exact_design_infeasible():
    """certify_design on the direct-drive axis at its own parameters (unstable above ~1,100 N m/rad):
    both LMI post-checks (the points and the range) fail and name themselves; an "eq22" design is
    left to its verification."""
    from importlib import resources

    from fuzzimp.design.optimisation.optimise import optimise
    from fuzzimp.specs import load_spec
    from fuzzimp.verify.run import certify_design

    quick = optimise(load_spec(resources.files("fuzzimp.specs") / "quick.toml"))
    direct = load_spec(resources.files("fuzzimp.specs") / "examples" / "direct_drive.toml", ['design.stability="exact"'])
    assert certify_design(quick) is quick  # stability "eq22": unchanged
    refused = certify_design(dataclasses.replace(quick, spec=direct))
    assert not refused.feasible and refused.violated[-2:] == ("lmi_common_lyapunov", "lmi_range_certificate")
    assert all(not p.passed and p.value == math.inf for p in refused.postchecks[-2:])
    assert "counterexample" in refused.postchecks[-1].where  # the range check names the unstable stiffness
