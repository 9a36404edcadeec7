"""Run folders as transactions: a reader sees the complete old run or the complete new one.

A command claims its output folder before it computes anything (:func:`claim_run_folder`): the
path is checked (a folder, writable, holding only files fimp wrote) and locked against a second
writer. Its files are then written into a hidden staging folder beside it, with a
``manifest.json`` naming every file, its SHA-256 and where a file carried over from elsewhere
came from, and the staging folder is swapped in as a unit (:func:`run_transaction`): one
``renameat2(RENAME_EXCHANGE)`` where the kernel and file system have it, else two renames whose
gap leaves no folder at all, never a mixed one (the next claim restores the old run if a kill
fell in the gap). Interrupts are held back over the swap. What a kill leaves (the staging
folder, the lock file) is hidden, never mistaken for a run, and removed by the next claim.

docs/runs.md states the guarantees; tests/reports/test_rundir.py and tests/test_interrupts.py
kill real runs to hold the code to them.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from fuzzimp.version import __version__
from fuzzimp.errors import RunFolderError, SpecError
from fuzzimp.interrupts import deferred, interrupt_of
from fuzzimp.textfile import read_json

__all__ = ["MANIFEST", "MANIFEST_SCHEMA", "claim_run_folder", "run_transaction", "read_manifest",
           "manifest_problems", "evidence_problems", "REPORT_OUTPUTS", "file_sha256", "manifest_of",
           "entry_problem", "files_problems", "links_in", "refuse_links"]

MANIFEST = "manifest.json"
MANIFEST_SCHEMA = "fimp.run/1"
SIGNATURE = "signature.json"  # written after the manifest, over it (reports/signature.py)
# Every name a fimp command writes into a run folder (tests/reports/test_rundir.py holds the
# commands to it): a folder holding only these, or what its manifest lists, may be replaced.
FIMP_FILES = frozenset({
    "design.json", "design.infeasible.json", "verdict.json", "junit.xml", "traces.npz", "fuzzy.json",
    "report.html", "report.pdf", "timeseries.csv", "metrics.json", "position.png", "speed.png", "torque.png",
    "damping.png", "memberships.png", "surface.png", "fimp_core.c", "fimp_core.h", "fimp_controller.c",
    "fimp_controller.h", "pareto.json", "front.csv", "points", "identify.json", "identified.toml", "fit.png",
    "contact.png", "commission.json", "start.toml", "logs", "controller", SIGNATURE,
})
_STAGE, _OLD, _LOCK = ".partial-", ".old-", ".lock"
# ``carried_from`` of a file a run kept (``report``) that no manifest recorded: its bytes are not
# known to come from a fimp run (a folder from before manifests, or one edited by hand).
UNRECORDED = "unrecorded: found in the folder, not written by a recorded run"
_RENAME_EXCHANGE, _AT_FDCWD = 2, -100  # <linux/fs.h>, <fcntl.h>


@dataclass
class _Claim:
    path: Path
    lock: int  # file descriptor holding the flock
    depth: int = 1
    committed: bool = False  # a transaction has swapped its run in


_CLAIMS: dict[Path, _Claim] = {}  # folders this process holds (a claim is re-entrant)


def _hidden(path: Path, kind: str) -> str:
    return f".{path.name}{kind}"


def read_manifest(folder: str | os.PathLike[str]) -> dict | None:
    """The folder's ``manifest.json`` as a dict, or None when it has none or it is unreadable.

    Examples
    --------
    >>> import tempfile
    >>> with run_transaction(Path(tempfile.mkdtemp()) / "run", command="example") as stage:
    ...     _ = (stage / "a.txt").write_text("complete")
    >>> manifest = read_manifest(stage.parent / "run")
    >>> manifest["schema"], manifest["command"], sorted(manifest["files"])
    ('fimp.run/1', 'example', ['a.txt'])
    """
    try:
        data = read_json(Path(folder) / MANIFEST)
    except ValueError:  # unreadable, not JSON, or beyond the reader's bounds (UnreadableJson)
        return None
    if not isinstance(data, dict) or data.get("schema") != MANIFEST_SCHEMA or not isinstance(data.get("files"), dict):
        return None
    return data


# What a run writes below the top of its folder (anything else there, a manifest above all, is not
# a run's: a run of its own or a user's): ``fimp design --pareto``'s point records
# (reports.pareto.point_folder; tests/reports/test_rundir_confined.py holds the two together).
FIMP_NESTED = re.compile(r"points/[a-z_]+-[0-9]+/design(\.infeasible)?\.json"  # and fimp commission's:
                         r"|logs/(free_space|contact)\.csv|controller/fimp_(core|controller)\.[ch]")


def _walk(path: Path) -> Iterator[Path]:
    """Every entry below ``path``, links included and never followed (``lstat`` order)."""
    for root, dirs, files in os.walk(path, followlinks=False):
        for name in sorted(dirs) + sorted(files):
            yield Path(root) / name


def links_in(path: str | os.PathLike[str]) -> list[tuple[str, str]]:
    """The symbolic links inside ``path``, each (its path relative to ``path``, its target): a run
    folder holds none."""
    path = Path(path)
    if path.is_symlink() or not path.is_dir():
        return []
    return [(item.relative_to(path).as_posix(), os.readlink(item)) for item in _walk(path) if item.is_symlink()]


def refuse_links(path: Path, shown: Path | str) -> None:
    """Raise RunFolderError naming the links inside ``path``: fimp never follows, hashes or copies
    one (its target may be anywhere: another run, a secret, a 200 GiB file)."""
    links = [f"{name} -> {target}" for name, target in links_in(path)]
    if links:
        raise RunFolderError(f"{shown}: holds symbolic links ({_some(links)}); a run folder holds only its own "
                             "files and fimp never follows a link: replace each with the file itself or remove it")


def _some(names: list[str], shown: int = 4) -> str:
    return ", ".join(names[:shown]) + (f" and {len(names) - shown} more" if len(names) > shown else "")


def _foreign(path: Path) -> list[str]:
    """Entries of an existing folder that no fimp run wrote (a run would delete them), at any depth:
    a top-level name a run writes, or the manifest lists; inside a folder, what its run wrote."""
    if not path.is_dir():
        return []
    manifest = read_manifest(path)
    listed = set(manifest["files"]) if manifest is not None else set()
    foreign = []
    for item in sorted(path.iterdir()):
        name = item.name
        if _is_debris(name) or name == MANIFEST:
            continue
        if name not in FIMP_FILES and name not in listed:
            foreign.append(name)
        elif item.is_dir() and not item.is_symlink():
            for inner in _walk(item):
                relative = inner.relative_to(path).as_posix()
                if inner.is_dir() and not inner.is_symlink():
                    continue
                ours = relative in listed or (FIMP_NESTED.fullmatch(relative) is not None and not inner.is_symlink())
                if not ours:
                    foreign.append(relative)
    return foreign


def _is_debris(name: str) -> bool:
    """Staging left inside a folder by versions before run folders were swapped whole: a report's
    ``.report.partial-*`` or ``.<a file fimp writes>.partial`` (a user's ``.thesis.partial`` is theirs)."""
    return name.startswith(".report.partial-") or (
        name.startswith(".") and name.endswith(".partial") and name[1:-len(".partial")] in FIMP_FILES)


def _check_path(path: Path, *, replaces: bool, shown: Path) -> None:
    """``path`` (absolute) may become a run folder; messages name it as the user gave it, ``shown``."""
    if path.is_symlink():
        raise RunFolderError(f"{shown}: is a symbolic link (to {os.readlink(path)}); a run writes a real folder "
                             "and never replaces a link: give the folder itself or another --out")
    if path.exists() and not path.is_dir():
        raise RunFolderError(f"{shown}: is a file, not a folder; a run writes a folder: remove the file or "
                             "choose another --out")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunFolderError(f"{shown}: cannot create its parent folder {shown.parent}: {exc.strerror or exc}") from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RunFolderError(f"{shown}: its parent folder {shown.parent} is not writable; choose another --out")
    refuse_links(path, shown)
    foreign = _foreign(path) if replaces else []
    if foreign:
        raise RunFolderError(f"{shown}: holds files no fimp run wrote ({_some(foreign)}); a run replaces its whole "
                             "folder, so move them or choose another --out")


def _lock(path: Path, shown: Path) -> int:
    lock_path = path.parent / _hidden(path, _LOCK)
    while True:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            raise RunFolderError(f"{shown}: another fimp run (process {holder}) is writing this folder; wait for "
                                 "it to finish or choose another --out") from None
        try:  # the holder may have removed the file between our open and our lock: take the new one
            same = os.fstat(fd).st_ino == os.stat(lock_path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            except OSError as exc:  # a full disk: leave no lock file behind
                _unlock(path, fd)
                raise _write_failure(exc, shown, lock_path) from None
            return fd
        os.close(fd)


_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)


def _write_failure(exc: OSError, shown: Path, where: Path | str | None = None) -> Exception:
    """A failed write (disk full, quota, read-only file system) as a RunFolderError naming the
    path that failed and saying the folder is unchanged; any other OSError as it is."""
    if exc.errno not in _FULL:
        return exc
    where = where or exc.filename or f"the new run into {os.path.abspath(shown.parent)}"
    return RunFolderError(f"{shown}: could not write {where}: {exc.strerror}; the folder is left as it was "
                          "(free space, or choose another --out)")


def _unlock(path: Path, fd: int) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path.parent / _hidden(path, _LOCK))
    os.close(fd)


