"""Run every benchmark and collect their results in one file.

Run: ``.venv/bin/python benchmarks/run_all.py`` -> ``benchmarks/results/all.json`` (each
benchmark also writes its own ``benchmarks/results/<name>.json``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


def main() -> int:
    RESULTS.mkdir(exist_ok=True)
    collected = {"date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "versions": {}, "benchmarks": {}}
    for name in ("casadi", "cvxpy", "clarabel", "control", "numpy", "scipy", "scikit-fuzzy", "simpful"):
        try:
            collected["versions"][name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            collected["versions"][name] = "not installed"
    failed = []
    for script in sorted(HERE.glob("bench_*.py")):
        print(f"== {script.name}", flush=True)
        result = RESULTS / (script.stem.removeprefix("bench_") + ".json")
        result.unlink(missing_ok=True)  # a benchmark that fails must not leave an old file to collect
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, str(script)], cwd=HERE.parent)
        entry = {"exit_code": proc.returncode, "wall_time_s": time.perf_counter() - start}
        if result.exists():
            entry["results"] = json.loads(result.read_text())
        collected["benchmarks"][script.stem] = entry
        if proc.returncode:
            failed.append(script.name)
    (RESULTS / "all.json").write_text(json.dumps(collected, indent=2) + "\n")
    print(f"wrote {RESULTS / 'all.json'}")
    if failed:
        print("failed:", ", ".join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
