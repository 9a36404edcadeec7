"""Verification and sign-off timed side by side against a baseline commit, in one run (issue 38).

Run: ``.venv/bin/python benchmarks/bench_verify.py [--baseline REV] [--repeats N] [--only NAME ...]``
(default: b106cff, the commit issue 38 started from; 2 repeats; every case) ->
``benchmarks/results/verify.json``. ``--grid-sizes`` runs the older study instead (verification
time against grid size, in this tree only) -> ``benchmarks/results/verify_grid_sizes.json``.

The baseline is checked out with ``git worktree`` into a temporary folder and imported as
``fuzzimp`` through ``PYTHONPATH`` (the venv's dependencies serve both trees). Every case is a
whole command in a fresh process, as a user runs it:

* ``default``: ``fimp verify --design specs/default.design.json``, warm compile and hint caches;
* ``default cold``: the same from an empty ``FIMP_CACHE_DIR``;
* ``fuzzy cold`` / ``fuzzy warm``: ``fimp verify --spec specs/fuzzy.toml --design
  specs/fuzzy.design.json`` (the box certificate on, as shipped) from an empty cache, and again
  with the cache that run left;
* ``400/1000``: the default design with ``verify.grid_points=400`` and
  ``verify.monte_carlo_samples=1000``, warm;
* ``signoff``: ``fimp signoff`` of the embedded default (its design stage included), warm.

Each tree has its own warm cache folder (filled by one untimed run per case first); a cold case
gets a new empty folder per run. The runs alternate baseline / this tree, so a noisy machine
loads both alike. Recorded per run: the wall time, the verdict's stage timings, the range
certificate's cells, SDP solves and its own seconds, and every check's value. Per case: the
ratio of median wall times (baseline / this: > 1 is a speed-up), each stage's ratio of medians,
and **whether every verdict value is unchanged** (each check's value, pass and the verdict's
pass, baseline against this tree, with the largest relative difference of any value that moved).
The machine (CPU model, cores, load average before and after) is written beside the results.
A first use's optimised build, which this tree leaves to a background process
(design.simulation.native), is waited for after each command, untimed (``background_build_s``):
the next run starts on a quiet machine, and the warm cases time the optimised libraries.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from baseline_tree import baseline_package, run_command, wait_for_background

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "verify.json"
BASELINE = "b106cff"  # main when issue 38 ("Verification in seconds") started
DEFAULT = ["verify", "--design", "specs/default.design.json"]
FUZZY = ["verify", "--spec", "specs/fuzzy.toml", "--design", "specs/fuzzy.design.json"]
CASES = {  # name -> (command, cold)
    "default": (DEFAULT, False),
    "default cold": (DEFAULT, True),
    "fuzzy cold": (FUZZY, True),
    "fuzzy warm": (FUZZY, False),
    "400/1000": (DEFAULT + ["--set", "verify.grid_points=400", "--set", "verify.monte_carlo_samples=1000"], False),
    "signoff": (["signoff"], False),
}
RANGE_CHECK = "lmi_range_certificate"


def _machine() -> dict:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model or platform.processor(), "cores": os.cpu_count(), "python": platform.python_version(),
            "system": platform.platform()}


def _values(verdict: dict) -> dict:
    """Each check's (passed, value), and the verdict's pass."""
    out = {"verdict passed": [bool(verdict.get("passed")), None]}
    for check in verdict.get("checks", []):
        out[check["name"]] = [bool(check.get("passed")), check.get("value")]
    return out


def _range_evidence(verdict: dict) -> dict:
    for check in verdict.get("checks", []):
        if check["name"] == RANGE_CHECK:
            e = check.get("evidence") or {}
            cells = len(e.get("cells") or [])
            seconds = e.get("wall_time")
            return {"cells": cells, "solves": e.get("solves"), "seconds": seconds,
                    "seconds_per_cell": seconds / cells if cells and isinstance(seconds, (int, float)) else None}
    return {}


def _run(tree: Path | None, argv: list[str], out: Path, cache: Path) -> dict:
    seconds, code = run_command(tree, argv, out, dict(os.environ, FIMP_CACHE_DIR=str(cache)))
    row = {"seconds": seconds, "exit": code, "background_build_s": wait_for_background(cache)}
    verdict_file = out / "verdict.json"
    if verdict_file.is_file():
        verdict = json.loads(verdict_file.read_text())
        row["stages_s"] = verdict["provenance"].get("timings_s", {})
        row["range_certificate"] = _range_evidence(verdict)
        row["values"] = _values(verdict)
    return row



def _compare(a: dict, b: dict) -> dict:
    """Baseline values ``a`` against this tree's ``b``: equal, or what moved and by how much."""
    moved = {}
    for name in sorted(set(a) | set(b)):
        if name not in a or name not in b:
            moved[name] = {"baseline": a.get(name), "this": b.get(name)}
            continue
        (pa, va), (pb, vb) = a[name], b[name]
        if pa != pb or not _same(va, vb):
            rel = None
            if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and math.isfinite(va) and math.isfinite(vb):
                rel = abs(va - vb) / max(abs(va), abs(vb), 1e-300)
            moved[name] = {"baseline": [pa, va], "this": [pb, vb], "relative_difference": rel}
    return {"unchanged": not moved, "moved": moved}


