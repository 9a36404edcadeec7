"""The sections of a specification: one frozen, validated dataclass per physical concept.

Units are written once, beside each field, as the field's metadata (:func:`~fuzzimp.design.display.quantity`),
so each section's ``repr`` shows them: ``Motor(inertia=0.01 kg m², damping=0.1 N m s/rad, ...)``.
An invalid section cannot be constructed: every ``__post_init__`` raises
:class:`~fuzzimp.errors.SpecError` naming ``section.field``, the value and what is allowed.
The whole :class:`~fuzzimp.design.spec.Spec` and its TOML mapping and hash are in
:mod:`fuzzimp.design.spec`, which re-exports every name here.

Examples
--------
>>> Motor()
Motor(inertia=0.01 kg m², damping=0.1 N m s/rad, emf_constant=0.01 V s/rad, torque_constant=0.01 N m/A, resistance=1.0 ohm, inductance=0.5 H)
>>> Motor() == Motor(inertia=0.01), unit_of(Environment, "stiffness_range")
(True, 'N m/rad')
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import ClassVar

from fuzzimp.errors import SpecError
from fuzzimp.design.display import fields_repr, quantity, unit_of
from fuzzimp.design.validation import (
    field_name,
    require_choice,
    require_finite,
    require_int_range,
    require_interval,
    require_nonnegative,
    require_positive,
)

__all__ = [
    "Motor",
    "Transmission",
    "Loads",
    "ImpedanceTarget",
    "Environment",
    "Pid",
    "Controller",
    "Scenario",
    "Goals",
    "Uncertainty",
    "Verification",
    "Fuzzy",
    "DesignProblem",
    "Compute",
    "Identification",
    "IDENTIFIABLE",
    "DESIGN_VARIABLES",
    "FUZZY_WIDTHS",
    "SCENARIO_KINDS",
    "STABILITY_CONSTRAINTS",
    "unit_of",
]


@dataclass(frozen=True, slots=True, repr=False)
class Motor:
    """BLDC motor of the linear driver, eqs. (1)-(3), (5)-(6) of the seed."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "motor"
    inertia: float = quantity(0.01, "kg m²")  # J  rotor inertia of eq. (5)
    damping: float = quantity(0.1, "N m s/rad")  # B  viscous damping of eq. (5)
    emf_constant: float = quantity(0.01, "V s/rad")  # K_em  back-emf constant of eq. (3)
    torque_constant: float = quantity(0.01, "N m/A")  # K_T  torque constant of eq. (2)
    resistance: float = quantity(1.0, "ohm")  # R  armature resistance of eq. (1)
    inductance: float = quantity(0.5, "H")  # L  armature inductance of eq. (1)

    def __post_init__(self) -> None:
        require_positive(self, "inertia", "emf_constant", "torque_constant", "resistance", "inductance")
        require_nonnegative(self, "damping")


@dataclass(frozen=True, slots=True, repr=False)
class Transmission:
    """Speed ratio of the driver (eq. 4), PWM stage (eq. 15) and how the reduction reflects loads.

    ``convention = "physical"``: motor-side inertia J_eq = J_m + n² J_link and damping
    b_eq = b_m + n² (b_link + viscous friction), output loads reflected by n
    (:mod:`fuzzimp.design.model.plant`). ``"seed"``: the seed's eq. (6) as printed,
    T_em/n = J θ̈_n + B θ̇_n + T (effective motor-side inertia n J); the link terms must be 0.
    With n = 1 and no link terms the two are the same model.
    """

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "transmission"
    speed_ratio: float = 1.0  # n = dθ/dθ_n, dimensionless, eq. (4)
    pwm_gain: float = quantity(1.0, "V per command unit")  # C_PWM = U_a/U_c  eq. (15)
    screw_lead: float = quantity(0.0, "m/rad")  # output-shaft rotation -> linear travel; 0 = rotational units only
    convention: str = "physical"  # "physical" | "seed"
    link_inertia: float = quantity(0.0, "kg m²")  # J_link  at the output shaft (reflected to the motor by n^2)
    link_damping: float = quantity(0.0, "N m s/rad")  # b_link  at the output shaft (reflected by n^2)

    def __post_init__(self) -> None:
        require_positive(self, "speed_ratio", "pwm_gain")
        require_nonnegative(self, "screw_lead", "link_inertia", "link_damping")
        require_choice(self, "convention", ("physical", "seed"))
        if self.convention == "seed" and (self.link_inertia or self.link_damping):
            raise SpecError("transmission.convention", "seed", "physical when transmission.link_inertia or "
                            "link_damping is set (the seed's eq. (6) has no link-side terms)",
                            f"link_inertia = {self.link_inertia:g}, link_damping = {self.link_damping:g}")


