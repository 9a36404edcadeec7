"""Metrics against analytic second-order answers and python-control's step_info."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest

from fuzzimp.design.simulation.metrics import first_impact_peak, force_metrics, step_info, window_contact_loss
from fuzzimp.design.model.loop import loop_structure
from fuzzimp.design.simulation.simulate import simulate
from tests.oracles import integral_of_absolute_error, oracle_torque


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot_is_analytic(zeta):
    wn = 4.0
    sys = control.tf([wn**2], [1, 2 * zeta * wn, wn**2])
    t = np.linspace(0, 20, 200_001)
    y = control.step_response(sys, t).outputs
    info = step_info(t, y, 1.0)
    expected = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert info.overshoot_pct == pytest.approx(expected, rel=1e-6)
    assert info.peak_time == pytest.approx(math.pi / (wn * math.sqrt(1 - zeta**2)), abs=2e-4)
    assert abs(info.steady_state_error) < 1e-6


@pytest.mark.parametrize("zeta", [0.3, 0.6, 1.2])
def test_agrees_with_python_control_step_info(zeta):
    sys = control.tf([9.0], [1, 6 * zeta, 9.0])
    t = np.linspace(0, 15, 150_001)
    y = control.step_response(sys, t).outputs
    ours = step_info(t, y, 1.0)
    ref = control.step_info(y, t, yfinal=1.0)
    dt = t[1] - t[0]
    assert ours.overshoot_pct == pytest.approx(ref["Overshoot"], abs=1e-6)
    assert ours.rise_time == pytest.approx(ref["RiseTime"], abs=2 * dt)
    assert ours.settling_time == pytest.approx(ref["SettlingTime"], abs=2 * dt)
    assert ours.peak == pytest.approx(ref["Peak"], rel=1e-9)


def test_iae_and_ise_of_an_exponential():
    # y = 1 - exp(-t/τ): IAE = τ, ISE = τ/2
    tau = 0.3
    t = np.linspace(0, 10, 200_001)
    info = step_info(t, 1 - np.exp(-t / tau), 1.0)
    assert info.iae == pytest.approx(tau, rel=1e-6)
    assert info.ise == pytest.approx(tau / 2, rel=1e-6)
    assert info.overshoot_pct == 0.0


def test_unsettled_signal_reports_nan_settling():
    t = np.linspace(0, 1, 1001)
    info = step_info(t, 1 + 0.5 * np.sin(40 * t), 1.0)
    assert math.isnan(info.settling_time)


def test_step_info_rejects_zero_step():
    with pytest.raises(ValueError):
        step_info(np.arange(3.0), np.zeros(3), 0.0)


def test_force_metrics_on_the_default_run_agree_with_the_independent_simulator(spec):
    """Contact instant, window peak and IAE of the default run, measured on the oracle's torque
    (tests/oracles.py: the loop written from the equations, RK4 with the graph's substeps)."""
    r = simulate(spec)
    m = force_metrics(r)
    substeps = loop_structure(spec).substeps
    torque = oracle_torque(spec, integrator="rk4", substeps=substeps)
    h, T_d = spec.controller.sample_time, spec.scenario.desired_torque
    first = int(np.flatnonzero(torque > 0)[0])
    assert m.contact_time == pytest.approx(first * h, abs=1e-12)
    assert m.peak_torque >= torque.max() * (1 - 1e-9)  # the future cannot lower the peak...
    assert m.peak_torque == pytest.approx(torque.max(), rel=1e-9)  # ...and here does not raise it
    assert m.overshoot_pct == pytest.approx(100 * (torque.max() / T_d - 1), rel=1e-9)
    assert m.iae == pytest.approx(integral_of_absolute_error(torque, T_d, h, first), rel=1e-9)
    assert 0 < m.impact_peak <= m.peak_torque
    assert 0 < m.settling_time < spec.scenario.duration
    assert math.isnan(m.release_time)


# --------------------------------------------------------------------------- contact held

# The shipped default design (impedance and PID as `fimp design` found them before the contact
# goal), which bounces on a stiff surface: the fixture of the contact-loss tests below.
BOUNCING_DESIGN = {"impedance.damping": 0.443687389708582, "impedance.mass": 0.0010000338576988375,
                   "impedance.stiffness": 0.03349321175370658, "pid.kp": 140.22635528854815,
                   "pid.kd": 27.1305021083756, "pid.ki": 14.30337605165461}


def bouncing_spec(env_stiffness: float = 100.0, **scenario):
    from fuzzimp.design.optimisation.space import apply_design
    from fuzzimp.design.spec import Spec

    spec = apply_design(Spec(), BOUNCING_DESIGN)
    return dataclasses.replace(spec, environment=dataclasses.replace(spec.environment, stiffness=env_stiffness),
                               scenario=dataclasses.replace(spec.scenario, **scenario))


def test_window_contact_loss_of_a_hand_built_trace():
    """A trace built by hand: contact from 0.2 s, lost on [0.5, 0.53) (position off the surface)
    and on [0.8, 0.82) (past the surface but the force 0: a damped surface the tool retreats
    from), before first contact and after the press nothing counts: 30 + 20 ms."""
    h = 1e-3
    t = np.arange(2000) * h
    in_contact = (t >= 0.2) & ~((t >= 0.5) & (t < 0.53))
    torque = np.where(in_contact & ~((t >= 0.8) & (t < 0.82)), 0.05, 0.0)
    in_phase = (t >= 0.2) & (t < 1.5)
    in_contact_after = in_contact.copy()
    in_contact_after[t >= 1.5] = False  # leaving after the press phase (retract) is not a loss
    loss = window_contact_loss(t, in_contact_after.astype(float), torque, in_phase, 0.2)
    assert loss == pytest.approx(0.050, abs=1e-12)
    assert math.isnan(window_contact_loss(t, np.zeros(t.size), np.zeros(t.size), in_phase, math.nan))


def test_first_impact_peak_is_where_the_force_first_stops_rising():
    T = np.array([0.0, 0.0, 0.0, 0.01, 0.03, 0.05, 0.05, 0.04, 0.0, 0.0, 0.03, 0.06])
    assert first_impact_peak(T, 3) == 6  # a plateau is still the peak: it falls after sample 6
    assert first_impact_peak(np.array([0.0, 0.01, 0.02]), 1) == 2  # never falls: the last sample


def test_contact_loss_of_a_bouncing_press_agrees_with_the_independent_simulator():
    """The bouncing design at K_e = 100: its time out of contact measured on the oracle's torque
    (tests/oracles.py, the loop from the equations, DOP853 to rtol 1e-11) is the metric's, to a
    sample per separation edge (RK4 and DOP853 may put a zero crossing one sample apart)."""
    spec = bouncing_spec(100.0)
    m = force_metrics(simulate(spec))
    h = spec.controller.sample_time
    torque = oracle_torque(spec, duration=4.0)  # the bounces end by 2.5 s (contact at 2.06 s)
    first = int(np.flatnonzero(torque > 0)[0])
    after = torque[first:]
    oracle_loss = np.count_nonzero(after <= 0.0) * h
    edges = np.count_nonzero(np.diff((after > 0).astype(int)) != 0)  # each separation starts and ends
    assert oracle_loss > 0.05 and edges >= 4  # it does bounce, more than once
    assert m.tail_status == "exact"
    assert m.contact_loss_time == pytest.approx(oracle_loss, abs=edges * h + 1e-12)
    # A soft surface holds the same press: no time out of contact over the whole press.
    soft = force_metrics(simulate(bouncing_spec(5.0)))
    assert soft.contact_loss_time == 0.0 and soft.tail_status == "exact"


def test_contact_loss_is_whole_press_not_the_window():
    """A window cut between two bounces (in contact at its end, bounces still to come) has no
    established future: the whole-press time out of contact is undefined (a goal on it fails), not
    the window's smaller count."""
    full = force_metrics(simulate(bouncing_spec(100.0)))
    cut = force_metrics(simulate(bouncing_spec(100.0, duration=2.18)))  # contact at 2.06 s, again at 2.17 s
    assert full.contact_loss_time > 0.1
    assert math.isnan(cut.contact_loss_time) and cut.tail_reason
