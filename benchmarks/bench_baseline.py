"""This tree against a named earlier commit, side by side: the commands a change was meant to speed up.

Each command runs as the user runs it (``python -m fuzzimp.cli ...`` in a fresh process,
imports and file writing included), alternately on the baseline commit (extracted with
``git archive`` into a temporary folder) and on this working tree, ``--repeats`` times each
after one warm-up run of each (which compiles the loop into the benchmark's own cache folder). Both trees
read the same spec and design files (this tree's), so they do the same work; the verdicts they
write are compared check by check (every value and worst case, timings left out): a change
measured here must not change an answer.

Ratios (median baseline time / median time of this tree) are the result; absolute times are
context (the machine is shared and noisy).

Run: ``.venv/bin/python benchmarks/bench_baseline.py [--baseline REV]`` ->
``benchmarks/results/baseline.json`` (about 3 minutes; ``--repeats N``, default 3; the default
baseline is the commit before verification's work was split over processes).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "baseline.json"

COMMANDS = {  # name: command arguments (run from ROOT)
    "verify specs/fuzzy.toml, 200 points, without the worst-case search (fuzzy, MATLAB mode)": [
        "verify", "--spec", "specs/fuzzy.toml", "--design", "specs/fuzzy.design.json",
        "--set", "verify.grid_points=200", "--set", "verify.search_starts=0"],
    "verify default, 200 points, without the worst-case search (fixed damping)": [
        "verify", "--design", "specs/default.design.json", "--set", "verify.grid_points=200",
        "--set", "verify.search_starts=0"],
    "verify default, 200 points, 1000 Monte Carlo draws, without the search": [
        "verify", "--design", "specs/default.design.json", "--set", "verify.grid_points=200",
        "--set", "verify.monte_carlo_samples=1000", "--set", "verify.search_starts=0"],
    # the shipped fuzzy design's whole tolerance box proved (specs/fuzzy.toml proves the nominal
    # plant), each run from no hints (NO_HINTS)
    "verify specs/fuzzy.toml with the tolerance box certified, 200 points, without the search": [
        "verify", "--spec", "specs/fuzzy.toml", "--design", "specs/fuzzy.design.json",
        "--set", "verify.box_certificate=true", "--set", "verify.grid_points=200", "--set", "verify.search_starts=0"],
    # design, verification and report; this tree's design also searches from three starts per goal
    # (one at d426bb5), so its design stage does more work for the same design
    "signoff default": ["signoff"],
}
IGNORED = {"wall_time", "solve_time", "timings_s", "date"}
# Commands whose every run starts without the range certificate's hints of earlier runs (the cells
# and P's it re-verifies instead of solving), so that they time the proof, not its replay. Their
# verdicts are compared with that check's pass, value and limit alone: a change to how the box is
# cut into cells proves the same claim with other cells.
NO_HINTS = {"verify specs/fuzzy.toml with the tolerance box certified, 200 points, without the search"}
# The commit before verification's Python work went to forked processes (the README's figures);
# `make bench` runs this file without arguments.
DEFAULT_BASELINE = "d426bb5"


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()


def _trees(baseline: str, folder: Path) -> dict[str, Path]:
    """{"baseline": a folder whose ``fuzzimp`` is the commit, "this tree": one whose ``fuzzimp`` is ROOT}."""
    base = folder / "baseline"
    (base / "fuzzimp").mkdir(parents=True)
    archive = subprocess.run(["git", "archive", baseline], cwd=ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(base / "fuzzimp")], input=archive, check=True)
    here = folder / "this"
    here.mkdir()
    (here / "fuzzimp").symlink_to(ROOT)
    return {"baseline": base, "this tree": here}


def _run(tree: Path, arguments: list[str], out: Path, cache: Path, hints: bool = True) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree), "FIMP_CACHE_DIR": str(cache)}  # ahead of the editable install
    if not hints:
        shutil.rmtree(cache / "range-certificates", ignore_errors=True)
    command = [sys.executable, "-m", "fuzzimp.cli", *arguments, "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode not in (0, 1):  # 1: a check failed, still a complete verdict
        raise RuntimeError(f"{' '.join(command)} exited {proc.returncode}: {proc.stderr[-2000:]}")
    return elapsed


def _answers(out: Path, cells: bool = True) -> list:
    """Every check's name, pass, value, worst case and evidence, without timings (and without the
    range certificate's evidence unless ``cells``)."""
    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in IGNORED}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value
    checks = json.loads((out / "verdict.json").read_text())["checks"]
    if not cells:  # what it proved, not how (its cells, and the worst case and reason that count them)
        checks = [{k: c[k] for k in ("name", "passed", "value", "limit")} if c["name"] == "lmi_range_certificate"
                  else c for c in checks]
    return strip(checks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default=DEFAULT_BASELINE,
                        help=f"the commit to compare against (default {DEFAULT_BASELINE})")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", default="", help="run the commands whose name contains this text")
    parser.add_argument("--results", type=Path, default=RESULTS, help=f"where to write (default {RESULTS})")
    args = parser.parse_args()
    commands = {name: arguments for name, arguments in COMMANDS.items() if args.only in name}
    if not commands:
        parser.error(f"--only {args.only!r} matches none of: " + "; ".join(COMMANDS))
    baseline = _git("rev-parse", args.baseline)
    results = {"baseline": baseline, "this_tree": _git("rev-parse", "HEAD"),
               "this_tree_has_uncommitted_changes": bool(_git("status", "--porcelain", "--untracked-files=no")),
               "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": sys.version.split()[0]},
               "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "repeats": args.repeats, "commands": {}}
    with tempfile.TemporaryDirectory() as tmp:
        trees = _trees(baseline, Path(tmp))
        for c, (name, arguments) in enumerate(commands.items()):
            times = {label: [] for label in trees}
            answers = {}
            for k in range(args.repeats + 1):  # the first of each is a warm-up (it may compile)
                for label, tree in trees.items():
                    out = Path(tmp) / f"command{c}-run{k}-{label.replace(' ', '-')}"
                    elapsed = _run(tree, arguments, out, Path(tmp) / "cache", name not in NO_HINTS)
                    if k:
                        times[label].append(elapsed)
                    answers[label] = _answers(out, name not in NO_HINTS)
            median = {label: statistics.median(t) for label, t in times.items()}
            entry = {"command": "fimp " + " ".join(arguments), "seconds": times, "median_s": median,
                     "ratio_baseline_over_this_tree": median["baseline"] / median["this tree"],
                     "same_verdict": answers["baseline"] == answers["this tree"],
                     "differing_checks": [a["name"] for a, b in zip(answers["baseline"], answers["this tree"])
                                          if a != b],
                     "compared": "every check" if name not in NO_HINTS else
                                 "every check, the range certificate's pass, value and limit (not its cells)"}
            results["commands"][name] = entry
            print(f"{name}: baseline {median['baseline']:.2f} s, this tree {median['this tree']:.2f} s, "
                  f"ratio {entry['ratio_baseline_over_this_tree']:.2f}, same verdict {entry['same_verdict']}",
                  flush=True)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