@dataclass(frozen=True, slots=True, repr=False)
class Loads:
    """Gravity T_g and friction T_f of eq. (5), acting at the output shaft."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "loads"
    gravity_torque: float = quantity(0.0, "N m")  # constant, or amplitude of m g l cos(θ)
    gravity_mode: str = "constant"  # "constant" | "cosine"
    # at the output shaft: reflected by n^2 (physical), added to b (seed)
    viscous_friction: float = quantity(0.0, "N m s/rad")
    coulomb_friction: float = quantity(0.0, "N m")  # T_c in T_c tanh(ω/ω_s)
    friction_smoothing: float = quantity(0.01, "rad/s")  # ω_s  velocity scale of the smooth Coulomb law

    def __post_init__(self) -> None:
        require_finite(self, "gravity_torque")
        require_choice(self, "gravity_mode", ("constant", "cosine"))
        require_nonnegative(self, "viscous_friction", "coulomb_friction")
        require_positive(self, "friction_smoothing")


@dataclass(frozen=True, slots=True, repr=False)
class ImpedanceTarget:
    """Target impedance Z(s) = M s^2 + B s + K of eq. (20) and how the admittance is used."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "impedance"
    mass: float = quantity(0.01, "kg m²")  # M_t
    damping: float = quantity(0.1, "N m s/rad")  # B_t
    stiffness: float = quantity(0.01, "N m/rad")  # K_t; 0 allowed in force-tracking mode
    mode: str = "force_tracking"  # "force_tracking": driven by T_L - T_d; "impedance": by T_L
    flow: str = "position"  # "position": Δθ_f corrects θ_r (Fig. 1); "speed": Δθ̇ corrects ω_r (Fig. 7)
    discretization: str = "tustin"  # "tustin" | "backward_euler"

    def __post_init__(self) -> None:
        require_positive(self, "mass", "damping")
        require_nonnegative(self, "stiffness")
        require_choice(self, "mode", ("force_tracking", "impedance"))
        require_choice(self, "flow", ("position", "speed"))
        require_choice(self, "discretization", ("tustin", "backward_euler"))
        if self.mode == "impedance" and self.stiffness == 0.0:
            raise SpecError(
                field_name(self, "stiffness"), self.stiffness, "> 0 in impedance mode",
                "use mode = \"force_tracking\" for K_t = 0",
            )

    @property
    def damping_ratio(self) -> float:
        """ξ = B_t / (2 sqrt(K_t M_t)) of eq. (22); inf when K_t = 0."""
        if self.stiffness == 0.0:
            return math.inf
        return self.damping / (2.0 * math.sqrt(self.stiffness * self.mass))


@dataclass(frozen=True, slots=True, repr=False)
class Environment:
    """Contact surface of eq. (21): unilateral spring K_e (with damping D_e) at θ_e."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "environment"
    stiffness: float = quantity(10.0, "N m/rad")  # K_e  nominal
    stiffness_range: tuple[float, float] = quantity((1.0, 100.0), "N m/rad")  # range the design must cover
    position: float = quantity(0.1, "rad")  # θ_e
    damping: float = quantity(0.0, "N m s/rad")  # D_e

    def __post_init__(self) -> None:
        require_positive(self, "stiffness")
        require_interval(self, "stiffness_range", positive=True)
        require_finite(self, "position")
        require_nonnegative(self, "damping")


@dataclass(frozen=True, slots=True, repr=False)
class Pid:
    """Discrete inner-loop PID position (or speed) controller."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "pid"
    kp: float = quantity(150.0, "command units/rad")
    ki: float = quantity(50.0, "command units/(rad s)")
    kd: float = quantity(80.0, "command units s/rad")
    derivative_filter: float = quantity(0.005, "s")  # T_f  first-order filter on the derivative
    output_limit: float = quantity(24.0, "command units")  # |U_c| <= limit (PWM / voltage limit)
    antiwindup: str = "back_calculation"  # "back_calculation" | "none"
    tracking_time: float = quantity(0.05, "s")  # T_t  back-calculation time constant

    def __post_init__(self) -> None:
        require_nonnegative(self, "kp", "ki", "kd")
        require_positive(self, "derivative_filter", "output_limit", "tracking_time")
        require_choice(self, "antiwindup", ("back_calculation", "none"))


