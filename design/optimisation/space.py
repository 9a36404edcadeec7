"""What the design optimisation works on: variables, their scaling, scenarios, eq. (22).

The transcription into an NLP (:mod:`design.optimisation.transcription`) and the solve loop
(:mod:`design.optimisation.optimise`) are built from the pieces here; nothing in this module knows about
CasADi's solvers.

* :class:`DesignSpace` — the ``[design]`` variables, each mapped to an entry of the loop's
  parameter vector ``p`` (:data:`design.model.loop.PARAMETER_NAMES`) or of the damping-law vector
  ``q`` (:func:`design.model.damping.law_parameters_for`), and scaled to O(1) by its bounds:
  ``v = lo + (hi − lo) u`` or, for positive bounds spanning at least
  :data:`LOG_SCALE_RATIO`, ``v = lo (hi/lo)^u``, so ``u ∈ [0, 1]`` either way.
* :class:`Scenario` — one closed-loop run the design must satisfy: an environment stiffness
  and (optionally) plant parameters scaled within ``[uncertainty]``.
* :func:`apply_design` — the spec with design values written into it.
* :func:`eq22_required_damping` — the K_t-safe form of eq. (22).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.model.damping import LAW_PARAMETERS, law_parameters_for
from fuzzimp.design.errors import SpecError
from fuzzimp.design.model.loop import PARAMETER_NAMES, loop_parameters
from fuzzimp.design.spec import DESIGN_VARIABLES, Spec

__all__ = [
    "EQ22_SMOOTHING",
    "LOG_SCALE_RATIO",
    "UNCERTAIN_PLANT_FIELDS",
    "DesignSpace",
    "Scenario",
    "apply_design",
    "design_space",
    "design_values",
    "corner_scenarios",
    "eq22_required_damping",
    "eq22_required_damping_smooth",
    "INTEGRAL_ZERO_MARGIN",
    "min_integral_gain",
    "lowest_damping_name",
    "stiffness_samples",
    "uncertainty_scenarios",
]

LOG_SCALE_RATIO = 10.0  # bounds 0 < lo with hi/lo at least this are scaled logarithmically
# √K_t has an infinite slope at K_t = 0; the NLP uses √(K_t + ε) − √ε <= √K_t instead, which
# only raises the required damping (conservative), by at most √ε / (√(K_t + 2 K_e) − √K_t):
# < 2e-5 relative for K_e >= 1 N m/rad and K_t <= 1 N m/rad.
EQ22_SMOOTHING = 1e-10  # ε [N m/rad]

# [uncertainty] field -> loop parameter it scales; K_em moves with K_T (one constant in SI units)
UNCERTAIN_PLANT_FIELDS = {
    "inertia": "motor_inertia",
    "damping": "motor_damping",
    "torque_constant": "torque_constant",
    "resistance": "resistance",
    "inductance": "inductance",
}

PLANT_SYMBOLS = {"inertia": "J", "damping": "b", "torque_constant": "K_T", "resistance": "R", "inductance": "L"}

_DIRECT = {  # design variable -> loop parameter of the same quantity
    "impedance.mass": "impedance_mass",
    "impedance.damping": "impedance_damping",
    "impedance.stiffness": "impedance_stiffness",
    "pid.kp": "kp",
    "pid.ki": "ki",
    "pid.kd": "kd",
    "fuzzy.damping_min": "damping_min",
    "fuzzy.damping_max": "damping_max",
}
_WIDTH = re.compile(r"^fuzzy\.widths\[(\d+)\]$")


def _target(name: str) -> tuple[str, int]:
    """Where a design variable enters the graph: ("p", index) or ("q", index)."""
    if name in _DIRECT:
        return "p", PARAMETER_NAMES.index(_DIRECT[name])
    field = name.removeprefix("fuzzy.")
    if field in LAW_PARAMETERS:
        return "q", LAW_PARAMETERS.index(field)
    match = _WIDTH.match(name)
    if match:
        return "q", len(LAW_PARAMETERS) + int(match.group(1))
    raise SpecError("design.variables", name, "one of " + ", ".join(DESIGN_VARIABLES[:11]) + ", fuzzy.widths[k]")


@dataclass(frozen=True, slots=True)
class DesignSpace:
    """Design variables, their bounds and their scaling to ``u ∈ [0, 1]``.

    Attributes
    ----------
    names : tuple of str
        Spec fields (:data:`design.spec.DESIGN_VARIABLES`), in ``[design] variables`` order.
    lower, upper : ndarray (n,)
        Bounds in the variables' own units.
    logarithmic : ndarray of bool (n,)
        Whether ``u`` maps logarithmically (positive bounds spanning a ratio >= LOG_SCALE_RATIO).
    targets : tuple of (str, int)
        ``("p", k)`` or ``("q", k)``: the graph entry each variable sets.
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    logarithmic: np.ndarray
    targets: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        return len(self.names)

    def to_unit(self, values: Sequence[float]) -> np.ndarray:
        """Scaled coordinates ``u`` (0 at the lower bound, 1 at the upper) of design values."""
        v = np.asarray(values, float)
        span = self.upper - self.lower
        linear = np.divide(v - self.lower, span, out=np.zeros_like(v), where=span > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            logs = np.log(np.where(self.logarithmic, v / self.lower, 1.0)) / np.log(
                np.where(self.logarithmic, self.upper / self.lower, math.e))
        return np.where(self.logarithmic, logs, linear)

    def from_unit(self, u, exp=np.exp):
        """Design values of scaled coordinates (numbers, or CasADi expressions with ``exp=ca.exp``)."""
        lo, hi = self.lower, self.upper
        out = []
        for k in range(self.size):
            if self.logarithmic[k]:
                out.append(lo[k] * exp(u[k] * math.log(hi[k] / lo[k])))
            else:
                out.append(lo[k] + (hi[k] - lo[k]) * u[k])
        return out


def design_space(spec: Spec) -> DesignSpace:
    """The spec's ``[design]`` variables as a :class:`DesignSpace`.

    Raises
    ------
    SpecError
        A fuzzy membership width is a variable while the table controller is selected (the
        table is precomputed from the spec's widths, so they do not enter the graph).
    """
    d = spec.design
    lower, upper = np.array(d.lower, float), np.array(d.upper, float)
    logarithmic = (lower > 0) & (upper >= LOG_SCALE_RATIO * lower)
    targets = []
    for k, name in enumerate(d.variables):
        if _WIDTH.match(name) and spec.fuzzy.controller == "table":
            raise SpecError(f"design.variables[{k}]", name, "no membership widths with fuzzy.controller = \"table\"",
                            "the table is precomputed from fuzzy.widths; design with controller = \"continuous\"")
        targets.append(_target(name))
    return DesignSpace(tuple(d.variables), lower, upper, logarithmic, tuple(targets))


def _base_widths(spec: Spec) -> np.ndarray:
    return law_parameters_for(spec)[len(LAW_PARAMETERS):]


def design_values(spec: Spec, names: Sequence[str]) -> np.ndarray:
    """Current values of design variables in a spec."""
    widths = _base_widths(spec) if spec.fuzzy.enabled else np.zeros(0)
    out = []
    for name in names:
        match = _WIDTH.match(name)
        if match:
            out.append(float(widths[int(match.group(1))]))
        else:
            section, _, field = name.partition(".")
            out.append(float(getattr(getattr(spec, section), field)))
    return np.array(out)


def apply_design(spec: Spec, parameters: Mapping[str, float]) -> Spec:
    """The spec with design values applied (``dataclasses.replace`` section by section).

    Parameters
    ----------
    spec : Spec
    parameters : mapping
        ``{"impedance.damping": 0.45, "fuzzy.widths[3]": 0.2, ...}``; names from
        :data:`design.spec.DESIGN_VARIABLES`.

    Raises
    ------
    SpecError
        An unknown name, a non-finite value, or a value the spec section rejects.
    """
    changes: dict[str, dict[str, object]] = {}
    widths: np.ndarray | None = None
    for name, value in parameters.items():
        if name not in DESIGN_VARIABLES:
            raise SpecError("design parameter", name, "one of " + ", ".join(DESIGN_VARIABLES[:11]) + ", fuzzy.widths[k]")
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not math.isfinite(value):
            raise SpecError(name, value, "a finite number")
        match = _WIDTH.match(name)
        if match:
            if not spec.fuzzy.enabled:
                raise SpecError(name, value, "a width of an enabled [fuzzy] controller", "set fuzzy.enabled = true")
            if widths is None:
                widths = _base_widths(spec).copy()
            widths[int(match.group(1))] = float(value)
            continue
        section, _, field = name.partition(".")
        changes.setdefault(section, {})[field] = float(value)
    if widths is not None:
        changes.setdefault("fuzzy", {})["widths"] = tuple(float(w) for w in widths)
    sections = {section: dataclasses.replace(getattr(spec, section), **fields) for section, fields in changes.items()}
    return dataclasses.replace(spec, **sections)


@dataclass(frozen=True, slots=True)
class Scenario:
    """One closed-loop run a design must satisfy.

    Attributes
    ----------
    env_stiffness : float
        K_e [N m/rad].
    plant_scale : tuple of (str, float)
        ``[uncertainty]`` field -> multiplier of the nominal value (empty: nominal plant).
    origin : str
        ``"sample"`` (multi-model sample set) or ``"worst-case round k"``.
    """

    env_stiffness: float
    plant_scale: tuple[tuple[str, float], ...] = ()
    origin: str = "sample"

    @property
    def label(self) -> str:
        """``K_e=100, J×1.0500, b×0.9000, …``: the plant factors by their symbols (console and report)."""
        text = f"K_e={self.env_stiffness:.4g}"
        for name, factor in self.plant_scale:
            text += f", {PLANT_SYMBOLS[name]}×{factor:.4f}"
        return text

    def parameter_column(self, spec: Spec) -> np.ndarray:
        """Loop parameter vector (:data:`design.model.loop.PARAMETER_NAMES` order) of this run."""
        p = loop_parameters(spec).copy()
        p[PARAMETER_NAMES.index("env_stiffness")] = self.env_stiffness
        for field, factor in self.plant_scale:
            p[PARAMETER_NAMES.index(UNCERTAIN_PLANT_FIELDS[field])] *= factor
            if field == "torque_constant":
                p[PARAMETER_NAMES.index("emf_constant")] *= factor
        return p

    def to_dict(self) -> dict[str, object]:
        return {"env_stiffness": self.env_stiffness, "plant_scale": dict(self.plant_scale), "origin": self.origin}


def stiffness_samples(spec: Spec, points: int | None = None) -> np.ndarray:
    """Log-spaced K_e over ``environment.stiffness_range``, both ends included."""
    lo, hi = spec.environment.stiffness_range
    n = spec.design.stiffness_samples if points is None else points
    if hi <= lo:
        return np.array([lo])
    if n == 1:
        return np.array([math.sqrt(lo * hi)])  # one sample: the geometric middle of the range
    return np.logspace(math.log10(lo), math.log10(hi), n)


def uncertainty_scenarios(spec: Spec, rng: np.random.Generator, n: int, origin: str = "draw") -> list[Scenario]:
    """``n`` seeded draws: plant parameters uniform within ±``[uncertainty]``, K_e log-uniform.

    The same distribution as the verification's Monte Carlo (K_T and K_em move together).
    """
    lo, hi = spec.environment.stiffness_range
    u = spec.uncertainty
    factors = {field: rng.uniform(1 - getattr(u, field), 1 + getattr(u, field), n) for field in UNCERTAIN_PLANT_FIELDS}
    stiffness = np.exp(rng.uniform(math.log(lo), math.log(hi), n))
    return [Scenario(float(stiffness[k]), tuple((f, float(factors[f][k])) for f in UNCERTAIN_PLANT_FIELDS), origin)
            for k in range(n)]


def corner_scenarios(spec: Spec, env_stiffness: Sequence[float], origin: str = "corner") -> list[Scenario]:
    """Every vertex of the ``[uncertainty]`` box (2^5 plant corners) at each stiffness.

    Seeded draws rarely land near a vertex in five dimensions (within 10 % of the half-width
    of a vertex in every coordinate with probability 0.1^5), and the worst plant usually sits
    at one: a design meeting every goal on 16 seeded draws overshot 50 % at K_e = 100 with the
    heavy, lightly damped motor of small R and L (measured while building the worst-case
    search; the verification's 64-draw Monte Carlo had found 34 %).
    """
    u = spec.uncertainty
    fields = [f for f in UNCERTAIN_PLANT_FIELDS if getattr(u, f) > 0]
    if not fields:  # no tolerances: the nominal plant, which the caller already has
        return []
    out = []
    for k_e in env_stiffness:
        for signs in itertools.product((-1.0, 1.0), repeat=len(fields)):
            scale = tuple((f, 1.0 + s * getattr(u, f)) for f, s in zip(fields, signs))
            out.append(Scenario(float(k_e), scale, origin))
    return out


def eq22_required_damping(mass, stiffness, env_stiffness):
    """Smallest B_t meeting eq. (22): B_t >= √M_t (√(K_t + 2 K_e) − √K_t).

    Eq. (22), ξ >= ½(√(1 + 2k) − 1) with ξ = B_t/(2√(K_t M_t)) and k = K_e/K_t, multiplied by
    2√(K_t M_t); finite as K_t -> 0 (then B_t >= √(2 K_e M_t)). Numbers or arrays.
    """
    return np.sqrt(mass) * (np.sqrt(stiffness + 2.0 * np.asarray(env_stiffness)) - np.sqrt(stiffness))


def eq22_required_damping_smooth(mass, stiffness, env_stiffness, sqrt=np.sqrt):
    """The NLP's form of :func:`eq22_required_damping`: √K_t -> √(K_t + ε) − √ε (see EQ22_SMOOTHING).

    Never below the exact bound; differentiable at K_t = 0. ``sqrt=ca.sqrt`` for expressions.
    """
    eps = EQ22_SMOOTHING
    return sqrt(mass) * (sqrt(stiffness + 2.0 * env_stiffness) - (sqrt(stiffness + eps) - math.sqrt(eps)))


INTEGRAL_ZERO_MARGIN = 0.02  # the NLP asks K_i/K_p >= (1 + margin) λ_min


def min_integral_gain(kp, rate):
    """Smallest K_i the design allows: K_i/K_p [1/s], the PID's slow zero, at least (1 + margin) ``rate``.

    K_i/K_p is ≈ the decay rate of the closed-loop mode near that zero.

    The PID's zeros are the roots of K_d s² + K_p s + K_i; for K_i ≪ K_p²/K_d the slow one sits
    at −K_i/K_p (the exact root is a little faster, so K_i/K_p is the conservative side). The
    inner loop's high gain pulls a closed-loop pole next to it, whatever the environment: a
    design can meet every response goal with a tiny K_i by near pole-zero cancellation and still
    carry a mode with a time constant of tens of seconds (measured on the default axis:
    K_i/K_p = 0.0269 1/s gave the exact loop's slowest decay 0.0272 1/s at every K_e; 0.0996
    gave 0.104). The design NLP keeps K_i/K_p >= ``verify.min_decay_rate`` (the decay the
    verification requires); the exact spectral radius in ``verify`` stays the judge. Numbers or
    CasADi expressions: the NLP row and the start repair both use it.
    """
    return rate * (1.0 + INTEGRAL_ZERO_MARGIN) * kp


def lowest_damping_name(spec: Spec) -> str:
    """The damping eq. (22) is checked on: B_min of an enabled fuzzy law, else B_t."""
    return "damping_min" if spec.fuzzy.enabled else "impedance_damping"
