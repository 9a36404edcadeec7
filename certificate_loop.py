"""The sampled closed loop, linearised in contact, as ``fimp certificate check`` derives it itself.

:mod:`fuzzimp.certificate` must not take the matrices a verdict records on trust: nothing in a
record ties them to the spec. This module builds the loop from the spec the verdict records
(``provenance.spec``, the plain mapping ``spec_to_mapping`` writes) with numpy alone, written from
the equations, not from the CasADi graph (design/model/loop.py; the two are compared, not shared):

* the plant of eqs. (1)-(6): ``θ̇ = ω``, ``ω̇ = (K_T i - B ω - n (T_L + T_g + T_c tanh(ω/ω_s)))/J``,
  ``i̇ = (C_PWM u - R i - K_em ω / n)/L``, with J and B in the equation's form of the
  transmission's convention (``"physical"``: ``J = (J_m + n² J_l)/n``, ``B = (b_m + n² (b_l +
  b_visc))/n``; ``"seed"``: the motor's J, and b plus the viscous friction), integrated over the
  sample by classical RK4 with the command held, the contact torque of eq. (21) at every stage;
* the controller's sample: force sensor low-pass ``α = exp(-2π f_c T_s)`` (first order), or
  ``ω²/(s² + 2ζω s + ω²)`` mapped by ``s = K (z - 1)/(z + 1)``, ``K = ω / tan(ω T_s / 2)`` (second
  order, ``controller.force_filter_order = 2``: the substitution done here on numpy polynomials,
  not from the toolkit's closed-form coefficients), the contact latch
  closed, the force error ``T_L - T_d`` (or ``T_L``, impedance mode), the admittance of eq. (20)
  discretised by the generalised bilinear transform (Tustin, α = 1/2, or backward Euler, α = 1)
  with the damping B frozen, the correction on the position (or speed) reference, the PID with
  its backward-Euler filtered derivative, saturation and back-calculation, a delay line of
  ``controller.delay_samples`` samples on the command and one of ``controller.force_delay_samples``
  on the force sensor's reading (before its low-pass);
* the number of RK4 substeps: ``controller.substeps``, or (0) the fewest keeping
  ``h |λ|max <= 0.25`` for the plant's fastest mode free and pressing on the stiffest surface
  (the toolkit's rule, design/model/loop.py ``required_substeps``).

The one-sample transition matrix is the Jacobian of that step with respect to the state at the
toolkit's operating point (pressing at T_d with zero tracking error: every branch on its linear
side), by the complex step: ``A e_j = Im f(x₀ + i h e_j) / h``. It has no difference to cancel, so
it is exact to rounding for any analytic step (the loop with Coulomb friction or cosine gravity
too), and for the affine step of a linear loop the imaginary part is ``h A e_j`` itself. The
branches (contact, saturation) are decided on the real part, as they are at x₀.

States are named as the toolkit names them (:data:`LOOP_STATES`, the latch dropped: it is
constant once closed, then the delay lines' further entries, :attr:`SampledLoop.states`); a
verdict's matrices are compared by those names.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LOOP_STATES", "PLANT_FACTORS", "RECIPROCAL_FACTORS", "STAGE_ROWS", "SampledLoop", "box_parameters",
           "degree_bound", "interpolated", "lobatto_nodes", "sampled_loop"]

LOOP_STATES = (
    "position", "speed", "current",
    "admittance_0", "admittance_1",
    "pid_integral", "pid_derivative", "pid_previous_error",
    "previous_command", "filtered_torque", "previous_force_error", "previous_damping",
)
PLANT = 3  # the plant's states come first
# the substeps' state: the plant's states, the command they hold, the controller's memory
STAGE_ROWS = (*LOOP_STATES[:PLANT], "held_command", *LOOP_STATES[PLANT:])
PLANT_FACTORS = ("inertia", "damping", "torque_constant", "resistance", "inductance")
RECIPROCAL_FACTORS = frozenset({"inertia", "inductance"})  # the loop only divides by J and L
ACCURACY_LIMIT = 0.25  # h |λ|max of an automatic substep (the toolkit's RK4_ACCURACY_LIMIT)
MAX_DELAY = 10  # the longest delay line a spec may ask for (the toolkit's MAX_DELAY_SAMPLES)
MAX_SUBSTEPS = 10_000  # substeps per sample: 10x the toolkit's own default limit (limits.Limits.substeps)
COMPLEX_STEP = 1e-20  # its imaginary step: second-order terms (1e-40 relative) vanish in rounding


def _get(mapping: dict, path: str):
    node = mapping
    for key in path.split("."):
        if not isinstance(node, dict) or key not in node:
            raise ValueError(f"the verdict's spec has no {path}")
        node = node[key]
    return node


def _number(mapping: dict, path: str, low: float = -math.inf) -> float:
    value = _get(mapping, path)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < low:
        raise ValueError(f"the verdict's spec has {path} = {value!r}: not a finite number >= {low:g}")
    return float(value)


def _positive(mapping: dict, path: str) -> float:
    value = _number(mapping, path)
    if not value > 0:
        raise ValueError(f"the verdict's spec has {path} = {value!r}: not > 0")
    return value


def _choice(mapping: dict, path: str, allowed: tuple) -> object:
    value = _get(mapping, path)
    if value not in allowed:
        raise ValueError(f"the verdict's spec has {path} = {value!r}: not one of {allowed}")
    return value


@dataclass(frozen=True)
class SampledLoop:
    """The loop's numbers, read from a spec mapping by :func:`sampled_loop`."""

    sample_time: float
    substeps: int
    mode: str
    flow: str
    discretization: str
    antiwindup: str
    delay: int  # samples of delay on the command
    force_delay: int  # samples of delay on the force sensor's reading
    inertia: float  # J of the equations (output coordinates)
    damping: float  # B of the equations
    emf_constant: float
    torque_constant: float
    resistance: float
    inductance: float
    speed_ratio: float
    pwm_gain: float
    gravity_torque: float
    gravity_mode: str
    coulomb_friction: float
    friction_smoothing: float
    impedance_mass: float
    impedance_stiffness: float
    env_damping: float
    surface: float
    kp: float
    ki: float
    kd: float
    derivative_filter: float
    output_limit: float
    tracking_time: float
    filter_alpha: float
    filter_biquad: tuple[float, ...]  # (b0, b1, b2, a1, a2) of the second-order filter, () for the first-order
    press_torque: float  # T_d at the operating point
    damping_ends: tuple[float, ...]  # (B_t,) or (B_min, B_max) of the fuzzy law
    damping_bounds: tuple[float, float]  # the loop's clamp of B (none with fixed damping)
    stiffness_range: tuple[float, float]
    tolerances: dict  # plant factor -> t (> 0) of [uncertainty]

    @property
    def states(self) -> tuple[str, ...]:
        """:data:`LOOP_STATES`, then the delay lines' entries beyond ``previous_command``: the command
        of k samples ago (``command_delay_k``, k = 2 … delay), the reading of k samples ago
        (``force_delay_k``, k = 1 … force_delay)."""
        return (LOOP_STATES + tuple(f"command_delay_{k}" for k in range(2, self.delay + 1))
                + tuple(f"force_delay_{k}" for k in range(1, self.force_delay + 1))
                + (("force_filter_state",) if self.filter_biquad else ()))

    @property
    def stage_rows(self) -> tuple[str, ...]:
        """The substeps' state (:data:`STAGE_ROWS` with the delay lines)."""
        return (*self.states[:PLANT], "held_command", *self.states[PLANT:])

    # ----------------------------------------------------------------------------- the step

    def _plant_rates(self, theta, omega, current, u, env_stiffness, f):
        """(θ̇, ω̇, i̇) of the plant (arrays; ``f`` the factors of J, b, K_T & K_em, R, L)."""
        J, b = self.inertia * f["inertia"], self.damping * f["damping"]
        KT, Kem = self.torque_constant * f["torque_constant"], self.emf_constant * f["torque_constant"]
        R, L = self.resistance * f["resistance"], self.inductance * f["inductance"]
        n = self.speed_ratio
        load = self._contact(theta, omega, env_stiffness)
        load = load + self.gravity_torque * (np.cos(theta) if self.gravity_mode == "cosine" else 1.0)
        if self.coulomb_friction:
            load = load + self.coulomb_friction * np.tanh(omega / self.friction_smoothing)
        return omega, (KT * current - b * omega - n * load) / J, (self.pwm_gain * u - R * current - Kem * omega / n) / L

    def _contact(self, theta, omega, env_stiffness):
        """T_L of eq. (21): K_e (θ - θ_e) + D_e ω while it presses, else 0 (decided on the real part)."""
        penetration = theta - self.surface
        push = env_stiffness * penetration + self.env_damping * omega
        return np.where((penetration.real > 0) & (push.real > 0), push, 0.0)

    def _substep(self, plant, u, env_stiffness, f, dt):
        """One classical RK4 step of the plant, the command held."""
        def rates(x):
            return self._plant_rates(*x, u, env_stiffness, f)

        k1 = rates(plant)
        k2 = rates([x + 0.5 * dt * k for x, k in zip(plant, k1)])
        k3 = rates([x + 0.5 * dt * k for x, k in zip(plant, k2)])
        k4 = rates([x + dt * k for x, k in zip(plant, k3)])
        return [x + dt / 6.0 * (a + 2.0 * b + 2.0 * c + d) for x, a, b, c, d in zip(plant, k1, k2, k3, k4)]

    def _admittance(self, damping):
        """(Ad, Bd, Cd, Dd) of Y(s) = 1/(M s² + B s + K), eq. (20), by the generalised bilinear
        transform: Ad = (I - a h A)⁻¹ (I + (1 - a) h A), Bd = (I - a h A)⁻¹ h Bc, Cd = C (I - a h A)⁻¹,
        Dd = a C Bd (as scipy.signal.cont2discrete's ``gbt``), entries as arrays over B."""
        a = 0.5 if self.discretization == "tustin" else 1.0
        h, M, K = self.sample_time, self.impedance_mass, self.impedance_stiffness
        # A = [[0, 1], [-K/M, -B/M]], Bc = [0, 1/M]
        det = 1.0 + a * h * damping / M + a * a * h * h * K / M  # det(I - a h A)
        inv = ((1.0 + a * h * damping / M) / det, a * h / det), (-a * h * K / M / det, 1.0 / det)
        c = (1.0 - a) * h
        plus = ((1.0, c), (-c * K / M, 1.0 - c * damping / M))
        Ad = tuple(tuple(inv[i][0] * plus[0][j] + inv[i][1] * plus[1][j] for j in range(2)) for i in range(2))
        Bd = (inv[0][1] * h / M, inv[1][1] * h / M)
        row = 0 if self.flow == "position" else 1
        return Ad, Bd, inv[row], a * Bd[row]

    def _controller(self, x, reference, env_stiffness, damping):
        """The controller's sample on the state ``x`` (a list of the :data:`LOOP_STATES` arrays):
        (its next memory, in :data:`LOOP_STATES` order from admittance_0, and the applied command)."""
        theta_r, omega_r, torque_d = reference
        theta, omega = x[0], x[1]
        w0, w1, integral, derivative, previous_error, previous_command, filtered, _, _ = x[PLANT:len(LOOP_STATES)]
        lines = x[len(LOOP_STATES):]
        commands = [previous_command] + lines[:max(self.delay - 1, 0)]  # 1, 2, … samples ago
        readings = [self._contact(theta, omega, env_stiffness)]  # 0, 1, … samples ago
        readings += lines[max(self.delay - 1, 0):max(self.delay - 1, 0) + self.force_delay]
        torque = readings[self.force_delay]
        if self.filter_biquad:  # transposed direct form II: y = b0 x + s1, s1' = b1 x - a1 y + s2, s2' = b2 x - a2 y
            b0, b1, b2, a1, a2 = self.filter_biquad
            measured = b0 * torque + filtered
            states = [b1 * torque - a1 * measured + lines[-1], b2 * torque - a2 * measured]
        else:
            measured = self.filter_alpha * filtered + (1.0 - self.filter_alpha) * torque
            states = [measured]
        force_error = measured - torque_d if self.mode == "force_tracking" else measured  # the latch is closed
        damping = np.clip(damping, *self.damping_bounds)
        Ad, Bd, Cd, Dd = self._admittance(damping)
        correction = Cd[0] * w0 + Cd[1] * w1 + Dd * force_error
        w0_next = Ad[0][0] * w0 + Ad[0][1] * w1 + Bd[0] * force_error
        w1_next = Ad[1][0] * w0 + Ad[1][1] * w1 + Bd[1] * force_error
        error = (theta_r - correction - theta) if self.flow == "position" else (omega_r - correction - omega)
        tf, h = self.derivative_filter, self.sample_time
        derivative_next = (tf * derivative + self.kd * (error - previous_error)) / (tf + h)
        raw = self.kp * error + integral + derivative_next
        command = np.where(raw.real > self.output_limit, self.output_limit,
                           np.where(raw.real < -self.output_limit, -self.output_limit, raw))
        integral_next = integral + h * self.ki * error
        if self.antiwindup == "back_calculation":
            integral_next = integral_next + h / self.tracking_time * (command - raw)
        applied = ([command] + commands)[self.delay]
        memory = [w0_next, w1_next, integral_next, derivative_next, error, command, states[0], force_error,
                  damping + 0.0 * theta] + commands[:self.delay - 1] + readings[:self.force_delay] + states[1:]
        return memory, applied

    def _operating_point(self, env_stiffness):
        """The toolkit's linearisation point (design/model/linear.py ``operating_point``): pressing at
        T_d with zero tracking error, so contact is active, the command unsaturated, the latch closed."""
        theta = self.surface + self.press_torque / env_stiffness
        zero = np.zeros_like(theta)
        x = [theta, zero, zero] + [zero] * 6 + [zero + self.press_torque, zero, zero]
        x += [zero] * max(self.delay - 1, 0) + [zero + self.press_torque] * self.force_delay  # the lines: their past
        if self.filter_biquad:  # the second-order filter at rest on the press torque
            b0, _, b2, _, a2 = self.filter_biquad
            x[PLANT + 6] = zero + (1.0 - b0) * self.press_torque
            x.append(zero + (b2 - a2) * self.press_torque)
        return x, (theta, zero, zero + self.press_torque)

    # ----------------------------------------------------------------------------- the matrices

    def _points(self, env_stiffness, damping, factors):
        k = np.atleast_1d(np.asarray(env_stiffness, dtype=float))
        b = np.broadcast_to(np.asarray(damping, dtype=float), k.shape)
        f = {name: np.broadcast_to(np.asarray(factors.get(name, 1.0), dtype=float), k.shape)[:, None]
             for name in PLANT_FACTORS}
        return k[:, None], b[:, None], f

    def transition(self, env_stiffness, damping, factors=None) -> np.ndarray:
        """A at each point (K_e, B, plant factors): shape (points, n, n) over :attr:`states`."""
        k, b, f = self._points(env_stiffness, damping, factors or {})
        n = len(self.states)
        x0, reference = self._operating_point(k)
        x = [v + 1j * COMPLEX_STEP * np.eye(n)[j][None, :] for j, v in enumerate(x0)]  # column j moves state j
        memory, applied = self._controller(x, reference, k, b)
        plant = x[:PLANT]
        dt = self.sample_time / self.substeps
        for _ in range(self.substeps):
            plant = self._substep(plant, applied, k, f, dt)
        rows = [*plant, *memory]
        return np.stack([r.imag / COMPLEX_STEP for r in rows], axis=1)  # (points, row, column)

    def stages(self, env_stiffness, damping, factors=None) -> tuple[np.ndarray, np.ndarray]:
        """The sample's two stages at each point: G, the controller's sample from the loop's state to
        the substeps' state (points, n + 1, n: :attr:`stage_rows` x :attr:`states`), and S, one
        RK4 substep over (the plant's states, the held command) (points, 4, 4); A = E Sⁿ G."""
        k, b, f = self._points(env_stiffness, damping, factors or {})
        n = len(self.states)
        x0, reference = self._operating_point(k)
        x = [v + 1j * COMPLEX_STEP * np.eye(n)[j][None, :] for j, v in enumerate(x0)]
        memory, applied = self._controller(x, reference, k, b)
        G = np.stack([r.imag / COMPLEX_STEP for r in [*x[:PLANT], applied, *memory]], axis=1)
        w = [v + 1j * COMPLEX_STEP * np.eye(PLANT + 1)[j][None, :]
             for j, v in enumerate([x0[0], x0[1], x0[2], np.zeros_like(k)])]
        after = self._substep(w[:PLANT], w[PLANT], k, f, self.sample_time / self.substeps)
        S = np.stack([r.imag / COMPLEX_STEP for r in [*after, w[PLANT] + 0.0 * k]], axis=1)
        return G, S

    def fastest_rate(self, env_stiffness: float) -> float:
        """|λ|max of the plant's linearisation, free and pressing on ``env_stiffness``, or the
        smooth Coulomb friction's rate if faster."""
        J, n = self.inertia, self.speed_ratio
        A = np.array([[0.0, 1.0, 0.0], [0.0, -self.damping / J, self.torque_constant / J],
                      [0.0, -self.emf_constant / (n * self.inductance), -self.resistance / self.inductance]])
        pressing = A.copy()
        pressing[1, 0] -= n * env_stiffness / J
        pressing[1, 1] -= n * self.env_damping / J
        rate = max(np.max(np.abs(np.linalg.eigvals(A))), np.max(np.abs(np.linalg.eigvals(pressing))))
        return float(max(rate, n * self.coulomb_friction / (self.friction_smoothing * J)))


