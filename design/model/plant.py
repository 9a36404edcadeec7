r"""Axis model: BLDC motor + linear driver, eqs. (1)-(6) and (15) of the seed.

Derivation (the seed's eqs. 14 and 16 are wrong; this is the corrected form)
---------------------------------------------------------------------------
With motor-shaft angle θ_n, output angle θ = n θ_n (eq. 4), and the torque balance of eq. (6),
whose loads T = T_L + T_g + T_f act beside the inertia J and damping B:

.. math::

    U_a = R i + L \dot i + K_{em}\dot θ_n          \quad(1, 3)
    \qquad T_{em} = K_T i                           \quad(2)
    \qquad T_{em}/n = J \ddot θ_n + B \dot θ_n + T \quad(6)
    \qquad U_a = C_{PWM} U_c                        \quad(15)

Laplace-transforming and eliminating i(s):

.. math::

    θ(s) = \frac{n K_T C_{PWM} U_c(s) - n^2 (R + L s) T(s)}
                {s\,[\,n (J s + B)(L s + R) + K_T K_{em}\,]}

The seed's eq. (14) writes the denominator as the *product* n²(Js²+Bs)(R+Ls)(K_T k_em s) where
the back-emf term must be *added*, and its numerator has minus signs inside
(n²T_L − n²T_g − n²T_f) where all loads add; eq. (16) repeats both slips and adds a stray
"(s)" on K_T. With n = 1 and the seed's numbers (J=0.01, B=0.1, K=0.01, R=1, L=0.5) the speed
transfer function is the familiar 0.01 / (0.005 s² + 0.06 s + 0.1001).

State-space form, states x = [θ, ω = θ̇, i] in output coordinates:

.. math::

    \dot θ = ω, \quad
    \dot ω = (K_T i - B ω - n T)/J, \quad
    \dot i = (C_{PWM} U_c - R i - K_{em} ω / n)/L

Motor-side speed is ω_n = ω/n. Everything numeric in the toolkit (simulation, optimisation,
verification) uses :func:`plant_ode`; :func:`transfer_functions` and :func:`state_space` are
the linear views of the same equations, tested to agree with it.

The gearbox (``transmission.convention``)
-----------------------------------------
Eq. (6) as the seed prints it, T_em/n = J θ̈_n + B θ̇_n + T, multiplies the *output* torque
balance with the *motor's* acceleration: its motor-side inertia is n J. For n = 1 that is
harmless; for a 100:1 reduction (n = 0.01) it models the axis with 1 % of its rotor inertia.
The physical balance on the motor shaft, with the link's inertia J_l and damping b_l at the
output and the loads T reflected through the reduction (output torque = motor torque / n,
so a load T at the output is n T at the motor), is

.. math::

    J_{eq} \ddot θ_n + b_{eq} \dot θ_n = K_T i - n T, \qquad
    J_{eq} = J_m + n^2 J_l, \quad b_{eq} = b_m + n^2 (b_l + b_{visc})

which in output coordinates (θ̈_n = ω̇/n) is ω̇ = (n K_T i − b_eq ω − n² T)/J_eq: the equations
above with J = J_eq/n and B = b_eq/n. So both conventions share :func:`plant_ode`, differing
only in the J and B they are given (:func:`_coefficients`), and

.. math::

    \frac{ω_n}{U_c} = \frac{K_T C_{PWM}}{(J_{eq} s + b_{eq})(L s + R) + K_T K_{em}}

``"physical"`` is the default; ``"seed"`` reproduces eq. (6) exactly. With n = 1 and no link
terms they coincide (the seed's textbook motor and the default spec are unchanged). Viscous
friction of ``[loads]`` acts at the output shaft (reflected by n²) under ``"physical"``; under
``"seed"`` it adds to B as given. The ``[uncertainty]`` inertia and damping tolerances scale the
equation's J and B, i.e. the whole reflected inertia and damping.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from fuzzimp.design.spec import Loads, Motor, Spec, Transmission

if TYPE_CHECKING:  # imported where used: python-control (and scipy.signal) cost a second to import
    import control

__all__ = [
    "PLANT_STATES",
    "PlantModel",
    "transfer_functions",
    "state_matrices",
    "state_space",
    "plant_ode",
    "load_torque",
    "contact_torque",
    "equation_inertia",
    "plant_parameters",
]

PLANT_STATES = ("position", "speed", "current")  # θ [rad], ω [rad/s], i [A]


@dataclass(frozen=True, slots=True)
class PlantModel:
    """Linear plant from PWM command U_c, as python-control objects.

    Attributes
    ----------
    speed_tf : control.TransferFunction
        U_c -> motor-side speed ω_n [rad/s per command unit].
    position_tf : control.TransferFunction
        U_c -> output position θ [rad per command unit].
    load_tf : control.TransferFunction
        Output-side load torque T -> θ [rad/(N m)].
    """

    speed_tf: control.TransferFunction
    position_tf: control.TransferFunction
    load_tf: control.TransferFunction


def _coefficients(motor: Motor, transmission: Transmission, loads: Loads):
    """(J, B, K_em, K_T, R, L, n, C_PWM) of the equations above, J and B in the seed's eq. (6) form.

    Physical convention: J = J_eq / n, B = b_eq / n (module docstring), so one set of equations
    serves both conventions; seed convention: the motor's J and b (plus viscous friction) as given.
    """
    n = transmission.speed_ratio
    if transmission.convention == "seed":
        J, B = motor.inertia, motor.damping + loads.viscous_friction
    else:
        J = (motor.inertia + n * n * transmission.link_inertia) / n
        B = (motor.damping + n * n * (transmission.link_damping + loads.viscous_friction)) / n
    return (J, B, motor.emf_constant, motor.torque_constant, motor.resistance, motor.inductance,
            n, transmission.pwm_gain)


def equation_inertia(spec: Spec) -> float:
    """The J of the plant's equations (output coordinates, seed's form): J_eq / n, or the motor's J
    under ``transmission.convention = "seed"``. Rates and contact stiffness scale with it."""
    return float(_coefficients(spec.motor, spec.transmission, spec.loads)[0])


def transfer_functions(spec: Spec) -> PlantModel:
    """Plant transfer functions of the corrected eq. (14)/(16).

    Viscous friction of ``[loads]`` adds to the motor damping; Coulomb friction and gravity are
    not part of the linear model.

    Examples
    --------
    The seed's motor (J = 0.01, b = 0.1, K = 0.01, R = 1, L = 0.5) and n = 1 give the familiar
    ω/U = K / ((J s + b)(L s + R) + K²) = 0.01 / (0.005 s² + 0.06 s + 0.1001):

    >>> from fuzzimp.design.spec import Spec
    >>> tf = transfer_functions(Spec()).speed_tf
    >>> [float(c) for c in tf.num[0][0]], [round(float(c), 6) for c in tf.den[0][0]]
    ([0.01], [0.005, 0.06, 0.1001])
    """
    import control

    J, B, Kem, KT, R, L, n, C = _coefficients(spec.motor, spec.transmission, spec.loads)
    # n (J s + B)(L s + R) + K_T K_em
    core = np.polyadd(n * np.polymul([J, B], [L, R]), [KT * Kem])
    speed = control.tf([KT * C], core)
    position = control.tf([n * KT * C], np.polymul(core, [1.0, 0.0]))
    load = control.tf(-(n**2) * np.array([L, R]), np.polymul(core, [1.0, 0.0]))
    return PlantModel(speed_tf=speed, position_tf=position, load_tf=load)


def state_space(spec: Spec) -> control.StateSpace:
    """Linear state-space model, states (θ, ω, i), inputs (U_c, T), outputs (θ, ω_n).

    Examples
    --------
    >>> import numpy as np
    >>> from fuzzimp.design.spec import Spec
    >>> ss = state_space(Spec())
    >>> ss.nstates, ss.ninputs, ss.noutputs  # (θ, ω, i); inputs (U_c, T); outputs (θ, ω_n)
    (3, 2, 2)
    >>> bool(np.allclose(np.sort(np.linalg.eigvals(ss.A).real)[-1], 0.0))  # the position integrator
    True
    """
    import control

    return control.ss(*state_matrices(spec), np.zeros((2, 2)))


def state_matrices(spec: Spec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` of :func:`state_space` as numpy arrays, without python-control (whose import,
    with scipy.signal's, is about a second: a command that only needs the matrices skips it).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> A, B, C = state_matrices(Spec())
    >>> A.shape, B.shape, C.shape
    ((3, 3), (3, 2), (2, 3))
    """
    J, B, Kem, KT, R, L, n, C = _coefficients(spec.motor, spec.transmission, spec.loads)
    A = np.array([[0.0, 1.0, 0.0], [0.0, -B / J, KT / J], [0.0, -Kem / (n * L), -R / L]])
    Bm = np.array([[0.0, 0.0], [0.0, -n / J], [C / L, 0.0]])
    Cm = np.array([[1.0, 0.0, 0.0], [0.0, 1.0 / n, 0.0]])
    return A, Bm, Cm