MAX_DELAY_SAMPLES = 10  # the longest delay line a spec's loop is built with (command or force sensor)
DELAY_SCAN_SAMPLES = 32  # the delay margin's scan tries every command delay up to this many samples


@dataclass(frozen=True, slots=True, repr=False)
class Controller:
    """Sampling and measurement chain of the discrete controller."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "controller"
    sample_time: float = quantity(0.001, "s")  # T_s
    substeps: int = 0  # RK4 substeps per sample for the plant; 0 = choose from the fastest mode
    delay_samples: int = 0  # samples between the PID's command and the plant (computation, fieldbus, drive)
    force_delay_samples: int = 0  # samples between the force sensor's reading and the controller
    force_filter_cutoff: float = quantity(0.0, "Hz")  # force-sensor low-pass; 0 = none
    force_filter_order: int = 1  # 1: first order; 2: ω²/(s² + 2ζω s + ω²), bilinear prewarped at the cutoff
    force_filter_damping: float = 0.7071  # ζ of the second-order filter
    contact_threshold: float = quantity(0.002, "N m")  # measured torque that latches "in contact"

    def __post_init__(self) -> None:
        require_positive(self, "sample_time")
        require_int_range(self, "substeps", 0, 10_000)
        require_int_range(self, "delay_samples", 0, MAX_DELAY_SAMPLES)
        require_int_range(self, "force_delay_samples", 0, MAX_DELAY_SAMPLES)
        require_int_range(self, "force_filter_order", 1, 2)
        if not (isinstance(self.force_filter_damping, (int, float)) and 0.05 <= self.force_filter_damping <= 10.0):
            raise SpecError(field_name(self, "force_filter_damping"), self.force_filter_damping,
                            "a damping ratio in [0.05, 10]")
        if self.force_filter_order == 2 and not self.force_filter_cutoff > 0:
            raise SpecError(field_name(self, "force_filter_cutoff"), self.force_filter_cutoff,
                            "> 0 with controller.force_filter_order = 2 (the second-order filter's natural frequency)")
        require_nonnegative(self, "force_filter_cutoff", "contact_threshold")
        if self.force_filter_cutoff >= 0.5 / self.sample_time:
            raise SpecError(
                field_name(self, "force_filter_cutoff"), self.force_filter_cutoff,
                f"below the Nyquist frequency {0.5 / self.sample_time:g} Hz",
            )


SCENARIO_KINDS = ("step", "ramp", "approach_and_press", "retract", "moving_surface")


@dataclass(frozen=True, slots=True, repr=False)
class Scenario:
    """Reference trajectory θ_r(t), desired torque T_d(t) and surface motion θ_e(t).

    Kinds:
      * ``step``: starts at rest on the surface, T_d steps 0 -> desired_torque at step_time.
      * ``ramp``: as step, T_d ramps to desired_torque over ramp_time.
      * ``approach_and_press``: free motion from start_position at approach_speed towards
        θ_e + press_depth, impact, then force tracking of desired_torque once contact latches.
      * ``retract``: approach_and_press, then at retract_time T_d -> 0 and θ_r returns to
        start_position at approach_speed (loss of contact).
      * ``moving_surface``: approach_and_press on a surface θ_e(t) = θ_e + A sin(2π f t)
        starting at retract_time (a curved mould passing under the tool).
    """

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "scenario"
    kind: str = "approach_and_press"
    duration: float = quantity(10.0, "s")
    start_position: float = quantity(0.0, "rad")  # θ(0)
    approach_speed: float = quantity(0.05, "rad/s")
    press_depth: float = quantity(0.02, "rad")  # how far past θ_e the reference goes
    desired_torque: float = quantity(0.05, "N m")  # T_d
    step_time: float = quantity(0.5, "s")
    ramp_time: float = quantity(1.0, "s")
    retract_time: float = quantity(7.0, "s")
    surface_amplitude: float = quantity(0.005, "rad")
    surface_frequency: float = quantity(0.5, "Hz")

    def __post_init__(self) -> None:
        require_choice(self, "kind", SCENARIO_KINDS)
        require_positive(self, "duration", "approach_speed", "ramp_time")
        require_finite(self, "start_position", "press_depth", "surface_amplitude")
        require_nonnegative(self, "desired_torque", "step_time", "retract_time", "surface_frequency")


@dataclass(frozen=True, slots=True, repr=False)
class Goals:
    """Performance goals checked at every environment stiffness (force response of the scenario)."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "goals"
    max_overshoot_pct: float = quantity(20.0, "%")  # of T_d
    settling_time: float = quantity(3.0, "s")  # into ±2 % of T_d, from first contact
    # |T* − T_d|: the final value the press settles to (finite press: at its end)
    steady_state_error: float = quantity(0.001, "N m")
    peak_torque: float = quantity(0.075, "N m")
    iae: float = quantity(0.05, "N m s")  # ∫|T_L − T_d| dt over the press phase
    # time without contact force (θ <= θ_e or T_L = 0) after first contact, over the whole press
    # (the window and the future after it); 0: the tool must never leave the part (polishing, moulding)
    # The seed's axis cannot hold contact at the seed's approach on a 100 N m/rad surface (no design of
    # the default space does, measured: docs/design.md), so the embedded default admits the impact
    # rebound of the shipped designs (searched worst 0.145 s) and no more; a polishing axis sets 0.
    max_contact_loss: float = quantity(0.15, "s")
    # Objective weights of the design optimisation (each goal's value divided by its limit).
    overshoot_weight: float = 0.0
    settling_weight: float = 0.0
    steady_state_weight: float = 0.0
    peak_weight: float = 0.0
    iae_weight: float = 1.0
    contact_loss_weight: float = 0.0  # needs max_contact_loss > 0 (the value is divided by the limit)

    def __post_init__(self) -> None:
        require_positive(self, "max_overshoot_pct", "settling_time", "steady_state_error", "peak_torque", "iae")
        require_nonnegative(self, "max_contact_loss", "overshoot_weight", "settling_weight", "steady_state_weight",
                            "peak_weight", "iae_weight", "contact_loss_weight")
        if self.contact_loss_weight > 0 and self.max_contact_loss == 0:
            raise SpecError(field_name(self, "contact_loss_weight"), self.contact_loss_weight,
                            "0 while goals.max_contact_loss = 0 (the objective divides each goal by its limit; "
                            "a zero limit is a constraint, not a term: set a limit > 0 to weigh it)")