_EXAMPLE = {  # the default spec's loop (a doctest's input): the seed's motor and controller
    "motor": {"inertia": 0.01, "damping": 0.1, "emf_constant": 0.01, "torque_constant": 0.01, "resistance": 1.0,
              "inductance": 0.5},
    "transmission": {"speed_ratio": 1.0, "pwm_gain": 1.0, "convention": "physical", "link_inertia": 0.0,
                     "link_damping": 0.0},
    "loads": {"gravity_torque": 0.0, "gravity_mode": "constant", "viscous_friction": 0.0, "coulomb_friction": 0.0,
              "friction_smoothing": 0.01},
    "impedance": {"mass": 0.01, "damping": 0.1, "stiffness": 0.01, "mode": "force_tracking", "flow": "position",
                  "discretization": "tustin"},
    "environment": {"stiffness_range": [1.0, 100.0], "stiffness": 10.0, "position": 0.1, "damping": 0.0},
    "pid": {"kp": 150.0, "ki": 50.0, "kd": 80.0, "derivative_filter": 0.005, "output_limit": 24.0,
            "antiwindup": "back_calculation", "tracking_time": 0.05},
    "controller": {"sample_time": 0.001, "substeps": 0, "delay_samples": 0, "force_delay_samples": 0,
                   "force_filter_cutoff": 0.0, "force_filter_order": 1, "force_filter_damping": 0.7071,
                   "contact_threshold": 0.002},
    "scenario": {"desired_torque": 0.05}, "fuzzy": {"enabled": False, "damping_min": 0.05, "damping_max": 1.0},
    "uncertainty": {"inertia": 0.05},
}


