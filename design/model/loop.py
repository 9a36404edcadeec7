"""The closed loop of Figures 1, 7 and 10 as one CasADi graph: the single source of truth.

One sample of the discrete controller (force measurement, contact latch, admittance with a
damping that may change every sample, inner PID with saturation and anti-windup, delay lines on
the command and on the force sensor's reading) followed by the continuous plant integrated over the sample with RK4
substeps, is built once as :func:`closed_loop_step`. Simulation rolls it with
``Function.mapaccum`` and batches it with ``Function.map``; optimisation and verification
differentiate and linearise the same graph.

Layout
------
* state ``x`` (:data:`STATE_NAMES`): plant (θ, ω, i) then controller memory;
* reference ``r`` per sample (:data:`REFERENCE_NAMES`): θ_r, ω_r, θ_e, T_d;
* parameters ``p`` (:data:`PARAMETER_NAMES`): every numeric coefficient, so one compiled
  graph serves any stiffness, plant or controller variant (a column per scenario);
* outputs ``y`` (:data:`OUTPUT_NAMES`) sampled at t_k, before the plant moves.

Build-time structure (modes, flows, discretisation, sample time, substeps) is a
:class:`LoopStructure`; changing it builds another graph.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fuzzimp.errors import CostLimitError, SpecError
from fuzzimp.limits import current as current_limits, require_substeps
from fuzzimp.design.model.plant import contact_torque, equation_inertia, plant_ode, plant_parameters, state_matrices
from fuzzimp.design.spec import Spec

__all__ = [
    "Layout",
    "delay_state_names",
    "spec_state_names",
    "force_filter_coefficients",
    "rk4_plant_step",
    "rk4_substep",
    "sampled_controller",
    "STATES",
    "REFERENCES",
    "PARAMETERS",
    "OUTPUTS",
    "CONTROLLER_STATES",
    "MEASUREMENTS",
    "STATE_NAMES",
    "REFERENCE_NAMES",
    "PARAMETER_NAMES",
    "OUTPUT_NAMES",
    "LoopStructure",
    "DampingLaw",
    "FIXED_DAMPING",
    "loop_structure",
    "loop_parameters",
    "closed_loop_step",
    "controller_step",
    "plant_step",
    "CONTROLLER_STATE_NAMES",
    "MEASUREMENT_NAMES",
    "CONTROLLER_REFERENCE_NAMES",
    "CONTROLLER_INFO_NAMES",
    "admittance_matrices",
    "required_substeps",
    "RK4_ACCURACY_LIMIT",
    "RK4_STABILITY_LIMIT",
]

STATE_NAMES = (
    "position", "speed", "current",  # plant
    "admittance_0", "admittance_1",  # Δθ, Δθ̇ of the admittance (eq. 20)
    "pid_integral", "pid_derivative", "pid_previous_error",
    "previous_command",  # the command one sample ago (the delay line's first entry)
    "filtered_torque",  # force-sensor low-pass state
    "engaged",  # contact latch (0/1)
    "previous_force_error",  # for the change of error EC
    "previous_damping",  # for the damping rate limit
)
REFERENCE_NAMES = ("reference_position", "reference_speed", "surface_position", "desired_torque")
PLANT_PARAMETER_NAMES = (
    "motor_inertia", "motor_damping", "emf_constant", "torque_constant", "resistance", "inductance",
    "speed_ratio", "pwm_gain", "gravity_torque", "coulomb_friction", "friction_smoothing",
)
PARAMETER_NAMES = PLANT_PARAMETER_NAMES + (
    "impedance_mass", "impedance_damping", "impedance_stiffness",
    "env_stiffness", "env_damping",
    "kp", "ki", "kd", "derivative_filter", "output_limit", "tracking_time",
    "force_filter_alpha", "contact_threshold",
    "damping_min", "damping_max", "damping_rate_limit",
)
OUTPUT_NAMES = (
    "position", "speed", "current", "torque", "measured_torque", "command", "damping",
    "correction", "commanded", "force_error", "engaged", "in_contact",
)

def delay_state_names(delay_samples: int, force_delay_samples: int = 0, filter_order: int = 1) -> tuple[str, ...]:
    """The states a loop adds to :data:`STATE_NAMES`: the delay lines' beyond ``previous_command``
    (``command_delay_k`` holds the command of k samples ago, k = 2 … ``delay_samples``;
    ``force_delay_k`` the force sensor's reading of k samples ago, k = 1 … ``force_delay_samples``),
    then a second-order force filter's second state (``force_filter_state``).

    Examples
    --------
    >>> delay_state_names(3, 1)
    ('command_delay_2', 'command_delay_3', 'force_delay_1')
    >>> delay_state_names(1), delay_state_names(0, 0, 2)
    ((), ('force_filter_state',))
    """
    return (tuple(f"command_delay_{k}" for k in range(2, delay_samples + 1))
            + tuple(f"force_delay_{k}" for k in range(1, force_delay_samples + 1))
            + (("force_filter_state",) if filter_order == 2 else ()))


def spec_state_names(spec: Spec) -> tuple[str, ...]:
    """The loop's state for ``spec``: :attr:`LoopStructure.state_names` of its structure."""
    c = spec.controller
    return STATE_NAMES + delay_state_names(c.delay_samples, c.force_delay_samples, c.force_filter_order)


def force_filter_coefficients(spec: Spec) -> tuple[float, float, float]:
    """(b0, a1, a2) of the second-order force-sensor low-pass ω²/(s² + 2ζω s + ω²), ω = 2π
    ``controller.force_filter_cutoff``, ζ = ``controller.force_filter_damping``, discretised by
    the bilinear transform prewarped at ω (the discrete response equals the continuous one there):
    ``H(z) = b0 (1 + 2 z⁻¹ + z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)``; () for the first-order filter.

    Examples
    --------
    >>> from fuzzimp.specs import load_spec
    >>> b0, a1, a2 = force_filter_coefficients(load_spec(None, ["controller.force_filter_cutoff=50",
    ...                                                         "controller.force_filter_order=2"]))
    >>> round(4 * b0 / (1 + a1 + a2), 12)  # unit gain at rest
    1.0
    """
    c = spec.controller
    if c.force_filter_order != 2:
        return ()
    w, zeta = 2.0 * math.pi * c.force_filter_cutoff, c.force_filter_damping
    k = w / math.tan(0.5 * w * c.sample_time)
    d = k * k + 2.0 * zeta * w * k + w * w
    return (w * w / d, 2.0 * (w * w - k * k) / d, (k * k - 2.0 * zeta * w * k + w * w) / d)


class Layout:
    """The named entries of a vector — a state, a parameter column, an output row — in the spirit
    of ``casadi.tools`` structs: ``PARAMETERS["env_stiffness"]`` is the entry's index, so code
    reads ``p[PARAMETERS["kp"]]`` instead of index arithmetic over a tuple of names.

    Examples
    --------
    >>> layout = Layout(("position", "speed"))
    >>> layout["speed"], len(layout), layout.named([0.1, 2.0])
    (1, 2, {'position': 0.1, 'speed': 2.0})
    """

    __slots__ = ("names", "_index")

    def __init__(self, names) -> None:
        self.names = tuple(names)
        self._index = {name: k for k, name in enumerate(self.names)}

    def __getitem__(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"{name!r} is not one of {self.names}") from None

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self):
        return iter(self.names)

    def indices(self, names) -> list[int]:
        """The indices of several entries, in the order given."""
        return [self[name] for name in names]

    def named(self, vector) -> dict:
        """The entries of ``vector`` by name."""
        return {name: vector[k] for k, name in enumerate(self.names)}


