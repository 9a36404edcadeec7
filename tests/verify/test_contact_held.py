"""The contact-held goal (``goals.max_contact_loss``) judged in the sweep, the Monte Carlo and the
worst-case search, against counts made apart from the metric.

The fixture is the default design as shipped before the goal (impedance and PID from `fimp
design`), which keeps contact on a soft surface and bounces on a hard one (from K_e ≈ 16 N m/rad
on the nominal plant). Each judged value is re-derived from the simulated torque alone: the
samples without contact force after the first one with it, times T_s (the whole press: every
run here is in contact at the end of its window with a valid tail, so nothing is added after it).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fuzzimp.design.optimisation.adversarial import SearchBox, surrogate_of, worst_case_search
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.requirements import PlantCase, case_columns, goal, plant_draws, stiffness_grid
from fuzzimp.design.simulation.simulate import simulate_batch
from fuzzimp.design.spec import Spec
from fuzzimp.verify.checks import check_monte_carlo, check_response_sweep

BOUNCING_DESIGN = {"impedance.damping": 0.443687389708582, "impedance.mass": 0.0010000338576988375,
                   "impedance.stiffness": 0.03349321175370658, "pid.kp": 140.22635528854815,
                   "pid.kd": 27.1305021083756, "pid.ki": 14.30337605165461}
GOAL = goal("max_contact_loss")


def design_spec(stiffness_range: tuple[float, float], **verify) -> Spec:
    spec = apply_design(Spec(), BOUNCING_DESIGN)
    return dataclasses.replace(  # a polishing user's limit: the tool never leaves the part
        spec, environment=dataclasses.replace(spec.environment, stiffness_range=stiffness_range),
        verify=dataclasses.replace(spec.verify, **verify), goals=dataclasses.replace(spec.goals, max_contact_loss=0.0))


def counted_loss(spec: Spec, cases: list[PlantCase]) -> np.ndarray:
    """Seconds with T_L <= 0 after the first sample with T_L > 0, from the torque alone."""
    P, Q = case_columns(spec, cases)
    torque = simulate_batch(spec, parameters=P, law_parameters=Q, tails=False).torque
    h = spec.controller.sample_time
    out = []
    for T in np.atleast_2d(torque):
        first = int(np.flatnonzero(T > 0)[0])
        out.append(np.count_nonzero(T[first:] <= 0.0) * h)
    return np.array(out)


def test_the_sweep_fails_a_bouncing_design_and_passes_a_press_that_holds():
    hard = design_spec((1.0, 100.0))
    grid = stiffness_grid(hard, 5)  # 1, 3.16, 10, 31.6, 100
    checks, _ = check_response_sweep(hard, grid)
    check = next(c for c in checks if c.name == "sweep_max_contact_loss")
    expected = counted_loss(hard, [PlantCase(float(k)) for k in grid])
    assert expected[-1] > 0.1 and expected[0] == 0.0  # it bounces at K_e = 100, holds at 1
    assert not check.passed and check.limit == 0.0
    assert check.value == pytest.approx(expected.max(), abs=1e-9)
    np.testing.assert_allclose(check.evidence["values"], expected, atol=1e-9)
    soft = design_spec((1.0, 10.0))
    checks, _ = check_response_sweep(soft, stiffness_grid(soft, 3))
    held = next(c for c in checks if c.name == "sweep_max_contact_loss")
    assert held.passed and held.value == 0.0


def test_the_monte_carlo_fails_the_draws_that_bounce():
    spec = design_spec((1.0, 100.0), monte_carlo_samples=8)
    check = check_monte_carlo(spec)
    draws = plant_draws(spec, np.random.default_rng(spec.verify.seed), 8)
    expected = counted_loss(spec, draws)
    values = np.asarray(check.evidence["values"]["max_contact_loss"])
    np.testing.assert_allclose(values, expected, atol=1e-9)
    assert 0 < np.count_nonzero(expected > 0) < 8  # some draws bounce, some hold
    assert check.evidence["pass_rates"]["max_contact_loss"] == pytest.approx(np.mean(expected == 0.0))
    assert not check.passed


def test_the_search_climbs_from_a_held_press_to_a_bounce():
    """From a soft surface (in contact throughout) the search's surrogate, the dip of the force
    after the impact, leads it to a stiffness where the press bounces; the judged worst is
    re-derived from that case's torque alone. On a range that holds, it finds nothing."""
    spec = design_spec((1.0, 100.0))
    start = PlantCase(8.0, origin="test")
    assert counted_loss(spec, [start])[0] == 0.0
    result = worst_case_search(spec, {"max_contact_loss": [start]})["max_contact_loss"]
    assert result.value > 0.0
    assert result.value == pytest.approx(counted_loss(spec, [result.worst])[0], abs=1e-9)
    soft = design_spec((1.0, 10.0))
    held = worst_case_search(soft, {"max_contact_loss": [PlantCase(3.0, origin="test")]})["max_contact_loss"]
    assert held.value == 0.0
    assert counted_loss(soft, [held.worst])[0] == 0.0


def test_an_unknown_goal_has_no_surrogate():
    with pytest.raises(KeyError, match="no_such_surrogate"):
        surrogate_of(dataclasses.replace(goal("iae"), surrogate="no_such_surrogate"))


def test_a_goal_without_a_surrogate_is_an_import_error():
    """A goal added to requirements.GOALS without a surrogate stops the search module at import
    instead of being climbed as another goal."""
    import subprocess
    import sys

    code = ("import dataclasses\n"
            "import fuzzimp.design.requirements as r\n"
            "r.GOALS = r.GOALS[:-1] + (dataclasses.replace(r.GOALS[-1], surrogate='unsearched'),)\n"
            "import fuzzimp.design.optimisation.adversarial\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode != 0
    assert "ImportError" in run.stderr and "unsearched" in run.stderr


def test_a_zero_limit_climb_is_scaled_by_one_sample():
    from fuzzimp.design.optimisation.adversarial import _climb_scale, _Loop

    spec = design_spec((1.0, 100.0))
    assert _climb_scale(GOAL, _Loop(spec)) == spec.controller.sample_time
    assert SearchBox.of(spec).size == 6  # K_e and the five plant factors
    assert _climb_scale(goal("iae"), _Loop(spec)) == spec.goals.iae  # a positive limit scales its own climb