def sampled_loop(spec: dict) -> SampledLoop:
    """The loop of a verdict's recorded spec (``provenance.spec``); ValueError naming a field the
    mapping lacks or holds out of range.

    Examples
    --------
    >>> loop = sampled_loop(_EXAMPLE)
    >>> loop.substeps, loop.transition([10.0], [0.1]).shape
    (1, (1, 12, 12))
    """
    if not isinstance(spec, dict):
        raise ValueError("the verdict records no spec mapping")
    n = _positive(spec, "transmission.speed_ratio")
    convention = _choice(spec, "transmission.convention", ("physical", "seed"))
    J_m, b_m = _positive(spec, "motor.inertia"), _number(spec, "motor.damping", 0.0)
    viscous = _number(spec, "loads.viscous_friction", 0.0)
    if convention == "seed":
        J, B = J_m, b_m + viscous
    else:
        J = (J_m + n * n * _number(spec, "transmission.link_inertia", 0.0)) / n
        B = (b_m + n * n * (_number(spec, "transmission.link_damping", 0.0) + viscous)) / n
    h = _positive(spec, "controller.sample_time")
    cutoff = _number(spec, "controller.force_filter_cutoff", 0.0)
    fuzzy = bool(_get(spec, "fuzzy.enabled"))
    if fuzzy:
        ends = (_positive(spec, "fuzzy.damping_min"), _positive(spec, "fuzzy.damping_max"))
        if ends[0] > ends[1]:
            raise ValueError(f"the verdict's spec has fuzzy.damping_min {ends[0]!r} > fuzzy.damping_max {ends[1]!r}")
    else:
        ends = (_number(spec, "impedance.damping", 0.0),)
    k_range = _get(spec, "environment.stiffness_range")
    if not (isinstance(k_range, list) and len(k_range) == 2 and all(isinstance(v, (int, float)) for v in k_range)
            and 0 < k_range[0] <= k_range[1] and math.isfinite(k_range[1])):
        raise ValueError(f"the verdict's spec has environment.stiffness_range = {k_range!r}: not [low, high], "
                         "0 < low <= high")
    tolerances = {}
    for name in PLANT_FACTORS:
        t = _number(spec, f"uncertainty.{name}", 0.0) if name in (_get(spec, "uncertainty") or {}) else 0.0
        if t >= 1.0:
            raise ValueError(f"the verdict's spec has uncertainty.{name} = {t!r}: not < 1")
        if t > 0:
            tolerances[name] = t
    desired = _number(spec, "scenario.desired_torque")
    threshold = _number(spec, "controller.contact_threshold", 0.0)
    delays = {}
    for path in ("controller.delay_samples", "controller.force_delay_samples"):
        delay = _get(spec, path)
        if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= MAX_DELAY:
            raise ValueError(f"the verdict's spec has {path} = {delay!r}: not a whole number in [0, {MAX_DELAY}]")
        delays[path] = delay
    loop = SampledLoop(
        sample_time=h, substeps=1,
        mode=_choice(spec, "impedance.mode", ("force_tracking", "impedance")),
        flow=_choice(spec, "impedance.flow", ("position", "speed")),
        discretization=_choice(spec, "impedance.discretization", ("tustin", "backward_euler")),
        antiwindup=_choice(spec, "pid.antiwindup", ("back_calculation", "none")),
        delay=delays["controller.delay_samples"], force_delay=delays["controller.force_delay_samples"],
        inertia=J, damping=B,
        emf_constant=_number(spec, "motor.emf_constant", 0.0),
        torque_constant=_number(spec, "motor.torque_constant", 0.0),
        resistance=_number(spec, "motor.resistance", 0.0), inductance=_positive(spec, "motor.inductance"),
        speed_ratio=n, pwm_gain=_number(spec, "transmission.pwm_gain"),
        gravity_torque=_number(spec, "loads.gravity_torque"),
        gravity_mode=_choice(spec, "loads.gravity_mode", ("constant", "cosine")),
        coulomb_friction=_number(spec, "loads.coulomb_friction", 0.0),
        friction_smoothing=_positive(spec, "loads.friction_smoothing"),
        impedance_mass=_positive(spec, "impedance.mass"), impedance_stiffness=_number(spec, "impedance.stiffness", 0.0),
        env_damping=_number(spec, "environment.damping", 0.0), surface=_number(spec, "environment.position"),
        kp=_number(spec, "pid.kp"), ki=_number(spec, "pid.ki"), kd=_number(spec, "pid.kd"),
        derivative_filter=_number(spec, "pid.derivative_filter", 0.0), output_limit=_positive(spec, "pid.output_limit"),
        tracking_time=_positive(spec, "pid.tracking_time"),
        filter_alpha=math.exp(-2.0 * math.pi * cutoff * h) if cutoff > 0 else 0.0,
        filter_biquad=_biquad(cutoff, _number(spec, "controller.force_filter_damping", 0.0), h)
        if _choice(spec, "controller.force_filter_order", (1, 2)) == 2 else (),
        press_torque=max(desired, 2.0 * threshold, 1e-6),
        damping_ends=ends, damping_bounds=ends if fuzzy else (0.0, math.inf),
        stiffness_range=(float(k_range[0]), float(k_range[1])), tolerances=tolerances,
    )
    substeps = _get(spec, "controller.substeps")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 0:
        raise ValueError(f"the verdict's spec has controller.substeps = {substeps!r}: not a whole number >= 0")
    if substeps == 0:  # the fewest keeping h |λ|max within the accuracy limit on the stiffest surface
        stiffest = max(k_range[1], _positive(spec, "environment.stiffness"))
        needed = loop.fastest_rate(stiffest) * h / ACCURACY_LIMIT
        if not math.isfinite(needed):
            raise ValueError("the verdict's spec has a plant mode of infinite rate")
        substeps = max(1, math.ceil(needed)) if needed <= MAX_SUBSTEPS else needed
    if substeps > MAX_SUBSTEPS:  # a record that would keep the checker busy for hours is refused
        raise ValueError(f"the verdict's spec needs {float(substeps):.3g} RK4 substeps per sample "
                         f"(controller.substeps, or the stiffest surface's rate): more than {MAX_SUBSTEPS:,}, the "
                         "most this checker re-derives a loop with")
    from dataclasses import replace

    return replace(loop, substeps=int(substeps))