# RK4's real-axis stability boundary is h|λ| ≈ 2.785; we demand a margin below it, and choose
# automatic substeps so that h|λ| stays in the accurate range (local error ~ (h|λ|)^5/120).
RK4_STABILITY_LIMIT = 2.5
UNBOUNDED = 1e300  # stands for "no bound" inside the graph (inf would poison derivatives)
RK4_ACCURACY_LIMIT = 0.25


@dataclass(frozen=True, slots=True)
class DampingLaw:
    """How the admittance damping B(k) is set each sample.

    ``function`` maps (force_error [N m], force_error_rate [N m/s], nominal_damping,
    law_parameters) to a damping [N m s/rad]; ``None`` keeps B(k) = B_t. The result is bounded
    to [damping_min, damping_max] and rate-limited by damping_rate_limit [N m s/rad per s].
    """

    name: str = "fixed"
    function: ca.Function | None = None
    n_parameters: int = 0


FIXED_DAMPING = DampingLaw()


@dataclass(frozen=True, slots=True)
class LoopStructure:
    """Build-time choices of the closed-loop graph (hashable, used as a cache key)."""

    sample_time: float  # T_s [s]
    substeps: int  # RK4 substeps per sample
    mode: str  # "force_tracking" | "impedance"
    flow: str  # "position" | "speed"
    discretization: str  # "tustin" | "backward_euler"
    antiwindup: str  # "back_calculation" | "none"
    delay_samples: int  # samples between the PID's command and the plant (0 to spec_sections.MAX_DELAY_SAMPLES)
    gravity_mode: str  # "constant" | "cosine"
    damping_law: DampingLaw = FIXED_DAMPING
    force_delay_samples: int = 0  # samples between the force sensor and the controller
    force_filter: tuple[float, ...] = ()  # (b0, a1, a2) of a second-order force filter (force_filter_coefficients)

    @property
    def state_names(self) -> tuple[str, ...]:
        """The loop's state: :data:`STATE_NAMES`, then the delay lines' further entries
        (:func:`delay_state_names`), so every state of a loop without them keeps its index."""
        return STATE_NAMES + delay_state_names(self.delay_samples, self.force_delay_samples, self.filter_order)

    @property
    def controller_state_names(self) -> tuple[str, ...]:
        """The controller's memory: :data:`CONTROLLER_STATE_NAMES`, then the delay lines' entries."""
        return CONTROLLER_STATE_NAMES + delay_state_names(self.delay_samples, self.force_delay_samples,
                                                          self.filter_order)

    @property
    def filter_order(self) -> int:
        return 2 if self.force_filter else 1


