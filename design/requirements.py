"""The rules of the domain, each written once: what the optimiser aims at is what the verifier checks.

* **eq. (22)** — :func:`eq22_required_damping` (the K_t-safe form the verdict reports) and
  :func:`eq22_required_damping_smooth` (the NLP's differentiable, never less conservative form);
* **the lowest damping of a law** — :func:`lowest_damping` (B_min of an enabled fuzzy law, else
  B_t), which eq. (22) is judged on, with its spec field and loop parameter; the dampings the
  exact stability is judged at (:func:`damping_extremes`) and the LMI's (:func:`lmi_dampings`);
* **the stiffness grid** — :func:`stiffness_grid`, log-spaced over ``environment.stiffness_range``;
* **plant cases** — :class:`PlantCase` (a stiffness and plant factors within ``[uncertainty]``),
  :func:`plant_draws` (the one Monte Carlo distribution: the verification's Monte Carlo and the
  design's worst-case search both draw from it) and :func:`tolerance_vertices` (every corner of
  the tolerance box);
* **goals** — :data:`GOALS`: each ``[goals]`` entry as one :class:`Goal` record, every piece a
  consumer needs (the metric of :class:`~fuzzimp.design.simulation.metrics.ForceMetrics` that
  measures it, whether it is judged on the magnitude or over the whole press, its unit, title,
  console label and report header, the keys of its search surrogate and NLP rows, which
  :func:`check_goal_table` checks against the consumers' tables at import); :func:`goal_value`;
  :data:`METRICS`, the label and unit of each metric a console prints;
* **the PID's slow zero** — :func:`min_integral_gain`, the decay-rate floor the design keeps;
* **the checks** — :func:`requirements`: every verification check's name, comparison and limit
  as a function of the spec. The checks decide with it, the design's post-checks too, and
  :func:`fuzzimp.verify.audit.audit_verdict` re-derives a written verdict from it.

Examples
--------
>>> from fuzzimp.design.spec import Spec
>>> spec = Spec()
>>> [round(float(k), 3) for k in stiffness_grid(spec, 3)]
[1.0, 10.0, 100.0]
>>> round(float(eq22_required_damping(0.01, 0.01, 100.0)), 4)  # the seed's impedance at K_e = 100
1.4042
>>> lowest_damping(spec), LOWEST_DAMPING_FIELD["fixed"]
(0.1, 'impedance.damping')
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import operator
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.model.loop import PARAMETERS, loop_parameters
from fuzzimp.design.spec import Goals, Spec

__all__ = [
    "COMPARISONS",
    "GOAL_CHECKS",
    "RANGE_CHECK",
    "SEARCH_CHECKS",
    "Requirement",
    "requirement",
    "requirements",
    "EQ22_SMOOTHING",
    "GOALS",
    "Goal",
    "METRICS",
    "Metric",
    "check_goal_table",
    "INTEGRAL_ZERO_MARGIN",
    "LOWEST_DAMPING_FIELD",
    "LOWEST_DAMPING_PARAMETER",
    "PLANT_SYMBOLS",
    "PLANT_TOLERANCES",
    "LAW_TOLERANCES",
    "TOLERANCES",
    "scaled_law",
    "case_columns",
    "tolerance_fields",
    "free_law_fields",
    "PlantCase",
    "EQ22_CHECK",
    "eq22_required",
    "eq22_required_damping",
    "eq22_required_damping_smooth",
    "goal",
    "goal_value",
    "damping_extremes",
    "damping_ends",
    "lmi_dampings",
    "damping_extreme_parameters",
    "decay_limit",
    "law_kind",
    "lowest_damping",
    "min_integral_gain",
    "plant_draws",
    "stiffness_grid",
    "tolerance_vertices",
]

# ----------------------------------------------------------------------------- eq. (22)

# √K_t has an infinite slope at K_t = 0; the NLP uses √(K_t + ε) − √ε <= √K_t instead, which
# only raises the required damping (conservative), by at most √ε / (√(K_t + 2 K_e) − √K_t):
# < 2e-5 relative for K_e >= 1 N m/rad and K_t <= 1 N m/rad.
EQ22_SMOOTHING = 1e-10  # ε [N m/rad]


def eq22_required_damping(mass, stiffness, env_stiffness):
    """Smallest B_t meeting eq. (22): B_t >= √M_t (√(K_t + 2 K_e) − √K_t).

    Eq. (22), ξ >= ½(√(1 + 2k) − 1) with ξ = B_t/(2√(K_t M_t)) and k = K_e/K_t, multiplied by
    2√(K_t M_t); finite as K_t -> 0 (then B_t >= √(2 K_e M_t)). Numbers or arrays.

    Examples
    --------
    The seed's M_t = 0.01, K_t = 0.01 against K_e = 4: √0.01 (√8.01 − √0.01) = 0.1(2.8302 − 0.1):

    >>> round(float(eq22_required_damping(0.01, 0.01, 4.0)), 6)
    0.273019
    >>> eq22_required_damping(0.01, 0.0, [0.5, 2.0]).round(6).tolist()  # K_t = 0: √(2 K_e M_t)
    [0.1, 0.2]
    """
    return np.sqrt(mass) * (np.sqrt(stiffness + 2.0 * np.asarray(env_stiffness)) - np.sqrt(stiffness))


def eq22_required_damping_smooth(mass, stiffness, env_stiffness, sqrt=np.sqrt):
    """The NLP's form of :func:`eq22_required_damping`: √K_t -> √(K_t + ε) − √ε (see EQ22_SMOOTHING).

    Never below the exact bound; differentiable at K_t = 0. ``sqrt=ca.sqrt`` for expressions.
    """
    eps = EQ22_SMOOTHING
    return sqrt(mass) * (sqrt(stiffness + 2.0 * env_stiffness) - (sqrt(stiffness + eps) - math.sqrt(eps)))


# ----------------------------------------------------------------------------- the lowest damping

# Eq. (22) and the exact stability are judged on the lowest damping the law can reach.
LOWEST_DAMPING_FIELD = {"fixed": "impedance.damping", "fuzzy": "fuzzy.damping_min"}
LOWEST_DAMPING_PARAMETER = {"fixed": "impedance_damping", "fuzzy": "damping_min"}


def law_kind(spec: Spec) -> str:
    """``"fuzzy"`` when the self-adjusting damping is on, else ``"fixed"``."""
    return "fuzzy" if spec.fuzzy.enabled else "fixed"


def lowest_damping(spec: Spec) -> float:
    """The lowest damping the spec's law can reach [N m s/rad]: B_min (fuzzy) or B_t (fixed)."""
    return spec.fuzzy.damping_min if spec.fuzzy.enabled else spec.impedance.damping