@dataclass(frozen=True, slots=True, repr=False)
class Uncertainty:
    """Relative tolerances (±fraction of nominal) for robust checks and Monte Carlo: the plant's,
    and the fuzzy law's quantization ranges T_E, T_EC where they are free on the axis (retuned at
    commissioning, or an A/D scale that is not known exactly), each constant over a press."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "uncertainty"
    inertia: float = 0.05
    damping: float = 0.1
    torque_constant: float = 0.025
    resistance: float = 0.05
    inductance: float = 0.05
    fuzzy_error_range: float = 0.0  # of fuzzy.error_range (T_E); needs fuzzy.enabled
    fuzzy_change_range: float = 0.0  # of fuzzy.change_range (T_EC); needs fuzzy.enabled

    def __post_init__(self) -> None:
        for name in ("inertia", "damping", "torque_constant", "resistance", "inductance", "fuzzy_error_range",
                     "fuzzy_change_range"):
            require_nonnegative(self, name)
            if getattr(self, name) >= 1.0:
                raise SpecError(field_name(self, name), getattr(self, name), "a fraction in [0, 1)")


@dataclass(frozen=True, slots=True, repr=False)
class Verification:
    """How the verification samples the stiffness range and the plant uncertainty."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "verify"
    grid_points: int = 41  # log-spaced K_e samples, both ends included
    monte_carlo_samples: int = 64
    monte_carlo_pass_rate: float = 1.0  # required fraction of draws meeting each goal
    seed: int = 2018  # rng seed of the Monte Carlo draw
    min_decay_rate: float = quantity(0.1, "1/s")  # demand ρ(A) <= exp(−rate T_s); `fimp design` keeps K_i/K_p above it
    lmi_stiffness_points: int = 5  # K_e samples of the LMI vertex set
    lmi_damping_points: int = 3  # B samples of the LMI vertex set
    min_gain_margin_db: float = quantity(6.0, "dB")
    min_phase_margin_deg: float = quantity(30.0, "deg")
    search_starts: int = 3  # starts per goal of the adversarial worst-case search; 0 = not run
    box_certificate: bool = True  # lmi_range_certificate proves the tolerance box too (false: nominal plant only)
    min_stiffness_margin: float = 2.0  # stability must be proved up to this multiple of the range's upper end
    min_delay_margin: int = 1  # samples of command delay beyond controller.delay_samples the loop must stay stable with

    def __post_init__(self) -> None:
        if not (isinstance(self.min_stiffness_margin, (int, float)) and math.isfinite(self.min_stiffness_margin)
                and 1.0 <= self.min_stiffness_margin <= 100.0):
            raise SpecError(field_name(self, "min_stiffness_margin"), self.min_stiffness_margin,
                            "a factor in [1, 100] (the stiffness margin proved above the range's upper end)")
        if not isinstance(self.box_certificate, bool):
            raise SpecError(field_name(self, "box_certificate"), self.box_certificate, "true or false")
        require_int_range(self, "grid_points", 2, 100_000)
        require_int_range(self, "min_delay_margin", 0, DELAY_SCAN_SAMPLES)
        require_int_range(self, "search_starts", 0, 100)
        require_int_range(self, "monte_carlo_samples", 0, 1_000_000)
        require_int_range(self, "seed", 0, 2**63 - 1)
        require_int_range(self, "lmi_stiffness_points", 2, 200)
        require_int_range(self, "lmi_damping_points", 1, 50)
        require_nonnegative(self, "min_gain_margin_db", "min_phase_margin_deg")
        require_positive(self, "min_decay_rate")
        if not 0.0 < self.monte_carlo_pass_rate <= 1.0:
            raise SpecError(field_name(self, "monte_carlo_pass_rate"), self.monte_carlo_pass_rate, "a fraction in (0, 1]")