def _fastest_rate(spec: Spec, env_stiffness: float) -> float:
    """|λ|max of the plant linearised in contact at ``env_stiffness`` plus the friction rate."""
    A = state_matrices(spec)[0]
    J, n = equation_inertia(spec), spec.transmission.speed_ratio
    A_contact = A.copy()
    A_contact[1, 0] -= n * env_stiffness / J
    A_contact[1, 1] -= n * spec.environment.damping / J
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(A_contact))):
        return math.inf
    rate = max(np.max(np.abs(np.linalg.eigvals(A))), np.max(np.abs(np.linalg.eigvals(A_contact))))
    friction = n * spec.loads.coulomb_friction / (spec.loads.friction_smoothing * J)
    return float(max(rate, friction))


def _fast_mode_keys(spec: Spec, env_stiffness: float) -> str:
    """The spec values behind the fastest mode, for a message: the largest of three rough rates."""
    m, n, loads = spec.motor, spec.transmission.speed_ratio, spec.loads
    J = equation_inertia(spec)
    inertia = (f"motor.inertia = {m.inertia:g}" if not spec.transmission.link_inertia else
               f"motor.inertia = {m.inertia:g}, transmission.link_inertia = {spec.transmission.link_inertia:g}")
    candidates = (
        (m.resistance / m.inductance, f"electrical R/L: motor.resistance = {m.resistance:g}, "
                                      f"motor.inductance = {m.inductance:g}"),
        (math.sqrt(n * env_stiffness / J), f"contact sqrt(n K_e / J): K_e = {env_stiffness:g}, the stiffest "
                                           f"this run analyses, {inertia}, transmission.speed_ratio = {n:g}"),
        (n * loads.coulomb_friction / (loads.friction_smoothing * J),
         f"friction: loads.coulomb_friction = {loads.coulomb_friction:g}, "
         f"loads.friction_smoothing = {loads.friction_smoothing:g}"),
    )
    return max(candidates, key=lambda c: c[0] if math.isfinite(c[0]) else math.inf)[1]


