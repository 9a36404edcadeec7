"""The whole press: closed-form futures against long simulations, closed forms and failure cases.

Oracles: the same loop simulated ten times longer than its slowest time constant (no tail
involved: ``tails=False``), the static force balance of an admittance with target stiffness
(closed form), and direct enumeration of the linear recurrence far past the point where the
Lyapunov bound stopped it.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fuzzimp.design.model.loop import STATE_NAMES, loop_parameters, loop_structure
from fuzzimp.design.simulation.metrics import SETTLING_BAND, force_metrics, step_info
from fuzzimp.design.model.reference import reference
from fuzzimp.design.simulation.simulate import simulate, simulate_batch
from fuzzimp.design.spec import Spec, spec_from_mapping
from fuzzimp.design.simulation.tail import equilibrium_operating_point, equilibrium_torque_function

SPECS = Path(__file__).resolve().parents[3] / "specs"
LONG_RTOL = 1e-6  # the bar: closed form vs a long simulation
LONG_FACTOR = 10  # long runs last this many slowest time constants past the window


def replace(spec: Spec, **sections) -> Spec:
    return dataclasses.replace(spec, **{k: dataclasses.replace(getattr(spec, k), **v) for k, v in sections.items()})


def shipped(name: str) -> Spec:
    record = json.loads((SPECS / name).read_text())
    return spec_from_mapping(record["spec"])


def _long(spec: Spec, stiffness: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """The same run simulated LONG_FACTOR slowest time constants past the window (no tail)."""
    h = spec.controller.sample_time
    duration = math.ceil((spec.scenario.duration + LONG_FACTOR * tau) / h) * h  # whole samples
    long_spec = replace(spec, scenario={"duration": duration})
    r = simulate_batch(long_spec, [stiffness], tails=False).run(0)
    return r.time, r.torque


def _slowest_time_constant(tail) -> float:
    rho = float(np.max(np.abs(np.linalg.eigvals(tail.A))))
    return -tail.sample_time / math.log(rho)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["default.design.json", "fuzzy.design.json"])
@pytest.mark.parametrize("stiffness", [1.0, 100.0])
def test_final_value_settling_and_peak_equal_a_long_simulation(name, stiffness):
    spec = shipped(name)
    r = simulate_batch(spec, [stiffness]).run(0)
    m = force_metrics(r)
    tau = _slowest_time_constant(r.tails[0])
    assert tau > 1.0  # a slow mode really is left at the end of the window
    t, torque = _long(spec, stiffness, tau)
    T_d = spec.scenario.desired_torque
    # final value: the long run has converged to within e^-10 of its slowest mode
    assert m.final_torque == pytest.approx(torque[-1], rel=LONG_RTOL)
    # settling over the long run, measured independently from its samples
    band = SETTLING_BAND * T_d
    phase = t >= m.contact_time
    outside = np.flatnonzero(np.abs(torque[phase] - T_d) > band)
    long_settling = (t[phase][outside[-1]] + (t[1] - t[0]) - m.contact_time) if outside.size else 0.0
    assert m.settling_time == pytest.approx(long_settling, abs=1e-9)
    assert m.peak_torque == pytest.approx(torque.max(), rel=1e-9)
    # the window's last sample is not the steady state: the slow mode is still moving it
    assert abs(m.window_error - m.steady_state_error) > 1e-5


def test_static_force_error_is_the_closed_form_without_waiting_for_it():
    """Force step on the surface with target stiffness K_t: T* = T_d / (1 + K_t/K_e) (force balance
    K_t (θ_r − θ) = T − T_d with θ_r = θ_e, θ = θ_e + T/K_e). The window is 2 s, far shorter than
    the slow mode: the window mean is far off, the final value is exact."""
    base = Spec()
    for kt, ke in ((0.5, 10.0), (0.02, 1.0), (0.0, 3.0)):
        spec = replace(base, impedance={"stiffness": kt, "damping": 0.5}, environment={"stiffness": ke},
                       scenario={"kind": "step", "duration": 2.0, "step_time": 0.1})
        m = force_metrics(simulate(spec))
        T_d = spec.scenario.desired_torque
        expected = T_d / (1.0 + kt / ke) - T_d
        assert m.steady_state_error == pytest.approx(expected, abs=1e-12 * T_d)
        assert m.tail_status == "exact"


def test_equilibrium_torque_function_is_the_tails_final_value():
    spec = shipped("default.design.json")
    for kind in ("approach_and_press", "step", "ramp"):
        s = replace(spec, scenario={"kind": kind})
        r_end = reference(s).signals[:, -1]
        f = equilibrium_torque_function(loop_structure(s))
        x = equilibrium_operating_point(r_end, len(STATE_NAMES))
        algebraic = float(f(x, r_end, loop_parameters(s)))
        assert algebraic == pytest.approx(force_metrics(simulate(s)).final_torque, rel=1e-12)


def test_enumeration_far_past_the_certificate_never_contradicts_it():
    """After certified_time the Lyapunov bound claims the force stays inside the band and below
    the reported peak: check it on 400 s of the linear recurrence itself."""
    spec = shipped("default.design.json")
    r = simulate_batch(spec, [1.0]).run(0)
    m = force_metrics(r)
    tail = r.tails[0]
    n = int(round((m.certified_time + 400.0 - tail.start_time) / tail.sample_time))
    y = tail.predict(n)[:, 0]
    times = tail.start_time + np.arange(n) * tail.sample_time
    later = times >= m.certified_time
    T_d = spec.scenario.desired_torque
    assert np.all(np.abs(y[later] - T_d) <= SETTLING_BAND * T_d)
    assert y.max() <= m.peak_torque * (1 + 1e-12)


def test_a_moving_surface_has_no_modelled_future_and_its_goals_are_undefined():
    spec = replace(Spec(), scenario={"kind": "moving_surface", "duration": 8.0})
    m = force_metrics(simulate(spec))
    assert math.isnan(m.steady_state_error) and math.isnan(m.settling_time) and math.isnan(m.peak_torque)
    assert "surface_position" in m.tail_reason and "still moves" in m.tail_reason
    assert math.isfinite(m.iae)  # transient measures of the window remain


def test_a_retract_is_a_finite_press_judged_when_it_ends():
    spec = replace(Spec(), scenario={"kind": "retract", "duration": 9.0, "retract_time": 6.0})
    r = simulate(spec)
    m = force_metrics(r)
    assert m.tail_status == "finite press"
    press = (r.time >= m.contact_time) & (r.time < 6.0)
    assert m.steady_state_error == pytest.approx(r.torque[press][-1] - spec.scenario.desired_torque, rel=1e-12)


def test_an_unstable_loop_never_settles():
    spec = replace(Spec(), pid={"kp": 2000.0}, impedance={"damping": 2.0}, environment={"stiffness": 1.0},
                   scenario={"kind": "step", "duration": 3.0})
    m = force_metrics(simulate(spec))
    assert math.isnan(m.steady_state_error) and math.isnan(m.settling_time)
    assert m.tail_reason  # says why: saturation, loss of contact or no Lyapunov bound


def test_a_run_still_out_of_contact_at_the_end_has_undefined_goals():
    spec = replace(Spec(), scenario={"duration": 1.0})  # the approach reaches the surface at ~2 s
    m = force_metrics(simulate(spec))
    assert math.isnan(m.steady_state_error)
    assert m.tail_reason == "no press phase with a non-zero target"


def test_the_window_mean_passes_where_the_true_steady_state_fails():
    """K_t = 0.04 and a slow PID zero at K_e = 1: the 10 s window's last-10 % mean is 4.9e-4 N m,
    the final value 1.15e-3 N m (goal 1e-3), and the force never settles into ±2 %."""
    spec = replace(Spec(), impedance={"damping": 1.5, "stiffness": 0.04}, pid={"ki": 16.0},
                   environment={"stiffness": 1.0})
    r = simulate(spec)
    m = force_metrics(r)
    press = r.time >= m.contact_time
    torque = r.torque[press]
    window_mean = np.mean(torque[-int(math.ceil(0.1 * torque.size)):]) - spec.scenario.desired_torque
    assert abs(window_mean) < spec.goals.steady_state_error < abs(m.steady_state_error)
    assert math.isnan(m.settling_time)  # T* is outside the band
    info = step_info(r.time[press], torque, spec.scenario.desired_torque)
    assert math.isfinite(info.settling_time)  # the window alone would call it settled


def test_the_futures_time_out_of_contact_is_the_simulated_samples_without_force():
    """A hand-built future: two states decaying at 0.5 per sample towards T* = 0.05 N m, in
    contact and unsaturated, after three simulated samples of which two had no contact force
    (the padding or a witness continuation): 2 T_s out of contact, and nothing predicted adds
    to it. A predicted loss of contact makes the future, and with it the time, undefined."""
    from fuzzimp.design.simulation.tail import Tail

    h = 1e-3
    tail = Tail(reason="", status="exact", start_time=1.0, sample_time=h,
                observed_time=np.array([0.997, 0.998, 0.999]), observed_torque=np.array([0.0, 0.02, 0.0]),
                A=0.5 * np.eye(2), deviation=np.array([0.01, 0.0]),
                C=np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), equilibrium=np.array([0.05, 0.12, 0.0]),
                equilibrium_state=np.zeros(3), surface_position=0.1, command_limit=24.0)
    future = tail.analyse(0.05, 0.001)
    assert future.valid and future.contact_loss == pytest.approx(2 * h, abs=1e-15)
    leaving = dataclasses.replace(tail, deviation=np.array([-0.06, 0.0]))  # T = 0.05 - 0.06 < 0: off the part
    gone = leaving.analyse(0.05, 0.001)
    assert not gone.valid and "loss of contact" in gone.reason and math.isnan(gone.contact_loss)
