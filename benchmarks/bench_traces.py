"""traces.npz written by reports/verdict_files.write_npz (members deflated on every core) against
the zipfile loop it replaced (one member at a time, the same level), side by side.

The arrays are a real run's: ``fimp verify --spec specs/fuzzy.toml --design
specs/fuzzy.design.json --set verify.grid_points=200 --set verify.search_starts=0`` (run first if
RUN has no traces.npz). Alternately, REPEATS times each, into the page cache (a temporary folder).
The ratio (median zipfile / median write_npz) is the result.

Run: ``.venv/bin/python benchmarks/bench_traces.py [RUN]`` -> ``benchmarks/results/traces.json``.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.reports.verdict_files import write_npz  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "traces.json"
REPEATS = 7


def baseline(path: Path, arrays: dict) -> None:
    """The writer before write_npz (reports/verdict_files.py at e74da07)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, value in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(value, dtype=float), allow_pickle=False)


def main() -> None:
    run = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.gettempdir()) / "fimp-bench-traces-run"
    if not (run / "traces.npz").is_file():
        subprocess.run([sys.executable, "-m", "fuzzimp.cli", "verify", "--spec", "specs/fuzzy.toml", "--design",
                        "specs/fuzzy.design.json", "--set", "verify.grid_points=200", "--set",
                        "verify.search_starts=0", "--out", str(run)], cwd=ROOT)
    with np.load(run / "traces.npz") as data:
        arrays = {name: data[name] for name in data.files}
    times = {"zipfile": [], "write_npz": []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(REPEATS):
            for label, writer in (("zipfile", baseline), ("write_npz", write_npz)):
                path = Path(tmp) / f"{label}-{k}.npz"
                started = time.perf_counter()
                writer(path, arrays)
                times[label].append(time.perf_counter() - started)
                size = path.stat().st_size
                path.unlink()
            print(f"repeat {k}: zipfile {times['zipfile'][-1]:.3f} s, write_npz {times['write_npz'][-1]:.3f} s "
                  f"({size / 1e6:.1f} MB)", flush=True)
    median = {label: statistics.median(t) for label, t in times.items()}
    ratio = median["zipfile"] / median["write_npz"]
    print(f"median zipfile {median['zipfile']:.3f} s, write_npz {median['write_npz']:.3f} s -> {ratio:.2f}x")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "command": "benchmarks/bench_traces.py", "baseline": "zipfile, one member at a time (e74da07)",
        "machine": platform.platform(), "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d"),
        "members": {name: list(np.shape(a)) for name, a in arrays.items()}, "bytes_written": size,
        "seconds": times, "median_s": median, "ratio_zipfile_over_write_npz": ratio}, indent=1) + "\n")


if __name__ == "__main__":
    main()
