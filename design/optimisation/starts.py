"""Start points of the design NLP: the eq. (22)-raised initial point and screened seeded draws.

Eq. (22) is algebraic in the design variables, so a start can meet it for free: the lowest
damping is raised onto the bound (with ``start_eq22_margin`` of
:class:`~fuzzimp.design.optimisation.settings.SearchSettings`) when it is a variable. The
screening ranks seeded Latin-hypercube draws by simulated goal violation, then objective, and
is run only when a further start is needed (``design.multistart > 1`` or a fallback).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from fuzzimp.errors import SpecError
from fuzzimp.design.optimisation.objective import evaluate_cases, weighted_objective, worst_violation
from fuzzimp.design.optimisation.settings import SearchSettings
from fuzzimp.design.optimisation.space import DesignSpace, apply_design
from fuzzimp.design.requirements import (
    LOWEST_DAMPING_FIELD,
    PlantCase,
    eq22_required_damping,
    law_kind,
    min_integral_gain,
)
from fuzzimp.design.spec import Spec, spec_from_mapping, spec_to_mapping
from fuzzimp.executor import executor_for

__all__ = ["Spares", "eq22_repair", "integral_zero_repair", "repair", "screen", "with_values"]

ORDER_GAP = 1e-6  # relative B_max − B_min kept at a start: survives the round trip through the unit box


def latin_hypercube(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    """``n`` points in [0, 1]^dim, one per row and column stratum."""
    cells = np.array([rng.permutation(n) for _ in range(dim)]).T
    return (cells + rng.uniform(size=(n, dim))) / n


def with_values(spec: Spec, space: DesignSpace, values: Sequence[float]) -> Spec:
    """The spec with design values (the variables' own units) applied."""
    return apply_design(spec, dict(zip(space.names, (float(v) for v in values))))


def _keep_order(spec: Spec, space: DesignSpace, values: np.ndarray) -> None:
    """B_min <= B_max in ``values`` (in place): B_max is raised to B_min (within its bound), then
    B_min lowered under B_max (not under its own bound); a fixed B_max caps B_min."""
    k = space.names.index("fuzzy.damping_min")
    if "fuzzy.damping_max" in space.names:
        m = space.names.index("fuzzy.damping_max")
        values[m] = min(max(values[m], values[k] * (1.0 + ORDER_GAP)), space.upper[m])
        ceiling = values[m]
    else:
        ceiling = spec.fuzzy.damping_max
    values[k] = max(min(values[k], ceiling / (1.0 + ORDER_GAP)), space.lower[k])


def ordered(spec: Spec, space: DesignSpace, values: Sequence[float]) -> np.ndarray:
    """Design values with B_min <= B_max restored where a solver's answer crossed them (IPOPT's
    acceptable or infeasible points may violate the order row by a little; the spec refuses a
    crossed pair). Values in order come back unchanged."""
    values = np.array(values, float)
    if not spec.fuzzy.enabled or "fuzzy.damping_min" not in space.names:
        return values
    k = space.names.index("fuzzy.damping_min")
    ceiling = values[space.names.index("fuzzy.damping_max")] if "fuzzy.damping_max" in space.names \
        else spec.fuzzy.damping_max
    if values[k] > ceiling:
        _keep_order(spec, space, values)
    return values


def order_repair(spec: Spec, space: DesignSpace, u: np.ndarray) -> np.ndarray:
    """Keep B_min <= B_max in a start whose draws crossed them (overlapping bounds)."""
    if not spec.fuzzy.enabled or "fuzzy.damping_min" not in space.names:
        return u
    values = np.array(space.from_unit(u))
    _keep_order(spec, space, values)
    return np.clip(space.to_unit(values), 0.0, 1.0)


def eq22_repair(spec: Spec, space: DesignSpace, u: np.ndarray, settings: SearchSettings = SearchSettings()) -> np.ndarray:
    """Raise the lowest damping (if it is a variable) onto eq. (22) at the stiffest K_e."""
    if spec.design.stability != "eq22":
        return u
    name = LOWEST_DAMPING_FIELD[law_kind(spec)]
    if name not in space.names:
        return u
    values = np.array(space.from_unit(u))
    imp = with_values(spec, space, values).impedance
    required = float(eq22_required_damping(imp.mass, imp.stiffness, spec.environment.stiffness_range[1]))
    k = space.names.index(name)
    values[k] = min(max(values[k], required * (1.0 + settings.start_eq22_margin)), space.upper[k])
    if spec.fuzzy.enabled:  # B_min was raised: B_max rises with it, or a fixed B_max stops it
        _keep_order(spec, space, values)
    return np.clip(space.to_unit(values), 0.0, 1.0)


def integral_zero_repair(spec: Spec, space: DesignSpace, u: np.ndarray) -> np.ndarray:
    """Raise K_i (if it is a variable) so that K_i/K_p meets ``verify.min_decay_rate``."""
    rate = spec.verify.min_decay_rate
    if rate <= 0 or "pid.ki" not in space.names:
        return u
    values = np.array(space.from_unit(u))
    kp = with_values(spec, space, values).pid.kp
    k = space.names.index("pid.ki")
    values[k] = min(max(values[k], float(min_integral_gain(kp, rate))), space.upper[k])
    return np.clip(space.to_unit(values), 0.0, 1.0)


def repair(spec: Spec, space: DesignSpace, u: np.ndarray, settings: SearchSettings = SearchSettings()) -> np.ndarray:
    """A start with B_min <= B_max, raised onto eq. (22) and onto the PID integral-zero rate (all algebraic)."""
    return integral_zero_repair(spec, space, eq22_repair(spec, space, order_repair(spec, space, u), settings))


def screen(spec: Spec, space: DesignSpace, samples: Sequence[PlantCase], u_init: np.ndarray,
           rng: np.random.Generator, settings: SearchSettings = SearchSettings()) -> tuple[list[np.ndarray], int]:
    """The initial point and ``settings.screen_candidates`` draws, raised onto eq. (22), best first;
    and the number of closed-loop simulations used.

    The candidates are simulated as one batch of independent tasks (the spec's executor: here, or
    one candidate per task on a cluster); the ranking does not depend on where they ran."""
    candidates = [u_init] + list(latin_hypercube(rng, settings.screen_candidates, space.size))
    candidates = [repair(spec, space, u, settings) for u in candidates]
    kept = []
    for k, u in enumerate(candidates):
        try:
            kept.append((k, u, with_values(spec, space, space.from_unit(u))))
        except SpecError:  # a draw the spec rejects (e.g. damping_min > damping_max)
            continue
    executor = executor_for(spec.compute)
    scores = executor.map(_screen_score, [(spec_to_mapping(c), tuple(samples)) for _, _, c in kept])
    ranked = [(max(score[0], 1.0), score[1], k, u) for (k, u, _), score in zip(kept, scores) if score is not None]
    ranked.sort(key=lambda item: item[:3])
    return [item[3] for item in ranked], len(ranked) * len(samples)


def _screen_score(spec_mapping: dict, samples: tuple[PlantCase, ...]) -> tuple[float, float] | None:
    """One task of the screening (here or on a cluster worker): a candidate's worst goal ratio
    and objective on the samples, None if the spec rejects it."""
    spec = spec_from_mapping(spec_mapping)
    try:
        results = evaluate_cases(spec, samples)
    except SpecError:
        return None
    return worst_violation(results)[2], weighted_objective(spec.goals, results)


class Spares:
    """Screened start points, simulated only when the first one is asked for.

    ``on_screen(simulations)`` is called once, when the screening runs.
    """

    def __init__(self, spec: Spec, space: DesignSpace, samples: Sequence[PlantCase], u_init: np.ndarray,
                 first: np.ndarray, on_screen: Callable[[int], None], enabled: bool,
                 settings: SearchSettings = SearchSettings()) -> None:
        self._spec, self._space, self._samples, self._u_init = spec, space, list(samples), u_init
        self._first, self._on_screen, self._enabled, self._settings = first, on_screen, enabled, settings
        self._ranking: list[np.ndarray] | None = None
        self.fallbacks = 0

    def pop(self) -> np.ndarray | None:
        """The next best screened start, or None (none left, or screening disabled)."""
        if not self._enabled:
            return None
        if self._ranking is None:
            draws, simulations = screen(self._spec, self._space, self._samples, self._u_init,
                                        np.random.default_rng(self._spec.design.seed), self._settings)
            self._ranking = [u for u in draws if not np.allclose(u, self._first)]
            self._on_screen(simulations)
        return self._ranking.pop(0) if self._ranking else None
