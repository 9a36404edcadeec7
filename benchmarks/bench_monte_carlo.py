"""A 10,000-draw Monte Carlo on the shipped default design, beside the default 64 draws.

``fimp verify --design specs/default.design.json`` in a fresh process with
``verify.monte_carlo_samples`` = 64 and 10,000 (each once; the Monte Carlo is simulated 64 draws
at a time and only their metrics kept, verify/checks.py), measuring the Monte Carlo stage's time
(the verdict's ``timings_s``), the process's peak resident memory, the verdict's pass rate and the
worst-case search's worst overshoot (it starts from the worst draws). The result is the cost per
draw in each run and the peak memory against the traces one batch of every draw would hold.

Run: ``.venv/bin/python benchmarks/bench_monte_carlo.py`` -> ``benchmarks/results/monte_carlo.json``
(about 2 minutes).
"""

from __future__ import annotations

import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "monte_carlo.json"
FIMP = [sys.executable, "-m", "fuzzimp.cli"]
SAMPLES, OUTPUTS = 10_000, 12  # ten seconds at 1 kHz, every output of the loop


def _run(draws: int, out: Path) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    proc = subprocess.run([*FIMP, "verify", "--design", "specs/default.design.json", "--set",
                           f"verify.monte_carlo_samples={draws}", "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise RuntimeError(proc.stderr[-2000:])
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KiB; the largest child so far
    verdict = json.loads((out / "verdict.json").read_text())
    checks = {c["name"]: c for c in verdict["checks"]}
    stage = verdict["provenance"]["timings_s"]["Monte Carlo"]
    return {"draws": draws, "wall_s": wall, "monte_carlo_stage_s": stage, "ms_per_draw": 1e3 * stage / draws,
            "peak_rss_gib": peak / 2**20, "peak_rss_grew": peak > before,
            "progress_lines": proc.stdout.count("Monte Carlo:") + proc.stderr.count("Monte Carlo:"),
            "pass_rate": checks["monte_carlo"]["value"],
            "searched_worst_overshoot_pct": checks["search_max_overshoot_pct"]["value"],
            "one_batch_traces_gib": OUTPUTS * draws * SAMPLES * 8 / 2**30}


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        rows = [_run(64, Path(tmp) / "small"), _run(SAMPLES, Path(tmp) / "large")]
    for row in rows:
        print(json.dumps(row))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"command": "benchmarks/bench_monte_carlo.py", "date": time.strftime("%Y-%m-%d"),
                                   "machine": platform.platform(), "rows": rows,
                                   "ms_per_draw_ratio_large_to_small": rows[1]["ms_per_draw"] / rows[0]["ms_per_draw"]},
                                  indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