STABILITY_CONSTRAINTS = ("eq22", "exact", "none")  # design.stability

FUZZY_WIDTHS = 21  # 7 terms × (E, EC, output)


@dataclass(frozen=True, slots=True, repr=False)
class Fuzzy:
    """Self-adjusting fuzzy damping B(k) of Figure 10: B = B_t + output_gain · u(E, EC).

    u is the output of the seed's 49-rule Mamdani FIS (rows E = force error, columns EC = its
    change) on universes normalised by ``error_range`` and ``change_range`` (inputs saturate at
    the universe edge), evaluated continuously or by the quantized table of eqs. 23-30; B(k)
    is then bounded to [damping_min, damping_max] and optionally rate-limited.
    """

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "fuzzy"
    enabled: bool = False
    damping_min: float = quantity(0.05, "N m s/rad")  # B_min
    damping_max: float = quantity(1.0, "N m s/rad")  # B_max
    damping_rate_limit: float = quantity(0.0, "N m s/rad per s")  # 0 = no limit
    controller: str = "continuous"  # "continuous" FIS | "table" (quantized, eqs. 23-30)
    operators: str = "matlab"  # "matlab" (min/max, 101-point centroid) | "smooth" (prod/sum, exact)
    error_range: float = quantity(0.05, "N m")  # T_m of E: E/T_m in [-1, 1]
    change_range: float = quantity(0.5, "N m/s")  # T_m of EC
    output_gain: float = quantity(0.5, "N m s/rad")  # per unit of the FIS output
    levels: int = 6  # n of eq. 23 (table controller)
    stages: int = 1  # 1 = eqs. 24-26, 2 = eqs. 27-30, ...
    companding: float = 0.0  # μ of the self-adjusting (μ-law) quantizer; 0 = linear
    widths: tuple[float, ...] = ()  # 21 Gaussian σ (E NB..PB, EC NB..PB, output NB..PB) on [-1, 1]; () = default
    LIST_FIELDS: ClassVar[dict[str, type]] = {"widths": float}

    def __post_init__(self) -> None:
        require_positive(self, "damping_min", "damping_max", "error_range", "change_range")
        if self.widths:
            if len(self.widths) != FUZZY_WIDTHS or not all(math.isfinite(w) and w > 0 for w in self.widths):
                raise SpecError(field_name(self, "widths"), list(self.widths),
                                f"{FUZZY_WIDTHS} finite σ > 0 (7 for E, 7 for EC, 7 for the output), or [] for the default")
        require_nonnegative(self, "damping_rate_limit", "output_gain", "companding")
        require_choice(self, "controller", ("continuous", "table"))
        require_choice(self, "operators", ("matlab", "smooth"))
        require_int_range(self, "levels", 1, 1000)
        require_int_range(self, "stages", 1, 6)
        if self.damping_min > self.damping_max:
            raise SpecError(field_name(self, "damping_min"), self.damping_min,
                            f"<= fuzzy.damping_max = {self.damping_max}")