def _substeps_for(spec: Spec, stiffness: float, step_limit: float) -> int:
    """Substeps keeping h|λ| <= ``step_limit``; refused above the run's substep limit."""
    rate = _fastest_rate(spec, stiffness)
    needed = rate * spec.controller.sample_time / step_limit
    require_substeps(math.ceil(needed) if math.isfinite(needed) else needed, rate,
                     _fast_mode_keys(spec, stiffness), spec.controller.sample_time)
    return max(1, math.ceil(needed))


def required_substeps(spec: Spec, env_stiffness: float | None = None) -> int:
    """Fewest RK4 substeps per sample keeping h|λ| within :data:`RK4_ACCURACY_LIMIT`.

    Raises
    ------
    CostLimitError
        More substeps than the run's limit (:mod:`fuzzimp.limits`, default 1000) would be needed.
    """
    stiffness = max(spec.environment.stiffness_range[1], spec.environment.stiffness)
    if env_stiffness is not None:
        stiffness = max(stiffness, env_stiffness)
    return _substeps_for(spec, stiffness, RK4_ACCURACY_LIMIT)


def loop_structure(spec: Spec, damping_law: DampingLaw = FIXED_DAMPING,
                   max_env_stiffness: float | None = None) -> LoopStructure:
    """Structure of the loop for a spec; checks a user-set substep count is stable.

    Raises
    ------
    SpecError
        ``controller.substeps`` is too small for the fastest plant mode at the largest
        environment stiffness (RK4 would be unstable).
    CostLimitError
        The loop would need (or ``controller.substeps`` asks for) more RK4 substeps per sample
        than the run's limit (:mod:`fuzzimp.limits`).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> s = loop_structure(Spec())
    >>> s.sample_time, s.mode, s.flow, s.substeps >= 1
    (0.001, 'force_tracking', 'position', True)
    """
    c = spec.controller
    substeps = c.substeps
    if substeps == 0:
        substeps = required_substeps(spec, max_env_stiffness)
    else:
        stiffness = max(spec.environment.stiffness_range[1], spec.environment.stiffness,
                        max_env_stiffness or 0.0)
        needed = _substeps_for(spec, stiffness, RK4_STABILITY_LIMIT)
        if substeps < needed:
            raise SpecError(
                "controller.substeps", substeps, f">= {needed} for the fastest mode "
                f"|λ| = {_fastest_rate(spec, stiffness):.3g} rad/s at K_e = {stiffness:g}",
                "or set substeps = 0 to choose automatically",
            )
        if substeps > current_limits().substeps:
            raise CostLimitError(
                f"controller.substeps = {substeps} is more than the limit substeps = {current_limits().substeps} "
                f"(the loop needs {needed}): lower controller.substeps, or raise the limit with --limit substeps=N")
    return LoopStructure(
        sample_time=c.sample_time, substeps=substeps, mode=spec.impedance.mode,
        flow=spec.impedance.flow, discretization=spec.impedance.discretization,
        antiwindup=spec.pid.antiwindup, delay_samples=c.delay_samples,
        gravity_mode=spec.loads.gravity_mode, damping_law=damping_law, force_delay_samples=c.force_delay_samples,
        force_filter=force_filter_coefficients(spec),
    )


