"""Files handed to other tools: a MATLAB .fis file, the generated C controller."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from fuzzimp.design.codegen import GeneratedController
from fuzzimp.errors import RunFolderError
from fuzzimp.design.fuzzy import FuzzySystem, write_fis
from fuzzimp.reports.rundir import run_transaction

__all__ = ["write_text_file", "write_fis_file", "write_controller"]


def write_text_file(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` in one step: a reader sees the old file or the new one, never half.

    Raises
    ------
    RunFolderError
        ``path`` is a folder.
    """
    path = Path(path)
    if path.is_dir():
        raise RunFolderError(f"{path}: is a folder; give the name of the file to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, staging = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
        os.chmod(staging, 0o666 & ~_umask())
        os.replace(staging, path)
    finally:
        if os.path.exists(staging):
            os.unlink(staging)
    return path


def write_fis_file(path: str | os.PathLike[str], fis: FuzzySystem) -> Path:
    """Write ``fis`` as a MATLAB .fis file (:func:`write_text_file`)."""
    return write_text_file(path, write_fis(fis))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_controller(out: str | os.PathLike[str], generated: GeneratedController) -> Path:
    """Write the generated C sources into the folder ``out`` as one step (:func:`run_transaction`)."""
    with run_transaction(out, command="export") as stage:
        for name, text in generated.files.items():
            (stage / name).write_text(text, encoding="utf-8")
    return Path(out)