DESIGN_VARIABLES = (
    "impedance.mass", "impedance.damping", "impedance.stiffness", "pid.kp", "pid.ki", "pid.kd",
    "fuzzy.damping_min", "fuzzy.damping_max", "fuzzy.output_gain", "fuzzy.error_range", "fuzzy.change_range",
) + tuple(f"fuzzy.widths[{k}]" for k in range(FUZZY_WIDTHS))


@dataclass(frozen=True, slots=True, repr=False)
class DesignProblem:
    """What the design optimisation may change, within which bounds, and how it samples.

    ``variables`` names spec fields (``DESIGN_VARIABLES``); ``lower``/``upper`` bound them and
    ``initial`` (empty = the spec's current values) starts the solver.
    """

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "design"
    variables: tuple[str, ...] = ("impedance.damping", "impedance.mass", "impedance.stiffness", "pid.kp", "pid.kd",
                                  "pid.ki")
    lower: tuple[float, ...] = (0.01, 0.001, 0.0, 50.0, 10.0, 0.0)
    upper: tuple[float, ...] = (5.0, 0.1, 1.0, 400.0, 200.0, 200.0)
    initial: tuple[float, ...] = ()
    stiffness_samples: int = 5  # log-spaced K_e samples of the multi-model NLP, both ends included
    horizon: float = quantity(0.0, "s")  # simulated horizon of the NLP; 0 = scenario.duration
    # "eq22": the lowest damping meets eq. (22) at every sample; "exact": every mode of the exact
    # sampled loop decays at verify.min_decay_rate (eq. 22 then reported as information); "none"
    stability: str = "eq22"
    smooth_operators: bool = True  # optimise with prod/sum and smooth max, re-check with the target operators
    max_rounds: int = 3  # worst-case rounds (add the worst scenario, re-solve)
    multistart: int = 1
    seed: int = 0
    max_iterations: int = 300
    LIST_FIELDS: ClassVar[dict[str, type]] = {"variables": str, "lower": float, "upper": float, "initial": float}
    REPLACED: ClassVar[dict[str, str]] = {
        "eq22_constraint": 'design.stability = "eq22" (for true) or "none" (for false), or "exact"'}

    def __post_init__(self) -> None:
        n = len(self.variables)
        for k, name in enumerate(self.variables):
            if name not in DESIGN_VARIABLES:
                raise SpecError(f"design.variables[{k}]", name, "one of " + ", ".join(DESIGN_VARIABLES[:11])
                                + ", fuzzy.widths[0..20]")
        if len(set(self.variables)) != n:
            raise SpecError("design.variables", list(self.variables), "names without repetition")
        for key in ("lower", "upper") + (("initial",) if self.initial else ()):
            values = getattr(self, key)
            if len(values) != n:
                raise SpecError(f"design.{key}", list(values), f"{n} numbers, one per design.variables entry")
            if not all(math.isfinite(v) for v in values):
                raise SpecError(f"design.{key}", list(values), "finite numbers")
        for k, (name, lo, hi) in enumerate(zip(self.variables, self.lower, self.upper)):
            if lo > hi:
                raise SpecError(f"design.lower[{k}]", lo, f"<= design.upper[{k}] = {hi} ({name})")
            if self.initial and not lo <= self.initial[k] <= hi:
                raise SpecError(f"design.initial[{k}]", self.initial[k], f"within [{lo}, {hi}] ({name})")
        require_int_range(self, "stiffness_samples", 1, 1000)
        require_nonnegative(self, "horizon")
        require_int_range(self, "max_rounds", 1, 100)
        require_int_range(self, "multistart", 1, 1000)
        require_int_range(self, "seed", 0, 2**63 - 1)
        require_int_range(self, "max_iterations", 1, 100_000)
        require_choice(self, "stability", STABILITY_CONSTRAINTS)