def damping_extremes(spec: Spec) -> tuple[float, ...]:
    """The dampings the exact stability is judged at: (B_t,) or (B_min, B_max) of a fuzzy law."""
    return (spec.fuzzy.damping_min, spec.fuzzy.damping_max) if spec.fuzzy.enabled else (spec.impedance.damping,)


def damping_ends(spec: Spec) -> tuple[float, ...]:
    """The distinct ends of the damping range, ascending: what the stability scans and the range
    certificate take (a fuzzy law with B_min = B_max has one).

    >>> from fuzzimp.design.spec import spec_from_mapping
    >>> damping_ends(spec_from_mapping({"fuzzy": {"enabled": True, "damping_min": 0.3, "damping_max": 0.3}}))
    (0.3,)
    """
    return tuple(sorted(set(damping_extremes(spec))))


def lmi_dampings(spec: Spec) -> np.ndarray:
    """The dampings of the LMI check's vertex set [N m s/rad]: ``verify.lmi_damping_points`` evenly
    over the :func:`damping_extremes` [B_min, B_max] of a fuzzy law, both ends included; B_t alone
    with fixed damping.

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec, spec_from_mapping
    >>> lmi_dampings(Spec()).tolist()
    [0.1]
    >>> fuzzy = spec_from_mapping({"fuzzy": {"enabled": True, "damping_min": 0.2, "damping_max": 0.6}})
    >>> lmi_dampings(fuzzy).tolist()  # verify.lmi_damping_points = 3
    [0.2, 0.4, 0.6]
    """
    ends = damping_extremes(spec)
    return np.linspace(*ends, spec.verify.lmi_damping_points) if len(ends) == 2 else np.array(ends)