def _biquad(cutoff: float, zeta: float, h: float) -> tuple[float, ...]:
    """(b0, b1, b2, a1, a2) of ω²/(s² + 2ζω s + ω²) under s = K (z - 1)/(z + 1), K = ω/tan(ωh/2):
    numerator and denominator multiplied by (z + 1)², expanded as numpy polynomials in z, and
    normalised by z²'s coefficient of the denominator."""
    if not cutoff > 0 or not 0 < zeta or not cutoff * h < 0.5:
        raise ValueError(f"the verdict's spec has a second-order force filter with cutoff {cutoff!r} Hz and damping "
                         f"{zeta!r}: not a cutoff in (0, Nyquist) and a positive damping")
    w = 2.0 * math.pi * cutoff
    k = w / math.tan(0.5 * w * h)
    P = np.polynomial.Polynomial
    minus, plus = P([-1.0, 1.0]), P([1.0, 1.0])  # z - 1, z + 1
    numerator = w * w * plus ** 2
    denominator = k * k * minus ** 2 + 2.0 * zeta * w * k * minus * plus + w * w * plus ** 2
    n, d = numerator.coef[::-1], denominator.coef[::-1]  # highest power first: z², z, 1
    return (n[0] / d[0], n[1] / d[0], n[2] / d[0], d[1] / d[0], d[2] / d[0])