def contact_torque(position, speed, surface_position, env_stiffness, env_damping):
    """Unilateral environment torque T_L of eq. (21), with damping, never pulling.

    T_L = max(0, K_e (θ − θ_e) + D_e ω) while θ > θ_e, else 0. Works on floats, numpy arrays
    and CasADi expressions.
    """
    penetration = position - surface_position
    if isinstance(penetration, (ca.SX, ca.MX, ca.DM)):
        push = ca.fmax(0, env_stiffness * penetration + env_damping * speed)
        return ca.if_else(penetration > 0, push, 0)
    push = np.maximum(0.0, env_stiffness * penetration + env_damping * speed)
    return np.where(penetration > 0, push, 0.0)


def load_torque(position, speed, *, gravity_torque, gravity_mode, coulomb_friction, friction_smoothing):
    """Gravity T_g plus smooth Coulomb friction T_c tanh(ω/ω_s) (CasADi expression)."""
    gravity = gravity_torque * (ca.cos(position) if gravity_mode == "cosine" else 1)
    return gravity + coulomb_friction * ca.tanh(speed / friction_smoothing)


def plant_ode(gravity_mode: str = "constant") -> ca.Function:
    """Continuous plant right-hand side as a named CasADi function.

    Inputs ``x`` (θ, ω, i), ``u`` (U_c), ``torque`` (external load T_L at the output), and
    ``p`` = (J, B_total, K_em, K_T, R, L, n, C_PWM, T_g, T_c, ω_s); output ``xdot``.

    Examples
    --------
    >>> import numpy as np
    >>> from fuzzimp.design.model.loop import loop_parameters
    >>> from fuzzimp.design.spec import Spec
    >>> f = plant_ode()
    >>> p = loop_parameters(Spec())[:11]
    >>> xdot = np.array(f([0.0, 0.0, 0.0], 1.0, 0.0, p)).ravel()  # 1 V at rest: di/dt = U/L = 2 A/s
    >>> [round(float(v), 9) for v in xdot]
    [0.0, 0.0, 2.0]
    """
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    torque = ca.SX.sym("torque")
    p = ca.SX.sym("p", 11)
    J, B, Kem, KT, R, L, n, C, Tg, Tc, ws = (p[k] for k in range(11))
    theta, omega, current = x[0], x[1], x[2]
    total = torque + load_torque(
        theta, omega, gravity_torque=Tg, gravity_mode=gravity_mode,
        coulomb_friction=Tc, friction_smoothing=ws,
    )
    xdot = ca.vertcat(
        omega,
        (KT * current - B * omega - n * total) / J,
        (C * u - R * current - Kem * omega / n) / L,
    )
    return ca.Function("plant_ode", [x, u, torque, p], [xdot], ["x", "u", "torque", "p"], ["xdot"])