def damping_extreme_parameters(spec: Spec) -> tuple[str, ...]:
    """The loop parameters holding :func:`damping_extremes`: ``("impedance_damping",)`` or B_min, B_max."""
    return ("damping_min", "damping_max") if spec.fuzzy.enabled else ("impedance_damping",)


# ----------------------------------------------------------------------------- decay and margins


def decay_limit(spec: Spec) -> float:
    """Largest spectral radius allowed: every mode decays at ``verify.min_decay_rate`` or faster,
    ρ(A) <= exp(−rate · T_s)."""
    return math.exp(-spec.verify.min_decay_rate * spec.controller.sample_time)


# ----------------------------------------------------------------------------- the stiffness grid


def stiffness_grid(spec: Spec, points: int) -> np.ndarray:
    """``points`` log-spaced K_e [N m/rad] over ``environment.stiffness_range``, both ends included.

    One point is the geometric middle of the range; a degenerate range is its one value.

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec, spec_from_mapping
    >>> spec = spec_from_mapping({"environment": {"stiffness_range": [1.0, 100.0]}})
    >>> stiffness_grid(spec, 3).tolist(), stiffness_grid(spec, 1).tolist()
    ([1.0, 10.0, 100.0], [10.0])
    """
    lo, hi = spec.environment.stiffness_range
    if hi <= lo:
        return np.array([lo])
    if points == 1:
        return np.array([math.sqrt(lo * hi)])
    return np.logspace(math.log10(lo), math.log10(hi), points)


# ----------------------------------------------------------------------------- plant cases

# [uncertainty] field -> the loop parameter it scales; K_em moves with K_T (one constant in SI units)
PLANT_TOLERANCES = {
    "inertia": "motor_inertia",
    "damping": "motor_damping",
    "torque_constant": "torque_constant",
    "resistance": "resistance",
    "inductance": "inductance",
}
# [uncertainty] field -> the entry of the fuzzy law's q it scales (T_E, T_EC: LAW_PARAMETERS order).
# Not the plant's: the linearised loop's A does not read them (B(k) stays in [B_min, B_max]), so the
# range certificate has no axis for them; the Monte Carlo, the vertices and the search do.
LAW_TOLERANCES = {"fuzzy_error_range": 0, "fuzzy_change_range": 1}
TOLERANCES = (*PLANT_TOLERANCES, *LAW_TOLERANCES)  # every factor a PlantCase may carry, in this order


def factor_parameters(field: str) -> tuple[str, ...]:
    """The loop parameters an ``[uncertainty]`` plant factor multiplies: its own, and K_em with
    K_T (one constant of the motor in SI units); none for a factor of the law's q."""
    if field in LAW_TOLERANCES:
        return ()
    return (PLANT_TOLERANCES[field],) + (("emf_constant",) if field == "torque_constant" else ())


def scaled_plant(parameters: np.ndarray, plant_scale) -> np.ndarray:
    """A copy of a loop parameter column with each plant ``(field, factor)`` of ``plant_scale`` applied."""
    p = np.array(parameters, dtype=float)
    for field, factor in plant_scale:
        for name in factor_parameters(field):
            p[PARAMETERS[name]] *= factor
    return p


def scaled_law(law_parameters: np.ndarray, plant_scale) -> np.ndarray:
    """A copy of the law's ``q`` with each law ``(field, factor)`` of ``plant_scale`` applied."""
    q = np.array(law_parameters, dtype=float)
    for field, factor in plant_scale:
        if field in LAW_TOLERANCES:
            q[LAW_TOLERANCES[field]] *= factor
    return q


def tolerance_fields(spec: Spec) -> tuple[str, ...]:
    """The ``[uncertainty]`` fields with a non-zero tolerance, :data:`TOLERANCES` order."""
    return tuple(f for f in TOLERANCES if getattr(spec.uncertainty, f) > 0)


def free_law_fields(spec: Spec) -> tuple[str, ...]:
    """The fuzzy law's ``[uncertainty]`` fields with a non-zero tolerance (its free ranges)."""
    return tuple(f for f in tolerance_fields(spec) if f in LAW_TOLERANCES)


PLANT_SYMBOLS = {"inertia": "J", "damping": "b", "torque_constant": "K_T", "resistance": "R", "inductance": "L",
                 "fuzzy_error_range": "T_E", "fuzzy_change_range": "T_EC"}


