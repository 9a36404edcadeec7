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


# --------------------------------------------------------------------------- the gearbox
# Independent oracle: the motor-shaft balance written here from first principles, in motor
# coordinates (θ_n, ω_n, i), and solved by the resolvent (s I - A)^-1 B and by solve_ivp.
#   J_eq ω̇_n = K_T i - b_eq ω_n - n T,   L i̇ = C U - R i - K_em ω_n,   θ = n θ_n
# with J_eq = J_m + n² J_link, b_eq = b_m + n² b_link (physical), or the seed's eq. (6) as printed,
#   T_em / n = J θ̈_n + B θ̇_n + T  =>  J ω̇_n = K_T i / n - B ω_n - T.

HARMONIC = Motor(inertia=3.3e-5, damping=2e-5, emf_constant=0.045, torque_constant=0.045, resistance=1.2,
                 inductance=1.0e-3)  # a small BLDC behind a 100:1 reduction


def _motor_side(spec: Spec):
    """(A, B, C) of the motor-side model above: inputs (U_c, T), outputs (θ, ω_n)."""
    m, t = spec.motor, spec.transmission
    n = t.speed_ratio
    if t.convention == "seed":
        J, b, kt = m.inertia, m.damping, m.torque_constant / n
        load = -1.0
    else:
        J, b, kt = m.inertia + n * n * t.link_inertia, m.damping + n * n * t.link_damping, m.torque_constant
        load = -n
    A = np.array([[0.0, 1.0, 0.0], [0.0, -b / J, kt / J], [0.0, -m.emf_constant / m.inductance,
                                                           -m.resistance / m.inductance]])
    B = np.array([[0.0, 0.0], [0.0, load / J], [t.pwm_gain / m.inductance, 0.0]])
    C = np.array([[n, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return A, B, C


def _gearbox_specs():
    for n in (0.01, 1.0):
        for convention, link in (("physical", (0.0, 0.0)), ("physical", (0.02, 0.05)), ("seed", (0.0, 0.0))):
            yield dataclasses.replace(Spec(), motor=HARMONIC, transmission=Transmission(
                speed_ratio=n, pwm_gain=24.0, convention=convention, link_inertia=link[0], link_damping=link[1]))


@pytest.mark.parametrize("spec", list(_gearbox_specs()),
                         ids=lambda s: f"n={s.transmission.speed_ratio:g}-{s.transmission.convention}"
                                       f"-link={s.transmission.link_inertia:g}")
def test_gearbox_frequency_responses_equal_the_motor_shaft_balance(spec):
    A, B, C = _motor_side(spec)
    model = transfer_functions(spec)
    for w in FREQUENCIES:
        s = 1j * w
        G = C @ np.linalg.solve(s * np.eye(3) - A, B)  # [[θ/U, θ/T], [ω_n/U, ω_n/T]]
        assert abs(complex(model.speed_tf(s)) - G[1, 0]) <= 1e-9 * abs(G[1, 0])
        assert abs(complex(model.position_tf(s)) - G[0, 0]) <= 1e-9 * abs(G[0, 0])
        assert abs(complex(model.load_tf(s)) - G[0, 1]) <= 1e-9 * abs(G[0, 1])


@pytest.mark.parametrize("spec", list(_gearbox_specs())[::2],
                         ids=lambda s: f"n={s.transmission.speed_ratio:g}-{s.transmission.convention}")
def test_gearbox_step_response_of_the_casadi_ode_equals_the_motor_shaft_balance(spec):
    from scipy.integrate import solve_ivp

    A, B, C = _motor_side(spec)
    u, torque = 1.0, 2e-3 / spec.transmission.speed_ratio * 0.01  # a small load at the output
    f = plant_ode()
    p = plant_parameters(spec)
    t_end = 0.2
    times = np.linspace(0.0, t_end, 41)
    fimp = solve_ivp(lambda t, x: np.array(f(x, u, torque, p)).ravel(), (0, t_end), np.zeros(3), t_eval=times,
                     rtol=1e-11, atol=1e-13, method="LSODA")
    oracle = solve_ivp(lambda t, x: A @ x + B @ np.array([u, torque]), (0, t_end), np.zeros(3), t_eval=times,
                       rtol=1e-11, atol=1e-13, method="LSODA")
    n = spec.transmission.speed_ratio
    omega_n = fimp.y[1] / n  # the ODE is in output coordinates: ω = n ω_n
    np.testing.assert_allclose(omega_n, oracle.y[1], rtol=0, atol=1e-7 * np.abs(oracle.y[1]).max())
    np.testing.assert_allclose(fimp.y[0], n * oracle.y[0], rtol=0, atol=1e-7 * np.abs(n * oracle.y[0]).max())
    assert np.abs(oracle.y[1]).max() > 1.0  # the motor did turn


def test_the_conventions_differ_behind_a_reduction_and_agree_without_one():
    def tf(n, convention):
        spec = dataclasses.replace(Spec(), motor=HARMONIC, transmission=Transmission(
            speed_ratio=n, pwm_gain=24.0, convention=convention))
        return transfer_functions(spec).speed_tf, plant_parameters(spec)

    n = 0.01
    (seed, _), (physical, _) = tf(n, "seed"), tf(n, "physical")
    assert not np.allclose(seed.den[0][0], physical.den[0][0])
    # the seed's eq. (6) is the physical model of a rotor with n J and n b: 1 % of them behind 100:1
    shrunk = dataclasses.replace(Spec(), motor=dataclasses.replace(HARMONIC, inertia=n * HARMONIC.inertia,
                                                                   damping=n * HARMONIC.damping),
                                 transmission=Transmission(speed_ratio=n, pwm_gain=24.0))
    for w in FREQUENCIES:
        assert abs(complex(seed(1j * w)) - complex(transfer_functions(shrunk).speed_tf(1j * w))) <= \
            1e-12 * abs(complex(seed(1j * w)))
    (_, p1), (_, q1) = tf(1.0, "seed"), tf(1.0, "physical")
    np.testing.assert_array_equal(p1, q1)  # n = 1: one model, bit for bit
    np.testing.assert_array_equal(plant_parameters(Spec()), plant_parameters(
        dataclasses.replace(Spec(), transmission=Transmission(convention="seed"))))  # the default spec unchanged


def test_link_terms_under_the_seed_convention_are_refused():
    from fuzzimp.errors import SpecError

    with pytest.raises(SpecError, match="transmission.convention"):
        Transmission(convention="seed", link_inertia=0.1)
    with pytest.raises(SpecError, match="transmission.convention"):
        Transmission(convention="gearbox")
    with pytest.raises(SpecError, match="link_damping"):
        Transmission(link_damping=-1.0)
