"""Whole commands timed side by side against a baseline commit, alternating, in one run.

Run: ``.venv/bin/python benchmarks/bench_commands.py [--baseline REV] [--repeats N] [--only NAME]``
(default: 44e6877, the commit issue 37 started from; 3 repeats; every command) ->
``benchmarks/results/commands.json``.

The baseline is checked out with ``git worktree`` into a temporary folder and imported as
``fuzzimp`` through ``PYTHONPATH`` (the venv's dependencies serve both). Each command runs once in
each tree to warm the compile cache, then ``repeats`` times in each tree alternately, so a noisy
machine loads both alike; the results give each run's wall time, the verdict's stage timings, and
the ratio of medians (this tree / baseline). A ratio > 1 is a slowdown.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from baseline_tree import baseline_package, run_command

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "commands.json"
COMMANDS = {
    "verify default design": ["verify", "--design", "specs/default.design.json"],
    "design default": ["design"],
}


def _run(tree: Path | None, argv: list[str], out: Path) -> dict:
    seconds, code = run_command(tree, argv, out)
    row = {"seconds": seconds, "exit": code}
    verdict = out / "verdict.json"
    if verdict.is_file():
        row["stages_s"] = json.loads(verdict.read_text())["provenance"].get("timings_s", {})
    return row


def main(argv: list[str]) -> int:
    baseline = argv[argv.index("--baseline") + 1] if "--baseline" in argv else "44e6877"
    repeats = int(argv[argv.index("--repeats") + 1]) if "--repeats" in argv else 3
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    with tempfile.TemporaryDirectory() as scratch, baseline_package(baseline, Path(scratch)) as package_root:
        work = Path(scratch)
        results = {}
        only = argv[argv.index("--only") + 1] if "--only" in argv else None
        for name, command in COMMANDS.items():
            if only is not None and name != only:
                continue
            for tree in (package_root, None):  # warm the compile cache of both
                _run(tree, command, work / "warm")
            runs = {"baseline": [], "this": []}
            for k in range(repeats):
                for label, tree in (("baseline", package_root), ("this", None)):
                    runs[label].append(_run(tree, command, work / f"{label}-{k}"))
            medians = {label: statistics.median(r["seconds"] for r in rows) for label, rows in runs.items()}
            results[name] = {"command": "fimp " + " ".join(command), "runs": runs, "median_s": medians,
                             "ratio_this_over_baseline": medians["this"] / medians["baseline"]}
            print(f"{name}: baseline {medians['baseline']:.1f} s, this {medians['this']:.1f} s, "
                  f"ratio {results[name]['ratio_this_over_baseline']:.2f}", flush=True)
    record = {"command": "benchmarks/bench_commands.py " + " ".join(argv), "baseline": baseline, "this": head,
              "machine": f"{os.cpu_count()} cores", "repeats": repeats, "results": results}
    RESULTS.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
