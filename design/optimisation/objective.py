"""The design goals measured by simulation: per-scenario values, margins, the objective.

This is the judge of every design: the optimiser's re-check, its worst-case search and the
derivative-free baseline all call :func:`evaluate_scenarios`, which simulates with
:func:`design.simulation.simulate.simulate_batch` (the spec's own damping law, i.e. the *target*
operators) and measures :func:`design.simulation.metrics.force_metrics`. The NLP's smooth expressions
(:mod:`design.optimisation.transcription`) approximate these numbers; they never replace them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.simulation.metrics import force_metrics
from fuzzimp.design.optimisation.space import Scenario
from fuzzimp.design.simulation.simulate import simulate_batch
from fuzzimp.design.spec import Goals, Spec

__all__ = [
    "GOALS",
    "GOAL_TOLERANCE",
    "Goal",
    "GoalValue",
    "ScenarioResult",
    "evaluate_scenarios",
    "violated_goals",
    "weighted_objective",
    "worst_violation",
]

# A goal counts as met when value <= limit (1 + GOAL_TOLERANCE): absorbs float round-off of
# a value the NLP drove exactly onto its limit, nothing more.
GOAL_TOLERANCE = 1e-9


@dataclass(frozen=True, slots=True)
class Goal:
    """One ``[goals]`` entry: its limit field, the metric that measures it, its weight field."""

    name: str  # field of Goals holding the limit
    metric: str  # field of ForceMetrics
    weight: str  # field of Goals holding the objective weight
    unit: str
    absolute: bool = False  # judged on |metric|

    def limit(self, goals: Goals) -> float:
        return float(getattr(goals, self.name))

    def weight_of(self, goals: Goals) -> float:
        return float(getattr(goals, self.weight))


GOALS = (
    Goal("max_overshoot_pct", "overshoot_pct", "overshoot_weight", "%"),
    Goal("settling_time", "settling_time", "settling_weight", "s"),
    Goal("steady_state_error", "steady_state_error", "steady_state_weight", "N m", absolute=True),
    Goal("peak_torque", "peak_torque", "peak_weight", "N m"),
    Goal("iae", "iae", "iae_weight", "N m s"),
)


@dataclass(frozen=True, slots=True)
class GoalValue:
    """A goal measured on one scenario.

    ``value`` is inf when the metric is undefined (no contact, never settles);
    ``margin = 1 − value/limit`` (> 0: met with that fraction to spare; < 0: violated).
    """

    goal: str
    value: float
    limit: float
    margin: float

    @property
    def met(self) -> bool:
        return self.value <= self.limit * (1.0 + GOAL_TOLERANCE)

    @property
    def ratio(self) -> float:
        return self.value / self.limit


@dataclass(frozen=True, slots=True)
class ScenarioResult:
    """Goals of one scenario from a re-simulation, with its first-contact instant [s]."""

    scenario: Scenario
    goals: tuple[GoalValue, ...]
    contact_time: float

    @property
    def feasible(self) -> bool:
        return all(g.met for g in self.goals)

    def goal(self, name: str) -> GoalValue:
        return next(g for g in self.goals if g.goal == name)

    @property
    def worst_ratio(self) -> float:
        """max value/limit over the goals (> 1 violates)."""
        return max(g.ratio for g in self.goals)


def _goal_values(goals: Goals, metrics) -> tuple[GoalValue, ...]:
    out = []
    for goal in GOALS:
        raw = getattr(metrics, goal.metric)
        value = abs(raw) if goal.absolute else raw
        value = float(value) if math.isfinite(value) else math.inf
        limit = goal.limit(goals)
        out.append(GoalValue(goal.name, value, limit, 1.0 - value / limit))
    return tuple(out)


def evaluate_scenarios(spec: Spec, scenarios: Sequence[Scenario]) -> tuple[ScenarioResult, ...]:
    """Simulate every scenario with the spec's controller and measure every goal.

    Parameters
    ----------
    spec : Spec
        The design under test (values applied), whose damping law (target operators) is used.
    scenarios : sequence of Scenario
    """
    if not scenarios:
        return ()
    P = np.column_stack([s.parameter_column(spec) for s in scenarios])
    batch = simulate_batch(spec, parameters=P)
    results = []
    for k, scenario in enumerate(scenarios):
        metrics = force_metrics(batch.run(k))
        results.append(ScenarioResult(scenario, _goal_values(spec.goals, metrics), float(metrics.contact_time)))
    return tuple(results)


def weighted_objective(goals: Goals, results: Sequence[ScenarioResult]) -> float:
    """Worst case over scenarios of the weighted sum of goal value / limit (the design objective).

    ``max_j Σ_g w_g value_gj / limit_g``; 0 when every weight is 0; inf when a weighted goal
    is undefined.
    """
    best = 0.0
    for result in results:
        total = 0.0
        for goal in GOALS:
            w = goal.weight_of(goals)
            if w > 0:
                total += w * result.goal(goal.name).ratio
        best = max(best, total)
    return best


def worst_violation(results: Sequence[ScenarioResult]) -> tuple[int, str, float]:
    """(scenario index, goal name, value/limit) of the largest value/limit over all goals."""
    index, name, ratio = -1, "", -math.inf
    for k, result in enumerate(results):
        for g in result.goals:
            if g.ratio > ratio:
                index, name, ratio = k, g.goal, g.ratio
    return index, name, ratio


def violated_goals(results: Sequence[ScenarioResult]) -> tuple[str, ...]:
    """Names of goals violated on at least one scenario, in :data:`GOALS` order."""
    bad = {g.goal for r in results for g in r.goals if not g.met}
    return tuple(goal.name for goal in GOALS if goal.name in bad)
