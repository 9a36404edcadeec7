"""Reading a user's text file: one place that turns every way a read can fail into one reason.

Every reader of the toolkit (spec TOML, design.json, verdict.json, traces, fuzzy.json, CSV
inputs, ``.fis`` files) reads through :func:`read_text` and wraps :class:`UnreadableFile` in its
own error (SpecError, RunFolderError, FisFormatError), so a missing file, a folder, a file without
read permission, a NUL byte in a name and non-UTF-8 bytes each give one line naming the file and
the cause -- never a traceback.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["UnreadableFile", "read_text"]


class UnreadableFile(ValueError):
    """A file cannot be read as UTF-8 text; ``reason`` says why (without the file name)."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


def read_text(path: str | os.PathLike[str], *, encoding: str = "utf-8") -> str:
    """The text of ``path`` decoded as ``encoding`` (``"utf-8-sig"`` also drops a BOM).

    Raises
    ------
    UnreadableFile
        Missing, a folder, unreadable, a bad file name, or bytes that are not UTF-8.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> (folder / "ok.txt").write_bytes("K_e = 1 N\\u00b7m/rad".encode())
    16
    >>> read_text(folder / "ok.txt")
    'K_e = 1 N·m/rad'
    >>> (folder / "latin1.txt").write_bytes(b"caf\\xe9 1")
    6
    >>> read_text(folder / "latin1.txt")
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableFile: ...latin1.txt: not UTF-8 text (byte 3: invalid continuation byte)
    >>> read_text(folder)
    Traceback (most recent call last):
    ...
    fuzzimp.textfile.UnreadableFile: ...: a folder, not a file
    """
    name = os.fspath(path)
    if not isinstance(name, str):
        name = os.fsdecode(name)
    try:
        if Path(name).is_dir():
            raise UnreadableFile(name, "a folder, not a file")
        raw = Path(name).read_bytes()
    except UnreadableFile:
        raise
    except FileNotFoundError:
        raise UnreadableFile(name, "no such file") from None
    except OSError as exc:  # no permission, a name too long, a device error
        raise UnreadableFile(name, f"cannot be read ({exc.strerror or exc})") from None
    except ValueError as exc:  # a NUL byte in the name
        raise UnreadableFile(name, f"not a usable file name ({exc})") from None
    try:
        return raw.decode(encoding)
    except UnicodeDecodeError as exc:
        raise UnreadableFile(name, f"not UTF-8 text (byte {exc.start}: {exc.reason})") from None