# ----------------------------------------------------------------------------- over a box of the record

def box_parameters(names, home, sigmas) -> tuple[np.ndarray, dict]:
    """K_e and the plant factors at points ``sigmas`` (n, m) of a box in the record's coordinates:
    axis 0 K_e over ``home[0]`` linearly, axis i the factor ``names[i - 1]`` over ``home[i]``,
    linearly in the factor, or in its reciprocal for J and L (σ = -1 the heaviest).

    Examples
    --------
    >>> k, f = box_parameters(["inertia"], [(1.0, 3.0), (0.8, 1.25)], [[0.0, -1.0], [1.0, 1.0]])
    >>> k.tolist(), [round(float(v), 12) for v in f["inertia"]]
    ([2.0, 3.0], [1.25, 0.8])
    """
    S = np.atleast_2d(np.asarray(sigmas, dtype=float))
    (a, b) = home[0]
    k = 0.5 * (a + b) + 0.5 * (b - a) * S[:, 0]
    factors = {}
    for i, (name, (lo, hi)) in enumerate(zip(names, home[1:]), start=1):
        if name in RECIPROCAL_FACTORS:
            r_lo, r_hi = 1.0 / hi, 1.0 / lo
            factors[name] = 1.0 / (0.5 * (r_lo + r_hi) + 0.5 * (r_hi - r_lo) * S[:, i])
        else:
            factors[name] = 0.5 * (lo + hi) + 0.5 * (hi - lo) * S[:, i]
    return k, factors