@dataclass(frozen=True, slots=True)
class PlantCase:
    """One closed-loop run a design must satisfy: a stiffness and a plant within the tolerance box.

    Attributes
    ----------
    env_stiffness : float
        K_e [N m/rad].
    plant_scale : tuple of (str, float)
        ``[uncertainty]`` field -> multiplier of the nominal value (empty: nominal plant).
    origin : str
        Where the case comes from: ``"sample"``, ``"search grid"``, ``"draw"``, ``"worst case, round k"``…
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
        """Loop parameter vector (:data:`~fuzzimp.design.model.loop.PARAMETER_NAMES` order) of this run."""
        p = loop_parameters(spec).copy()
        p[PARAMETERS["env_stiffness"]] = self.env_stiffness
        return scaled_plant(p, self.plant_scale)

    def law_column(self, spec: Spec) -> np.ndarray:
        """The damping law's ``q`` of this run: the spec's, with its law factors applied (empty
        for fixed damping)."""
        from fuzzimp.design.model.damping import law_parameters_for

        return scaled_law(law_parameters_for(spec), self.plant_scale) if spec.fuzzy.enabled else np.zeros(0)

    def to_dict(self) -> dict[str, object]:
        return {"env_stiffness": self.env_stiffness, "plant_scale": dict(self.plant_scale), "origin": self.origin}


def case_columns(spec: Spec, cases: Sequence[PlantCase]) -> tuple[np.ndarray, np.ndarray]:
    """The loop parameters (n_p, n) and the damping law's ``q`` (n_q, n; n_q = 0 for fixed damping)
    of each case, for ``simulate_batch(spec, parameters=P, law_parameters=Q)``."""
    P = np.column_stack([case.parameter_column(spec) for case in cases])
    Q = np.column_stack([case.law_column(spec) for case in cases]) if spec.fuzzy.enabled else np.zeros((0, len(cases)))
    return P, Q


def plant_draws(spec: Spec, rng: np.random.Generator, n: int, origin: str = "draw") -> list[PlantCase]:
    """``n`` seeded draws of the one Monte Carlo distribution: every plant factor uniform within
    ±``[uncertainty]``, K_e log-uniform over the range (K_T and K_em move together).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> draws = plant_draws(Spec(), np.random.default_rng(0), 100)  # J within ±5 %, K_e in [1, 100]
    >>> all(0.95 <= dict(d.plant_scale)["inertia"] <= 1.05 and 1 <= d.env_stiffness <= 100 for d in draws)
    True
    """
    lo, hi = spec.environment.stiffness_range
    u = spec.uncertainty
    factors = {field: rng.uniform(1 - getattr(u, field), 1 + getattr(u, field), n) for field in PLANT_TOLERANCES}
    stiffness = np.exp(rng.uniform(math.log(lo), math.log(hi), n))
    # The law's factors after the stiffness, and only where they are free: without them the draws
    # are the ones they always were
    law = free_law_fields(spec)
    factors |= {field: rng.uniform(1 - getattr(u, field), 1 + getattr(u, field), n) for field in law}
    fields = (*PLANT_TOLERANCES, *law)
    return [PlantCase(float(stiffness[k]), tuple((f, float(factors[f][k])) for f in fields), origin)
            for k in range(n)]


def tolerance_vertices(spec: Spec, env_stiffness: Sequence[float], origin: str = "corner") -> list[PlantCase]:
    """Every vertex of the ``[uncertainty]`` box (2^5 plant corners; 2^7 with the fuzzy law's two
    quantization ranges free) at each stiffness.

    Seeded draws rarely land near a vertex in five dimensions (within 10 % of the half-width
    of a vertex in every coordinate with probability 0.1^5), and the worst plant usually sits
    at one: a design meeting every goal on 16 seeded draws overshot 50 % at K_e = 100 with the
    heavy, lightly damped motor of small R and L (measured while building the worst-case
    search; the verification's 64-draw Monte Carlo had found 34 %).
    """
    u = spec.uncertainty
    fields = tolerance_fields(spec)
    if not fields:  # no tolerances: the nominal plant, which the caller already has
        return []
    out = []
    for k_e in env_stiffness:
        for signs in itertools.product((-1.0, 1.0), repeat=len(fields)):
            scale = tuple((f, 1.0 + s * getattr(u, f)) for f, s in zip(fields, signs))
            out.append(PlantCase(float(k_e), scale, origin))
    return out


# ----------------------------------------------------------------------------- goals


@dataclass(frozen=True, slots=True, kw_only=True)
class Goal:
    """One ``[goals]`` entry and every piece a consumer needs of it, in one record.

    Each consumer reads its piece here; the pieces that name an entry of a consumer's table
    (``surrogate``, ``nlp_rows``) are checked against that table when the consumer is imported
    (:func:`check_goal_table`), so a goal with a piece missing or unknown stops the import.

    Attributes
    ----------
    name : str
        Field of :class:`~fuzzimp.design.spec.Goals` holding the limit.
    metric : str
        Field of :class:`~fuzzimp.design.simulation.metrics.ForceMetrics` that measures it.
    weight : str
        Field of :class:`~fuzzimp.design.spec.Goals` holding its objective weight.
    unit : str
        Unit of the metric and the limit (``"N m"``); the console prints it after the value.
    title : str
        The goal in words, for check titles and reasons (``"force settling time (2 %)"``).
    label : str
        Its short console label (``"settling time"``), printed before the value and :attr:`unit`.
    column : str
        Its column in the report's table of goals per sample, shown as :attr:`header`.
    whole_press : bool
        Judged over the run's whole press (the simulated window and its closed-form future,
        :mod:`fuzzimp.design.simulation.tail`), not only the window: the sweep's evidence then
        records how far each run's future reaches.
    surrogate : str
        Key of its smooth surrogate in the worst-case search
        (``_SURROGATES`` of :mod:`fuzzimp.design.optimisation.adversarial`).
    nlp_rows : str
        Key of the row builder that constrains it in the design NLP
        (``_GOAL_ROWS`` of :mod:`fuzzimp.design.optimisation.transcription`; goals may share one).
    absolute : bool
        Judged on the metric's magnitude.
    """

    name: str
    metric: str
    weight: str
    unit: str
    title: str
    label: str
    column: str
    whole_press: bool
    surrogate: str
    nlp_rows: str
    absolute: bool = False

    def __post_init__(self) -> None:
        for piece in ("name", "metric", "weight", "unit", "title", "label", "column", "surrogate", "nlp_rows"):
            if not isinstance(getattr(self, piece), str) or not getattr(self, piece):
                raise ValueError(f"goal {self.name!r}: {piece} = {getattr(self, piece)!r} is invalid: expected a "
                                 f"non-empty string (every goal carries every piece of its record)")
        for flag in ("whole_press", "absolute"):
            if not isinstance(getattr(self, flag), bool):
                raise ValueError(f"goal {self.name!r}: {flag} = {getattr(self, flag)!r} is invalid: expected a bool")
        fields = {f.name for f in dataclasses.fields(Goals)}
        for piece in ("name", "weight"):
            if getattr(self, piece) not in fields:
                raise ValueError(f"goal {self.name!r}: {piece} = {getattr(self, piece)!r} is not a field of "
                                 f"[goals] (it has {', '.join(sorted(fields))})")

    @property
    def header(self) -> str:
        """The report's column header: :attr:`column` and :attr:`unit` (``"settling [s]"``)."""
        return f"{self.column} [{self.unit}]"

    def limit(self, goals) -> float:
        return float(getattr(goals, self.name))

    def limit_for_spec(self, spec: Spec) -> float:
        return self.limit(spec.goals)

    def weight_of(self, goals) -> float:
        return float(getattr(goals, self.weight))


