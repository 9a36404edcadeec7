"""Run folders written all-or-nothing.

Files are staged in a hidden sibling folder and moved into place only when every file has
been written, so a failed command never leaves a run folder that looks complete.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["staged_run_dir"]


@contextlib.contextmanager
def staged_run_dir(out: str | os.PathLike[str], replaces: tuple[str, ...] = ()) -> Iterator[Path]:
    """Yield a staging folder; on success move its files into ``out`` (created if needed).

    ``replaces`` names files of ``out`` that belong to the run: those the new run did not
    write are removed, so no stale file (a design.json of an earlier run beside this run's
    design.infeasible.json) survives to look like part of this run.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> out = Path(tempfile.mkdtemp()) / "run"
    >>> with staged_run_dir(out) as stage:
    ...     _ = (stage / "a.txt").write_text("complete")
    ...     out.exists()  # nothing is visible until the block ends
    False
    >>> (out / "a.txt").read_text()
    'complete'
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        yield stage
        out.mkdir(parents=True, exist_ok=True)
        written = {item.name for item in stage.iterdir()}
        for name in replaces:  # stale files go first: an interrupted move leaves gaps, not a mix
            if name not in written and (out / name).is_file():
                (out / name).unlink()
        for item in sorted(stage.iterdir()):
            target = out / item.name
            if target.is_dir() and not item.is_dir():
                shutil.rmtree(target)
            os.replace(item, target)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
