"""Signed run folders: an Ed25519 signature over the manifest, which hashes every file.

A run folder's ``manifest.json`` names each file with its SHA-256 (:mod:`reports.rundir`), but
anyone who can write the folder can rewrite a verdict and its manifest together. A signature
made with a key only its owner holds closes that: ``signature.json`` holds the exact manifest
text that was signed, the signer's public key and the Ed25519 signature of
``b"fimp.signature/1\\n" + manifest bytes`` (the prefix keeps the signature from meaning
anything to another program). Checking a folder (:func:`check_signature`) verifies the
signature on that text, then every file the signed manifest lists against its size and SHA-256
(never reading outside the folder, never following a link), then the signer's key against the
keys the reader trusts. Any other file, or any change, makes the signature invalid — except
``report.html`` and ``report.pdf``, output drawn from the signed files: one rendered after
signing is named as not covered.

Keys are OpenSSH's formats, so ``ssh-keygen -t ed25519`` keys work too and a fingerprint reads
as ``ssh-keygen -l`` prints it (``SHA256:`` + base64 of the public key blob's SHA-256). The
private key file must be readable by its owner only (as ssh requires). A passphrase-protected
key is opened with ``$FIMP_KEY_PASSPHRASE``.

docs/runs.md states the threat model: what a signature proves and what it does not.
"""

from __future__ import annotations

import base64
import binascii
import dataclasses
import getpass
import hashlib
import json
import os
import re
import socket
import stat
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from cryptography.exceptions import InvalidSignature, UnsupportedAlgorithm
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ed25519

from fuzzimp.errors import SpecError
from fuzzimp.reports.rundir import (MANIFEST, MANIFEST_SCHEMA, REPORT_OUTPUTS, SIGNATURE, entry_problem,
                                    files_problems)
from fuzzimp.textfile import MAX_JSON_BYTES, UnreadableFile, parse_json, read_json, read_text

__all__ = ["SIGNATURE", "SIGNATURE_SCHEMA", "SigningKey", "SignatureStatus", "generate_key", "load_signing_key",
           "load_trusted_keys", "sign_folder", "check_signature", "fingerprint_of"]

SIGNATURE_SCHEMA = "fimp.signature/1"
_PREFIX = (SIGNATURE_SCHEMA + "\n").encode()
_OUTPUTS = frozenset(REPORT_OUTPUTS)  # what a later `fimp report` may add or re-render
PASSPHRASE = "FIMP_KEY_PASSPHRASE"


def fingerprint_of(public_line: str) -> str:
    """``SHA256:<base64>`` of an OpenSSH public key line's blob, as ``ssh-keygen -l`` prints it
    (tests/reports/test_signature.py holds the two equal)."""
    blob = base64.b64decode(public_line.split()[1], validate=True)
    return "SHA256:" + base64.b64encode(hashlib.sha256(blob).digest()).decode().rstrip("=")


def _public_line(public_key, comment: str = "") -> str:
    line = public_key.public_bytes(serialization.Encoding.OpenSSH, serialization.PublicFormat.OpenSSH).decode()
    return f"{line} {comment}".strip()


@dataclass(frozen=True)
class SigningKey:
    """A private Ed25519 key read from ``path`` (:func:`load_signing_key`)."""

    path: Path
    private: object = field(repr=False)
    public_line: str  # OpenSSH: "ssh-ed25519 AAAA..."

    @property
    def fingerprint(self) -> str:
        return fingerprint_of(self.public_line)

    def sign(self, data: bytes) -> bytes:
        return self.private.sign(_PREFIX + data)


