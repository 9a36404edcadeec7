"""Where a run came from: tool version, git commit, package versions, Python (for verdict.json)."""

from __future__ import annotations

import subprocess
import sys
from importlib import metadata
from pathlib import Path

from fuzzimp.version import __version__ as TOOL_VERSION  # one source: the package metadata

__all__ = ["TOOL_VERSION", "environment", "PACKAGES"]

PACKAGES = ("casadi", "cvxpy", "clarabel", "control", "numpy", "scipy", "matplotlib")




def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def environment() -> dict[str, object]:
    """Git commit (of the checkout the code runs from, "" if none), package versions, Python."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return {"git_commit": _git_commit(), "packages": versions, "python": sys.version.split()[0]}