def degree_bound(loop: SampledLoop, stage: str, factors: int) -> tuple[int, ...]:
    """The degree per coordinate (K_e, then each plant factor) of the loop's matrices over a box,
    from the step's structure: one RK4 substep is a polynomial of degree 4 in h M, M the plant's
    matrix with the held command, each of whose entries is of degree <= 1 in every factor
    (K_T/J, R/L, C/L, ...); K_e enters M once (the contact torque's -n K_e/J), and a walk of four
    steps through M meets it at most twice; the controller reads it once (the measured torque).
    So A (``"A"``) is of degree 2n in K_e and 4n in each factor, the controller's stage G (``"G"``)
    of degree 1 and 0, one substep S (``"S"``) of degree 2 and 4.

    Examples
    --------
    >>> from dataclasses import replace
    >>> loop = replace(sampled_loop(_EXAMPLE), substeps=3)
    >>> degree_bound(loop, "A", 2), degree_bound(loop, "S", 2)
    ((6, 12, 12), (2, 4, 4))
    """
    n = loop.substeps
    k, f = {"A": (2 * n, 4 * n), "G": (1, 0), "S": (2, 4)}[stage]
    return (k,) + (f,) * factors


def lobatto_nodes(degree: int) -> np.ndarray:
    """The degree + 1 Chebyshev-Lobatto points of [-1, 1] (its ends among them; 0 for degree 0).

    Examples
    --------
    >>> [round(float(x), 12) for x in lobatto_nodes(2)], lobatto_nodes(0).tolist()
    ([-1.0, 0.0, 1.0], [0.0])
    """
    return np.array([0.0]) if degree == 0 else np.cos(np.pi * np.arange(degree + 1) / degree)[::-1].copy()