GOALS = (
    Goal(name="max_overshoot_pct", metric="overshoot_pct", weight="overshoot_weight", unit="%",
         title="force overshoot", label="overshoot", column="overshoot", whole_press=True,
         surrogate="overshoot", nlp_rows="peak"),
    Goal(name="settling_time", metric="settling_time", weight="settling_weight", unit="s",
         title="force settling time (2 %)", label="settling time", column="settling", whole_press=True,
         surrogate="settling", nlp_rows="settling"),
    Goal(name="steady_state_error", metric="steady_state_error", weight="steady_state_weight", unit="N m",
         title="steady-state force error |T_L − T_d|", label="steady-state error", column="steady-state error",
         whole_press=True, surrogate="steady_state", nlp_rows="steady_state", absolute=True),
    Goal(name="peak_torque", metric="peak_torque", weight="peak_weight", unit="N m",
         title="peak contact torque", label="peak torque", column="peak torque", whole_press=True,
         surrogate="peak", nlp_rows="peak"),
    Goal(name="iae", metric="iae", weight="iae_weight", unit="N m s",
         title="integral of absolute force error", label="IAE", column="IAE", whole_press=False,
         surrogate="iae", nlp_rows="iae"),
    Goal(name="max_contact_loss", metric="contact_loss_time", weight="contact_loss_weight", unit="s",
         title="time out of contact after first contact", label="time out of contact", column="out of contact",
         whole_press=True, surrogate="contact_loss", nlp_rows="contact"),
)


