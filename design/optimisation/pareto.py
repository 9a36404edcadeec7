"""Trade-off fronts between two goals: the ε-constraint method over :func:`optimise`.

``fimp design --pareto A,B`` asks what tightening goal B costs in goal A. Each point of the front
is a full design (every round, worst-case loop and post-check of :func:`optimise`):

1. **Anchor A.** Minimise the worst case of A (objective weight 1 on A, 0 elsewhere) with every
   goal at its spec limit. Its worst B is the top of the ε range: looser B buys no more A.
2. **Anchor B.** Minimise the worst case of B with A at its spec limit, twice: warm-started
   from anchor A and from the spec's own start; the better is kept. Its worst B is the bottom
   of the range.
3. **Between.** ``points − 2`` values ε_k spaced evenly between the two; at each, minimise A
   with B's limit lowered to ε_k, warm-started from the previous feasible point (its NLP's
   samples, windows and multipliers), walking from anchor A towards anchor B. An infeasible
   anchor B still bounds the walk (its worst B), so the walk finds where the other goals stop B.

The front is traced inside the spec's limits: every point meets every goal (A and B included) or
is marked infeasible. To see what relaxing a goal would buy, raise its limit (``--set goals.X=…``).
A point's values are its worst over its design's sample set and worst-case scenario,
re-simulated with the spec's own (target) operators. IPOPT finds local optima: a point another
point dominates (no worse in both goals, better in one) is flagged, never hidden.

:func:`fixed_counterpart` makes the fixed-damping problem on the same axis from a fuzzy spec, so
the two laws' fronts can be compared on one plot. design/ is pure: the caller writes the files.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.optimisation.optimise import Design, optimise
from fuzzimp.design.optimisation.settings import DEFAULT_SETTINGS, DesignSettings
from fuzzimp.design.requirements import GOALS, goal, law_kind
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SolverFailure, SpecError

__all__ = ["MAX_POINTS", "Front", "FrontPoint", "check_points", "fixed_counterpart", "parse_goal_pair",
           "seed_from_fixed", "trace_front"]

MAX_POINTS = 25  # each point is a full design run
# anchors closer than this (relative, in B) mean the two goals do not conflict inside the limits
NO_CONFLICT = 1e-3
SAME = 1e-6  # relative difference below which two worst-case values are the same
REPAIR_PASSES = 2  # passes of re-solving points another point beats on their own problem

Progress = Callable[[str], None]


def parse_goal_pair(text: str, field: str = "goals") -> tuple[str, str]:
    """``"iae,max_overshoot_pct"`` -> ``("iae", "max_overshoot_pct")``: two different goal names.

    Examples
    --------
    >>> parse_goal_pair("iae, max_overshoot_pct")
    ('iae', 'max_overshoot_pct')
    >>> parse_goal_pair("iae")
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: goals = 'iae' is invalid: expected two different goals GOAL_A,GOAL_B from max_overshoot_pct, settling_time, steady_state_error, peak_torque, iae, max_contact_loss
    """
    names = [part.strip() for part in str(text).split(",")]
    allowed = ", ".join(g.name for g in GOALS)
    if len(names) != 2 or names[0] == names[1] or not all(n in {g.name for g in GOALS} for n in names):
        raise SpecError(field, text, f"two different goals GOAL_A,GOAL_B from {allowed}")
    return names[0], names[1]


def check_points(points: int) -> int:
    """``points`` when it is a whole number from 2 to :data:`MAX_POINTS`, else SpecError."""
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or not 2 <= points <= MAX_POINTS:
        raise SpecError("points", points, f"a whole number from 2 to {MAX_POINTS} (each point is a design)")
    return int(points)


@dataclass(frozen=True, slots=True)
class FrontPoint:
    """One design of a front.

    Attributes
    ----------
    role : str
        ``"anchor A"`` (least A), ``"anchor B"`` (least B) or ``"ε"`` (least A with B <= ε).
    epsilon : float
        The limit on B this point was designed under (B's spec limit for the anchors).
    objective_value, constrained_value : float
        Worst A and worst B over the design's sample set and worst-case scenario (inf: none).
    design : Design or None
        None when IPOPT failed (``status`` says how).
    status : str
        The solver's status.
    problem : Spec
        The design problem ``design`` answers (weights and B's limit as the method set them).
    dominated : bool
        Another feasible point is no worse in both goals and better in one.
    repaired : bool
        Another point of the front beat this one on its own problem, so it was solved again from
        there (:func:`_repair`); it holds the better of that answer and the beating design.
    """

    role: str
    epsilon: float
    objective_value: float
    constrained_value: float
    design: Design | None
    status: str
    problem: Spec
    dominated: bool = False
    repaired: bool = False

    @property
    def feasible(self) -> bool:
        return self.design is not None and self.design.feasible


@dataclass(frozen=True, slots=True)
class Front:
    """The front of one damping law: its points from anchor A to anchor B, and what was found.

    ``note`` is empty, or says why the front is one point or none (an infeasible anchor, goals
    that do not conflict inside the limits).
    """

    law: str  # "fixed" or "fuzzy"
    objective: str  # goal A, minimised
    constrained: str  # goal B, bounded by ε
    points: tuple[FrontPoint, ...]
    note: str = ""
    spec: Spec | None = None  # the problem traced (weights and limits as given)


def worst_value(design: Design, name: str) -> float:
    """A goal's worst over a design's sample set and its worst-case scenario (target operators)."""
    return max(r.goal(name).value for r in (*design.goals, design.worst_case))


def _weighted(spec: Spec, name: str) -> Spec:
    """The spec with objective weight 1 on goal ``name`` and 0 on the others."""
    changes = {g.weight: 1.0 if g.name == name else 0.0 for g in GOALS}
    return dataclasses.replace(spec, goals=dataclasses.replace(spec.goals, **changes))


def _limited(spec: Spec, name: str, limit: float) -> Spec:
    return dataclasses.replace(spec, goals=dataclasses.replace(spec.goals, **{name: float(limit)}))


def fixed_counterpart(spec: Spec) -> Spec:
    """The fixed-damping design problem on a fuzzy spec's axis: the law off, its ``fuzzy.*``
    variables dropped (the impedance, PID and everything else as the spec has them).

    Raises
    ------
    SpecError
        ``impedance.damping`` is not among the design variables (the fixed law would have no
        damping to design).

    Examples
    --------
    >>> from importlib import resources
    >>> from fuzzimp.specs import load_spec
    >>> fixed = fixed_counterpart(load_spec(resources.files("fuzzimp.specs") / "fuzzy.toml"))
    >>> fixed.fuzzy.enabled, fixed.design.variables[:2], len(fixed.design.variables)
    (False, ('impedance.damping', 'impedance.mass'), 6)
    """
    d = spec.design
    keep = [k for k, name in enumerate(d.variables) if not name.startswith("fuzzy.")]
    if "impedance.damping" not in d.variables:
        raise SpecError("design.variables", list(d.variables),
                        "impedance.damping among them, for the fixed-damping front beside the fuzzy one")
    design = dataclasses.replace(d, variables=tuple(d.variables[k] for k in keep),
                                 lower=tuple(d.lower[k] for k in keep), upper=tuple(d.upper[k] for k in keep),
                                 initial=tuple(d.initial[k] for k in keep) if d.initial else d.initial)
    return spec.with_fixed_damping(design)


def _below(a: float, b: float) -> bool:
    """a is less than b by more than :data:`SAME` (relative): a difference a re-solve's round-off
    or the contact latch's saw-tooth can make is no improvement."""
    return a < b - SAME * abs(b)


def _mark_dominated(points: Sequence[FrontPoint]) -> tuple[FrontPoint, ...]:
    out = []
    for p in points:
        dominated = p.feasible and any(
            q is not p and q.feasible and not _below(p.objective_value, q.objective_value)
            and not _below(p.constrained_value, q.constrained_value)
            and (_below(q.objective_value, p.objective_value) or _below(q.constrained_value, p.constrained_value))
            for q in points)
        out.append(dataclasses.replace(p, dominated=dominated))
    return tuple(out)


def _carried(source: FrontPoint, role: str):
    """How ``source``'s design starts a point of ``role``: its NLP restarted exactly (samples,
    windows, multipliers) when both minimise the same goal, else its parameters alone (another
    objective has other epigraph rows, and IPOPT's restart options on another problem's
    multipliers stopped in 3 iterations where it stood)."""
    if (source.role == "anchor B") == (role == "anchor B"):
        return source.design
    return dict(source.design.parameters)


def _point(role: str, epsilon: float, objective: str, constrained: str, problem: Spec,
           run: Callable[[Spec], Design]) -> FrontPoint:
    try:
        design = run(problem)
    except SolverFailure as exc:
        return FrontPoint(role, epsilon, math.inf, math.inf, None, exc.status, problem)
    return FrontPoint(role, epsilon, worst_value(design, objective), worst_value(design, constrained), design,
                      design.stats.status, problem)


def _runner(law: str, progress: Progress | None, settings: DesignSettings,
            finish: Callable[[Design], Design]) -> Callable[[str, Spec, object], Design]:
    """One design of a front: :func:`optimise` with its progress lines prefixed, then ``finish``."""
    say = progress or (lambda message: None)

    def run(label: str, problem: Spec, warm) -> Design:
        say(f"{law} front, {label}")
        return finish(optimise(problem, progress=lambda m: say(f"  {label}: {m}"), warm_start=warm,
                               settings=settings))

    return run


def trace_front(spec: Spec, objective: str, constrained: str, points: int = 5, *,
                progress: Progress | None = None, settings: DesignSettings = DEFAULT_SETTINGS,
                finish: Callable[[Design], Design] = lambda design: design,
                warm_start=None) -> Front:
    """The front between goal ``objective`` (A, minimised) and goal ``constrained`` (B, bounded).

    Parameters
    ----------
    spec : Spec
        The design problem; its goal limits bound the front and its weights are replaced.
    objective, constrained : str
        Two different goal names (:data:`~fuzzimp.design.requirements.GOALS`).
    points : int
        Designs on the front, anchors included (2 to :data:`MAX_POINTS`).
    progress : callable, optional
        One line per stage; each design's own progress lines are prefixed with the point.
    finish : callable
        Applied to every design (``fimp design`` passes the LMI post-check of
        :func:`fuzzimp.verify.run.certify_design`).
    warm_start : optional
        Where anchor A starts (as :func:`optimise`'s ``warm_start``).

    Returns
    -------
    Front
        Points in the order anchor A, the ε points (B decreasing), anchor B; dominated points
        flagged. An infeasible anchor A ends the front there (no design meets the goals).

    Examples
    --------
    ``fimp design --spec specs/quick.toml --set design.max_rounds=3 --pareto iae,settling_time``
    traces the quick problem's front in about 15 s (tests/design/optimisation/test_pareto.py
    judges it against the method's definition and the independent simulator).
    """
    parse_goal_pair(f"{objective},{constrained}")  # two different goal names, else SpecError
    check_points(points)
    law = law_kind(spec)
    b_limit = goal(constrained).limit(spec.goals)
    run = _runner(law, progress, settings, finish)

    a_spec = _weighted(spec, objective)
    first = _point("anchor A", b_limit, objective, constrained, a_spec,
                   lambda problem: run(f"anchor A (least {objective})", problem, warm_start))
    if not first.feasible:
        return Front(law, objective, constrained, (first,), f"no design meets every goal (anchor A: "
                     f"{first.status}, violated {', '.join(first.design.violated) if first.design else 'solver'})", spec)
    # anchor B from anchor A's parameters and from the spec's own start (screened like any
    # design), the better kept: either alone missed the least B on specs/fuzzy.toml's axis
    last = min((_point("anchor B", b_limit, objective, constrained, _weighted(spec, constrained),
                       lambda problem: run(f"anchor B (least {constrained}) from {where}", problem, warm))
                for where, warm in (("anchor A", _carried(first, "anchor B")), ("the spec's start", warm_start))),
               key=lambda p: (not p.feasible, p.constrained_value))
    # An infeasible anchor B still says how far B went: the ε points walk towards its value from
    # anchor A, each from the last feasible point, and find where the goals stop it.
    top, bottom = first.constrained_value, last.constrained_value
    note = "" if last.feasible else (
        f"anchor B found no feasible design ({last.status}"
        + (f", violated {', '.join(last.design.violated)}" if last.design else "")
        + (f"): the ε points walk from anchor A towards its {constrained} {bottom:.4g}" if math.isfinite(bottom)
           else "): the front is anchor A"))
    if not math.isfinite(bottom) or bottom >= top * (1 - NO_CONFLICT):
        if last.feasible:
            note = f"the goals do not conflict inside the limits: least {constrained} costs no {objective}"
        ends = _repair([first, last], objective, constrained, run) if last.feasible else _mark_dominated((first, last))
        return Front(law, objective, constrained, ends, note, spec)
    found = [first]
    previous = first.design
    for k, epsilon in enumerate(np.linspace(top, bottom, points)[1:-1], start=1):
        point = _point("ε", float(epsilon), objective, constrained, _limited(a_spec, constrained, epsilon),
                       lambda problem: run(f"point {k} of {points - 2} ({constrained} <= {epsilon:.4g})",
                                           problem, previous))
        found.append(point)
        if point.feasible:
            previous = point.design
    found.append(last)
    return Front(law, objective, constrained, _repair(found, objective, constrained, run), note, spec)


def _minimised(p: FrontPoint) -> Callable[[FrontPoint], float]:
    """What ``p``'s problem minimises, as a key of points: B for anchor B, A for the others."""
    return (lambda q: q.constrained_value) if p.role == "anchor B" else (lambda q: q.objective_value)


def _label(p: FrontPoint, k: int) -> str:
    return p.role if p.role != "ε" else f"point {k}"


def _better(p: FrontPoint, q: FrontPoint) -> bool:
    """q is feasible for p's problem and better in its objective (anchor B minimises B, the rest A)."""
    if not q.feasible or q is p:
        return False
    if p.role == "anchor B":
        return _below(q.constrained_value, p.constrained_value)
    return q.constrained_value <= p.epsilon and (not p.feasible or _below(q.objective_value, p.objective_value))


def _repair(points: list[FrontPoint], objective: str, constrained: str,
            run: Callable[[str, Spec, Design], Design]) -> tuple[FrontPoint, ...]:
    """Passes against IPOPT's local optima: a point that another point beats on its own problem
    (feasible for it and better in what it minimises) is solved again from the best such point,
    and keeps the better of the new answer and that design (itself a valid answer to the problem).
    Each replacement strictly improves the point; after :data:`REPAIR_PASSES` passes a point still
    beaten takes the beating design as it is, so no point is beaten on its own problem."""
    points = list(points)
    for _ in range(REPAIR_PASSES):
        changed = False
        for k, p in enumerate(points):
            rivals = [q for q in points if _better(p, q)]
            if not rivals:
                continue
            key = _minimised(p)
            q = min(rivals, key=key)
            again = _point(p.role, p.epsilon, objective, constrained, p.problem,
                           lambda problem: run(f"{_label(p, k)} again, from a better design of the front", problem,
                                                  _carried(q, p.role)))
            best = again if _better(p, again) and key(again) <= key(q) else q
            points[k] = dataclasses.replace(best, role=p.role, epsilon=p.epsilon, repaired=True)
            changed = True
        if not changed:
            break
    for k, p in enumerate(points):  # still beaten after the passes: adopt the beating design itself
        rivals = [q for q in points if _better(p, q)]
        if rivals:
            best = min(rivals, key=_minimised(p))
            points[k] = dataclasses.replace(best, role=p.role, epsilon=p.epsilon, repaired=True)
    return _mark_dominated(points)


def _embedded(design: Design, problem: Spec) -> dict[str, float]:
    """A fixed-damping design as a start of the fuzzy problem: its shared variables as they are,
    B_min = B_max = its B_t (the fuzzy law is then that fixed damping), the rest at the problem's values."""
    from fuzzimp.design.optimisation.space import design_space, design_values

    names = design_space(problem).names
    out = {name: float(v) for name, v in zip(names, design_values(problem, names))}
    out.update({name: float(v) for name, v in design.parameters.items() if name in out})
    for name in ("fuzzy.damping_min", "fuzzy.damping_max"):
        if name in out:
            out[name] = float(design.parameters["impedance.damping"])
    return out


def seed_from_fixed(front: Front, fixed: Front, *, progress: Progress | None = None,
                    settings: DesignSettings = DEFAULT_SETTINGS,
                    finish: Callable[[Design], Design] = lambda design: design) -> Front:
    """The fuzzy front, with every point the fixed-damping front beats on its own problem solved
    again from that fixed design (a fuzzy law with B_min = B_max = B_t *is* that fixed damping,
    so the fuzzy front should never lie above the fixed one). A re-solve replaces the point only
    when it is feasible and better; the fixed design itself cannot stand in (it is another law).

    Fronts of other laws come back unchanged.
    """
    if front.law != "fuzzy" or fixed.law != "fixed" or "impedance.damping" not in (front.spec.design.variables
                                                                                  if front.spec else ()):
        return front
    run = _runner(front.law, progress, settings, finish)
    points, changed = list(front.points), False
    for k, p in enumerate(points):
        rivals = [q for q in fixed.points if _better(p, q)]
        if not rivals:
            continue
        key = _minimised(p)
        start = _embedded(min(rivals, key=key).design, p.problem)
        again = _point(p.role, p.epsilon, front.objective, front.constrained, p.problem,
                       lambda problem: run(f"{_label(p, k)} again, from the fixed-damping front's better design",
                                           problem, start))
        if again.feasible and (not p.feasible or _below(key(again), key(p))):
            points[k] = dataclasses.replace(again, repaired=True)
            changed = True
    return dataclasses.replace(front, points=_mark_dominated(points)) if changed else front