def _same(x, y) -> bool:
    if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
        return True
    return x == y


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b else None


def _median_stages(rows: list[dict]) -> dict:
    names = {name for r in rows for name in r.get("stages_s", {})}
    return {n: statistics.median(r["stages_s"][n] for r in rows if n in r.get("stages_s", {})) for n in sorted(names)}


def compare(argv: list[str]) -> int:
    baseline = argv[argv.index("--baseline") + 1] if "--baseline" in argv else BASELINE
    repeats = int(argv[argv.index("--repeats") + 1]) if "--repeats" in argv else 2
    only = [argv[i + 1] for i, a in enumerate(argv) if a == "--only"]
    unknown = [name for name in only if name not in CASES]
    if unknown:
        raise SystemExit(f"--only {unknown[0]!r}: expected one of {', '.join(CASES)}")
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                capture_output=True, text=True).stdout.strip())
    load_before = os.getloadavg()
    results = {}
    with tempfile.TemporaryDirectory(prefix="fimp-bench-verify-") as scratch, \
            baseline_package(baseline, Path(scratch)) as package_root:
        work = Path(scratch)
        trees = {"baseline": package_root, "this": None}
        warm = {label: work / f"cache-{label}" for label in trees}
        for name, (command, cold) in CASES.items():
            if only and name not in only:
                continue
            if not cold:  # fill each tree's own cache once, untimed
                for label, tree in trees.items():
                    _run(tree, command, work / f"warm-{label}", warm[label])
            runs = {label: [] for label in trees}
            for k in range(repeats):
                for label, tree in trees.items():
                    cache = work / f"cold-{label}-{name.replace('/', '-').replace(' ', '-')}-{k}" if cold \
                        else warm[label]
                    runs[label].append(_run(tree, command, work / f"{label}-{k}", cache))
            medians = {label: statistics.median(r["seconds"] for r in rows) for label, rows in runs.items()}
            stages = {label: _median_stages(rows) for label, rows in runs.items()}
            per_cell = {label: statistics.median(r["range_certificate"]["seconds_per_cell"] for r in rows)
                        if all((r.get("range_certificate") or {}).get("seconds_per_cell") for r in rows) else None
                        for label, rows in runs.items()}
            values = [_compare(a.get("values", {}), b.get("values", {}))
                      for a in runs["baseline"] for b in runs["this"]]
            results[name] = {
                "command": "fimp " + " ".join(command) + (" (empty FIMP_CACHE_DIR)" if cold else " (warm cache)"),
                "runs": runs, "median_s": medians,
                "speedup_baseline_over_this": medians["baseline"] / medians["this"],
                "stage_median_s": stages,
                "stage_speedup": {n: _ratio(stages["baseline"].get(n), stages["this"].get(n))
                                  for n in stages["this"]},
                "range_certificate_seconds_per_cell": per_cell,
                "range_certificate_per_cell_speedup": _ratio(per_cell["baseline"], per_cell["this"]),
                "values": values[0] if all(v == values[0] for v in values) else {"differ_between_runs": values},
            }
            v = results[name]["values"]
            print(f"{name}: baseline {medians['baseline']:.1f} s, this {medians['this']:.1f} s, "
                  f"speed-up {results[name]['speedup_baseline_over_this']:.2f}x; values "
                  f"{'unchanged' if v.get('unchanged') else 'MOVED: ' + ', '.join(v.get('moved', {}) or ['(differ)'])}",
                  flush=True)
    record = {"command": "benchmarks/bench_verify.py " + " ".join(argv), "baseline": baseline,
              "this": head + (" (with uncommitted changes)" if dirty else ""), "repeats": repeats,
              "machine": _machine(), "load_average_before": load_before, "load_average_after": os.getloadavg(),
              "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "results": results}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {RESULTS}")
    return 0


def grid_sizes() -> int:
    """The older study: verification time against grid size (LMI included), this tree only."""
    sys.path.insert(0, str(ROOT.parent))
    from fuzzimp.design.spec import Spec
    from fuzzimp.verify.run import verify

    base = Spec()
    verify(dataclasses.replace(base, verify=dataclasses.replace(base.verify, grid_points=3, monte_carlo_samples=2)))
    results = {"runs": {}}
    for points in (25, 50, 100, 200):
        for fuzzy in (False, True):
            spec = dataclasses.replace(base, verify=dataclasses.replace(base.verify, grid_points=points),
                                       fuzzy=dataclasses.replace(base.fuzzy, enabled=fuzzy))
            t0 = time.perf_counter()
            run = verify(spec)
            wall = time.perf_counter() - t0
            results["runs"][f"{points}{'-fuzzy' if fuzzy else ''}"] = {
                "grid_points": points, "fuzzy": fuzzy, "wall_time_s": wall,
                "stages_s": run.verdict.provenance["timings_s"], "checks": len(run.verdict.checks),
                "passed": run.verdict.passed}
            print(f"{points:4d} points fuzzy={fuzzy!s:5}: {wall:6.2f} s", flush=True)
    out = RESULTS.with_name("verify_grid_sizes.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(grid_sizes() if "--grid-sizes" in sys.argv[1:] else compare(sys.argv[1:]))