def _by_name(goals: Sequence[Goal]) -> dict[str, Goal]:
    out: dict[str, Goal] = {}
    for g in goals:
        if g.name in out:
            raise ValueError(f"two goals are called {g.name!r}: each [goals] entry has one record")
        out[g.name] = g
    return out


_GOALS = _by_name(GOALS)


def goal(name: str) -> Goal:
    """The goal called ``name``; KeyError naming it and the goals there are if there is none."""
    try:
        return _GOALS[name]
    except KeyError:
        raise KeyError(f"no goal is called {name!r} (the goals are {', '.join(_GOALS)})") from None


def check_goal_table(piece: str, table: Collection[str], owner: str, goals: Sequence[Goal] | None = None) -> None:
    """Every goal's ``piece`` (a field of :class:`Goal` naming an entry of a consumer's table) is a
    key of ``table``, and every key of ``table`` is some goal's (``goals``: :data:`GOALS`): else
    ImportError naming the goals and keys. A consumer calls it on its own table when it is
    imported, so a goal added without its entry (or an entry left without its goal) stops the
    import instead of being dispatched to another goal's entry.

    Examples
    --------
    >>> check_goal_table("nlp_rows", {"peak", "settling", "steady_state", "iae", "contact"}, "the NLP")
    >>> check_goal_table("surrogate", {"overshoot"}, "a search", GOALS[:1])
    >>> check_goal_table("surrogate", {"overshoot"}, "a search", GOALS[:2])
    Traceback (most recent call last):
    ...
    ImportError: a search has no entry for the goal(s) settling_time (surrogate 'settling'): ...
    """
    goals = GOALS if goals is None else goals
    missing = [g for g in goals if getattr(g, piece) not in table]
    unused = sorted(set(table) - {getattr(g, piece) for g in goals})
    if missing:
        raise ImportError(f"{owner} has no entry for the goal(s) {', '.join(g.name for g in missing)} "
                          f"({', '.join(f'{piece} {getattr(g, piece)!r}' for g in missing)}): add one, or correct "
                          f"the goal's {piece} (the entries are {', '.join(map(repr, table))})")
    if unused:
        raise ImportError(f"{owner} has entries no goal names as its {piece}: {', '.join(map(repr, unused))} "
                          "(remove them, or name them in a goal's record)")


@dataclass(frozen=True, slots=True)
class Metric:
    """A measured quantity of :class:`~fuzzimp.design.simulation.metrics.ForceMetrics` as a console
    prints it: ``label``, the value of field ``name``, and its unit (the field's own, written once
    in ForceMetrics)."""

    name: str  # field of ForceMetrics
    label: str

    @property
    def unit(self) -> str:
        from fuzzimp.design.display import unit_of
        from fuzzimp.design.simulation.metrics import ForceMetrics  # the rollouts: only when printed

        return unit_of(ForceMetrics, self.name)


def _goal_metric(name: str) -> Metric:
    g = goal(name)
    return Metric(g.metric, g.label)


# What `fimp simulate` prints of one run, in order: the goals' metrics with their goals' labels and
# units, and the run's other quantities.
METRICS = (
    Metric("contact_time", "contact at"),
    _goal_metric("peak_torque"),
    Metric("impact_peak", "impact peak"),
    _goal_metric("max_overshoot_pct"),
    _goal_metric("settling_time"),
    _goal_metric("steady_state_error"),
    Metric("final_torque", "final torque"),
    _goal_metric("iae"),
)