def loop_parameters(spec: Spec) -> np.ndarray:
    """Numeric parameter vector (:data:`PARAMETER_NAMES` order) of a spec.

    With ``[fuzzy] enabled`` the damping is bounded to [damping_min, damping_max] and
    rate-limited; otherwise the band never binds (B(k) = B_t).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> p = loop_parameters(Spec())
    >>> float(p[PARAMETERS["kp"]]), float(p[PARAMETERS["env_stiffness"]]), len(p) == len(PARAMETER_NAMES)
    (150.0, 10.0, True)
    """
    imp, env, pid, c, fz = spec.impedance, spec.environment, spec.pid, spec.controller, spec.fuzzy
    alpha = math.exp(-2.0 * math.pi * c.force_filter_cutoff * c.sample_time) if c.force_filter_cutoff > 0 else 0.0
    lo, hi = (fz.damping_min, fz.damping_max) if fz.enabled else (0.0, UNBOUNDED)
    rate = fz.damping_rate_limit if fz.enabled and fz.damping_rate_limit > 0 else UNBOUNDED
    values = list(plant_parameters(spec)) + [
        imp.mass, imp.damping, imp.stiffness, env.stiffness, env.damping,
        pid.kp, pid.ki, pid.kd, pid.derivative_filter, pid.output_limit, pid.tracking_time,
        alpha, c.contact_threshold, lo, hi, rate,
    ]
    return np.array(values, dtype=float)


def admittance_matrices(mass, damping, stiffness, sample_time: float, discretization: str, flow: str):
    """Discrete admittance (Ad, Bd, Cd, Dd) of Y(s) = 1/(M s² + B s + K), eq. (20).

    Generalised bilinear transform with α = 1/2 (Tustin) or α = 1 (backward Euler), the same
    formulas as :func:`scipy.signal.cont2discrete`; the 2x2 inverse is written out so that
    the damping may be a CasADi expression that changes every sample. Both maps keep every
    stable continuous admittance stable, however large B/M is.
    """
    alpha = 0.5 if discretization == "tustin" else 1.0
    h = sample_time
    # A = [[0, 1], [-K/M, -B/M]], B_in = [0, 1/M]; G = I - α h A
    g11, g12 = 1.0, -alpha * h
    g21, g22 = alpha * h * stiffness / mass, 1.0 + alpha * h * damping / mass
    det = g11 * g22 - g12 * g21
    inv = ((g22 / det, -g12 / det), (-g21 / det, g11 / det))
    b = (1.0 - alpha) * h
    # N = I + (1-α) h A
    n11, n12, n21, n22 = 1.0, b, -b * stiffness / mass, 1.0 - b * damping / mass
    Ad = ((inv[0][0] * n11 + inv[0][1] * n21, inv[0][0] * n12 + inv[0][1] * n22),
          (inv[1][0] * n11 + inv[1][1] * n21, inv[1][0] * n12 + inv[1][1] * n22))
    Bd = (inv[0][1] * h / mass, inv[1][1] * h / mass)
    row = 0 if flow == "position" else 1
    Cd = (inv[row][0], inv[row][1])  # C G^{-1} with C = e_row^T
    Dd = alpha * Bd[row]
    return Ad, Bd, Cd, Dd


def _rk4(ode: ca.Function, x, u, theta_e, p_plant, env_k, env_d, h: float, substeps: int):
    dt = h / substeps

    def f(state):
        torque = contact_torque(state[0], state[1], theta_e, env_k, env_d)
        return ode(state, u, torque, p_plant)

    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def rk4_plant_step(ode: ca.Function, substeps: int) -> ca.Function:
    """The free plant (no contact) over one interval with its command held: the loop's RK4.

    ``plant_interval(x, [u, h], p)``: state after h seconds of command u, ``substeps`` RK4 steps,
    ``p`` as :func:`~fuzzimp.design.model.plant.plant_ode` takes it. ``fimp identify`` rolls it
    over a log's intervals (each its own h).
    """
    x, uh, p = ca.SX.sym("x", 3), ca.SX.sym("uh", 2), ca.SX.sym("p", 11)
    return ca.Function("plant_interval", [x, uh, p], [_rk4(ode, x, uh[0], 0.0, p, 0.0, 0.0, uh[1], substeps)],
                       ["x", "uh", "p"], ["x_next"])


