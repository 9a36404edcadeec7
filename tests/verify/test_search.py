"""The adversarial worst-case search against independent witnesses.

* its gradients against central differences of the same surrogate (the search climbs them);
* its worst against a dense grid of nominal runs simulated and measured independently of it
  (``simulate_batch`` + ``force_metrics`` at 60 stiffnesses): never better, for every goal;
* a goal whose limit lies between the coarse grid's worst and an interior worst: the sweep passes,
  the search fails, and the counterexample it reports violates the goal when re-simulated alone;
* ``verify.search_starts = 0``: the checks say "not run" and fail, as a Monte Carlo of no draws
  does: a sign-off cannot rest on a search that was skipped.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fuzzimp.design.requirements import GOALS, PlantCase, goal, goal_value, stiffness_grid
from fuzzimp.design.simulation.metrics import force_metrics
from fuzzimp.design.simulation.simulate import simulate, simulate_batch
from fuzzimp.specs import load_spec
from fuzzimp.verify import checks
from fuzzimp.verify.checks import check_worst_case_search
from fuzzimp.verify.run import verify
from fuzzimp.design.optimisation.adversarial import SearchBox, _Loop, _surrogate, worst_case_search

SHORT = ["scenario.kind=\"step\"", "scenario.step_time=0.1", "scenario.duration=2.0",
         "environment.stiffness_range=[1.0, 30.0]", "verify.monte_carlo_samples=4"]


NOMINAL = [f"uncertainty.{f}=0.0" for f in ("inertia", "damping", "torque_constant", "resistance", "inductance")]


def _spec(*extra):
    return load_spec(None, [*SHORT, *extra])


@pytest.mark.parametrize("name", [g.name for g in GOALS])
def test_surrogate_gradients_equal_central_differences(name):
    spec = _spec()
    loop, box, g = _Loop(spec), SearchBox.of(spec), goal(name)
    z = np.array([0.63, 0.3, 0.7, 0.45, 0.2, 0.8])

    def value(zz):
        case = box.case(zz, "test")
        p = case.parameter_column(spec)
        return _surrogate(g, loop, p, *loop.torque(p, case.law_column(spec)))

    v, grad_p = value(z)
    case = box.case(z, "test")
    grad = grad_p @ box.chain(case, case.parameter_column(spec), case.law_column(spec))
    step = 1e-6
    fd = np.array([(value(z + step * e)[0] - value(z - step * e)[0]) / (2 * step) for e in np.eye(z.size)])
    assert np.abs(grad).max() > 0 or name == "steady_state_error"
    np.testing.assert_allclose(grad, fd, rtol=2e-3, atol=2e-3 * max(np.abs(fd).max(), 1e-12))


def test_the_searched_worst_is_never_better_than_a_dense_grid():
    spec = _spec("verify.grid_points=5")
    dense = stiffness_grid(spec, 60)
    witness = simulate_batch(spec, dense)
    dense_worst = {g.name: max(goal_value(force_metrics(witness.run(k)), g) for k in range(dense.size))
                   for g in GOALS}
    coarse = stiffness_grid(spec, 5)
    batch = simulate_batch(spec, coarse)
    starts = {}
    for g in GOALS:
        values = [goal_value(force_metrics(batch.run(k)), g) for k in range(coarse.size)]
        starts[g.name] = [PlantCase(float(coarse[int(np.argmax(values))]))]
    results = worst_case_search(spec, starts)
    for g in GOALS:
        assert results[g.name].value >= dense_worst[g.name] * (1 - 1e-6), g.name


def test_a_goal_missed_between_grid_points_fails_the_search_with_a_counterexample():
    base = _spec(*NOMINAL)
    # IAE over K_e on the nominal plant, independently: its worst lies inside the range.
    dense = stiffness_grid(base, 40)
    witness = simulate_batch(base, dense)
    iae = np.array([force_metrics(witness.run(k)).iae for k in range(dense.size)])
    ends = max(iae[0], iae[-1])
    assert iae.max() > ends * 1.02, "the witness needs an interior maximum"
    limit = float(0.5 * (ends + iae.max()))  # met at both grid points (the range's ends), missed inside
    spec = load_spec(None, [*SHORT, *NOMINAL, "verify.grid_points=2", f"goals.iae={limit!r}"])
    verdict = verify(spec).verdict
    checks = {c.name: c for c in verdict.checks}
    assert checks["sweep_iae"].passed
    search = checks["search_iae"]
    assert not search.passed and not verdict.passed
    found = search.evidence["worst"]
    assert 1.0 < found["env_stiffness"] < 30.0 and found["plant_scale"] == {}
    alone = simulate(load_spec(None, [*SHORT, f"environment.stiffness={float(found['env_stiffness'])!r}"]))
    assert force_metrics(alone).iae > limit  # the counterexample, re-simulated by itself


def test_no_starts_means_not_run_and_a_failed_check():
    spec = _spec("verify.grid_points=3", "verify.search_starts=0")
    checks = check_worst_case_search(spec, [], None)
    assert [c.name for c in checks] == [f"search_{g.name}" for g in GOALS]
    assert all(not c.passed and math.isnan(c.value) and "not run" in c.reason for c in checks)


def test_without_a_compiler_the_search_climbs_the_vms_sensitivities_the_same():
    compiled, vm = _Loop(_spec('compute.backend="compiled"')), _Loop(_spec('compute.backend="vm"'))
    assert compiled.native is not None and vm.native is None
    p = SearchBox.of(compiled.spec).case(np.full(6, 0.4), "test").parameter_column(compiled.spec)
    q = np.zeros(0)  # fixed damping
    (T_c, dT_c), (T_v, dT_v) = compiled.torque(p, q), vm.torque(p, q)
    assert T_c.shape == T_v.shape and dT_c.shape == dT_v.shape
    np.testing.assert_allclose(T_v, T_c, rtol=0, atol=1e-12 * np.abs(T_c).max())
    np.testing.assert_allclose(dT_v, dT_c, rtol=0, atol=1e-12 * np.abs(dT_c).max())


def test_the_search_is_never_better_than_the_box_corners_across_the_range():
    """The verification's search starts from the box's vertices at log-spaced stiffnesses across
    the range: its worst is never better than every corner's at 10 log-spaced stiffnesses (sharing
    only the range's ends with the search's 9), each simulated here on its own (simulate +
    force_metrics, one run per corner), and a corner is among every goal's starts. On this spec the
    worst overshoot and peak torque sit at corners of an interior stiffness (K_e ~ 3 of [1, 30]),
    and from the ends' corners alone the searched settling was 1.540 s against a corner's 1.718 s.
    (A front point's design held 10.3 % overshoot on a corner at K_e = 100; the search from the
    grid and the draws alone had ended at 7.5 %.)"""
    import dataclasses
    import itertools

    spec = _spec("verify.grid_points=3", "verify.search_starts=3")
    verdict = verify(spec).verdict
    u, lo, hi = spec.uncertainty, *spec.environment.stiffness_range
    corner_worst = {g.name: -math.inf for g in GOALS}
    where = {}
    for k_e, signs in itertools.product(np.geomspace(lo, hi, 10), itertools.product((-1, 1), repeat=5)):
        f = dict(zip(("inertia", "damping", "torque_constant", "resistance", "inductance"),
                     (1 + s * getattr(u, name) for s, name in zip(signs, ("inertia", "damping", "torque_constant",
                                                                           "resistance", "inductance")))))
        m = spec.motor
        alone = dataclasses.replace(spec, environment=dataclasses.replace(spec.environment, stiffness=k_e),
                                    motor=dataclasses.replace(
                                        m, inertia=m.inertia * f["inertia"], damping=m.damping * f["damping"],
                                        torque_constant=m.torque_constant * f["torque_constant"],
                                        emf_constant=m.emf_constant * f["torque_constant"],
                                        resistance=m.resistance * f["resistance"],
                                        inductance=m.inductance * f["inductance"]))
        metrics = force_metrics(simulate(alone))
        for g in GOALS:
            value = goal_value(metrics, g)
            if value > corner_worst[g.name]:
                corner_worst[g.name], where[g.name] = value, float(k_e)
    assert lo < where["max_overshoot_pct"] < hi and lo < where["peak_torque"] < hi  # interior worst corners
    for g in GOALS:
        check = verdict.check(f"search_{g.name}")
        assert check.value >= corner_worst[g.name] * (1 - 1e-9), g.name
        assert any(s["start"]["origin"] == "corner" for s in check.evidence["starts"]), g.name
        assert sum(check.evidence["starts_by_kind"].values()) == len(check.evidence["starts"]) == 3
        assert check.evidence["corners_ranked"]["vertices"] == checks.SEARCH_CORNER_STIFFNESSES * 32


def test_a_run_judged_for_the_search_is_the_runs_own_whichever_batch_measured_it():
    """The search's record of measured runs (the vertices ranked, then the start and end points):
    a run measured in a forked share of a large batch, or served again from the record, has the
    metrics of the run simulated alone; a case seen before is not simulated again."""
    spec = _spec("compute.threads=2")
    corners = checks.search_corners(spec)
    judged = checks._Judged(spec)
    first = judged(corners[:70])  # over two processes where the machine forks (>= 32 runs each)
    again = judged([corners[69], corners[70], corners[3], corners[69]])
    assert judged.simulated == 71
    for case, metrics in [(corners[3], first[3]), (corners[69], again[0]), (corners[70], again[1]),
                          (corners[3], again[2])]:
        P, Q = case.parameter_column(spec)[:, None], case.law_column(spec)[:, None]
        alone = force_metrics(simulate_batch(spec, parameters=P, law_parameters=Q).run(0))
        assert [goal_value(metrics, g) for g in GOALS] == [goal_value(alone, g) for g in GOALS]
    assert again[0] is again[3]
