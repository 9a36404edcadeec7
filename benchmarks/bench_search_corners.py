"""The worst-case search against a dense grid over K_e x every vertex of the tolerance box (and
random interior points of the box), on every shipped design: is a goal tightened to its searched
worst ever violated somewhere the search did not look?

For each shipped design and goal: the searched worst (``check_worst_case_search``, the
verification's 3 starts per goal) with the box's vertices ranked at 9 log-spaced stiffnesses
across the range (this release) and, side by side in the same run, at the range's two ends only
(the previous starts, ``SEARCH_CORNER_STIFFNESSES = 2``); and the worst over a brute-force set:
``--stiffnesses`` (default 40) log-spaced K_e x every vertex of the box, plus ``--interior``
(default 200) seeded uniform points of K_e x the box. Each point is judged by the same simulation
and whole-press metric as the search. A goal whose limit were set to its searched worst would be
signed off while violated wherever the brute-force worst exceeds it: ``missed`` says so (a
relative excess above 1e-9).

Run: ``.venv/bin/python benchmarks/bench_search_corners.py`` -> ``benchmarks/results/search_corners.json``
(a few minutes here: two searches per design and ~1,500 judged runs per design; ``--quick``: 12
stiffnesses and 50 interior points).
"""

from __future__ import annotations

import json
import platform
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.optimisation.space import apply_design  # noqa: E402
from fuzzimp.design.requirements import (  # noqa: E402
    GOALS,
    PlantCase,
    case_columns,
    goal_value,
    plant_draws,
    stiffness_grid,
    tolerance_vertices,
)
from fuzzimp.design.simulation.metrics import force_metrics  # noqa: E402
from fuzzimp.design.simulation.simulate import simulate_batch  # noqa: E402
from fuzzimp.design.spec import Spec, spec_from_mapping  # noqa: E402
from fuzzimp.reports.design_file import read_design  # noqa: E402
from fuzzimp.verify import checks  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "search_corners.json"
CHUNK = 256  # runs judged per batch


def _shipped() -> dict[str, Spec]:
    out = {}
    for name in ("default", "fuzzy", "fuzzy_widths"):
        spec = spec_from_mapping(tomllib.loads((ROOT / "specs" / f"{name}.toml").read_text()))
        out[name] = apply_design(spec, read_design(ROOT / "specs" / f"{name}.design.json")["parameters"])
    return out


def _judged(spec: Spec, cases: list[PlantCase]) -> np.ndarray:
    """(len(cases), len(GOALS)) goal values, each case simulated with its whole-press metrics."""
    rows = []
    for start in range(0, len(cases), CHUNK):
        part = cases[start:start + CHUNK]
        P, Q = case_columns(spec, part)
        batch = simulate_batch(spec, parameters=P, law_parameters=Q)
        for k in range(len(part)):
            m = force_metrics(batch.run(k))
            rows.append([goal_value(m, g) for g in GOALS])
    return np.array(rows, float)


def _search(spec: Spec, corner_stiffnesses: int) -> tuple[list, float]:
    grid = stiffness_grid(spec, spec.verify.grid_points)
    sweep, _ = checks.check_response_sweep(spec, grid)
    monte = checks.check_monte_carlo(spec)
    saved = checks.SEARCH_CORNER_STIFFNESSES
    checks.SEARCH_CORNER_STIFFNESSES = corner_stiffnesses
    try:
        t0 = time.perf_counter()
        found = checks.check_worst_case_search(spec, sweep, monte)
        return found, time.perf_counter() - t0
    finally:
        checks.SEARCH_CORNER_STIFFNESSES = saved


def measure(spec: Spec, stiffnesses: int, interior: int) -> dict:
    new, new_time = _search(spec, checks.SEARCH_CORNER_STIFFNESSES)
    old, old_time = _search(spec, 2)
    corners = tolerance_vertices(spec, stiffness_grid(spec, stiffnesses), "dense corner")
    inside = plant_draws(spec, np.random.default_rng(35), interior, "interior")
    dense = corners + inside
    t0 = time.perf_counter()
    values = _judged(spec, dense)
    dense_time = time.perf_counter() - t0
    out = {"search_wall_time_s": {"corners at SEARCH_CORNER_STIFFNESSES stiffnesses": new_time, "corners at the ends": old_time},
           "dense_points": {"stiffness x vertices": len(corners), "interior draws": len(inside)},
           "dense_wall_time_s": dense_time, "goals": {}}
    for j, g in enumerate(GOALS):
        column = values[:, j]
        finite = np.where(np.isfinite(column), column, -np.inf)
        k = int(np.argmax(finite))
        worst = float(finite[k])
        entry = {"dense_worst": worst, "dense_worst_at": dense[k].label}
        for label, found in (("searched", new), ("searched_ends_only", old)):
            check = next(c for c in found if c.name == f"search_{g.name}")
            entry[label] = check.value
            entry[f"{label}_at"] = check.worst_case
            excess = worst - check.value
            entry[f"{label}_missed"] = bool(np.isfinite(check.value) and excess > 1e-9 * max(abs(worst), 1e-300))
        out["goals"][g.name] = entry
        print(f"  {g.name}: dense {worst:.6g} at {dense[k].label}; searched {entry['searched']:.6g}"
              f"{' MISSED' if entry['searched_missed'] else ''}; ends only {entry['searched_ends_only']:.6g}"
              f"{' MISSED' if entry['searched_ends_only_missed'] else ''}", flush=True)
    return out


def main() -> None:
    quick = "--quick" in sys.argv
    stiffnesses, interior = (12, 50) if quick else (40, 200)
    results = {}
    for name, spec in _shipped().items():
        print(name, flush=True)
        results[name] = measure(spec, stiffnesses, interior)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "command": "benchmarks/bench_search_corners.py" + (" --quick" if quick else ""),
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "machine": platform.platform(),
        "cases": results}, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
