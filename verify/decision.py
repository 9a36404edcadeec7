"""Deciding a check: its value against its requirement, and the worst point of a grid.

Every check of :mod:`fuzzimp.verify.checks` and its siblings decides with :func:`decide`, which
reads the comparison, limit and unit from :func:`fuzzimp.design.requirements.requirement`: a
check never carries its own copy of a limit.
"""

from __future__ import annotations

import numpy as np

from fuzzimp.design.requirements import requirement
from fuzzimp.design.spec import Spec
from fuzzimp.verify.verdict import Check, goal_check

__all__ = ["decide", "worst_on_grid"]


def decide(spec: Spec, name: str, title: str, value: float, worst_case: str = "", **kwargs) -> Check:
    """A check decided against its requirement (design.requirements: comparison, limit, unit);
    ``kwargs`` go to :meth:`~fuzzimp.verify.verdict.Check.decide` (evidence, reason, require...).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> check = decide(Spec(), "monte_carlo", "Monte Carlo pass rate", 1.0)
    >>> check.passed, check.comparison, check.limit
    (True, '>=', 1.0)
    """
    r = requirement(name)
    return Check.decide(name, title, value, r.limit_for(spec), r.comparison, r.unit, worst_case,
                        marginal=goal_check(name), **kwargs)


def worst_on_grid(grid: np.ndarray, values: np.ndarray, largest: bool) -> tuple[float, str]:
    """The worst value over a stiffness grid (largest or smallest; a non-finite value is the worst)
    and where: ``"K_e = ... N m/rad"``.

    Examples
    --------
    >>> worst_on_grid(np.array([1.0, 10.0, 100.0]), np.array([0.2, np.nan, 0.5]), largest=True)
    (inf, 'K_e = 10 N m/rad')
    """
    finite = np.where(np.isfinite(values), values, np.inf if largest else -np.inf)
    k = int(np.argmax(finite) if largest else np.argmin(finite))
    return float(finite[k]), f"K_e = {grid[k]:.4g} N m/rad"