def interpolated(evaluate, degrees) -> tuple[np.ndarray, np.ndarray]:
    """The polynomial of degree ``degrees[i]`` along axis i through ``evaluate(sigmas)`` (values
    (points, ...)) at the tensor grid of :func:`lobatto_nodes`: its coefficients (the layout of
    :func:`fuzzimp.certificate.polynomial_values`) and the values on the grid. Exact for a
    polynomial of at most those degrees, to the rounding of the grid's Vandermonde solves.

    Examples
    --------
    >>> C, _ = interpolated(lambda s: (1.0 + 2.0 * s[:, 0] * s[:, 1] ** 2)[:, None], (1, 2))
    >>> np.round(C[..., 0], 12).tolist()  # 1 + 2 σ_0 σ_1²
    [[1.0, 0.0, 0.0], [0.0, 0.0, 2.0]]
    """
    nodes = [lobatto_nodes(d) for d in degrees]
    grid = np.array(list(itertools.product(*nodes))).reshape(-1, len(degrees))
    values = np.asarray(evaluate(grid))
    tensor = values.reshape(tuple(d + 1 for d in degrees) + values.shape[1:])
    C = tensor
    for axis, x in enumerate(nodes):
        vandermonde = x[:, None] ** np.arange(x.size)[None, :]
        C = np.moveaxis(np.tensordot(np.linalg.inv(vandermonde), C, axes=(1, axis)), 0, axis)
    return C, tensor
