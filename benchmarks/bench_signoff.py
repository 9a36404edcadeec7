"""Wall time of the main job, ``fimp signoff`` on the embedded default spec, stage by stage.

Run: ``.venv/bin/python benchmarks/bench_signoff.py`` -> ``benchmarks/results/signoff.json``.
Target (issue 6): under 3 minutes on this machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "signoff.json"


def main() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "signoff"
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, str(ROOT / "cli.py"), "signoff", "--out", str(out)],
                              capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        verdict = json.loads((out / "verdict.json").read_text()) if (out / "verdict.json").exists() else {}
        design_file = out / "design.json"
        design = json.loads(design_file.read_text()) if design_file.exists() else {}
    timings = verdict.get("provenance", {}).get("timings_s", {})
    design_s = design.get("solver", {}).get("wall_time")
    result = {"wall_time_s": wall, "exit_code": proc.returncode, "target_s": 180.0,
              "design_stage_s": design_s, "verify_stage_s": sum(timings.values()) if timings else None,
              "design_feasible": design.get("feasible"), "stage_timings_s": timings,
              "passed": verdict.get("passed"), "progress_lines": proc.stderr.count("...")}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    res = main()
    print(json.dumps(res, indent=2))
    print(f"wrote {RESULTS}")
