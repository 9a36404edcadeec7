"""The adversarial worst-case search (design/optimisation/adversarial.py) against the grid it
starts from, a dense brute-force grid and the Monte Carlo, on the seed's parameters and on both
shipped designs.

For each case and goal: the worst over the verification's 41-point grid (nominal plant), over a
2,000-point log-spaced grid (nominal plant: between the grid points, not the box; with the fuzzy
law's quantization ranges free, 40 stiffnesses x 7 T_E x 7 T_EC, 1,960 points), over the 64
Monte Carlo draws, and the searched worst (K_e and the tolerance box, 3 starts), each judged by
the same simulation and whole-press metric; the search's wall time and rollouts beside the dense
grid's. The claim checked: the searched worst is never better than the dense grid's.

Run: ``.venv/bin/python benchmarks/bench_search.py`` -> ``benchmarks/results/search.json``
(about a minute here once its loops are compiled; ``--quick`` uses a 400-point dense grid).

Against a baseline commit: ``.venv/bin/python benchmarks/bench_search.py --baseline b106cff
[--repeats 3] [--cases default,fuzzy,fuzzy_widths,direct_drive,harmonic_drive]`` ->
``benchmarks/results/search_vs_baseline.json``: the verification's search
(``check_worst_case_search``: the box's vertices ranked, the climbs, the judging) timed in this
tree and in the baseline's (``git worktree``, imported through ``PYTHONPATH`` in a subprocess),
alternately, ``repeats`` times after one warm-up run each (compile caches), on every shipped
design and the examples (their seed parameters); the sweep and Monte Carlo it starts from are
run first and not timed. Recorded: each run's seconds, the ratio of medians (baseline / this: > 1
is a speed-up), and whether every goal's judged worst value and where it was found are the
baseline's exactly (the same floats).
"""

from __future__ import annotations

import dataclasses
import itertools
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
    free_law_fields,
    goal_value,
    stiffness_grid,
)
from fuzzimp.design.simulation.metrics import force_metrics  # noqa: E402
from fuzzimp.design.simulation.simulate import simulate_batch  # noqa: E402
from fuzzimp.design.spec import Spec, spec_from_mapping  # noqa: E402
from fuzzimp.reports.design_file import read_design  # noqa: E402
from fuzzimp.verify.checks import check_monte_carlo, check_response_sweep, check_worst_case_search  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "search.json"
AGAINST = ROOT / "benchmarks" / "results" / "search_vs_baseline.json"
SPECS = {"default": ("specs/default.toml", "specs/default.design.json"),
         "fuzzy": ("specs/fuzzy.toml", "specs/fuzzy.design.json"),
         "fuzzy_widths": ("specs/fuzzy_widths.toml", "specs/fuzzy_widths.design.json"),
         "direct_drive": ("specs/examples/direct_drive.toml", None),
         "harmonic_drive": ("specs/examples/harmonic_drive.toml", None)}


def _cases() -> dict[str, Spec]:
    fuzzy = spec_from_mapping(tomllib.loads((ROOT / "specs" / "fuzzy.toml").read_text()))
    return {
        "seed parameters (default spec)": Spec(),
        "shipped default design": apply_design(Spec(), read_design(ROOT / "specs" / "default.design.json")[
            "parameters"]),
        "shipped fuzzy design (MATLAB mode)": apply_design(fuzzy, read_design(ROOT / "specs" / "fuzzy.design.json")[
            "parameters"]),
        "shipped fuzzy design, T_E and T_EC free by ±20 %": apply_design(
            dataclasses.replace(fuzzy, uncertainty=dataclasses.replace(
                fuzzy.uncertainty, fuzzy_error_range=0.2, fuzzy_change_range=0.2)),
            read_design(ROOT / "specs" / "fuzzy.design.json")["parameters"]),
    }