class _Section:
    """A spec section's attributes, some replaced (by CasADi expressions, as ``fimp identify`` estimates them)."""

    def __init__(self, section, replaced) -> None:
        for f in dataclasses.fields(section):
            setattr(self, f.name, replaced.get(f.name, getattr(section, f.name)))


def plant_parameters(spec: Spec, values=None):
    """The ``p`` vector of :func:`plant_ode` for a spec: a numpy array; or, with ``values`` (a
    mapping of ``"motor.…"``, ``"transmission.…"`` or ``"loads.…"`` field names to expressions,
    e.g. CasADi symbols), a CasADi column of the same formulas with those fields replaced.

    Examples
    --------
    >>> import casadi as ca
    >>> from fuzzimp.design.spec import Spec
    >>> plant_parameters(Spec())[:2]  # J, B of the equations: the seed's motor
    array([0.01, 0.1 ])
    >>> j = ca.SX.sym("j")
    >>> plant_parameters(Spec(), {"motor.inertia": j, "loads.coulomb_friction": 0.2})[[0, 9]]
    SX([j, 0.2])
    """
    if values is None:
        motor, transmission, loads = spec.motor, spec.transmission, spec.loads
    else:
        motor, transmission, loads = (
            _Section(getattr(spec, name), {k.split(".", 1)[1]: v for k, v in values.items()
                                          if k.split(".", 1)[0] == name})
            for name in ("motor", "transmission", "loads"))
    J, B, Kem, KT, R, L, n, C = _coefficients(motor, transmission, loads)
    entries = [J, B, Kem, KT, R, L, n, C, loads.gravity_torque, loads.coulomb_friction, loads.friction_smoothing]
    return np.array(entries) if values is None else ca.vertcat(*entries)
