"""Verification time against grid size (LMI included) on the default spec.

Run: ``.venv/bin/python benchmarks/bench_verify.py`` -> ``benchmarks/results/verify.json``.
Target (issue 5): 200 grid points, every check including the LMI, under 30 s on 2 cores.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.spec import Spec  # noqa: E402
from fuzzimp.verify import verify  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "verify.json"


def main() -> dict:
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
                "stages_s": run.verdict.provenance["timings_s"],
                "monte_carlo_samples": spec.verify.monte_carlo_samples,
                "checks": len(run.verdict.checks), "passed": run.verdict.passed,
            }
            print(f"{points:4d} points fuzzy={fuzzy!s:5}: {wall:6.2f} s", flush=True)
    results["target_s"] = 30.0
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    return results


if __name__ == "__main__":
    main()
    print(f"wrote {RESULTS}")