def goal_value(metrics, g: Goal) -> float:
    """The value a goal is judged on, from one run's metrics: inf where it is undefined (a goal that
    cannot be measured is not met)."""
    raw = float(getattr(metrics, g.metric))
    value = abs(raw) if g.absolute else raw
    return value if math.isfinite(value) else math.inf


# ----------------------------------------------------------------------------- the PID's slow zero

INTEGRAL_ZERO_MARGIN = 0.02  # the NLP asks K_i/K_p >= (1 + margin) λ_min


def min_integral_gain(kp, rate):
    """Smallest K_i the design allows: K_i/K_p [1/s], the PID's slow zero, at least (1 + margin) ``rate``.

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


# ----------------------------------------------------------------------------- the checks

COMPARISONS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}
GOAL_CHECKS = tuple(f"sweep_{g.name}" for g in GOALS)
SEARCH_CHECKS = tuple(f"search_{g.name}" for g in GOALS)


@dataclass(frozen=True, slots=True)
class Requirement:
    """One check of the verification: passed iff ``value <comparison> limit(spec)``.

    ``summary`` is the requirement in a few words, as the report's traceability table names it.
    """

    name: str
    comparison: str
    unit: str
    limit: Callable[[Spec], float]
    summary: str

    def limit_for(self, spec: Spec) -> float:
        return float(self.limit(spec))


EQ22_CHECK = "eq22_stability_bound"
RANGE_CHECK = "lmi_range_certificate"
_DESIGN = Requirement("design_feasible", "<=", "problems", lambda s: 0.0, "design record matches the spec")
_TABLE: tuple[Requirement, ...] = (
    Requirement(EQ22_CHECK, ">=", "× required", lambda s: 1.0, "eq. (22) damping bound"),
    Requirement("exact_spectral_radius", "<=", "", decay_limit, "exact sampled-loop stability"),
    Requirement("stiffness_margin", ">=", "N m/rad",
                lambda s: s.verify.min_stiffness_margin * s.environment.stiffness_range[1],
                "stiffness margin k_e,max"),
    Requirement("delay_margin", ">=", "samples", lambda s: s.verify.min_delay_margin,
                "delay margin (samples of command delay beyond controller.delay_samples)"),
    *(Requirement(f"sweep_{g.name}", "<=", g.unit, g.limit_for_spec, f"{g.title} goal") for g in GOALS),
    Requirement("lmi_common_lyapunov", "<", "per sample", lambda s: 1.0, "LMI stability certificate"),
    Requirement(RANGE_CHECK, "<=", "of the box", lambda s: 0.0,
                "stability proved over the whole stiffness and damping ranges and tolerance box"),
    Requirement("monte_carlo", ">=", "fraction", lambda s: s.verify.monte_carlo_pass_rate,
                "Monte Carlo pass rate"),
    *(Requirement(f"search_{g.name}", "<=", g.unit, g.limit_for_spec, f"{g.title} goal, searched worst case")
      for g in GOALS),
    Requirement("inner_gain_margin", ">=", "dB", lambda s: s.verify.min_gain_margin_db, "inner-loop gain margin"),
    Requirement("inner_phase_margin", ">=", "deg", lambda s: s.verify.min_phase_margin_deg,
                "inner-loop phase margin"),
)
_BY_NAME = {r.name: r for r in (_DESIGN, *_TABLE)}


def requirements(spec: Spec, *, design: bool) -> tuple[Requirement, ...]:
    """The checks a verification of ``spec`` must hold, in verdict order (``design``: a design
    record is verified, which adds ``design_feasible``).

    Eq. (22) is a requirement unless ``design.stability = "exact"``: then the exact sampled loop
    (its spectral radius, the stiffness margin and the LMI certificate, required always) decides
    stability, and eq. (22) is reported as information in ``exact_spectral_radius``'s evidence.
    """
    table = tuple(r for r in _TABLE if r.name != EQ22_CHECK or eq22_required(spec))
    return ((_DESIGN,) if design else ()) + table


def eq22_required(spec: Spec) -> bool:
    """Whether eq. (22) is a check of the verdict (else information): not with ``design.stability = "exact"``."""
    return spec.design.stability != "exact"


def requirement(name: str) -> Requirement:
    """The requirement of the check called ``name`` (KeyError if there is none)."""
    return _BY_NAME[name]
