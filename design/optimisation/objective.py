"""The design goals measured by simulation: per-case values, margins, the objective.

This is the judge of every design: the optimiser's re-check, its worst-case search and the
derivative-free baseline all call :func:`evaluate_cases`, which simulates with
:func:`~fuzzimp.design.simulation.simulate.simulate_batch` (the spec's own damping law, i.e. the
*target* operators) and measures :func:`~fuzzimp.design.simulation.metrics.force_metrics` over the
whole press. The goals themselves (which metric, which unit, magnitude or not) are
:data:`fuzzimp.design.requirements.GOALS`, the table the verification uses too. The NLP's smooth
expressions (:mod:`~fuzzimp.design.optimisation.transcription`) approximate these numbers; they
never replace them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from fuzzimp.design.requirements import GOALS, PlantCase, case_columns, goal_value
from fuzzimp.design.simulation.metrics import force_metrics
from fuzzimp.design.simulation.simulate import simulate_batch
from fuzzimp.design.spec import Goals, Spec

__all__ = [
    "GOAL_TOLERANCE",
    "GoalValue",
    "CaseResult",
    "evaluate_cases",
    "violated_goals",
    "weighted_objective",
    "worst_violation",
]

# A goal counts as met when value <= limit (1 + GOAL_TOLERANCE): absorbs float round-off of
# a value the NLP drove exactly onto its limit, nothing more.
GOAL_TOLERANCE = 1e-9


@dataclass(frozen=True, slots=True)
class GoalValue:
    """A goal measured on one case.

    ``value`` is inf when the metric is undefined (no contact, never settles);
    ``margin = 1 − value/limit`` (> 0: met with that fraction to spare; < 0: violated). A zero
    limit (``goals.max_contact_loss = 0``: none allowed) has ratio 0 when the value is 0 and inf
    otherwise.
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
        return _ratio(self.value, self.limit)


def _ratio(value: float, limit: float) -> float:
    """value / limit; with a zero limit 0 if the value is 0 too, else inf (any violates it)."""
    if limit == 0.0:
        return 0.0 if value <= 0.0 else math.inf
    return value / limit


@dataclass(frozen=True, slots=True)
class CaseResult:
    """Goals of one case from a re-simulation, with its first-contact instant [s]."""

    case: PlantCase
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
    for g in GOALS:
        value, limit = goal_value(metrics, g), g.limit(goals)
        out.append(GoalValue(g.name, value, limit, 1.0 - _ratio(value, limit)))
    return tuple(out)


def evaluate_cases(spec: Spec, cases: Sequence[PlantCase]) -> tuple[CaseResult, ...]:
    """Simulate every case with the spec's controller and measure every goal.

    Parameters
    ----------
    spec : Spec
        The design under test (values applied), whose damping law (target operators) is used.
    cases : sequence of PlantCase

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> results = evaluate_cases(Spec(), [PlantCase(1.0), PlantCase(100.0)])
    >>> [(r.case.label, round(r.goal("max_overshoot_pct").value, 1)) for r in results]
    [('K_e=1', 43.1), ('K_e=100', 84.6)]
    """
    if not cases:
        return ()
    P, Q = case_columns(spec, cases)
    batch = simulate_batch(spec, parameters=P, law_parameters=Q)
    results = []
    for k, case in enumerate(cases):
        metrics = force_metrics(batch.run(k))
        results.append(CaseResult(case, _goal_values(spec.goals, metrics), float(metrics.contact_time)))
    return tuple(results)


def weighted_objective(goals: Goals, results: Sequence[CaseResult]) -> float:
    """Worst case over cases of the weighted sum of goal value / limit (the design objective).

    ``max_j Σ_g w_g value_gj / limit_g``; 0 when every weight is 0; inf when a weighted goal
    is undefined.
    """
    best = 0.0
    for result in results:
        total = 0.0
        for g in GOALS:
            w = g.weight_of(goals)
            if w > 0:
                total += w * result.goal(g.name).ratio
        best = max(best, total)
    return best


def worst_violation(results: Sequence[CaseResult]) -> tuple[int, str, float]:
    """(case index, goal name, value/limit) of the largest value/limit over all goals."""
    index, name, ratio = -1, "", -math.inf
    for k, result in enumerate(results):
        for g in result.goals:
            if g.ratio > ratio:
                index, name, ratio = k, g.goal, g.ratio
    return index, name, ratio


def violated_goals(results: Sequence[CaseResult]) -> tuple[str, ...]:
    """Names of goals violated on at least one case, in :data:`~fuzzimp.design.requirements.GOALS` order."""
    bad = {g.goal for r in results for g in r.goals if not g.met}
    return tuple(goal.name for goal in GOALS if goal.name in bad)
