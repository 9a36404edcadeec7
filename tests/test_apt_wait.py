"""`make test-tools` waits for another apt-get instead of failing (tools/apt-get-waiting).

A stand-in ``apt-get`` on PATH fails as the real one does while another process holds the
package lock (its message and exit 100) a given number of times, then succeeds: the script
must wait, say so, and succeed; any other failure must come back at once with apt-get's code.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "apt-get-waiting"

FAKE = """#!/bin/sh
count=$(cat "{counter}" 2>/dev/null || echo 0)
echo $((count + 1)) > "{counter}"
if [ "$count" -lt {locked} ]; then
  echo "E: Could not get lock /var/lib/dpkg/lock-frontend. It is held by process 4242 (unattended-upgr)" >&2
  exit 100
fi
{after}
"""


def _run(tmp_path: Path, locked: int, after: str = 'echo "installed $*"; exit 0', wait: int = 60):
    (tmp_path / "bin").mkdir()
    fake = tmp_path / "bin" / "apt-get"
    fake.write_text(FAKE.format(counter=tmp_path / "count", locked=locked, after=after))
    fake.chmod(0o755)
    env = dict(os.environ, PATH=f"{tmp_path / 'bin'}:{os.environ['PATH']}", APT_LOCK_WAIT=str(wait), APT_LOCK_POLL="1")
    t0 = time.monotonic()
    result = subprocess.run([str(SCRIPT), "install", "-y", "poppler-utils"], capture_output=True, text=True,
                            env=env, timeout=120)
    return result, time.monotonic() - t0, int((tmp_path / "count").read_text())


def test_a_held_lock_is_waited_for_with_a_message(tmp_path):
    result, _, calls = _run(tmp_path, locked=2)
    assert result.returncode == 0, result.stderr
    assert calls == 3 and "install -y poppler-utils" in result.stdout
    assert result.stdout.count("holds the package lock (held by process 4242 (unattended-upgr)); waiting") == 2
    assert "waiting for it (1 s so far)" in result.stdout


def test_another_failure_comes_back_at_once_with_its_code(tmp_path):
    result, _, calls = _run(tmp_path, locked=0, after='echo "E: Unable to locate package x" >&2; exit 100')
    assert result.returncode == 100 and calls == 1  # tried once: not waited on
    assert "Unable to locate package x" in result.stderr and "waiting" not in result.stdout


def test_the_wait_is_bounded(tmp_path):
    result, _, calls = _run(tmp_path, locked=99, wait=3)
    assert result.returncode == 100 and calls == 4
    assert "has held the package lock for 3 s" in result.stderr
