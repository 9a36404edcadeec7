"""The independent simulator: the seed's loop written from the equations, not from the graph.

One copy, used by the tests (cross-integrator checks, re-judging designs) and by
``benchmarks/bench_simulation.py`` (the plain-Python peer). Nothing here imports the toolkit's
loop: the plant is eqs. (1)-(6) and (21) as a NumPy right-hand side, the admittance eq. (20)
Tustin-discretised from its textbook formula, the PID written from its difference equations
(filtered derivative, saturation, back-calculation anti-windup), the contact latch from its
definition. Only the reference signals come from the toolkit (``fuzzimp.design.model.reference``).

Scope: fixed damping, force tracking, the position flow, no delay, no force filter, constant or
zero gravity and no Coulomb friction; :func:`oracle_torque` refuses anything else.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from fuzzimp.design.model.reference import reference
from fuzzimp.design.spec import Spec

__all__ = ["oracle_torque", "integral_of_absolute_error"]


def _supported(spec: Spec) -> None:
    unsupported = {
        "fuzzy.enabled": spec.fuzzy.enabled, "impedance.mode": spec.impedance.mode != "force_tracking",
        "impedance.flow": spec.impedance.flow != "position",
        "impedance.discretization": spec.impedance.discretization != "tustin",
        "controller.delay_samples": spec.controller.delay_samples != 0,
        "controller.force_filter_cutoff": spec.controller.force_filter_cutoff != 0,
        "loads.coulomb_friction": spec.loads.coulomb_friction != 0,
        "loads.gravity_torque": spec.loads.gravity_torque != 0,
        "pid.antiwindup": spec.pid.antiwindup != "back_calculation",
    }
    bad = [name for name, yes in unsupported.items() if yes]
    if bad:
        raise ValueError(f"the oracle does not model {', '.join(bad)}")


def oracle_torque(spec: Spec, *, integrator: str = "solve_ivp", substeps: int = 1, rtol: float = 1e-11,
                  method: str = "DOP853", duration: float | None = None) -> np.ndarray:
    """Contact torque T_L at every sample of the spec's scenario, at its nominal K_e.

    Parameters
    ----------
    spec : Spec
    integrator : {"solve_ivp", "rk4"}
        The plant between samples: scipy's ``method`` (DOP853) to ``rtol`` (the accurate oracle),
        or classical RK4 with ``substeps`` steps per sample (the fast peer; the graph's scheme,
        written anew).
    duration : float, optional
        Simulate only this long [s] (the reference is the spec's, truncated).
    """
    _supported(spec)
    m, tr, imp, env, pid = spec.motor, spec.transmission, spec.impedance, spec.environment, spec.pid
    J, B, Kem, KT, R, L, n, C = (m.inertia, m.damping, m.emf_constant, m.torque_constant,
                                 m.resistance, m.inductance, tr.speed_ratio, tr.pwm_gain)
    h = spec.controller.sample_time
    ref = reference(spec)
    N = ref.time.size if duration is None else min(ref.time.size, int(round(duration / h)))

    def contact(theta: float, omega: float, theta_e: float) -> float:
        pen = theta - theta_e  # eq. (21), unilateral, with environment damping, never pulling
        return max(0.0, env.stiffness * pen + env.damping * omega) if pen > 0 else 0.0

    def rhs(_t, x, u, theta_e):
        theta, omega, i = x
        T = contact(theta, omega, theta_e)
        return np.array([omega, (KT * i - B * omega - n * T) / J, (C * u - R * i - Kem * omega / n) / L])

    # Eq. (20), Y(s) = 1/(M s² + B s + K), Tustin: G = (I − h/2 A)⁻¹, Ad = G (I + h/2 A), Bd = G B h.
    Ac = np.array([[0.0, 1.0], [-imp.stiffness / imp.mass, -imp.damping / imp.mass]])
    G = np.linalg.inv(np.eye(2) - h / 2 * Ac)
    Ad, Bd = G @ (np.eye(2) + h / 2 * Ac), G @ np.array([0.0, 1.0 / imp.mass]) * h
    Cd, Dd = G[0], 0.5 * Bd[0]
    x = np.array([ref.start_position, 0.0, 0.0])
    w = np.zeros(2)
    integ = deriv = e_prev = 0.0
    engaged = 1.0 if ref.start_engaged else 0.0
    torque = np.zeros(N)
    dt = h / substeps
    for k in range(N):
        th_r, _, th_e, T_d = ref.signals[:, k]
        T = contact(x[0], x[1], th_e)
        torque[k] = T
        if T > spec.controller.contact_threshold:
            engaged = 1.0
        ef = T - engaged * T_d
        corr = Cd @ w + Dd * ef
        w = Ad @ w + Bd * ef
        e = th_r - corr - x[0]
        deriv = (pid.derivative_filter * deriv + pid.kd * (e - e_prev)) / (pid.derivative_filter + h)
        raw = pid.kp * e + integ + deriv
        u = min(max(raw, -pid.output_limit), pid.output_limit)
        integ += h * pid.ki * e + h / pid.tracking_time * (u - raw)
        e_prev = e
        if integrator == "rk4":
            for _ in range(substeps):
                k1 = rhs(0, x, u, th_e)
                k2 = rhs(0, x + dt / 2 * k1, u, th_e)
                k3 = rhs(0, x + dt / 2 * k2, u, th_e)
                k4 = rhs(0, x + dt * k3, u, th_e)
                x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        elif integrator == "solve_ivp":
            x = solve_ivp(rhs, (0, h), x, args=(u, th_e), rtol=rtol, atol=1e-14, method=method).y[:, -1]
        else:
            raise ValueError(f"integrator = {integrator!r}: expected 'solve_ivp' or 'rk4'")
    return torque


def integral_of_absolute_error(torque: np.ndarray, target: float, h: float, start: int) -> float:
    """∫|T − T_d| dt over samples ``start:`` by the trapezoid rule (the goal's definition)."""
    e = np.abs(torque[start:] - target)
    return float(h * (e.sum() - 0.5 * (e[0] + e[-1]))) if e.size > 1 else 0.0

