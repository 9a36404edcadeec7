"""Rule plan shared by the NumPy and CasADi evaluators.

Gather indices for the antecedents and, per output, how rules are grouped by consequent
term before aggregation. Grouping is exact whenever the operators allow it: with
max-aggregation ``max_r imp(w_r, m) = imp(max_r w_r, m)`` for both implications, and with
sum-aggregation plus prod-implication ``sum_r w_r m = (sum_r w_r) m``; otherwise every
rule is its own group. This is what makes the 49-rule default system cost 7 implied sets
per point instead of 49, in both engines.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fuzzimp.design.fuzzy.system import FuzzySystem, LinguisticVariable, MembershipFunction

__all__ = ["MATLAB_POINTS", "OutputPlan", "RulePlan", "rule_plan", "output_grid", "ratio_or_middle"]

#: Output samples per range in MATLAB's ``evalfis`` (its ``NumSamplePoints`` default).
MATLAB_POINTS = 101


@dataclass(frozen=True, slots=True)
class OutputPlan:
    """How the rules of one output are grouped before aggregation (internal structure).

    ``rule_order`` lists the rules touching this output sorted by group; group ``g``
    spans ``rule_order[starts[g]:starts[g + 1]]`` and implies ``terms[g]`` (its
    complement when ``negated[g]``). ``merge`` says how rule strengths in a group combine
    into one exactly ("max", "sum") or "none" (one group per rule).
    """

    low: float
    high: float
    rule_order: np.ndarray
    starts: np.ndarray
    terms: tuple[MembershipFunction, ...]
    negated: np.ndarray
    merge: str

    @property
    def middle(self) -> float:
        """Output when no rule fires (MATLAB convention)."""
        return 0.5 * (self.low + self.high)


@dataclass(frozen=True, slots=True)
class RulePlan:
    """Index arrays shared by the NumPy and CasADi evaluators (internal structure).

    ``columns[i][r]`` indexes input ``i``'s extended grade vector
    ``[mu_1..mu_T, 1-mu_1..1-mu_T, 1, 0]`` for rule ``r``: a term, its NOT, or the
    neutral element of the rule's connective for a don't-care.
    """

    columns: tuple[np.ndarray, ...]
    is_or: np.ndarray
    weights: np.ndarray
    outputs: tuple[OutputPlan, ...]


def rule_plan(fis: FuzzySystem) -> RulePlan:
    """Precompute gather indices and output groups of ``fis``.

    Parameters
    ----------
    fis : FuzzySystem

    Returns
    -------
    RulePlan
    """
    is_or = np.array([r.connective == "or" for r in fis.rules], dtype=bool)
    columns = []
    for i, variable in enumerate(fis.inputs):
        count = len(variable.terms)
        col = np.empty(len(fis.rules), dtype=np.intp)
        for r, rule in enumerate(fis.rules):
            a = rule.antecedent[i]
            # Don't care = neutral element: 1 for AND (min/prod), 0 for OR (max/probor).
            col[r] = a - 1 if a > 0 else count - a - 1 if a < 0 else 2 * count + int(is_or[r])
        columns.append(col)
    weights = np.array([r.weight for r in fis.rules], dtype=float)
    if fis.aggregation == "max":
        merge = "max"
    elif fis.aggregation == "sum" and fis.implication == "prod":
        merge = "sum"
    else:
        merge = "none"
    outputs = []
    for o, variable in enumerate(fis.outputs):
        touching = [(rule.consequent[o], r) for r, rule in enumerate(fis.rules) if rule.consequent[o] != 0]
        if merge == "none":
            keys = [(k, r) for k, r in touching]
            order = [r for _, r in keys]
            group_keys = [k for k, _ in keys]
            starts = list(range(len(order)))
        else:
            group_keys = sorted({k for k, _ in touching}, key=lambda k: (abs(k), k))
            order, starts = [], []
            for key in group_keys:
                starts.append(len(order))
                order.extend(r for k, r in touching if k == key)
        outputs.append(
            OutputPlan(
                low=variable.range[0],
                high=variable.range[1],
                rule_order=np.array(order, dtype=np.intp),
                starts=np.array(starts, dtype=np.intp),
                terms=tuple(variable.terms[abs(k) - 1] for k in group_keys),
                negated=np.array([k < 0 for k in group_keys], dtype=bool),
                merge=merge,
            )
        )
    return RulePlan(tuple(columns), is_or, weights, tuple(outputs))


def output_grid(variable: LinguisticVariable, points: int = MATLAB_POINTS) -> np.ndarray:
    """Evenly spaced samples of an output range, endpoints included.

    Parameters
    ----------
    variable : LinguisticVariable
    points : int, optional

    Returns
    -------
    ndarray of shape (points,)

    Examples
    --------
    >>> from fuzzimp.design.fuzzy.system import default_fis
    >>> grid = output_grid(default_fis().outputs[0])
    >>> grid.size, float(grid[50])
    (101, 0.0)
    """
    return np.linspace(variable.range[0], variable.range[1], points)


def ratio_or_middle(numerator: np.ndarray, total: np.ndarray, middle: float) -> np.ndarray:
    """``numerator / total``, or ``middle`` where nothing fired (``total`` not > 0)."""
    empty = ~(total > 0.0)
    return np.where(empty, middle, numerator / np.where(empty, 1.0, total))