def _recover(path: Path) -> None:
    """Under the lock: remove what a killed run left, restoring an old run caught between renames."""
    for entry in sorted(path.parent.iterdir()):
        if entry.is_symlink() and entry.name.startswith((_hidden(path, _OLD), _hidden(path, _STAGE))):
            entry.unlink()  # never ours: removed, not followed
        elif entry.name.startswith(_hidden(path, _OLD)):
            if not path.exists() and (entry / "run").is_dir():
                os.rename(entry / "run", path)
            shutil.rmtree(entry, ignore_errors=True)
        elif entry.name.startswith(_hidden(path, _STAGE)):
            shutil.rmtree(entry, ignore_errors=True)
    if path.is_dir():
        for entry in path.iterdir():
            if _is_debris(entry.name):
                shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink()


@contextlib.contextmanager
def claim_run_folder(out: str | os.PathLike[str], *, replaces: bool = True) -> Iterator[Path]:
    """Check and lock the output folder ``out`` for this run, before any computation.

    Parameters
    ----------
    out : path
        The run folder (need not exist yet).
    replaces : bool
        The run replaces the folder's contents (every command but ``report``): refuse a folder
        holding files no fimp run wrote.

    Yields
    ------
    Path
        ``out``, absolute. Claims nest: a run that claims a folder it already holds goes on.

    Raises
    ------
    RunFolderError
        ``out`` is a file, its parent cannot be written, it holds foreign files, or another
        fimp process holds it.
    SpecError
        ``out`` is not a path (a str or os.PathLike, not empty).

    Examples
    --------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "run"
    >>> with claim_run_folder(out):
    ...     (out.parent / ".run.lock").exists()  # a second writer is refused until the block ends
    True
    >>> (out.parent / ".run.lock").exists()
    False
    """
    if not isinstance(out, (str, os.PathLike)) or not os.fspath(out):
        raise SpecError("out", out, "a folder's path (a str or os.PathLike)")
    path, shown = Path(os.path.abspath(out)), Path(out)
    claim = _CLAIMS.get(path)
    if claim is not None:
        claim.depth += 1
        try:
            yield path
        finally:
            claim.depth -= 1
        return
    _check_path(path, replaces=replaces, shown=shown)
    claim = _CLAIMS[path] = _Claim(path, _lock(path, shown))
    try:
        _recover(path)
        _check_path(path, replaces=replaces, shown=shown)  # again, now that no one else can change it
        yield path
    except BaseException as exc:  # (an interrupt inside a C call may come back as another error)
        interrupt = interrupt_of(exc)
        if interrupt is not None:
            state = "holds the new run (complete before the interrupt)" if claim.committed else "left as it was"
            interrupt.add_note(f"{shown}: {state}")
        raise
    finally:
        del _CLAIMS[path]
        _unlock(path, claim.lock)


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes, read in blocks (manifests, and the log identify.json names)."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _write_manifest(stage: Path, command: str, carried: Mapping[str, str]) -> None:
    manifest = manifest_of(stage, command, carried)
    (stage / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")


def manifest_of(stage: str | os.PathLike[str], command: str, carried: Mapping[str, str] = {}) -> dict:
    """The manifest a transaction writes for the files now in ``stage`` (a report drawn inside
    the transaction shows it: the folder's record is written only when the transaction ends)."""
    stage = Path(stage)
    files = {}
    for item in sorted(stage.iterdir()):
        if item.is_file():
            entry: dict[str, object] = {"sha256": file_sha256(item), "bytes": item.stat().st_size}
            if item.name in carried:
                entry["carried_from"] = carried[item.name]
            files[item.name] = entry
        else:
            files[item.name] = {"folder": True}
            for inner in sorted(item.rglob("*")):  # a folder's files by their paths: checked like the rest
                if inner.is_file():
                    files[inner.relative_to(stage).as_posix()] = {"sha256": file_sha256(inner), "bytes": inner.stat().st_size}
    return {"schema": MANIFEST_SCHEMA, "command": command, "tool_version": __version__,
            "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "files": files}


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two folders atomically; False where the kernel or file system cannot."""
    renameat2 = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if renameat2 is None:
        return False
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EXDEV):
        return False
    raise OSError(code, os.strerror(code), str(b))


def _swap_in(stage: Path, path: Path) -> None:
    """Make ``stage`` the folder ``path``; the old folder ends up (and is removed) at ``stage``."""
    if not path.exists():
        os.rename(stage, path)
        return
    if _exchange(stage, path):
        shutil.rmtree(stage)
        return
    old = Path(tempfile.mkdtemp(prefix=_hidden(path, _OLD), dir=path.parent))
    os.rename(path, old / "run")  # from here to the next rename there is no folder at all
    os.rename(stage, path)
    shutil.rmtree(old)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def run_transaction(out: str | os.PathLike[str], *, command: str, carry: Mapping[str, str | os.PathLike[str]] = {},
                    keep: bool = False, record: bool = True,
                    sign: Callable[[Path], object] | None = None) -> Iterator[Path]:
    """Yield a staging folder; when the block ends without error, it becomes ``out`` as a unit.

    Parameters
    ----------
    out : path
        The run folder (claimed here if the caller has not claimed it).
    command : str
        Recorded in the manifest (``"verify"``, ``"signoff"``, ...).
    carry : mapping of name -> path
        Files from elsewhere to include (copied into the stage before the block runs; the
        manifest records where each came from).
    keep : bool
        Start from the folder's current files (``report``, which adds to a run); else the new
        folder holds only what the block writes and ``carry`` brings.
    record : bool
        Write a new manifest of the stage. ``False`` (with ``keep``) keeps the folder's manifest
        byte for byte: a block that only removes output (a stale report) must not make the
        manifest vouch for files it refused.
    sign : callable, optional
        Called with the stage once its manifest is written (``signature.json`` over it:
        :func:`reports.signature.sign_folder`); the run is swapped in only after it returns.

    Examples
    --------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "run"
    >>> with run_transaction(out, command="example") as stage:
    ...     _ = (stage / "a.txt").write_text("complete")
    ...     out.exists()  # nothing is visible until the block ends
    False
    >>> sorted(p.name for p in out.iterdir())
    ['a.txt', 'manifest.json']
    """
    with claim_run_folder(out, replaces=not keep) as path:
        claim = _CLAIMS[path]
        try:
            stage = Path(tempfile.mkdtemp(prefix=_hidden(path, _STAGE), dir=path.parent))
        except OSError as exc:
            raise _write_failure(exc, Path(out), path.parent) from None
        try:
            before = (read_manifest(path) or {}) if keep else {}
            carried = _fill(stage, path, carry, before.get("files", {}) if keep else None)
            earlier = before.get("command")  # the run's history: "verify + report"
            command = f"{earlier} + {command}" if isinstance(earlier, str) and earlier else command
            yield stage
            if record:
                _write_manifest(stage, command, carried)
                if sign is not None:
                    sign(stage)
            elif keep and (path / MANIFEST).is_file():
                shutil.copy2(path / MANIFEST, stage / MANIFEST)
            os.chmod(stage, 0o777 & ~_umask())  # mkdtemp's 0700 would hide the run from a team
            for item in stage.iterdir():
                if item.is_file():
                    _fsync(item)
            with deferred():  # an interrupt now would cut the swap in half: it waits until the end
                _swap_in(stage, path)
                _fsync(path.parent)
                claim.committed = True
        except OSError as exc:
            raise _write_failure(exc, Path(out)) from None
        finally:
            with deferred():
                shutil.rmtree(stage, ignore_errors=True)


def _fill(stage: Path, path: Path, carry: Mapping[str, str | os.PathLike[str]],
          before: Mapping[str, object] | None) -> dict[str, str]:
    """Copy into the stage what the run keeps (``before``: the folder's manifest entries, None
    for a run that starts empty) and carries; returns each copied file's ``carried_from``."""
    carried: dict[str, str] = {}
    if before is not None and path.is_dir():
        for item in path.iterdir():
            if item.name == MANIFEST:
                continue
            if item.is_symlink():  # refused when the folder was claimed; one made since is not copied
                raise RunFolderError(f"{item}: is a symbolic link; a run folder holds only its own files")
            if item.is_dir():
                shutil.copytree(item, stage / item.name, symlinks=True)
            else:
                shutil.copy2(item, stage / item.name)  # a copy: a writer may change it in place
            entry = before.get(item.name)
            if item.name == SIGNATURE and entry is None:  # written after the manifest: it vouches for itself
                continue
            if not isinstance(entry, dict) or (not item.is_dir() and entry.get("sha256") != file_sha256(item)):
                carried[item.name] = UNRECORDED  # no run recorded these bytes: the manifest says so
            elif entry.get("carried_from"):
                carried[item.name] = entry["carried_from"]
    for name, source in carry.items():
        shutil.copyfile(source, stage / name)
        carried[name] = os.path.abspath(source)
    return carried


def manifest_problems(folder: str | os.PathLike[str]) -> list[str]:
    """How the folder's files differ from its manifest (for a folder without one, older runs,
    only the links it holds).

    Examples
    --------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "run"
    >>> with run_transaction(out, command="example") as stage:
    ...     _ = (stage / "a.txt").write_text("complete")
    >>> manifest_problems(out)
    []
    >>> _ = (out / "a.txt").write_text("edited by hand")
    >>> manifest_problems(out)
    ['a.txt: its contents are not the ones this run wrote (SHA-256 differs from manifest.json)']
    """
    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest is None:
        if (folder / MANIFEST).exists():
            return [f"{MANIFEST}: unreadable or not a {MANIFEST_SCHEMA} manifest"]
        return [f"{name}: a symbolic link (to {target}); a run folder holds none and fimp never follows one"
                for name, target in links_in(folder)]
    return files_problems(folder, manifest["files"], MANIFEST, frozenset({MANIFEST, SIGNATURE}))


REPORT_OUTPUTS = ("report.html", "report.pdf")  # what reading a folder produces; never evidence of the run


def evidence_problems(folder: str | os.PathLike[str]) -> list[str]:
    """:func:`manifest_problems` with the reports' aside: output, never evidence (an edited or stale
    report does not make a folder's evidence unreadable)."""
    return [p for p in manifest_problems(folder) if not p.startswith(tuple(f"{n}:" for n in REPORT_OUTPUTS))]


def entry_problem(name: object, entry: object) -> str | None:
    """Why a manifest entry is not one a run writes (None when it is): a plain relative path
    inside the folder (no ``..``, ``.``, empty part, leading ``/`` or backslash) and either
    ``{"folder": true}`` or ``{"sha256": 64 hex digits, "bytes": n}`` (optionally ``carried_from``).

    Examples
    --------
    >>> entry_problem("points/a/design.json", {"sha256": "0" * 64, "bytes": 3}) is None
    True
    >>> entry_problem("../x", {"folder": True})
    'not a plain relative path inside the folder'
    >>> entry_problem("verdict.json", {"folder": 1})
    'an entry is {"folder": true} or {"sha256": <64 hex digits>, "bytes": <size>} (carried_from optional)'
    """
    if not isinstance(name, str) or not name or len(name) > 1024 or name.startswith("/") or "\\" in name \
            or "\0" in name or any(part in ("", ".", "..") or len(part) > 255 for part in name.split("/")):
        return "not a plain relative path inside the folder"
    if isinstance(entry, dict) and entry == {"folder": True} and entry["folder"] is True:
        return None
    if (isinstance(entry, dict) and set(entry) - {"carried_from"} == {"sha256", "bytes"}
            and isinstance(entry["sha256"], str) and len(entry["sha256"]) == 64
            and all(c in "0123456789abcdef" for c in entry["sha256"])
            and type(entry["bytes"]) is int and entry["bytes"] >= 0
            and isinstance(entry.get("carried_from", ""), str)):
        return None
    return 'an entry is {"folder": true} or {"sha256": <64 hex digits>, "bytes": <size>} (carried_from optional)'


def files_problems(folder: Path, files: Mapping[str, object], record: str,
                   allowed_extra: frozenset[str] = frozenset()) -> list[str]:
    """How ``folder``'s files differ from ``files`` (a manifest's entries; ``record`` names it in
    the messages). Nothing outside the folder is read: an entry that is not a plain relative path
    is a problem, never a path; a link is named, never followed; a size is compared before any
    byte is hashed. Names in ``allowed_extra`` may be present unlisted (the record itself)."""
    problems = []
    for name, entry in files.items():
        bad = entry_problem(name, entry)
        if bad is not None:
            problems.append(f"{name!r}: {record} lists it wrongly: {bad}")
            continue
        item = folder / name
        parents = [folder.joinpath(*name.split("/")[:k]) for k in range(1, name.count("/") + 1)]
        if any(p.is_symlink() for p in parents + [item]):
            problems.append(f"{name}: a symbolic link (a run folder holds none; not followed)")
        elif entry.get("folder"):
            if not item.is_dir():
                problems.append(f"{name}: listed in {record} as a folder but " + ("is a file" if item.exists() else "missing"))
        elif not item.is_file():
            problems.append(f"{name}: listed in {record} but " + ("is not a file" if item.exists() else "missing"))
        elif item.stat().st_size != entry["bytes"] or file_sha256(item) != entry["sha256"]:
            problems.append(f"{name}: its contents are not the ones this run wrote (SHA-256 differs from {record})")
    listed_folders = {name for name, entry in files.items() if isinstance(entry, dict) and entry.get("folder")
                      and entry_problem(name, entry) is None}
    for item in sorted(folder.iterdir()):
        if item.name in files or item.name in allowed_extra:
            continue
        kind = "a symbolic link, not followed; " if item.is_symlink() else ""
        problems.append(f"{item.name}: {kind}not written by this run (not in {record})")
    for name in sorted(listed_folders):  # inside a listed folder: only the files listed with it
        top = folder / name
        if top.is_dir() and not top.is_symlink():
            for inner in _walk(top):
                relative = inner.relative_to(folder).as_posix()
                if inner.is_symlink():
                    problems.append(f"{relative}: a symbolic link (a run folder holds none; not followed)")
                elif inner.is_file() and relative not in files:
                    problems.append(f"{relative}: not written by this run (not in {record})")
    return problems
