"""A baseline commit importable beside this tree, for the benchmarks that time the two side by side.

``with baseline_package(rev, work) as root:`` checks ``rev`` out with ``git worktree`` into
``work/baseline`` and yields a folder holding ``fuzzimp`` (a link to that checkout): put it first
on a child's ``PYTHONPATH`` and the child imports the baseline's ``fuzzimp`` with this venv's
dependencies. The worktree is removed afterwards, whatever happened. :func:`run_command` runs one
``fimp`` command in a fresh process on either tree.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def baseline_package(rev: str, work: Path) -> Iterator[Path]:
    checkout = work / "baseline"
    subprocess.run(["git", "worktree", "add", "--detach", "-q", str(checkout), rev], cwd=ROOT, check=True)
    try:
        package_root = work / "pkg"
        package_root.mkdir()
        (package_root / "fuzzimp").symlink_to(checkout)
        yield package_root
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(checkout)], cwd=ROOT, check=False)


def run_command(tree: Path | None, argv: list[str], out: Path, env: dict | None = None) -> tuple[float, int]:
    """(seconds, exit code) of ``fimp <argv> --out <out>`` in a fresh process, on the baseline
    (``tree``, a :func:`baseline_package` root) or on this tree (None); exit 0 or 1 (a verdict)
    only, anything else raises with the command's last words."""
    env = dict(os.environ if env is None else env)
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    else:
        env.pop("PYTHONPATH", None)
    command = [sys.executable, "-m", "fuzzimp.cli", *argv, "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=7200)
    seconds = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(argv)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return seconds, proc.returncode


def wait_for_background(cache: Path, timeout: float = 1800.0) -> float:
    """Seconds until the optimised builds a first use left to the background in ``cache`` are
    done (no job folder left; design.simulation.native): the next run then starts on a machine as
    quiet as this one did, and a warm cache holds the optimised libraries."""
    t0 = time.perf_counter()
    while list((cache / "native").glob(".job-*")) and time.perf_counter() - t0 < timeout:
        time.sleep(0.5)
    return time.perf_counter() - t0