def generate_key(path: str | os.PathLike[str], comment: str | None = None) -> SigningKey:
    """Write a new Ed25519 key: ``path`` (private, OpenSSH format, mode 0600) and ``path.pub``.

    Neither file may exist (a key is never overwritten); both appear complete or not at all.

    Raises
    ------
    SpecError
        A file exists, or the folder cannot be written.

    Examples
    --------
    >>> import stat, tempfile
    >>> key = generate_key(Path(tempfile.mkdtemp()) / "signer.key", "press 4")
    >>> oct(stat.S_IMODE(key.path.stat().st_mode)), key.fingerprint.startswith("SHA256:")
    ('0o600', True)
    >>> Path(f"{key.path}.pub").read_text().split()[0], Path(f"{key.path}.pub").read_text().split()[2:]
    ('ssh-ed25519', ['press', '4'])
    """
    path = Path(path)
    public_path = Path(f"{path}.pub")
    for target in (path, public_path):
        if target.exists() or target.is_symlink():
            raise SpecError("keyfile", str(target), "a path where no file is (fimp keygen never overwrites a key)",
                            "it exists")
    key = ed25519.Ed25519PrivateKey.generate()
    if comment is None:
        comment = f"fimp {getpass.getuser()}@{socket.gethostname()} {time.strftime('%Y-%m-%d', time.gmtime())}"
    private_bytes = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.OpenSSH,
                                      serialization.NoEncryption())
    public_line = _public_line(key.public_key(), comment)
    written = []
    try:
        for target, data, mode in ((path, private_bytes, 0o600), (public_path, (public_line + "\n").encode(), 0o644)):
            temporary = target.with_name(f".{target.name}.partial-{os.getpid()}")
            fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
            try:
                view = memoryview(data)
                while view:  # a short write (a full disk, a file-size limit) is never taken for the key
                    view = view[os.write(fd, view):]
                os.fsync(fd)
            except OSError:
                os.unlink(temporary)
                raise
            finally:
                os.close(fd)
            try:
                os.link(temporary, target)  # fails if the name was taken meanwhile: never overwrites
            finally:
                os.unlink(temporary)
            written.append(target)
    except OSError as exc:
        for target in written:
            target.unlink(missing_ok=True)
        raise SpecError("keyfile", str(path), "a writable path where no file is", exc.strerror or str(exc)) from None
    return SigningKey(path, key, _public_line(key.public_key()))


def load_signing_key(path: str | os.PathLike[str]) -> SigningKey:
    """The private Ed25519 key in ``path`` (OpenSSH or PKCS#8 PEM), checked before any work.

    Raises
    ------
    SpecError
        Missing or unreadable, readable by group or others, not an Ed25519 private key, or
        protected by a passphrase that ``$FIMP_KEY_PASSPHRASE`` does not open.

    Examples
    --------
    >>> import os, tempfile
    >>> made = generate_key(Path(tempfile.mkdtemp()) / "signer.key")
    >>> load_signing_key(made.path).fingerprint == made.fingerprint
    True
    >>> os.chmod(made.path, 0o644)
    >>> load_signing_key(made.path)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: sign = '...signer.key' is invalid: expected a private key only its owner can read (mode 0644: run `chmod 600 ...signer.key`)
    """
    path = Path(path)
    try:
        data = read_text(path, max_bytes=64 << 10).encode("utf-8")  # a regular file only, never a FIFO or device
        info = path.stat()
    except UnreadableFile as exc:
        raise SpecError("sign", str(path), "a readable Ed25519 private key file (fimp keygen KEYFILE)",
                        exc.reason) from None
    except OSError as exc:
        raise SpecError("sign", str(path), "a readable Ed25519 private key file (fimp keygen KEYFILE)",
                        exc.strerror or str(exc)) from None
    if stat.S_IMODE(info.st_mode) & 0o077:
        raise SpecError("sign", str(path), "a private key only its owner can read",
                        f"mode {stat.S_IMODE(info.st_mode):04o}: run `chmod 600 {path}`")
    passphrase = os.environ.get(PASSPHRASE)
    password = passphrase.encode() if passphrase else None
    key, problem = None, "not an Ed25519 private key (OpenSSH or PKCS#8 PEM)"
    for loader in (serialization.load_ssh_private_key, serialization.load_pem_private_key):
        try:
            key = loader(data, password=password)
            break
        except UnsupportedAlgorithm as exc:  # an OpenSSH key with a passphrase (its KDF is bcrypt's), or no key
            problem = ("protected by a passphrase in OpenSSH's format, which needs the bcrypt package (pip install "
                       "bcrypt)" if "bcrypt" in str(exc) else problem)
        except TypeError:  # encrypted and no passphrase, or a passphrase for a plain key
            problem = (f"protected by a passphrase: set ${PASSPHRASE}" if password is None else
                       f"not protected by a passphrase: unset ${PASSPHRASE}")
        except ValueError as exc:
            if "password" in str(exc).lower() or "decrypt" in str(exc).lower():
                problem = f"${PASSPHRASE} does not open it"
    if not isinstance(key, ed25519.Ed25519PrivateKey):
        raise SpecError("sign", str(path), "an Ed25519 private key (fimp keygen KEYFILE, or ssh-keygen -t ed25519)",
                        problem if key is None else f"{_kind(key)} key")
    return SigningKey(path, key, _public_line(key.public_key()))