def _dense_cases(spec: Spec, points: int) -> list[PlantCase]:
    """The brute-force grid: K_e log-spaced, and with the law's ranges free 7 values of each."""
    free = [(f, getattr(spec.uncertainty, f)) for f in free_law_fields(spec)]
    if not free:
        return [PlantCase(float(k)) for k in stiffness_grid(spec, points)]
    per = 7 ** len(free)
    axes = [[(f, float(v)) for v in np.linspace(1 - t, 1 + t, 7)] for f, t in free]
    return [PlantCase(float(k), tuple(combo)) for k in stiffness_grid(spec, max(2, points // per))
            for combo in itertools.product(*axes)]


def measure(spec: Spec, dense_points: int) -> dict:
    grid = stiffness_grid(spec, spec.verify.grid_points)
    sweep, _ = check_response_sweep(spec, grid)
    monte = check_monte_carlo(spec)
    t0 = time.perf_counter()
    search = check_worst_case_search(spec, sweep, monte)
    search_time = time.perf_counter() - t0
    dense = _dense_cases(spec, dense_points)
    t0 = time.perf_counter()
    P, Q = case_columns(spec, dense)
    batch = simulate_batch(spec, parameters=P, law_parameters=Q)
    metrics = [force_metrics(batch.run(k)) for k in range(len(dense))]
    dense_time = time.perf_counter() - t0
    out = {"search_wall_time_s": search_time, "dense_grid_points": len(dense), "dense_wall_time_s": dense_time,
           "goals": {}}
    sweeps = {c.name: c for c in sweep}
    for g, check in zip(GOALS, search):
        values = np.array([goal_value(m, g) for m in metrics])
        k = int(np.argmax(values))
        mc = np.asarray(monte.evidence["values"][g.name], float)
        entry = {
            "limit": check.limit, "grid_worst": sweeps[f"sweep_{g.name}"].value,
            "dense_worst": float(values[k]), "dense_worst_at": dense[k].label,
            "monte_carlo_worst": float(mc.max()), "searched_worst": check.value, "searched_at": check.worst_case,
            "search_rollouts": check.evidence["evaluations"],
            "searched_not_better_than_dense": bool(check.value >= values[k] * (1 - 1e-9)),
        }
        entry["searched_over_grid"] = entry["searched_worst"] / entry["grid_worst"] if entry["grid_worst"] else None
        entry["dense_over_grid"] = entry["dense_worst"] / entry["grid_worst"] if entry["grid_worst"] else None
        out["goals"][g.name] = entry
        print(f"  {g.name}: grid {entry['grid_worst']:.6g}, dense {entry['dense_worst']:.6g}, "
              f"MC {entry['monte_carlo_worst']:.6g}, searched {entry['searched_worst']:.6g} "
              f"({entry['search_rollouts']} rollouts)", flush=True)
    return out


def worker(name: str) -> None:
    """One timed search of ``SPECS[name]`` in whichever ``fuzzimp`` is imported; JSON on stdout."""
    from fuzzimp.design.optimisation import adversarial
    from fuzzimp.specs import load_spec

    spec_path, design_path = SPECS[name]
    spec = load_spec(str(ROOT / spec_path))
    if design_path is not None:
        spec = apply_design(spec, read_design(ROOT / design_path)["parameters"])
    grid = stiffness_grid(spec, spec.verify.grid_points)
    sweep, _ = check_response_sweep(spec, grid)
    monte = check_monte_carlo(spec)
    adversarial._loop_for(spec)  # its sensitivities compiled or loaded (the first run compiles them)
    t0 = time.perf_counter()
    search = check_worst_case_search(spec, sweep, monte)
    seconds = time.perf_counter() - t0
    print(json.dumps({"seconds": seconds, "goals": {c.name: {
        "value": c.value, "worst_case": c.worst_case, "passed": c.passed,
        "ends": [s["end"] for s in c.evidence["starts"]], "evaluations": c.evidence["evaluations"]}
        for c in search}, "search_cost": search[0].evidence.get("search_cost")}))


def _tree_run(package_root: Path, name: str) -> dict:
    import os
    import subprocess

    env = dict(os.environ, PYTHONPATH=str(package_root))
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", name], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=3600)
    if proc.returncode != 0:
        raise RuntimeError(f"{name} failed in {package_root}: {proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def against(argv: list[str]) -> None:
    """This tree's search against a baseline commit's, alternately (module docstring)."""
    import statistics
    import subprocess
    import tempfile

    baseline = argv[argv.index("--baseline") + 1]
    repeats = int(argv[argv.index("--repeats") + 1]) if "--repeats" in argv else 3
    names = argv[argv.index("--cases") + 1].split(",") if "--cases" in argv else list(SPECS)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True,
                           text=True).stdout.strip()
    results = {}
    with tempfile.TemporaryDirectory(prefix="fimp-bench-search-") as scratch:
        work = Path(scratch)
        checkout = work / "baseline"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(checkout), baseline], cwd=ROOT, check=True)
        trees = {"baseline": work / "base-pkg", "this": work / "this-pkg"}
        for label, target in (("baseline", checkout), ("this", ROOT)):
            trees[label].mkdir()
            (trees[label] / "fuzzimp").symlink_to(target)
        try:
            for name in names:
                warm = {label: _tree_run(tree, name) for label, tree in trees.items()}
                runs = {label: [] for label in trees}
                for _ in range(repeats):
                    for label, tree in trees.items():
                        runs[label].append(_tree_run(tree, name))
                medians = {label: statistics.median(r["seconds"] for r in rows) for label, rows in runs.items()}
                ref = warm["baseline"]["goals"]
                same = all(r["goals"][g]["value"] == ref[g]["value"] and r["goals"][g]["worst_case"] == ref[g][
                    "worst_case"] for rows in runs.values() for r in [*rows, warm["this"]] for g in ref)
                results[name] = {
                    "seconds": {label: [r["seconds"] for r in rows] for label, rows in runs.items()},
                    "median_s": medians, "speedup_baseline_over_this": medians["baseline"] / medians["this"],
                    "same_worst_values": same,
                    "same_end_points": all(warm["this"]["goals"][g]["ends"] == ref[g]["ends"] for g in ref),
                    "values": {g: {"baseline": ref[g]["value"], "this": warm["this"]["goals"][g]["value"]}
                               for g in ref},
                    "search_cost_this": warm["this"]["search_cost"]}
                print(f"{name}: baseline {medians['baseline']:.2f} s, this {medians['this']:.2f} s, speed-up "
                      f"{results[name]['speedup_baseline_over_this']:.2f}x, same worst values: {same}", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(checkout)], cwd=ROOT, check=False)
    AGAINST.parent.mkdir(parents=True, exist_ok=True)
    AGAINST.write_text(json.dumps({
        "command": "benchmarks/bench_search.py " + " ".join(argv), "baseline": baseline,
        "this": head.strip() + (" + uncommitted changes" if dirty else ""),
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "machine": platform.platform(),
        "cores": __import__("os").cpu_count(), "load_average": __import__("os").getloadavg(),
        "repeats": repeats, "cases": results}, indent=1) + "\n")
    print(f"wrote {AGAINST}")


def main() -> None:
    if "--worker" in sys.argv:
        worker(sys.argv[sys.argv.index("--worker") + 1])
        return
    if "--baseline" in sys.argv:
        against(sys.argv[1:])
        return
    dense_points = 400 if "--quick" in sys.argv else 2000
    results = {}
    for name, spec in _cases().items():
        print(name, flush=True)
        results[name] = measure(spec, dense_points)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "command": "benchmarks/bench_search.py" + (" --quick" if "--quick" in sys.argv else ""),
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "machine": platform.platform(),
        "cases": results}, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
