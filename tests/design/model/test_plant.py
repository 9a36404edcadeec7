"""The three views of the axis model agree: transfer function, state space, CasADi ODE."""

from __future__ import annotations

import dataclasses

import casadi as ca
import control
import numpy as np
import pytest

from fuzzimp.design.model.plant import plant_ode, plant_parameters, state_space, transfer_functions
from fuzzimp.design.spec import Motor, Spec, Transmission
from tests.conftest import MODEL_RTOL

FREQUENCIES = np.logspace(-2, 3, 41)  # [rad/s]


def _variants():
    base = Spec()
    yield base
    yield dataclasses.replace(base, transmission=Transmission(speed_ratio=0.2, pwm_gain=12.0))
    yield dataclasses.replace(base, motor=Motor(inertia=2e-4, damping=1e-3, emf_constant=0.05,
                                                torque_constant=0.05, resistance=0.8, inductance=1e-3),
                              transmission=Transmission(speed_ratio=3.0, pwm_gain=24.0))


def _casadi_linearisation(spec: Spec):
    ode = plant_ode()
    x, u, t = ca.SX.sym("x", 3), ca.SX.sym("u"), ca.SX.sym("t")
    f = ode(x, u, t, plant_parameters(spec))
    jac = ca.Function("linearise", [x, u, t], [ca.jacobian(f, x), ca.jacobian(f, ca.vertcat(u, t))])
    A, B = jac(np.zeros(3), 0.0, 0.0)
    return np.array(A), np.array(B)


def test_seed_speed_transfer_function_matches_the_known_dc_motor():
    # J=0.01, b=0.1, K=0.01, R=1, L=0.5: the classic K / ((Js+b)(Ls+R) + K^2).
    tf = transfer_functions(Spec()).speed_tf
    np.testing.assert_allclose(tf.num[0][0], [0.01], rtol=1e-15)
    np.testing.assert_allclose(tf.den[0][0], [0.005, 0.06, 0.1001], rtol=1e-15)


@pytest.mark.parametrize("spec", list(_variants()), ids=["seed", "reduction", "fast-motor"])
def test_casadi_ode_linearisation_equals_state_space(spec):
    A, B = _casadi_linearisation(spec)
    ss = state_space(spec)
    np.testing.assert_allclose(A, ss.A, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(B, ss.B, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("spec", list(_variants()), ids=["seed", "reduction", "fast-motor"])
def test_frequency_responses_agree(spec):
    model = transfer_functions(spec)
    ss = state_space(spec)
    A, B = _casadi_linearisation(spec)
    n = spec.transmission.speed_ratio
    for w in FREQUENCIES:
        s = 1j * w
        resolvent = np.linalg.solve(s * np.eye(3) - A, B)  # from the CasADi graph
        theta_u, theta_t = resolvent[0, 0], resolvent[0, 1]
        omega_n_u = resolvent[1, 0] / n
        for tf_value, other in (
            (model.position_tf(s), theta_u),
            (model.speed_tf(s), omega_n_u),
            (model.load_tf(s), theta_t),
            (model.position_tf(s), ss(s)[0, 0]),
            (model.speed_tf(s), ss(s)[1, 0]),
        ):
            assert abs(tf_value - other) <= MODEL_RTOL * abs(tf_value)


@pytest.mark.parametrize("spec", list(_variants())[:2], ids=["seed", "reduction"])
def test_step_responses_agree(spec):
    """CasADi ODE integrated by CVODES vs python-control's exact step of the TF."""
    t = np.linspace(0.0, 3.0, 61)
    model = transfer_functions(spec)
    expected = control.forced_response(model.speed_tf, t, np.ones_like(t)).outputs
    ode = plant_ode()
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u")
    dae = {"x": x, "p": u, "ode": ode(x, u, 0.0, plant_parameters(spec))}
    sim = ca.integrator("sim", "cvodes", dae, 0.0, t[1:], {"abstol": 1e-16, "reltol": 1e-13})
    X = np.array(sim(x0=np.zeros(3), p=1.0)["xf"])
    got = np.concatenate([[0.0], X[1] / spec.transmission.speed_ratio])
    np.testing.assert_allclose(got, expected, rtol=0, atol=MODEL_RTOL * np.max(np.abs(expected)))
    ss_step = control.forced_response(state_space(spec)[1, 0], t, np.ones_like(t)).outputs
    np.testing.assert_allclose(ss_step, expected, rtol=0, atol=MODEL_RTOL * np.max(np.abs(expected)))


def test_seed_equation_14_as_printed_is_not_the_model():
    """The printed eq. (14) multiplies the back-emf term into the denominator; ours adds it."""
    spec = Spec()
    m = spec.motor
    s = 1j * 3.0
    printed = m.torque_constant / ((m.inertia * s**2 + m.damping * s) * (m.resistance + m.inductance * s)
                                   * (m.torque_constant * m.emf_constant * s))
    ours = transfer_functions(spec).position_tf(s)
    assert abs(printed - ours) > 0.5 * abs(ours)


def test_load_torque_enters_with_n_squared_and_the_armature_impedance():
    spec = dataclasses.replace(Spec(), transmission=Transmission(speed_ratio=2.0))
    model = transfer_functions(spec)
    s = 0.7j
    ratio = model.load_tf(s) / model.position_tf(s)
    m = spec.motor
    expected = -(2.0**2) * (m.resistance + m.inductance * s) / (2.0 * m.torque_constant)
    assert abs(ratio - expected) < 1e-12 * abs(expected)
