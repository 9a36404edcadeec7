"""The fuzzy law's quantization ranges as free inputs of the verification ([uncertainty]
fuzzy_error_range, fuzzy_change_range): the draws, the vertices and the worst-case search range
over T_E and T_EC as over the plant's factors.

Oracles: the loop simulated alone with the spec's own ``fuzzy.error_range`` / ``change_range``
changed (no factor code in the way), central differences of the search's surrogate, and the
draws and vertices of the same spec without the law's tolerances.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fuzzimp.design.optimisation.adversarial import SearchBox, _Loop, _surrogate
from fuzzimp.design.requirements import (
    GOALS,
    PlantCase,
    case_columns,
    goal,
    goal_value,
    plant_draws,
    stiffness_grid,
    tolerance_vertices,
)
from fuzzimp.design.simulation.metrics import force_metrics
from fuzzimp.design.simulation.simulate import simulate, simulate_batch
from fuzzimp.errors import SpecError
from fuzzimp.specs import load_spec
from fuzzimp.verify.checks import check_monte_carlo, check_response_sweep, check_worst_case_search

SHORT = ["scenario.kind=\"step\"", "scenario.step_time=0.1", "scenario.duration=2.0",
         "environment.stiffness_range=[1.0, 30.0]", "verify.monte_carlo_samples=4", "fuzzy.enabled=true"]
NOMINAL = [f"uncertainty.{f}=0.0" for f in ("inertia", "damping", "torque_constant", "resistance", "inductance")]
FREE = ["uncertainty.fuzzy_error_range=0.3", "uncertainty.fuzzy_change_range=0.3"]


def _spec(*extra):
    return load_spec(None, [*SHORT, *extra])


def _retuned(spec, case: PlantCase):
    """The spec itself at the case: its stiffness and its law's ranges times the case's factors."""
    f = dict(case.plant_scale)
    fuzzy = dataclasses.replace(spec.fuzzy, error_range=spec.fuzzy.error_range * f.get("fuzzy_error_range", 1.0),
                                change_range=spec.fuzzy.change_range * f.get("fuzzy_change_range", 1.0))
    environment = dataclasses.replace(spec.environment, stiffness=case.env_stiffness)
    return dataclasses.replace(spec, fuzzy=fuzzy, environment=environment)


def test_a_law_tolerance_needs_the_fuzzy_law_and_a_fraction():
    with pytest.raises(SpecError, match=r"uncertainty.fuzzy_error_range = 0.1 .*fuzzy.enabled = false"):
        load_spec(None, ["uncertainty.fuzzy_error_range=0.1"])
    with pytest.raises(SpecError, match="uncertainty.fuzzy_change_range"):
        _spec("uncertainty.fuzzy_change_range=1.0")
    with pytest.raises(SpecError, match="uncertainty.fuzzy_change_range"):
        _spec("uncertainty.fuzzy_change_range=-0.1")


def test_a_case_with_law_factors_runs_the_retuned_law():
    spec = _spec(*FREE)
    case = PlantCase(5.0, (("inertia", 1.02), ("fuzzy_error_range", 0.7), ("fuzzy_change_range", 1.3)))
    P, Q = case_columns(spec, [case])
    assert np.array_equal(P[:, 0], PlantCase(5.0, (("inertia", 1.02),)).parameter_column(spec))  # the plant's alone
    batch = simulate_batch(spec, parameters=P, law_parameters=Q)
    retuned = _retuned(spec, case)
    alone = simulate(dataclasses.replace(retuned, motor=dataclasses.replace(retuned.motor,
                                                                              inertia=1.02 * spec.motor.inertia)))
    np.testing.assert_allclose(batch.torque[0], alone.torque, rtol=0, atol=1e-12)
    nominal = simulate(_retuned(spec, PlantCase(5.0)))
    assert np.abs(nominal.torque - alone.torque).max() > 1e-4  # the factors matter here


def test_the_draws_add_the_laws_factors_without_moving_the_plants():
    plain, free = _spec(), _spec(*FREE)
    a = plant_draws(plain, np.random.default_rng(7), 50)
    b = plant_draws(free, np.random.default_rng(7), 50)
    for x, y in zip(a, b):
        assert x.env_stiffness == y.env_stiffness and dict(y.plant_scale).items() >= dict(x.plant_scale).items()
        assert "fuzzy_error_range" not in dict(x.plant_scale)
    law = np.array([[dict(d.plant_scale)[f] for f in ("fuzzy_error_range", "fuzzy_change_range")] for d in b])
    assert law.min() >= 0.7 and law.max() <= 1.3 and law.std(axis=0).min() > 0.1
    assert abs(np.corrcoef(law.T)[0, 1]) < 0.5  # two draws, not one


def test_the_vertices_take_the_laws_corners_too():
    spec = _spec(*NOMINAL, *FREE)
    vertices = tolerance_vertices(spec, [1.0, 30.0])
    assert len(vertices) == 8
    assert {tuple(v for _, v in c.plant_scale) for c in vertices} == {(a, b) for a in (0.7, 1.3) for b in (0.7, 1.3)}
    assert len(tolerance_vertices(_spec(*FREE), [1.0])) == 2 ** 7
    assert tolerance_vertices(_spec(*NOMINAL), [1.0]) == []


def test_the_monte_carlo_runs_each_draw_with_its_own_law():
    spec = _spec(*NOMINAL, *FREE)
    check = check_monte_carlo(spec)
    draws = plant_draws(spec, np.random.default_rng(spec.verify.seed), spec.verify.monte_carlo_samples)
    assert check.evidence["parameters"]["fuzzy_error_range"] == pytest.approx(
        [dict(d.plant_scale)["fuzzy_error_range"] * spec.fuzzy.error_range for d in draws], rel=1e-15)
    for k in (0, 3):
        alone = force_metrics(simulate(_retuned(spec, draws[k])))
        assert check.evidence["values"]["iae"][k] == pytest.approx(alone.iae, rel=1e-12)


@pytest.mark.parametrize("name", ["max_overshoot_pct", "iae", "settling_time"])
def test_the_searchs_gradients_to_the_laws_factors_equal_central_differences(name):
    spec = _spec(*FREE, 'fuzzy.operators="smooth"')
    loop, box, g = _Loop(spec), SearchBox.of(spec), goal(name)
    assert box.fields[-2:] == ("fuzzy_error_range", "fuzzy_change_range") and box.size == 8
    z = np.array([0.4, 0.3, 0.7, 0.45, 0.2, 0.8, 0.35, 0.6])

    def value(zz):
        case = box.case(zz, "test")
        p, q = case.parameter_column(spec), case.law_column(spec)
        return _surrogate(g, loop, p, *loop.torque(p, q)), case, p, q

    (v, grad_v), case, p, q = value(z)
    grad = grad_v @ box.chain(case, p, q)
    step = 1e-6
    fd = np.array([(value(z + step * e)[0][0] - value(z - step * e)[0][0]) / (2 * step) for e in np.eye(z.size)])
    assert np.abs(grad[-2:]).max() > 1e-3 * np.abs(grad).max()  # the law's directions are really there
    np.testing.assert_allclose(grad, fd, rtol=2e-3, atol=2e-3 * max(np.abs(fd).max(), 1e-12))


def test_an_overshoot_missed_only_at_a_retuned_law_fails_the_search_with_a_counterexample():
    """Nominal plant, T_E and T_EC free by ±30 %: the limit lies above every nominal-law grid
    point's overshoot (a dense witness grid, the law as specified) and below a retuned law's
    witness (the spec itself with its ranges changed). The sweep passes, the search fails, and the
    point it reports violates the goal re-simulated alone."""
    base = _spec(*NOMINAL, "verify.grid_points=5", "verify.search_starts=2", "verify.monte_carlo_samples=0")
    overshoot = goal("max_overshoot_pct")
    dense = stiffness_grid(base, 12)
    witness = simulate_batch(base, dense)
    nominal_worst = max(goal_value(force_metrics(witness.run(k)), overshoot) for k in range(dense.size))
    retuned = max(goal_value(force_metrics(simulate(_retuned(base, PlantCase(float(k), (
        ("fuzzy_error_range", 0.7), ("fuzzy_change_range", 1.3)))))), overshoot) for k in (3.0, 5.0, 8.0))
    assert retuned > nominal_worst * 1.3, "the witness needs a retuned law that overshoots more"
    limit = float(0.5 * (nominal_worst + retuned))
    spec = load_spec(None, [*SHORT, *NOMINAL, *FREE, "verify.grid_points=5", "verify.search_starts=2",
                            "verify.monte_carlo_samples=0", f"goals.max_overshoot_pct={limit!r}"])
    sweep, _ = check_response_sweep(spec, stiffness_grid(spec, spec.verify.grid_points))
    checks = {c.name: c for c in sweep}
    assert checks["sweep_max_overshoot_pct"].passed
    search = {c.name: c for c in check_worst_case_search(spec, list(checks.values()), check_monte_carlo(spec))}
    found = search["search_max_overshoot_pct"]
    assert not found.passed and found.value > limit
    worst = found.evidence["worst"]
    factors = worst["plant_scale"]
    assert set(factors) == {"fuzzy_error_range", "fuzzy_change_range"} and factors != {
        "fuzzy_error_range": 1.0, "fuzzy_change_range": 1.0}
    assert "T_E×" in found.worst_case and "T_EC×" in found.worst_case
    alone = force_metrics(simulate(_retuned(spec, PlantCase(worst["env_stiffness"], tuple(factors.items())))))
    assert goal_value(alone, overshoot) > limit  # the counterexample, re-simulated by itself
    # Without the law's tolerances the same search finds nothing: the law's axes found it.
    fixed_law = dataclasses.replace(spec, uncertainty=dataclasses.replace(spec.uncertainty, fuzzy_error_range=0.0,
                                                                          fuzzy_change_range=0.0))
    plain = {c.name: c for c in check_worst_case_search(fixed_law, list(checks.values()), check_monte_carlo(fixed_law))}
    assert plain["search_max_overshoot_pct"].passed
    assert {g.name for g in GOALS} == {n.removeprefix("search_") for n in search}


def test_the_searched_worst_is_never_better_than_a_200_point_grid_over_stiffness_and_the_laws_ranges():
    """A brute-force witness over K_e x T_E x T_EC (8 x 5 x 5 = 200 runs, nominal plant, each
    simulated and measured independently of the search): the search, from its usual starts, ends
    at least as bad for every goal."""
    import itertools

    spec = _spec(*NOMINAL, *FREE, "verify.grid_points=5", "verify.search_starts=3")
    ranges = np.linspace(0.7, 1.3, 5)
    cases = [PlantCase(float(k), (("fuzzy_error_range", float(a)), ("fuzzy_change_range", float(b))))
             for k, a, b in itertools.product(stiffness_grid(spec, 8), ranges, ranges)]
    assert len(cases) == 200
    P, Q = case_columns(spec, cases)
    Q = np.column_stack([np.concatenate([[spec.fuzzy.error_range * dict(c.plant_scale)["fuzzy_error_range"],
                                          spec.fuzzy.change_range * dict(c.plant_scale)["fuzzy_change_range"]],
                                         Q[2:, j]]) for j, c in enumerate(cases)])  # the witness's own q
    witness = simulate_batch(spec, parameters=P, law_parameters=Q)
    dense = {g.name: max(goal_value(force_metrics(witness.run(k)), g) for k in range(len(cases))) for g in GOALS}
    sweep, _ = check_response_sweep(spec, stiffness_grid(spec, spec.verify.grid_points))
    search = {c.name: c for c in check_worst_case_search(spec, sweep, check_monte_carlo(spec))}
    for g in GOALS:
        assert search[f"search_{g.name}"].value >= dense[g.name] * (1 - 1e-6), g.name
