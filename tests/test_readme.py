"""The README a newcomer follows: every tour command runs as written and exits as the README says;
every file the README names exists in a clone."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
TOUR = re.search(r"## A short tour of the CLI.*?```sh\n(.*?)```", README, re.S).group(1)
LINE = re.compile(r"^(?P<command>\S.*?)\s+# \[exit (?P<code>\d)\]")
COMMANDS = [(m["command"], int(m["code"])) for m in map(LINE.match, TOUR.splitlines()) if m]
TIMEOUT = 600


def test_the_tour_lists_its_commands_with_their_exit_codes():
    lines = [ln for ln in TOUR.splitlines() if ln.strip() and not ln.startswith("#")]
    assert len(COMMANDS) == len(lines) >= 12, "every tour line must end with '# [exit N] …'"


def _argv(command: str) -> list[str]:
    words = shlex.split(command)
    if words[0] == ".venv/bin/fimp":
        return [str(Path(sys.executable).parent / "fimp"), *words[1:]]
    if words[:2] == [".venv/bin/python", "cli.py"]:
        return [sys.executable, str(ROOT / "cli.py"), *words[2:]]
    raise AssertionError(f"unexpected tour command {command!r}")


@pytest.mark.slow
@pytest.mark.acceptance
def test_every_tour_command_runs_as_written(tmp_path):
    """In a folder that holds what a fresh clone holds (specs/, docs/), in the README's order."""
    for name in ("specs", "docs"):
        (tmp_path / name).symlink_to(ROOT / name)
    for command, expected in COMMANDS:
        proc = subprocess.run(_argv(command), cwd=tmp_path, capture_output=True, text=True, timeout=TIMEOUT,
                              env={**os.environ, "PYTHONWARNINGS": "ignore"})
        assert proc.returncode == expected, f"{command}: exit {proc.returncode}, README says {expected}\n" \
                                            f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
        assert "Traceback" not in proc.stderr, command


def test_every_file_the_readme_names_exists():
    named = set(re.findall(r"`((?:specs|docs|benchmarks|tests|design|verify|reports)/[\w./-]+)`", README))
    named |= set(re.findall(r"\]\(((?:specs|docs|benchmarks)/[\w./-]+)\)", README))
    assert named, "the README names no files?"
    generated = "benchmarks/results/"  # written by `make bench`, named as such in the README
    missing = sorted(n for n in named if not n.startswith(generated) and not (ROOT / n).exists())
    assert not missing, f"the README names files a clone does not have: {missing}"
