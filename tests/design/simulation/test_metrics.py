"""Metrics against analytic second-order answers and python-control's step_info."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from fuzzimp.design.simulation.metrics import force_metrics, step_info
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
