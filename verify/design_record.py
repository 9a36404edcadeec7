"""The design-record check: the design being verified is one the optimiser declared feasible, and
it is the verified spec's (:func:`check_design_record`)."""

from __future__ import annotations

import math

from fuzzimp.design.requirements import GOALS, eq22_required
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SpecError
from fuzzimp.verify.decision import decide
from fuzzimp.verify.verdict import Check

__all__ = ["DESIGN_ALLOWED_DIFFERENCES", "check_design_record"]


# A design verified with other values of these is still the same design: they say over which
# ranges it is verified (stiffness, tolerance box) and how the tools search (verify, design).
DESIGN_ALLOWED_DIFFERENCES = ("environment.stiffness_range", "uncertainty.", "verify.", "design.", "compute.")


def _law(spec: Spec) -> str:
    f = spec.fuzzy
    if not f.enabled:
        return "fixed damping"
    text = f"fuzzy damping ({f.controller}, {f.operators} operators"
    if f.controller == "table":
        text += f", {f.levels} levels, {f.stages} stage(s), companding {f.companding:g}"
    return text + ")"


def _goal_difference_allowed(key: str, design_spec: Spec, spec: Spec) -> bool:
    """A ``[goals]`` difference that leaves the design the verified spec's: an objective weight
    (it only steers the optimiser), or a limit the design was found under that is no looser than
    the verified one (a point of a trade-off front, ``fimp design --pareto``, met a tighter ε)."""
    section, _, name = key.partition(".")
    if section != "goals":
        return False
    if name in {g.weight for g in GOALS}:
        return True
    return name in {g.name for g in GOALS} and getattr(design_spec.goals, name) <= getattr(spec.goals, name)


def _spec_differences(mine: dict, theirs: dict) -> list[str]:
    out = []
    for section in sorted(set(mine) | set(theirs)):
        a, b = mine.get(section, {}), theirs.get(section, {})
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                out.append(f"{section}.{key}")
    return out


def check_design_record(spec: Spec, record: dict) -> Check:
    """The design being verified is one the optimiser declared feasible, and it is this spec's.

    Fails for a ``design.infeasible.json`` (the optimiser could not meet a goal: the verdict
    must not sign such a design off even if the sampled checks here happen to pass); when a
    design parameter differs from the verified spec's value (the verdict would be about other
    numbers); when the design's damping law (fixed or fuzzy, its operators and controller)
    is not the verified spec's; and when the spec the design was found for differs from the
    verified one in anything but :data:`DESIGN_ALLOWED_DIFFERENCES` (the stiffness range and
    tolerance box it is verified over, and the verification's and optimiser's settings), the
    goals' objective weights, and goal limits no looser than the verified ones (a point of a
    trade-off front was designed under a tighter ε). The
    value counts the problems; the reason names each.
    """
    from fuzzimp.design.optimisation.space import design_values
    from fuzzimp.design.spec import spec_from_mapping, spec_hash, spec_to_mapping

    params = dict(record.get("parameters") or {})
    mismatched = {}
    for name, value in params.items():
        try:
            mine = float(design_values(spec, [name])[0])
        except (AttributeError, IndexError, ValueError):  # a name this spec does not carry
            mine = math.nan
        if not math.isclose(float(value), mine, rel_tol=1e-12, abs_tol=0.0):
            mismatched[name] = {"design": float(value), "spec": mine}
    violated = list(record.get("violated") or [])
    feasible = bool(record.get("feasible"))
    problems = []
    if mismatched:
        problems.append("design parameters differ from the verified spec: " + ", ".join(sorted(mismatched)))
    if not feasible:
        problems.append("the optimiser reported the design infeasible: " + (", ".join(violated) or "no goal named"))
    differences, law = [], ""
    try:
        design_spec = spec_from_mapping(record.get("spec"))
    except (SpecError, TypeError, ValueError, AttributeError) as exc:
        problems.append(f"the design record's spec cannot be read ({exc}); re-run `fimp design`")
    else:
        law = _law(design_spec)
        if law != _law(spec):
            problems.append(f"the design is for {law}, the verified spec has {_law(spec)}")
        differences = _spec_differences(spec_to_mapping(design_spec), spec_to_mapping(spec))
        forbidden = [d for d in differences if not d.startswith(DESIGN_ALLOWED_DIFFERENCES)
                     and not _goal_difference_allowed(d, design_spec, spec)]
        if forbidden:
            problems.append("the verified spec differs from the design's in " + ", ".join(forbidden))
        if eq22_required(design_spec) and not eq22_required(spec):  # never a verify-time switch
            problems.append(f"the design was made with design.stability = \"{design_spec.design.stability}\"; "
                            "verifying it with \"exact\" would drop eq. 22 from its checks (design it with "
                            "\"exact\", which also certifies it)")
    solver = record.get("solver") or {}
    evidence = {"feasible": feasible, "violated": violated, "objective": record.get("objective"),
                "solver_status": solver.get("status"), "rounds": solver.get("rounds"),
                "design_spec_hash": record.get("design_spec_hash"), "verified_spec_hash": spec_hash(spec),
                "design_spec_hash_matches": record.get("design_spec_hash") == spec_hash(spec),
                "design_law": law, "verified_law": _law(spec), "spec_differences": differences,
                "allowed_differences": list(DESIGN_ALLOWED_DIFFERENCES),
                "parameters": params, "mismatched": mismatched, "problems": problems}
    return decide(spec, "design_feasible", "Design met its goals in the optimiser and is the verified one",
                  float(len(problems)), worst_case="; ".join(problems), evidence=evidence,
                  reason="; ".join(problems))
