"""Every tunable of the design optimisation, typed, in one place, with the measurement that chose it.

The spec's ``[design]`` section says *what* to design (variables, bounds, samples, rounds);
these settings say *how* the NLP is built and solved. They are frozen dataclasses validated on
construction: ``optimise(spec, settings=DesignSettings(nlp=NlpSettings(aggregate_chunk=0)))``
runs the one-row-per-sample ablation without touching a module global.

Examples
--------
>>> settings = DesignSettings()
>>> settings.nlp.goal_margin, settings.search.worst_case_draws, settings.nlp.ipopt["hessian_approximation"]
(0.02, 16, 'limited-memory')
>>> NlpSettings(goal_margin=0.5)
Traceback (most recent call last):
...
fuzzimp.errors.SpecError: settings.nlp.goal_margin = 0.5 is invalid: expected a fraction in [0, 0.2)
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Mapping
from dataclasses import dataclass, field

from fuzzimp.errors import SpecError

__all__ = ["IPOPT_DEFAULTS", "NlpSettings", "StartSettings", "SearchSettings", "DesignSettings", "DEFAULT_SETTINGS"]

# The contact latch closes on a threshold crossing, so the sample it closes at jumps as the
# parameters move: the peak torque is a saw-tooth of ~0.1 % in the gains and the dual
# infeasibility never falls to IPOPT's default tolerance. Convergence is therefore declared
# at that noise level: "acceptable" = constraint violation <= 2e-3 (of a limit),
# complementarity <= 1e-3, objective changing by < 0.5 % for 3 iterations, dual
# infeasibility not required. The re-simulation, not this status, decides the goals.
IPOPT_DEFAULTS: Mapping[str, object] = types.MappingProxyType({
    "hessian_approximation": "limited-memory",
    "limited_memory_max_history": 6,
    "mu_strategy": "adaptive",
    "tol": 1e-4,
    "constr_viol_tol": 1e-4,
    "acceptable_tol": 1e10,
    "acceptable_iter": 3,
    "acceptable_obj_change_tol": 5e-3,
    "acceptable_constr_viol_tol": 2e-3,
    "acceptable_compl_inf_tol": 1e-3,
    "watchdog_shortened_iter_trigger": 0,
    "print_level": 0,
    "sb": "yes",
})


def _frozen(mapping: Mapping[str, object]) -> Mapping[str, object]:
    return types.MappingProxyType(dict(mapping))


def _reduce(self: object) -> tuple:
    """Pickle a settings object by its fields, read-only mappings as dicts (``__post_init__``
    freezes them again): settings travel with a design start to a Dask worker."""
    values = (getattr(self, f.name) for f in dataclasses.fields(self))
    return type(self), tuple(dict(v) if isinstance(v, types.MappingProxyType) else v for v in values)


def _require(name: str, value: object, ok: bool, allowed: str) -> None:
    if not ok:
        raise SpecError(name, value, allowed)


@dataclass(frozen=True, slots=True)
class NlpSettings:
    """How the NLP is transcribed (docs/design.md measures the choices).

    Attributes
    ----------
    goal_margin : float
        Every goal limit is tightened by this fraction in the NLP: IPOPT's acceptable violation
        (2e-3 of a limit) and the latch-timing jumps move a constraint by up to ~1 % between the
        NLP and the re-check.
    aggregate_chunk : int
        Samples per smooth-max path row (50 ms at 1 kHz); 0 = one row per sample (the ablation:
        169 against 66 iterations on the default).
    ks_sharpness : float
        ρ of the Kreisselmeier-Steinhauser smooth max, in units of a scaled row (limit = 1): it
        exceeds the true max by at most log(chunk)/ρ = 0.2 % of a limit.
    contact_allowance : float
        [s] the sample windows tolerate the contact instant moving this much within a round.
    iae_smoothing : float
        δ / T_d of sqrt(e² + δ²) ≈ |e|: adds at most δ · press time to the IAE.
    settling_surrogate_width : float
        Width of the sigmoid counting time outside the band (the objective's settling term only).
    contact_floor : float
        With ``goals.max_contact_loss = 0`` the NLP keeps the contact force at or above this
        fraction of T_d from the first impact's peak to the press end (the re-check counts the
        samples at 0): room for the smooth operators and the latch timing the NLP does not see.
    contact_watch : float
        A case gets those rows for a round only when its force at the round's start dips below
        this fraction of T_d after the first impact: rows far from binding only perturb IPOPT's
        path (measured on the test suite's fast problem: rows never active, its minimum force
        0.58 T_d and more, moved its design from feasible to a settling violation). A case that
        moves towards a bounce within a round is judged by the re-check, and the next round's
        windows, from that design, give it its rows.
    eq22_margin : float
        The NLP asks B_low >= (1 + margin) B_required, so IPOPT's acceptable violation stays inside.
    decay_margin : float
        With ``design.stability = "exact"`` the NLP asks every mode's decay rate (its smooth lower
        bound) >= (1 + margin) ``verify.min_decay_rate``.
    stiffness_margin_rows : bool
        The NLP also asks it above the range, up to ``verify.min_stiffness_margin`` × K_max
        (:func:`~fuzzimp.design.optimisation.stability.stiffness_margin_decay`). Off at the start:
        :func:`~fuzzimp.design.optimisation.optimise.optimise` turns it on for the next round
        when a round's design is unstable there (rows far from binding only perturb IPOPT's path).
    jacobian : str
        ``"sensitivity"`` (forward sensitivities of the step, 3x cheaper, measured) or
        ``"mapaccum"`` (CasADi's AD through the rollout).
    threads : int
        Threads for the cases' rollouts on CasADi's VM (``compute.backend = "vm"``): measured
        1.6x on this 2-core machine when idle, no gain (and no loss) while another process holds
        a core. A compiled loop uses ``compute.threads`` instead.
    ipopt : mapping
        IPOPT options (:data:`IPOPT_DEFAULTS`; ``max_iter`` comes from ``design.max_iterations``).
    """

    __reduce__ = _reduce

    goal_margin: float = 0.02
    aggregate_chunk: int = 50
    ks_sharpness: float = 2000.0
    contact_allowance: float = 0.05
    iae_smoothing: float = 1e-4
    settling_surrogate_width: float = 0.1
    contact_floor: float = 0.1
    contact_watch: float = 0.5
    eq22_margin: float = 0.005
    decay_margin: float = 0.01
    stiffness_margin_rows: bool = False
    jacobian: str = "sensitivity"
    threads: int = 2
    ipopt: Mapping[str, object] = field(default_factory=lambda: IPOPT_DEFAULTS)

    def __post_init__(self) -> None:
        p = "settings.nlp."
        _require(p + "goal_margin", self.goal_margin, 0.0 <= self.goal_margin < 0.2, "a fraction in [0, 0.2)")
        _require(p + "aggregate_chunk", self.aggregate_chunk,
                 isinstance(self.aggregate_chunk, int) and self.aggregate_chunk >= 0, "an integer >= 0")
        _require(p + "contact_floor", self.contact_floor, 0.0 <= self.contact_floor < 1.0, "a fraction in [0, 1)")
        _require(p + "contact_watch", self.contact_watch, self.contact_floor <= self.contact_watch,
                 f"a fraction >= contact_floor ({self.contact_floor})")
        for name in ("ks_sharpness", "contact_allowance", "iae_smoothing", "settling_surrogate_width"):
            value = getattr(self, name)
            _require(p + name, value, value > 0, "a number > 0")
        for name in ("eq22_margin", "decay_margin"):
            _require(p + name, getattr(self, name), getattr(self, name) >= 0, "a number >= 0")
        _require(p + "jacobian", self.jacobian, self.jacobian in ("sensitivity", "mapaccum"),
                 "'sensitivity' or 'mapaccum'")
        _require(p + "threads", self.threads, isinstance(self.threads, int) and self.threads >= 1, "an integer >= 1")
        object.__setattr__(self, "ipopt", _frozen(self.ipopt))

    def with_ipopt(self, **options: object) -> NlpSettings:
        """These settings with some IPOPT options replaced."""
        return dataclasses.replace(self, ipopt={**self.ipopt, **options})


# A later round or a parameters-only warm start: primal point only, small barrier.
_WARM = {"mu_init": 1e-3, "bound_push": 1e-6, "bound_frac": 1e-6}
# A restart from a Design: the same NLP (samples, windows) and its multipliers. L-BFGS has no
# curvature pairs yet, so its first step is the Lagrangian gradient over B0 = init_val·I: a
# large B0 keeps a converged point from being thrown across the box before curvature is known.
_RESTART = {"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
            "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
            "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9,
            "limited_memory_initialization": "constant", "limited_memory_init_val": 100.0}


@dataclass(frozen=True, slots=True)
class StartSettings:
    """IPOPT options by kind of start (added to :attr:`NlpSettings.ipopt`).

    Attributes
    ----------
    cold : mapping
        A first solve from a start point.
    warm : mapping
        A primal point only (a parameters-only warm start).
    restart : mapping
        The same NLP from its own solution and multipliers (a Design or its design.json).
    next_round : mapping
        The next worst-case round: the previous multipliers on the rows it shares, a little
        barrier room for the added case's rows (measured: about half the iterations of a cold round).
    """

    __reduce__ = _reduce

    cold: Mapping[str, object] = field(default_factory=dict)
    warm: Mapping[str, object] = field(default_factory=lambda: dict(_WARM))
    restart: Mapping[str, object] = field(default_factory=lambda: dict(_RESTART))
    next_round: Mapping[str, object] = field(default_factory=lambda: {**_RESTART, "mu_init": 1e-4})

    def __post_init__(self) -> None:
        for name in ("cold", "warm", "restart", "next_round"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))


@dataclass(frozen=True, slots=True)
class SearchSettings:
    """The robust loop around the NLP: starts, the worst-case search, feasibility tolerances.

    Attributes
    ----------
    screen_candidates : int
        Seeded Latin-hypercube start candidates screened by simulation (only when a further
        start is needed).
    fallback_starts : int
        Further screened starts tried when no start converged to a feasible point.
    start_eq22_margin : float
        Screened starts sit this far above the eq. (22) bound.
    worst_case_draws : int
        Seeded plant/stiffness draws of the worst-case search, besides the grid.
    corner_stiffness_points : int
        Log-spaced K_e (ends included) at which every vertex of the tolerance box is searched.
    eq22_tolerance : float
        Relative: B_low >= B_required (1 − tol) counts as meeting eq. 22.
    adversarial_starts : int or None
        Once a round's design meets every goal on the samples, the grid, the draws and the
        vertices, each goal is searched for a worse case over K_e and the tolerance box
        (:mod:`fuzzimp.design.optimisation.adversarial`, the search ``verify`` runs) from this
        many of its worst cases, taken in turn from the grid, the draws and the box's corners
        as verify takes its starts; a violation found becomes a sample of the next round.
        None (the default): ``verify.search_starts``, so the design asks what verify will ask
        (with one start a design met a 25 % overshoot goal at 24.48 % where verify's three
        starts found 25.03 %). 0: off.
    """

    screen_candidates: int = 16
    fallback_starts: int = 1
    start_eq22_margin: float = 0.02
    worst_case_draws: int = 16
    corner_stiffness_points: int = 5
    eq22_tolerance: float = 1e-6
    adversarial_starts: int | None = None

    def __post_init__(self) -> None:
        p = "settings.search."
        for name in ("screen_candidates", "fallback_starts", "worst_case_draws", "corner_stiffness_points"):
            value = getattr(self, name)
            _require(p + name, value, isinstance(value, int) and value >= 0, "an integer >= 0")
        value = self.adversarial_starts
        _require(p + "adversarial_starts", value,
                 value is None or (isinstance(value, int) and not isinstance(value, bool) and value >= 0),
                 "an integer >= 0, or None for verify.search_starts")
        for name in ("start_eq22_margin", "eq22_tolerance"):
            value = getattr(self, name)
            _require(p + name, value, value >= 0, "a number >= 0")


@dataclass(frozen=True, slots=True)
class DesignSettings:
    """All of the above: ``optimise(spec, settings=...)``."""

    nlp: NlpSettings = field(default_factory=NlpSettings)
    starts: StartSettings = field(default_factory=StartSettings)
    search: SearchSettings = field(default_factory=SearchSettings)


DEFAULT_SETTINGS = DesignSettings()