@dataclass(frozen=True, slots=True, repr=False)
class Compute:
    """How rollouts are evaluated; never what they compute (so not part of :func:`spec_hash`)."""

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "compute"
    backend: str = "auto"  # "auto" (compiled when a C compiler works, else the VM) | "compiled" | "vm"
    threads: int = 0  # threads a compiled batch splits its runs over (0: one per core this process may use)
    scheduler: str = ""  # "tcp://host:8786", "local:N" (N local worker processes); "" = $DASK_SCHEDULER_ADDRESS or none
    task_timeout: float = quantity(600.0, "s")  # a cluster batch fails when no task finishes for this long
    connect_timeout: float = quantity(10.0, "s")  # reaching the scheduler (and its answer) takes at most this long
    # waiting for its workers (local:N: all N; an address: one) at most this long
    worker_timeout: float = quantity(60.0, "s")
    # false: the range certificate replays only a fresh run's own cells from the cache (every inequality
    # re-verified; the record is that run's to the bit). true: any earlier run's, and a near loop's
    # cells as the first cut (faster for a new design), but the cells recorded then depend on the cache
    certificate_hints: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.certificate_hints, bool):
            raise SpecError(field_name(self, "certificate_hints"), self.certificate_hints, "true or false")
        require_choice(self, "backend", ("auto", "compiled", "vm"))
        require_int_range(self, "threads", 0, 1024)
        require_positive(self, "task_timeout", "connect_timeout", "worker_timeout")
        if self.scheduler and "://" not in self.scheduler and not re.fullmatch(r"local(:[1-9][0-9]*)?",
                                                                              self.scheduler):
            raise SpecError(field_name(self, "scheduler"), self.scheduler,
                            "a scheduler address such as tcp://host:8786, local or local:N (N worker processes "
                            "on this machine), or \"\" for none")
        # local:N beyond this machine's cap is refused where the spec is used (the CLI, before any work;
        # executor_for), not here: a recorded spec must load on any machine (fimp verify --reproduce)


IDENTIFIABLE = ("motor.inertia", "motor.damping", "motor.emf_constant", "motor.torque_constant",
                "motor.resistance", "motor.inductance", "transmission.link_inertia", "transmission.link_damping",
                "loads.viscous_friction", "loads.coulomb_friction")  # identify.parameters