def _kind(key: object) -> str:
    """``an RSA``, ``an ECDSA``, ... for a private key of another algorithm."""
    from cryptography.hazmat.primitives.asymmetric import ec, ed448, rsa

    for kinds, text in ((rsa.RSAPrivateKey, "an RSA"), (ec.EllipticCurvePrivateKey, "an ECDSA"),
                        (ed448.Ed448PrivateKey, "an Ed448")):
        if isinstance(key, kinds):
            return text
    return f"a {type(key).__name__}"


def load_trusted_keys(paths: Iterable[str | os.PathLike[str]]) -> dict[str, str]:
    """The public keys of ``paths`` by fingerprint: each file holds OpenSSH public key lines
    (``ssh-ed25519 AAAA... comment``; ``#`` comments and blank lines skipped), so a ``.pub`` file
    and a team's keys file read alike.

    Raises
    ------
    SpecError
        A file is unreadable, holds no key, or a line is not an Ed25519 public key (named by its
        line number).

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> a, b = generate_key(folder / "a"), generate_key(folder / "b")
    >>> team = folder / "team.keys"
    >>> _ = team.write_text("# who may sign\\n" + Path(f"{a.path}.pub").read_text() + Path(f"{b.path}.pub").read_text())
    >>> sorted(load_trusted_keys([team])) == sorted([a.fingerprint, b.fingerprint])
    True
    """
    trusted: dict[str, str] = {}
    for path in paths:
        try:
            text = read_text(Path(path), max_bytes=1 << 20)
        except UnreadableFile as exc:
            raise SpecError("trust", str(path), "a readable file of Ed25519 public keys (KEYFILE.pub)",
                            exc.reason) from None
        found = 0
        for number, line in enumerate(text.splitlines(), 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            try:
                key = serialization.load_ssh_public_key(" ".join(line.split()[:2]).encode())
            except (ValueError, binascii.Error, IndexError, UnsupportedAlgorithm):
                key = None
            if not isinstance(key, ed25519.Ed25519PublicKey):
                raise SpecError("trust", f"{path}:{number}", "an OpenSSH Ed25519 public key line "
                                "(ssh-ed25519 AAAA... comment)", _short(line))
            trusted[fingerprint_of(line)] = line
            found += 1
        if not found:
            raise SpecError("trust", str(path), "a file of Ed25519 public keys (KEYFILE.pub)", "it holds none")
    return trusted


def _short(text: str, limit: int = 48) -> str:
    return text if len(text) <= limit else text[:limit] + "..."


def sign_folder(stage: str | os.PathLike[str], key: SigningKey) -> Path:
    """Sign the manifest just written into ``stage``: ``signature.json`` beside it."""
    stage = Path(stage)
    manifest = (stage / MANIFEST).read_bytes()
    record = {"schema": SIGNATURE_SCHEMA, "algorithm": "ed25519", "public_key": key.public_line,
              "fingerprint": key.fingerprint, "manifest": manifest.decode("utf-8"),
              "signature": base64.b64encode(key.sign(manifest)).decode()}
    path = stage / SIGNATURE
    path.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    return path


@dataclass(frozen=True)
class SignatureStatus:
    """What :func:`check_signature` found.

    ``state`` is ``"unsigned"``, ``"invalid"`` (the signature, its record or a signed file does not
    hold: ``reason`` says which), ``"untrusted"`` (valid, by a key not among those trusted),
    ``"trusted"`` (valid, by a trusted key) or ``"valid"`` (valid; no trusted keys were given);
    ``"signing"`` for a report drawn inside the transaction that will sign the folder.
    """

    state: str
    reason: str = ""
    fingerprint: str = ""
    signer: str = ""  # the public key line's comment
    added: tuple[str, ...] = ()  # reports added, re-rendered or removed after signing (not covered)

    def meets(self, trust_asked: bool) -> bool:
        """What a reader asking for trust (``--trust``) accepts: only ``trusted``; without trust
        asked, anything but a signature that does not hold."""
        return self.state in ("trusted", "signing") if trust_asked else self.state != "invalid"

    def after_report(self) -> "SignatureStatus":
        """The status a report drawn now on the folder carries: that report is not covered."""
        if self.state in ("valid", "trusted", "untrusted"):
            return dataclasses.replace(self, added=tuple(sorted(_OUTPUTS)))
        return self

    def line(self) -> str:
        """One line for the banner and the terminal."""
        who = f"key {self.fingerprint}" + (f" ({self.signer})" if self.signer else "")
        added = (f"; {', '.join(self.added)} drawn after signing (not covered)" if self.added else "")
        if self.state == "signing":
            return (f"SIGNED by {who} as this folder was written ({SIGNATURE}, over the manifest of every file "
                    "including this report; check it with --trust KEY.pub)")
        if self.state == "unsigned":
            return f"UNSIGNED: {self.reason}"
        if self.state == "invalid":
            return f"SIGNATURE INVALID: {self.reason}"
        if self.state == "untrusted":
            return f"SIGNED by {who}, a key not among the trusted keys{added}"
        if self.state == "trusted":
            return f"SIGNED by trusted {who}: every signed file matches{added}"
        return f"SIGNED by {who}: every signed file matches (no trusted keys given: pass --trust KEY.pub){added}"


def check_signature(folder: str | os.PathLike[str], trusted: Mapping[str, str] | None = None) -> SignatureStatus:
    """Check ``folder``'s ``signature.json`` (see the module's description) against ``trusted``
    (fingerprint -> public key line, :func:`load_trusted_keys`; None: trust not asked).

    Examples
    --------
    >>> import tempfile
    >>> from fuzzimp.reports.rundir import run_transaction
    >>> base = Path(tempfile.mkdtemp())
    >>> key = generate_key(base / "signer.key")
    >>> with run_transaction(base / "run", command="verify", sign=lambda stage: sign_folder(stage, key)) as stage:
    ...     _ = (stage / "verdict.json").write_text('{"passed": true}')
    >>> trusted = load_trusted_keys([base / "signer.key.pub"])
    >>> check_signature(base / "run", trusted).state
    'trusted'
    >>> _ = (base / "run" / "verdict.json").write_text('{"passed": false}')
    >>> print(check_signature(base / "run", trusted).line())
    SIGNATURE INVALID: verdict.json: its contents are not the ones this run wrote (SHA-256 differs from the signed manifest)
    """
    folder = Path(folder)
    path = folder / SIGNATURE
    if not path.exists() and not path.is_symlink():
        return SignatureStatus("unsigned", f"no {SIGNATURE} (sign with --sign KEYFILE)")
    if path.is_symlink():
        return SignatureStatus("invalid", f"{SIGNATURE} is a symbolic link (not followed)")
    try:
        record = read_json(path)
    except UnreadableFile as exc:
        return SignatureStatus("invalid", f"{SIGNATURE}: {exc.reason}")
    fields = {"schema": str, "algorithm": str, "public_key": str, "fingerprint": str, "manifest": str,
              "signature": str}
    if not isinstance(record, dict) or set(record) != set(fields) or not all(
            isinstance(record[k], t) for k, t in fields.items()):
        return SignatureStatus("invalid", f"{SIGNATURE}: not a {SIGNATURE_SCHEMA} record (fields "
                               + ", ".join(fields) + ", each a string)")
    if record["schema"] != SIGNATURE_SCHEMA or record["algorithm"] != "ed25519":
        return SignatureStatus("invalid", f"{SIGNATURE}: schema {_short(record['schema'])!r}, algorithm "
                               f"{_short(record['algorithm'])!r}; this version reads {SIGNATURE_SCHEMA}, ed25519")
    line = record["public_key"]
    try:
        public = serialization.load_ssh_public_key(" ".join(line.split()[:2]).encode())
        fingerprint = fingerprint_of(line)
    except (ValueError, binascii.Error, IndexError, UnsupportedAlgorithm):
        public, fingerprint = None, ""
    if not isinstance(public, ed25519.Ed25519PublicKey):
        return SignatureStatus("invalid", f"{SIGNATURE}: public_key is not an Ed25519 key")
    signer = " ".join(line.split()[2:])
    if record["fingerprint"] != fingerprint:
        return SignatureStatus("invalid", f"{SIGNATURE}: the recorded fingerprint {_short(record['fingerprint'])} "
                               f"is not the public key's ({fingerprint})", fingerprint, signer)
    manifest_bytes = record["manifest"].encode("utf-8")
    try:
        public.verify(base64.b64decode(record["signature"], validate=True), _PREFIX + manifest_bytes)
    except (InvalidSignature, binascii.Error, ValueError):
        return SignatureStatus("invalid", f"the signature does not match the signed manifest for key {fingerprint}",
                               fingerprint, signer)
    try:
        manifest = parse_json(record["manifest"], f"{SIGNATURE}: manifest")
    except UnreadableFile as exc:
        return SignatureStatus("invalid", f"{SIGNATURE}: the signed manifest: {exc.reason}", fingerprint, signer)
    if not isinstance(manifest, dict) or manifest.get("schema") != MANIFEST_SCHEMA or not isinstance(
            manifest.get("files"), dict):
        return SignatureStatus("invalid", f"{SIGNATURE}: the signed text is not a {MANIFEST_SCHEMA} manifest",
                               fingerprint, signer)
    signed_files = manifest["files"]
    problems = files_problems(folder, signed_files, "the signed manifest", frozenset({MANIFEST, SIGNATURE}))
    held = [p for p in problems if p.split(":", 1)[0] not in _OUTPUTS or "symbolic link" in p]
    if held:
        more = f" (and {len(held) - 1} more)" if len(held) > 1 else ""
        return SignatureStatus("invalid", held[0] + more, fingerprint, signer)
    added: tuple[str, ...] = ()
    outputs = sorted({p.split(":", 1)[0] for p in problems} & _OUTPUTS)
    current = _current_manifest(folder)
    if current != manifest_bytes:
        later = _later_report_problem(folder, current, manifest)
        if later:
            return SignatureStatus("invalid", f"{MANIFEST}: {later}", fingerprint, signer)
        added = tuple(outputs)
    elif outputs:
        return SignatureStatus("invalid", problems[0], fingerprint, signer)
    state = "valid" if trusted is None else "trusted" if fingerprint in trusted else "untrusted"
    return SignatureStatus(state, "", fingerprint, signer, added)


def _current_manifest(folder: Path) -> bytes | None:
    """The folder's manifest.json as bytes; None where it is not a readable regular UTF-8 file."""
    path = folder / MANIFEST
    if path.is_symlink():
        return None
    try:
        return read_text(path, max_bytes=MAX_JSON_BYTES).encode("utf-8")  # (UTF-8 round-trips byte for byte)
    except UnreadableFile:
        return None


def _later_report_problem(folder: Path, current: bytes | None, signed: dict) -> str:
    """Why the folder's manifest is not one a later ``fimp report`` wrote over the signed one
    ("" when it is): its command extends the signed one with `` + report``, it lists every
    signed file with the signed entry (reports aside) and nothing else but reports and the
    signature, and the folder's files match it."""
    expected = "neither the signed manifest nor one a later `fimp report` wrote over it"
    if current is None:
        return f"missing, or not a readable UTF-8 file; {expected}"
    try:
        data = parse_json(current.decode("utf-8"), MANIFEST)
    except UnreadableFile:
        return f"unreadable; {expected}"
    if not isinstance(data, dict) or not isinstance(data.get("files"), dict) or data.get("schema") != MANIFEST_SCHEMA:
        return f"not a {MANIFEST_SCHEMA} manifest; {expected}"
    command, signed_command = data.get("command"), signed.get("command")
    if not (isinstance(command, str) and isinstance(signed_command, str) and command.startswith(signed_command)
            and re.fullmatch(r"( \+ report)+", command[len(signed_command):])):
        return f"written by `fimp {_short(str(command))}`; {expected}"
    files, signed_files = data["files"], signed["files"]
    for name in sorted(_OUTPUTS):  # a report writes both, as files
        entry = files.get(name)
        if not (isinstance(entry, dict) and "sha256" in entry and entry_problem(name, entry) is None):
            return f"it does not list {name} as a file, as the report it says it is would; {expected}"
    for name, entry in signed_files.items():
        if name not in _OUTPUTS and files.get(name) != entry:
            return f"its entry for {name} is not the signed one; {expected}"
    extra = sorted(set(files) - set(signed_files) - _OUTPUTS - {SIGNATURE})
    if extra:
        return f"lists {extra[0]}, which the signed manifest does not; {expected}"
    problems = files_problems(folder, files, MANIFEST, frozenset({MANIFEST, SIGNATURE}))
    if problems:
        return f"{problems[0]}; {expected}"
    return ""
