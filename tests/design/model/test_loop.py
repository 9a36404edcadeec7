"""Closed loop: discretisation, cross-checks against independent integrators, loop features."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest
from scipy.signal import cont2discrete

from fuzzimp.errors import SpecError
from fuzzimp.design.model.loop import (
    PARAMETERS,
    admittance_matrices,
    loop_structure,
    required_substeps,
)
from fuzzimp.design.simulation.metrics import force_metrics
from fuzzimp.design.model.plant import state_space
from fuzzimp.design.model.reference import reference
from fuzzimp.design.simulation.simulate import simulate, simulate_batch
from fuzzimp.design.spec import Spec
from tests.conftest import CROSS_INTEGRATOR_RTOL
from tests.oracles import oracle_torque


def replace(spec: Spec, **sections) -> Spec:
    """``replace(spec, pid={"kp": 1})``: nested dataclasses.replace."""
    return dataclasses.replace(spec, **{name: dataclasses.replace(getattr(spec, name), **values)
                                        for name, values in sections.items()})


@pytest.mark.parametrize(("method", "scipy_method"), [("tustin", "bilinear"), ("backward_euler", "backward_diff")])
@pytest.mark.parametrize("flow", ["position", "speed"])
def test_admittance_discretisation_matches_scipy(method, scipy_method, flow):
    M, B, K, h = 0.01, 3.7, 0.4, 1e-3
    A = np.array([[0.0, 1.0], [-K / M, -B / M]])
    Bin = np.array([[0.0], [1.0 / M]])
    C = np.array([[1.0, 0.0]]) if flow == "position" else np.array([[0.0, 1.0]])
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, Bin, C, np.zeros((1, 1))), h, method=scipy_method)
    ours = admittance_matrices(M, B, K, h, method, flow)
    np.testing.assert_allclose(np.array(ours[0]), Ad, rtol=1e-13)
    np.testing.assert_allclose(np.array(ours[1]), Bd.ravel(), rtol=1e-13)
    np.testing.assert_allclose(np.array(ours[2]), Cd.ravel(), rtol=1e-13, atol=1e-18)
    assert ours[3] == pytest.approx(Dd.item(), rel=1e-13, abs=1e-18)


def test_free_space_loop_equals_python_control_discrete_loop():
    """No contact, no saturation: the rollout is a linear discrete loop; compare with control."""
    base = Spec()
    spec = replace(base, environment={"position": 100.0}, scenario={"kind": "approach_and_press", "duration": 2.0,
                                                                    "approach_speed": 0.05},
                   pid={"output_limit": 1e6})
    r = simulate(spec)
    h = spec.controller.sample_time
    # State-space path (expm-based ZOH): polynomial TFs with poles clustered near z = 1 would
    # lose ~1e-5 to conditioning, more than the tolerance tested here.
    plant = control.sample_system(state_space(spec)[0, 0], h, method="zoh")
    kp, ki, kd, tf = spec.pid.kp, spec.pid.ki, spec.pid.kd, spec.pid.derivative_filter
    z = control.tf([1.0, 0.0], [1.0], h)
    # u_k = kp e + I_k + D_k with I_{k+1} = I_k + h ki e_k and backward-Euler filtered D.
    pid = control.ss(kp + h * ki / (z - 1) + kd * (z - 1) / ((tf + h) * z - tf))
    loop = control.feedback(pid * plant, 1)
    ref = reference(spec).signals[0]
    expected = control.forced_response(loop, r.time, ref).outputs
    # RK4 with h = 1 ms on poles at 2 and 10 rad/s: far below 1e-9 relative.
    np.testing.assert_allclose(r.position, expected, rtol=0, atol=1e-9 * np.max(np.abs(expected)))


@pytest.mark.slow
def test_closed_loop_against_solve_ivp_through_impact():
    spec = replace(Spec(), scenario={"duration": 2.6, "approach_speed": 0.06},
                   controller={"substeps": 8})  # contact at ~1.67 s, impact and press
    got = simulate(spec).torque
    expected = oracle_torque(spec)
    assert expected.max() > 0.03  # the check covers real contact
    np.testing.assert_allclose(got, expected, rtol=0, atol=CROSS_INTEGRATOR_RTOL * expected.max() * 10)


def test_substep_refinement_converges():
    """RK4 error falls ~16x per halving of the substep: a convergence test, not a guess."""
    base = replace(Spec(), environment={"stiffness": 100.0}, scenario={"duration": 3.0, "approach_speed": 0.06})
    runs = {s: simulate(replace(base, controller={"substeps": s})).torque for s in (4, 8, 16, 64)}
    e4 = np.max(np.abs(runs[4] - runs[64]))
    e8 = np.max(np.abs(runs[8] - runs[64]))
    e16 = np.max(np.abs(runs[16] - runs[64]))
    assert e8 < e4 and e16 < e8
    # The contact kink limits RK4 to low order at the touch-down sample; the error is still
    # far below anything a force goal could resolve.
    assert e16 < 1e-5 * np.max(runs[64])


def test_automatic_substeps_and_rejection_of_unstable_choice():
    spec = replace(Spec(), environment={"stiffness_range": (1.0, 1e6)})
    assert required_substeps(spec) >= 40  # sqrt(1e6/0.01) = 1e4 rad/s, h = 1 ms
    with pytest.raises(SpecError, match="controller.substeps"):
        loop_structure(replace(spec, controller={"substeps": 1}))


def test_no_torque_before_contact_and_spring_law_after(spec):
    r = simulate(spec)
    theta_e = spec.environment.position
    free = r.position <= theta_e
    assert np.all(r.torque[free] == 0.0)
    assert np.any(~free)
    np.testing.assert_allclose(r.torque[~free], spec.environment.stiffness * (r.position[~free] - theta_e),
                               rtol=1e-12)
    assert np.all(r.torque >= 0.0)


def test_retract_loses_contact_and_torque_returns_to_zero(spec):
    spec = replace(spec, scenario={"kind": "retract", "duration": 9.0, "retract_time": 6.0})
    r = simulate(spec)
    m = force_metrics(r)
    assert math.isfinite(m.release_time) and 0.0 < m.release_time < 3.0
    assert r.torque[-1] == 0.0 and r.position[-1] < spec.environment.position
    assert np.all(r.torque >= 0.0)


def test_moving_surface_is_followed_in_contact(spec):
    spec = replace(spec, scenario={"kind": "moving_surface", "duration": 8.0, "surface_amplitude": 0.01,
                                   "surface_frequency": 0.5})
    r = simulate(spec)
    late = r.time > 5.0
    assert np.all(r.in_contact[late] == 1.0)  # never loses the curved surface
    surface = r.reference.signals[2]
    corr = np.corrcoef(r.position[late], surface[late])[0, 1]
    assert corr > 0.9  # the tool rides the surface


@pytest.mark.parametrize(("stiffness", "kt"), [(10.0, 0.0), (10.0, 1.0)])
def test_static_force_error_only_with_target_stiffness(step_spec, stiffness, kt):
    # A faster PID integral than the default so the slowest closed-loop pole dies out in 30 s.
    spec = replace(step_spec, impedance={"stiffness": kt, "damping": 0.5}, environment={"stiffness": stiffness},
                   pid={"ki": 150.0}, scenario={"duration": 30.0})
    m = force_metrics(simulate(spec))
    T_d = spec.scenario.desired_torque
    # steady state: T_L - T_d = K_t (θ_r - θ), θ_r = θ_e, θ = θ_e + T_L/K_e  =>  T_L = T_d / (1 + K_t/K_e)
    expected = T_d / (1 + kt / stiffness) - T_d
    assert m.steady_state_error == pytest.approx(expected, abs=1e-5 * T_d)
    if kt == 0.0:
        assert abs(m.steady_state_error) < 1e-5 * T_d
    else:
        assert abs(m.steady_state_error) > 0.05 * T_d


def _free_step(limit: float, antiwindup: str) -> Spec:
    return replace(Spec(), environment={"position": 100.0}, pid={"output_limit": limit, "antiwindup": antiwindup},
                   scenario={"kind": "approach_and_press", "duration": 6.0, "approach_speed": 50.0,
                             "press_depth": -99.5})  # reference jumps to 0.5 rad within 10 ms


def test_saturation_limits_the_command():
    r = simulate(_free_step(3.0, "back_calculation"))
    assert np.max(np.abs(r.command)) <= 3.0 + 1e-12
    assert np.max(np.abs(r.command)) == pytest.approx(3.0)


def test_anti_windup_reduces_overshoot_after_saturation():
    with_aw = simulate(_free_step(3.0, "back_calculation"))
    without = simulate(_free_step(3.0, "none"))
    over_aw = with_aw.position.max() - 0.5
    over_none = without.position.max() - 0.5
    assert over_none > 2 * over_aw
    assert over_none > 0.05


def test_delay_and_force_filter_change_the_response(spec):
    base = simulate(spec)
    delayed = simulate(replace(spec, controller={"delay_samples": 1}))
    first = np.flatnonzero(base.command != 0.0)[0]
    assert np.flatnonzero(delayed.command != 0.0)[0] == first + 1  # one sample later
    assert delayed.command[first + 1] == base.command[first]
    assert not np.allclose(base.torque, delayed.torque)
    filtered = simulate(replace(spec, controller={"force_filter_cutoff": 5.0}))
    k = np.argmax(filtered.torque > 0.01)
    assert filtered.measured_torque[k] < filtered.torque[k]  # the sensor lags
    np.testing.assert_array_equal(base.measured_torque, base.torque)


def test_speed_flow_presses_to_the_desired_torque(spec):
    spec = replace(spec, impedance={"flow": "speed", "stiffness": 0.0, "damping": 1.0},
                   pid={"kp": 50.0, "ki": 300.0, "kd": 0.0}, scenario={"press_depth": 0.05})
    r = simulate(spec)
    assert r.torque[-1] == pytest.approx(spec.scenario.desired_torque, rel=0.02)


def test_batch_equals_single_runs(spec):
    stiffness = [1.0, 7.0, 100.0]
    batch = simulate_batch(spec, stiffness)
    assert batch.torque.shape == (3, reference(spec).time.size)
    for k, ke in enumerate(stiffness):
        single = simulate(spec.with_stiffness(ke))
        np.testing.assert_array_equal(batch.torque[k], single.torque)
    np.testing.assert_array_equal(batch.env_stiffness, stiffness)


def test_parameter_columns_in_batches(spec):
    from fuzzimp.design.model.loop import loop_parameters

    p = np.repeat(loop_parameters(spec)[:, None], 2, axis=1)
    p[PARAMETERS["impedance_damping"], 1] = 1.0
    batch = simulate_batch(spec, parameters=p)
    single = simulate(replace(spec, impedance={"damping": 1.0}))
    np.testing.assert_array_equal(batch.torque[1], single.torque)
    assert not np.allclose(batch.torque[0], batch.torque[1])


def test_gravity_is_held_by_the_integral_with_the_predicted_current():
    """Constant gravity torque T_g: at rest the motor must supply n T_g / K_T amps."""
    spec = replace(Spec(), loads={"gravity_torque": 0.02}, environment={"position": 100.0},
                   scenario={"duration": 30.0, "approach_speed": 1e-9, "press_depth": -100.0})
    r = simulate(spec)
    n, kt = spec.transmission.speed_ratio, spec.motor.torque_constant
    assert r.current[-1] == pytest.approx(n * 0.02 / kt, rel=1e-4)
    assert abs(r.position[-1]) < 1e-5  # the PID integral removes the sag
    assert r.position.min() < -1e-3  # but gravity did pull the arm down first


def test_cosine_gravity_vanishes_at_a_quarter_turn():
    spec = replace(Spec(), loads={"gravity_torque": 0.02, "gravity_mode": "cosine"},
                   environment={"position": 100.0},
                   scenario={"duration": 30.0, "start_position": math.pi / 2, "approach_speed": 1e-9,
                             "press_depth": -100.0})
    r = simulate(spec)
    assert abs(r.current[-1]) < 1e-6


def test_coulomb_friction_costs_the_predicted_current_at_constant_speed():
    speed = 0.2
    base = replace(Spec(), environment={"position": 100.0},
                   scenario={"duration": 20.0, "approach_speed": speed, "press_depth": -90.0})
    smooth = 0.01
    plain = simulate(base)
    rubbing = simulate(replace(base, loads={"coulomb_friction": 0.005, "friction_smoothing": smooth}))
    k = 12_000  # mid-ramp, steady speed
    assert rubbing.speed[k] == pytest.approx(speed, rel=1e-3)
    extra = rubbing.current[k] - plain.current[k]
    expected = 0.005 * math.tanh(speed / smooth) / spec_kt()
    assert extra == pytest.approx(expected, rel=2e-3)


def spec_kt() -> float:
    return Spec().motor.torque_constant


def test_ramp_of_the_desired_torque_is_tracked(step_spec):
    spec = replace(step_spec, impedance={"stiffness": 0.0, "damping": 0.5}, pid={"ki": 150.0},
                   scenario={"kind": "ramp", "ramp_time": 2.0, "duration": 8.0})
    r = simulate(spec)
    desired = r.reference.signals[3]
    assert desired[-1] == spec.scenario.desired_torque and desired[1000] < desired[-1]
    mid = (r.time > 1.0) & (r.time < 2.0)
    assert np.max(np.abs(r.torque[mid] - desired[mid])) < 0.2 * spec.scenario.desired_torque  # lags, follows
    assert np.all(np.diff(r.torque[mid]) > 0)
    assert r.torque[-1] == pytest.approx(spec.scenario.desired_torque, rel=1e-3)


def test_impedance_mode_settles_at_the_spring_series_torque(step_spec):
    """Driven by T_L alone: K_t(θ_r − θ) = T_L = K_e(θ − θ_e), so T_L = K_t K_e/(K_t+K_e)(θ_r − θ_e)."""
    kt, ke, depth = 2.0, 10.0, 0.01
    spec = replace(step_spec, impedance={"mode": "impedance", "stiffness": kt, "damping": 0.5},
                   environment={"stiffness": ke}, pid={"ki": 150.0},
                   scenario={"kind": "approach_and_press", "duration": 30.0, "start_position": 0.09,
                             "press_depth": depth})
    r = simulate(spec)
    assert r.torque[-1] == pytest.approx(kt * ke / (kt + ke) * depth, rel=1e-4)


def test_process_parallel_batch_is_identical_to_serial(spec):
    """On the VM a batch may spread over forked processes (executor.ForkExecutor); a compiled
    batch splits over threads instead (tests/design/simulation/test_native.py)."""
    stiffness = list(np.logspace(0, 2, 10))
    short = replace(spec, scenario={"duration": 2.0}, compute={"backend": "vm"})
    serial = simulate_batch(short, stiffness, workers=1)
    parallel = simulate_batch(short, stiffness, workers=2)
    np.testing.assert_array_equal(serial.torque, parallel.torque)
    np.testing.assert_array_equal(serial.command, parallel.command)