CONTROLLER_STATE_NAMES = STATE_NAMES[3:]
MEASUREMENT_NAMES = ("position", "speed", "torque")  # encoder θ [rad], ω [rad/s], force sensor T_L [N m]
CONTROLLER_REFERENCE_NAMES = ("reference_position", "reference_speed", "desired_torque")
CONTROLLER_INFO_NAMES = ("measured_torque", "damping", "correction", "commanded", "force_error", "engaged")

STATES, REFERENCES, PARAMETERS, OUTPUTS = (Layout(n) for n in (STATE_NAMES, REFERENCE_NAMES, PARAMETER_NAMES,
                                                                OUTPUT_NAMES))
CONTROLLER_STATES, MEASUREMENTS = Layout(CONTROLLER_STATE_NAMES), Layout(MEASUREMENT_NAMES)


@functools.lru_cache(maxsize=64)
def controller_step(structure: LoopStructure, law_held: bool = False) -> ca.Function:
    """The discrete controller alone: ``(c, m, r, p, q) -> (c_next, command, info)``.

    ``c`` is the controller memory (:data:`CONTROLLER_STATE_NAMES`), ``m`` the sampled
    measurements (:data:`MEASUREMENT_NAMES`), ``r`` the reference
    (:data:`CONTROLLER_REFERENCE_NAMES`). This is the law that runs on the robot: the
    simulation (:func:`closed_loop_step`) and the generated C both call this graph.

    With ``law_held`` (a fuzzy law only) the law's output is an input instead:
    ``(c, m, r, p, q, b) -> (c_next, command, info, u)`` where ``b`` stands for
    ``damping_law.function(u[0], u[1], B_t, q)`` and ``u`` = (force error, its rate) are the
    law's inputs at this sample. Derivatives then pass through the law by the chain rule on its
    two inputs (:func:`fuzzimp.design.optimisation.sensitivity._sample`) instead of through its
    whole graph once per direction.
    """
    s = structure
    h = s.sample_time
    c = ca.SX.sym("c", len(s.controller_state_names))
    m = ca.SX.sym("m", len(MEASUREMENT_NAMES))
    r = ca.SX.sym("r", len(CONTROLLER_REFERENCE_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    q = ca.SX.sym("q", s.damping_law.n_parameters)
    P = {name: p[k] for k, name in enumerate(PARAMETER_NAMES)}
    C = {name: c[k] for k, name in enumerate(s.controller_state_names)}
    theta, omega, sensed = m[0], m[1], m[2]
    theta_r, omega_r, torque_d = r[0], r[1], r[2]

    force_line, measured, filter_next = _force_sensor(s, C, P, sensed)
    engaged = ca.fmax(C["engaged"], ca.if_else(measured > P["contact_threshold"], 1, 0))
    if s.mode == "force_tracking":
        force_error = measured - engaged * torque_d  # admittance driven by T_L - T_d
    else:
        force_error = measured  # eq. (19): driven by T_L
    force_rate = (force_error - C["previous_force_error"]) / h

    nominal = P["impedance_damping"]
    held = law_held and s.damping_law.function is not None
    b = ca.SX.sym("b", 1 if held else 0)
    if s.damping_law.function is None:
        damping = nominal
    elif held:
        damping = b[0]
    else:
        damping = s.damping_law.function(force_error, force_rate, nominal, q)
    rate_step = P["damping_rate_limit"] * h
    previous = ca.if_else(C["previous_damping"] > 0, C["previous_damping"], damping)
    damping = ca.fmin(ca.fmax(damping, previous - rate_step), previous + rate_step)
    damping = ca.fmin(ca.fmax(damping, P["damping_min"]), P["damping_max"])

    Ad, Bd, Cd, Dd = admittance_matrices(
        P["impedance_mass"], damping, P["impedance_stiffness"], h, s.discretization, s.flow
    )
    w0, w1 = C["admittance_0"], C["admittance_1"]
    correction = Cd[0] * w0 + Cd[1] * w1 + Dd * force_error  # Δθ_f (or Δθ̇_f)
    w0_next = Ad[0][0] * w0 + Ad[0][1] * w1 + Bd[0] * force_error
    w1_next = Ad[1][0] * w0 + Ad[1][1] * w1 + Bd[1] * force_error

    if s.flow == "position":
        commanded = theta_r - correction  # eq. (18): θ = θ_r - Δθ_f
        error = commanded - theta
    else:
        commanded = omega_r - correction
        error = commanded - omega

    # Discrete PID, backward-Euler filtered derivative, saturation, back-calculation.
    tf = P["derivative_filter"]
    derivative = (tf * C["pid_derivative"] + P["kd"] * (error - C["pid_previous_error"])) / (tf + h)
    raw = P["kp"] * error + C["pid_integral"] + derivative
    limit = P["output_limit"]
    command = ca.fmin(ca.fmax(raw, -limit), limit)
    integral = C["pid_integral"] + h * P["ki"] * error
    if s.antiwindup == "back_calculation":
        integral = integral + (h / P["tracking_time"]) * (command - raw)
    # The command's delay line: the plant gets the command of delay_samples samples ago.
    command_line = [command, C["previous_command"]] + [C[f"command_delay_{k}"]
                                                       for k in range(2, s.delay_samples + 1)]
    applied = command_line[s.delay_samples]

    c_next = ca.vertcat(w0_next, w1_next, integral, derivative, error, command, filter_next[0], engaged,
                        force_error, damping, *command_line[1:s.delay_samples], *force_line[:s.force_delay_samples],
                        *filter_next[1:])
    info = ca.vertcat(measured, damping, correction, commanded, force_error, engaged)
    if held:
        return ca.Function("controller_step_held", [c, m, r, p, q, b],
                           [c_next, applied, info, ca.vertcat(force_error, force_rate)],
                           ["c", "m", "r", "p", "q", "b"], ["c_next", "command", "info", "u"])
    return ca.Function("controller_step", [c, m, r, p, q], [c_next, applied, info],
                       ["c", "m", "r", "p", "q"], ["c_next", "command", "info"])


def _force_sensor(s: LoopStructure, C: dict, P: dict, sensed):
    """The force sensor's reading after its delay line, through a first- or second-order low-pass:
    (the line's entries from the newest, the measured torque, the filter's next states)."""
    force_line = [sensed] + [C[f"force_delay_{k}"] for k in range(1, s.force_delay_samples + 1)]
    torque = force_line[-1]
    if s.force_filter:  # the biquad in transposed direct form II: filtered_torque and force_filter_state
        b0, a1, a2 = s.force_filter
        measured = b0 * torque + C["filtered_torque"]
        return force_line, measured, [2.0 * b0 * torque - a1 * measured + C["force_filter_state"],
                                      b0 * torque - a2 * measured]
    alpha = P["force_filter_alpha"]
    measured = alpha * C["filtered_torque"] + (1 - alpha) * torque
    return force_line, measured, [measured]


@functools.lru_cache(maxsize=64)
def plant_step(structure: LoopStructure) -> ca.Function:
    """The plant over one sample with the command held: ``(x, u, surface, p) -> x_next``.

    RK4 with the structure's substeps, contact torque of eq. (21) at every stage; ``x`` is
    (θ, ω, i) and ``p`` the loop parameters (:data:`PARAMETER_NAMES`). The closed loop
    integrates its plant with this function, and the inner-loop linearisation
    (:func:`fuzzimp.design.model.linear.inner_loop`) differentiates it.
    """
    return _plant_interval("plant_step", structure, structure.sample_time, structure.substeps)


@functools.lru_cache(maxsize=64)
def rk4_substep(structure: LoopStructure) -> ca.Function:
    """One of :func:`plant_step`'s RK4 substeps (step h / substeps), arguments as its own: the
    range certificate's lifted stages (:func:`fuzzimp.design.model.linear.lifted_cell`)."""
    return _plant_interval("rk4_substep", structure, structure.sample_time / structure.substeps, 1)


def _plant_interval(label: str, s: LoopStructure, h: float, substeps: int) -> ca.Function:
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    surface = ca.SX.sym("surface")
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    P = {name: p[k] for k, name in enumerate(PARAMETER_NAMES)}
    x_next = _rk4(plant_ode(s.gravity_mode), x, u, surface, p[: len(PLANT_PARAMETER_NAMES)],
                  P["env_stiffness"], P["env_damping"], h, substeps)
    return ca.Function(label, [x, u, surface, p], [x_next], ["x", "u", "surface", "p"], ["x_next"])


def sampled_controller(structure: LoopStructure, x, r, p, q, b=None):
    """The contact torque of eq. (21) at the state ``x`` and the controller's sample on it
    (:func:`controller_step`'s outputs, held law if ``b`` is given): what the sample does before
    the plant integrates; :func:`closed_loop_step` and the range certificate's controller stage
    (:func:`fuzzimp.design.model.linear.lifted_cell`) both build it here."""
    P = {name: p[k] for k, name in enumerate(PARAMETER_NAMES)}
    theta_r, omega_r, theta_e, torque_d = (r[k] for k in range(4))
    theta, omega = x[0], x[1]
    torque = contact_torque(theta, omega, theta_e, P["env_stiffness"], P["env_damping"])  # eq. (21)
    controller = controller_step(structure, b is not None)(
        x[3:], ca.vertcat(theta, omega, torque), ca.vertcat(theta_r, omega_r, torque_d), p, q, *([b] if b is not None else []))
    return torque, controller


@functools.lru_cache(maxsize=64)
def closed_loop_step(structure: LoopStructure, law_held: bool = False) -> ca.Function:
    """One controller sample plus plant integration: ``step(x, r, p, q) -> (x_next, y)``.

    ``q`` holds the damping law's own parameters (empty for fixed damping). With ``law_held``
    and a fuzzy law, ``step(x, r, p, q, b) -> (x_next, y, u)``: the law's output ``b`` is an
    input and its inputs ``u`` an output (see :func:`controller_step`).
    """
    s = structure
    x = ca.SX.sym("x", len(s.state_names))
    r = ca.SX.sym("r", len(REFERENCE_NAMES))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    q = ca.SX.sym("q", s.damping_law.n_parameters)
    theta, omega, theta_e = x[0], x[1], r[2]
    held = law_held and s.damping_law.function is not None
    b = ca.SX.sym("b", 1 if held else 0)
    torque, controller = sampled_controller(s, x, r, p, q, b if held else None)
    c_next, applied, info = controller[:3]
    I = {name: info[k] for k, name in enumerate(CONTROLLER_INFO_NAMES)}
    plant_x = plant_step(s)(x[:3], applied, theta_e, p)
    x_next = ca.vertcat(plant_x, c_next)
    y = ca.vertcat(
        theta, omega, x[2], torque, I["measured_torque"], applied, I["damping"], I["correction"],
        I["commanded"], I["force_error"], I["engaged"], ca.if_else(theta > theta_e, 1, 0),
    )
    if held:
        return ca.Function("closed_loop_step_held", [x, r, p, q, b], [x_next, y, controller[3]],
                           ["x", "r", "p", "q", "b"], ["x_next", "y", "u"])
    return ca.Function("closed_loop_step", [x, r, p, q], [x_next, y], ["x", "r", "p", "q"], ["x_next", "y"])