@dataclass(frozen=True, slots=True, repr=False)
class Identification:
    """How ``fimp identify`` estimates the motor from a free-space log and K_e from a contact log.

    How, not what: like ``[compute]`` it is left out of :func:`spec_hash` (an identified spec is a
    new spec anyway, with its own hash).
    """

    __repr__ = fields_repr
    SECTION: ClassVar[str] = "identify"
    parameters: tuple[str, ...] = ("motor.inertia", "motor.damping", "motor.torque_constant", "motor.resistance",
                                   "motor.inductance")
    emf_equals_torque_constant: bool = True  # K_em follows the estimated K_T (equal in SI units)
    multistart: int = 3  # IPOPT starts: the spec's values, then log-uniform draws within x/÷ 2 of them
    seed: int = 0
    max_iterations: int = 200
    # fraction; identified: standard error at most this fraction (so within 3 % at 3 errors)
    max_relative_error: float = 0.01
    command_limit: float = quantity(0.0, "command units")  # |command| at or above it is saturated; 0 = pid.output_limit
    command_delay_samples: int = 0  # rows between a logged command and the axis receiving it
    # > 0: the delay is estimated among command_delay_samples … this many rows (the fit's profile likelihood);
    # 0: it is command_delay_samples
    max_command_delay_samples: int = 0
    confidence: float = 0.95  # of the contact stiffness and damping intervals
    stiffness_margin: float = 1.25  # suggested stiffness_range = [low / margin, high * margin] of the measured
    # identified.toml's [uncertainty]: the box holding the estimate's confidence ellipsoid at this many standard errors
    confidence_sigma: float = 3.0
    # "auto": on a joint with a reduction (speed_ratio != 1 or link terms) loads.coulomb_friction is tested
    # too unless listed; "fixed": the spec's friction is kept
    friction: str = "auto"
    # a motor.damping estimate above this multiple of the spec's (the datasheet's) is flagged as implausible
    max_damping_ratio: float = 3.0
    LIST_FIELDS: ClassVar[dict[str, type]] = {"parameters": str}

    def __post_init__(self) -> None:
        if not self.parameters:
            raise SpecError("identify.parameters", [], "at least one of " + ", ".join(IDENTIFIABLE))
        for k, name in enumerate(self.parameters):
            if name not in IDENTIFIABLE:
                raise SpecError(f"identify.parameters[{k}]", name, "one of " + ", ".join(IDENTIFIABLE))
        if len(set(self.parameters)) != len(self.parameters):
            raise SpecError("identify.parameters", list(self.parameters), "names without repetition")
        if (self.emf_equals_torque_constant and "motor.emf_constant" in self.parameters):
            raise SpecError("identify.parameters", list(self.parameters),
                            "no motor.emf_constant while identify.emf_equals_torque_constant = true (it follows "
                            "motor.torque_constant)", "set emf_equals_torque_constant = false to estimate both")
        require_int_range(self, "multistart", 1, 100)
        require_int_range(self, "seed", 0, 2**63 - 1)
        require_int_range(self, "max_iterations", 1, 100_000)
        require_nonnegative(self, "command_limit")
        require_int_range(self, "command_delay_samples", 0, 1000)
        require_int_range(self, "max_command_delay_samples", 0, 1000)
        if 0 < self.max_command_delay_samples <= self.command_delay_samples:
            raise SpecError(field_name(self, "max_command_delay_samples"), self.max_command_delay_samples,
                            f"0 (no search) or more than identify.command_delay_samples = {self.command_delay_samples} "
                            "(the search runs from it)")
        require_positive(self, "max_relative_error")
        if not 0.0 < self.confidence < 1.0:
            raise SpecError(field_name(self, "confidence"), self.confidence, "a fraction in (0, 1)")
        if not self.stiffness_margin >= 1.0:
            raise SpecError(field_name(self, "stiffness_margin"), self.stiffness_margin, "a factor >= 1")
        if not (isinstance(self.confidence_sigma, (int, float)) and 0.5 <= self.confidence_sigma <= 10.0):
            raise SpecError(field_name(self, "confidence_sigma"), self.confidence_sigma,
                            "a number of standard errors in [0.5, 10]")
        require_choice(self, "friction", ("auto", "fixed"))
        if not (isinstance(self.max_damping_ratio, (int, float)) and self.max_damping_ratio > 1.0
                and math.isfinite(self.max_damping_ratio)):
            raise SpecError(field_name(self, "max_damping_ratio"), self.max_damping_ratio, "a finite factor > 1")
