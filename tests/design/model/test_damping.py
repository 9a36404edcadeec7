"""The fuzzy damping loop of Figure 10: the law in the graph, bounds, rate limit, Fig. 11 shape."""

from __future__ import annotations

import numpy as np
import pytest

from fuzzimp.design.model.damping import damping_fis, fuzzy_damping_law, law_parameters_for
from fuzzimp.design.fuzzy import evaluate
from fuzzimp.design.simulation.metrics import force_metrics
from fuzzimp.design.simulation.simulate import simulate, simulate_batch
from fuzzimp.design.spec import Spec
from tests.design.model.test_loop import replace


def fuzzy(spec: Spec, **values) -> Spec:
    return replace(spec, fuzzy={"enabled": True, **values})


@pytest.mark.parametrize("operators", ["matlab", "smooth"])
def test_law_in_the_graph_equals_the_numpy_fis(spec, operators):
    spec = fuzzy(spec, operators=operators)
    law = fuzzy_damping_law(spec.fuzzy)
    q = law_parameters_for(spec)
    rng = np.random.default_rng(3)
    E = rng.uniform(-0.08, 0.08, 40)  # beyond the 0.05 universe too: saturation
    EC = rng.uniform(-0.8, 0.8, 40)
    mode = "exact" if operators == "smooth" else "matlab"
    u = evaluate(damping_fis(spec.fuzzy), np.column_stack([np.clip(E / 0.05, -1, 1), np.clip(EC / 0.5, -1, 1)]),
                 mode=mode)[:, 0]
    got = np.array([float(law.function(e, ec, 0.3, q)) for e, ec in zip(E, EC)])
    np.testing.assert_allclose(got, 0.3 + spec.fuzzy.output_gain * u, rtol=0, atol=1e-9)


def test_damping_stays_in_bounds_and_obeys_the_rate_limit(spec):
    spec = fuzzy(spec, damping_min=0.08, damping_max=0.3, damping_rate_limit=2.0)
    r = simulate(spec)
    assert r.damping.min() >= 0.08 - 1e-15 and r.damping.max() <= 0.3 + 1e-15
    assert r.damping.max() > 0.2 and r.damping.min() < 0.1  # the bounds are reached, not idle
    step = np.max(np.abs(np.diff(r.damping)))
    assert step <= 2.0 * spec.controller.sample_time * (1 + 1e-9)
    free = simulate(fuzzy(spec, damping_min=0.08, damping_max=0.3, damping_rate_limit=0.0))
    assert np.max(np.abs(np.diff(free.damping))) > step  # without the limit it moves faster


def test_figure_11_shape_overshoot_then_steady(spec):
    """The seed's Fig. 11: T_L overshoots, then settles to a steady value with B(k) steady."""
    r = simulate(fuzzy(spec))
    m = force_metrics(r)
    T_d = spec.scenario.desired_torque
    assert m.overshoot_pct > 1.0  # an overshoot...
    tail = r.time > 8.0
    assert np.ptp(r.torque[tail]) < 5e-3 * T_d  # ...then a (slowly) steady torque, as in Fig. 11
    assert np.ptp(r.damping[tail]) < 1e-3  # and a steady B(k)
    assert abs(r.torque[-1] - T_d) < 0.01 * T_d


def test_fuzzy_reduces_overshoot_at_the_nominal_stiffness(spec):
    fixed = force_metrics(simulate(fuzzy(spec), fixed_damping=True))
    adaptive = force_metrics(simulate(fuzzy(spec)))
    assert fixed.overshoot_pct == pytest.approx(force_metrics(simulate(spec)).overshoot_pct)
    assert adaptive.overshoot_pct < 0.7 * fixed.overshoot_pct
    assert adaptive.peak_torque < fixed.peak_torque


def test_table_controller_tracks_the_continuous_fis(spec):
    cont = simulate(fuzzy(spec))
    table = simulate(fuzzy(spec, controller="table", levels=6, stages=2))
    assert not np.array_equal(cont.damping, table.damping)
    assert np.max(np.abs(cont.torque - table.torque)) < 0.05 * spec.scenario.desired_torque


def test_batch_uses_the_fuzzy_law(spec):
    spec = fuzzy(spec)
    batch = simulate_batch(spec, [5.0, 50.0])
    single = simulate(spec.with_stiffness(50.0))
    np.testing.assert_array_equal(batch.damping[1], single.damping)
    assert np.ptp(batch.damping[1]) > 0.1


def test_law_parameters_are_graph_inputs(spec):
    spec = fuzzy(spec)
    base = simulate_batch(spec, [10.0])
    q = law_parameters_for(spec)[:, None].copy()
    q[2] = 0.0  # output gain 0: the fuzzy loop degenerates to fixed damping B_t
    zero = simulate_batch(spec, [10.0], law_parameters=q)
    fixed = simulate(spec, fixed_damping=True)
    np.testing.assert_allclose(zero.torque[0], fixed.torque, rtol=0, atol=1e-15)
    assert not np.allclose(base.torque[0], fixed.torque)


def test_membership_widths_are_graph_inputs(spec):
    spec = fuzzy(spec, operators="smooth")
    q = law_parameters_for(spec)
    assert q.size == 3 + 21
    law = fuzzy_damping_law(spec.fuzzy)
    wide = q.copy()
    wide[3:] *= 2.0
    from fuzzimp.design.fuzzy import default_fis, with_smooth_operators

    fis = with_smooth_operators(default_fis(widths=wide[3:]))
    u = evaluate(fis, np.array([[0.3, -0.6]]), mode="exact")[0, 0]
    assert float(law.function(0.3 * 0.05, -0.6 * 0.5, 0.2, wide)) == pytest.approx(0.2 + 0.5 * u, abs=1e-9)
    assert float(law.function(0.3 * 0.05, -0.6 * 0.5, 0.2, q)) != pytest.approx(0.2 + 0.5 * u, abs=1e-6)


def test_spec_widths_change_the_table_and_are_validated(spec):
    from fuzzimp.errors import SpecError
    from fuzzimp.design.spec import spec_from_mapping

    with pytest.raises(SpecError, match="fuzzy.widths"):
        spec_from_mapping({"fuzzy": {"widths": [0.1] * 5}})
    with pytest.raises(SpecError, match="fuzzy.widths"):
        spec_from_mapping({"fuzzy": {"widths": [0.1] * 20 + [-1.0]}})
    narrow = fuzzy(spec, controller="table", widths=tuple([0.1] * 21))
    a = simulate(fuzzy(spec, controller="table"))
    b = simulate(narrow)
    assert not np.allclose(a.damping, b.damping)


def test_fixed_damping_comparison_of_a_fuzzy_design_spec():
    """A spec designing fuzzy variables stays valid for its fixed-damping comparison run."""
    import dataclasses

    from fuzzimp.design.simulation.simulate import simulate_batch
    from fuzzimp.design.spec import DesignProblem, Spec

    base = Spec()
    spec = dataclasses.replace(
        base, fuzzy=dataclasses.replace(base.fuzzy, enabled=True),
        scenario=dataclasses.replace(base.scenario, duration=4.0),
        design=DesignProblem(variables=("fuzzy.output_gain",), lower=(0.0,), upper=(2.0,)))
    fixed = simulate_batch(spec, [1.0, 10.0], fixed_damping=True)
    fuzzy = simulate_batch(spec, [1.0, 10.0])
    assert np.ptp(fixed.damping) == 0.0 and np.ptp(fuzzy.damping) > 0.0
