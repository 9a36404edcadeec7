"""Signed sign-offs: a folder signed with a key verifies; any changed byte of any file, a changed
signature, a re-signing with another key, a stripped signature or trusting another key is refused
with the reason.

Independent oracles: OpenSSH's ``ssh-keygen`` for the key formats and fingerprints, OpenSSL's
``pkeyutl`` for the Ed25519 signature itself (each skipped where the tool is missing), and the
consistent forgeries are built here with hashlib and json, not with the toolkit's writers.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fuzzimp import cli
from fuzzimp.errors import SpecError
from fuzzimp.reports.rundir import MANIFEST, SIGNATURE, manifest_problems
from fuzzimp.reports.signature import (
    check_signature,
    generate_key,
    load_signing_key,
    load_trusted_keys,
    sign_folder,
)

SMALL = ["--set", "verify.grid_points=3", "--set", "verify.monte_carlo_samples=2", "--set", "scenario.duration=5"]


@pytest.fixture(scope="module")
def signed(tmp_path_factory):
    """A signoff folder signed by ``key``, the key pair and a second (untrusted) pair."""
    base = tmp_path_factory.mktemp("signed")
    key, other = base / "key", base / "other"
    assert cli.main(["keygen", str(key)]) == 0 and cli.main(["keygen", str(other)]) == 0
    out = base / "run"
    assert cli.main(["signoff", "--no-design", "--out", str(out), "--sign", str(key), *SMALL]) == 1  # the seed fails
    return out, key, other


def _copy(signed_folder: Path, tmp_path: Path) -> Path:
    target = tmp_path / "run"
    shutil.copytree(signed_folder, target)
    return target


def _rehash(folder: Path, name: str) -> None:
    """Rewrite manifest.json so its entry for ``name`` matches the file again (a consistent forgery)."""
    manifest = json.loads((folder / MANIFEST).read_text())
    data = (folder / name).read_bytes()
    manifest["files"][name] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")


def test_a_signed_signoff_verifies_and_its_report_says_so(signed, capsys):
    out, key, _ = signed
    names = {p.name for p in out.iterdir()}
    assert {"verdict.json", "report.html", "report.pdf", MANIFEST, SIGNATURE} <= names
    assert manifest_problems(out) == []
    status = check_signature(out, load_trusted_keys([f"{key}.pub"]))
    assert status.state == "trusted" and status.added == (), status  # the report is covered: it was signed
    assert status.fingerprint == load_signing_key(key).fingerprint
    html = (out / "report.html").read_text()
    assert f"SIGNED by key {status.fingerprint} as this folder was written" in html
    assert cli.main(["certificate", "check", str(out), "--trust", f"{key}.pub"]) == 0
    assert f"SIGNED by trusted key {status.fingerprint}: every signed file matches" in capsys.readouterr().out


def test_the_fingerprint_is_the_one_ssh_keygen_prints(signed):
    if shutil.which("ssh-keygen") is None:
        pytest.skip("ssh-keygen (OpenSSH) not installed")
    _, key, _ = signed
    printed = subprocess.run(["ssh-keygen", "-lf", f"{key}.pub"], capture_output=True, text=True, check=True).stdout
    assert printed.split()[1] == load_signing_key(key).fingerprint


def test_a_key_made_by_ssh_keygen_signs(tmp_path):
    if shutil.which("ssh-keygen") is None:
        pytest.skip("ssh-keygen (OpenSSH) not installed")
    subprocess.run(["ssh-keygen", "-t", "ed25519", "-N", "", "-q", "-f", str(tmp_path / "k")], check=True)
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "verdict.json").write_text("{}")
    data = b"{}"
    (folder / MANIFEST).write_text(json.dumps({"schema": "fimp.run/1", "command": "verify", "files": {
        "verdict.json": {"sha256": hashlib.sha256(data).hexdigest(), "bytes": 2}}}))
    sign_folder(folder, load_signing_key(tmp_path / "k"))
    assert check_signature(folder, load_trusted_keys([tmp_path / "k.pub"])).state == "trusted"


def test_the_signature_verifies_with_openssl(signed, tmp_path):
    """Ed25519 over b"fimp.signature/1\\n" + the signed manifest, checked by a second implementation."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed")
    out = signed[0]
    record = json.loads((out / SIGNATURE).read_text())
    blob = base64.b64decode(record["public_key"].split()[1])
    raw = blob[-32:]  # the OpenSSH blob ends with the 32-byte Ed25519 key
    der = bytes.fromhex("302a300506032b6570032100") + raw  # SubjectPublicKeyInfo, RFC 8410
    (tmp_path / "pub.der").write_bytes(der)
    (tmp_path / "msg").write_bytes(b"fimp.signature/1\n" + record["manifest"].encode())
    (tmp_path / "sig").write_bytes(base64.b64decode(record["signature"]))
    command = ["openssl", "pkeyutl", "-verify", "-pubin", "-keyform", "DER", "-inkey", str(tmp_path / "pub.der"),
               "-rawin", "-in", str(tmp_path / "msg"), "-sigfile", str(tmp_path / "sig")]
    result = subprocess.run(command, capture_output=True, text=True)
    if "unknown option" in result.stderr.lower() or "rawin" in result.stderr.lower():
        pytest.skip(f"this openssl cannot verify raw Ed25519: {result.stderr.strip()[:80]}")
    assert result.returncode == 0 and "Success" in result.stdout, result.stdout + result.stderr
    (tmp_path / "msg").write_bytes(b"fimp.signature/1\n" + record["manifest"].encode() + b" ")
    assert subprocess.run(command, capture_output=True, text=True).returncode != 0  # the oracle can fail


def test_the_signed_manifest_is_the_manifest_and_hashes_every_file(signed):
    out = signed[0]
    record = json.loads((out / SIGNATURE).read_text())
    assert record["manifest"].encode() == (out / MANIFEST).read_bytes()
    listed = json.loads(record["manifest"])["files"]
    on_disk = {p.name for p in out.iterdir()} - {MANIFEST, SIGNATURE}
    assert set(listed) == on_disk
    for name in on_disk:
        assert listed[name]["sha256"] == hashlib.sha256((out / name).read_bytes()).hexdigest()


def _every_file(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.is_file())


def test_changing_any_byte_of_any_file_breaks_the_signature(signed, tmp_path):
    out, key, _ = signed
    trusted = load_trusted_keys([f"{key}.pub"])
    for name in _every_file(out):
        for consistent in (False, True):
            if consistent and name in (MANIFEST, SIGNATURE):
                continue
            folder = tmp_path / f"{name}-{consistent}"
            shutil.copytree(out, folder)
            data = bytearray((folder / name).read_bytes())
            data[len(data) // 2] ^= 0x01
            (folder / name).write_bytes(bytes(data))
            if consistent:
                _rehash(folder, name)  # the manifest rewritten to match: only the signature stands in the way
            status = check_signature(folder, trusted)
            assert status.state == "invalid", (name, consistent, status)
            assert not status.meets(True) and not status.meets(False)


def test_a_forged_verdict_with_its_manifest_rewritten_is_not_trusted_by_the_commands(signed, tmp_path, capsys):
    out, key, _ = signed
    folder = _copy(out, tmp_path)
    verdict = json.loads((folder / "verdict.json").read_text())
    for check in verdict["checks"]:  # consistent with itself: every check claimed passed
        check["passed"] = True
    verdict["passed"] = True
    (folder / "verdict.json").write_text(json.dumps(verdict, indent=1))
    _rehash(folder, "verdict.json")
    capsys.readouterr()
    code = cli.main(["report", "--run", str(folder), "--trust", f"{key}.pub"])
    text = capsys.readouterr()
    if code == 2:  # the report refused the forged verdict's own inconsistency first
        assert "verdict.json" in text.err
    else:
        assert code == 1 and "SIGNATURE INVALID: verdict.json" in text.out
        html = (folder / "report.html").read_text()
        assert 'data-verdict="not-trusted"' in html and "NOT TRUSTED" in html
    assert cli.main(["certificate", "check", str(folder), "--trust", f"{key}.pub"]) in (1, 2)


def test_a_changed_signature_or_record_field_is_refused(signed, tmp_path):
    out, key, other = signed
    trusted = load_trusted_keys([f"{key}.pub"])
    record = json.loads((out / SIGNATURE).read_text())
    other_line = (Path(f"{other}.pub").read_text().split()[:2])
    forgeries = {
        "signature": dict(record, signature=base64.b64encode(bytes(64)).decode()),
        "signature not base64": dict(record, signature="%%%"),
        "fingerprint": dict(record, fingerprint="SHA256:" + "A" * 43),
        "public key swapped": dict(record, public_key=" ".join(other_line)),
        "manifest text": dict(record, manifest=record["manifest"].replace('"signoff"', '"verify"')),
        "schema": dict(record, schema="fimp.signature/0"),
        "extra field": dict(record, note="x"),
        "missing field": {k: v for k, v in record.items() if k != "manifest"},
    }
    for what, forged in forgeries.items():
        folder = tmp_path / what.replace(" ", "_")
        shutil.copytree(out, folder)
        (folder / SIGNATURE).write_text(json.dumps(forged))
        status = check_signature(folder, trusted)
        assert status.state == "invalid", (what, status)
        assert status.reason, what


def test_re_signing_with_another_key_is_valid_but_not_trusted(signed, tmp_path, capsys):
    out, key, other = signed
    folder = _copy(out, tmp_path)
    sign_folder(folder, load_signing_key(other))  # the attacker's own key, over the same manifest
    assert check_signature(folder, load_trusted_keys([f"{key}.pub"])).state == "untrusted"
    assert check_signature(folder, load_trusted_keys([f"{other}.pub"])).state == "trusted"
    status = check_signature(folder)
    assert status.state == "valid" and status.meets(False)  # no trust asked: the signature holds, the key is named
    untrusted = check_signature(out, load_trusted_keys([f"{other}.pub"]))  # trusting another key
    assert not untrusted.meets(True) and "a key not among the trusted keys" in untrusted.line()


def test_a_stripped_signature_is_unsigned_and_fails_where_trust_is_asked(signed, tmp_path, capsys):
    out, key, _ = signed
    folder = _copy(out, tmp_path)
    (folder / SIGNATURE).unlink()
    assert check_signature(folder).state == "unsigned"
    capsys.readouterr()
    assert cli.main(["report", "--run", str(folder), "--trust", f"{key}.pub"]) == 1
    assert "UNSIGNED" in capsys.readouterr().out
    html = (folder / "report.html").read_text()
    assert 'data-verdict="not-trusted"' in html and "UNSIGNED: no signature.json" in html
    assert check_signature(folder).meets(False)  # without trust asked: unsigned is said, not failed


def test_a_later_report_keeps_the_signature_and_says_it_is_not_covered(signed, tmp_path, capsys):
    out, key, _ = signed
    folder = _copy(out, tmp_path)
    assert cli.main(["report", "--run", str(folder), "--trust", f"{key}.pub"]) == 0
    status = check_signature(folder, load_trusted_keys([f"{key}.pub"]))
    assert status.state == "trusted" and status.added == ("report.html", "report.pdf"), status
    assert "drawn after signing (not covered)" in (folder / "report.html").read_text()
    # a file added after signing is not a report: the signature no longer vouches for the folder
    (folder / "notes.txt").write_text("added")
    assert check_signature(folder).state == "invalid"


def test_a_pdf_report_shows_the_signature(signed):
    if shutil.which("pdftotext") is None:
        pytest.skip("pdftotext (poppler) not installed")
    out = signed[0]
    text = subprocess.run(["pdftotext", str(out / "report.pdf"), "-"], capture_output=True, text=True,
                          check=True).stdout
    assert "SIGNED by key SHA256:" in text.replace("\n", " ")


def test_keygen_never_overwrites_and_writes_a_private_key(tmp_path, capsys):
    key = tmp_path / "k"
    assert cli.main(["keygen", str(key), "--comment", "press 4"]) == 0
    assert os.stat(key).st_mode & 0o777 == 0o600
    assert Path(f"{key}.pub").read_text().startswith("ssh-ed25519 ") and "press 4" in Path(f"{key}.pub").read_text()
    before = key.read_bytes()
    assert cli.main(["keygen", str(key)]) == 2
    assert "never overwrites a key" in capsys.readouterr().err
    assert key.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["k", "k.pub"]
    with pytest.raises(SpecError, match="exists"):
        generate_key(tmp_path / "k")


def test_bad_keys_are_refused_before_any_work_naming_the_file(tmp_path, capsys, monkeypatch):
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    key = tmp_path / "k"
    generate_key(key)
    os.chmod(key, 0o644)
    assert cli.main(["verify", "--sign", str(key), "--out", str(tmp_path / "v")]) == 2
    assert f"chmod 600 {key}" in capsys.readouterr().err and not (tmp_path / "v").exists()
    ec_key = tmp_path / "ec"
    ec_key.write_bytes(ec.generate_private_key(ec.SECP256R1()).private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
    os.chmod(ec_key, 0o600)
    with pytest.raises(SpecError, match=r"an Ed25519 private key .*\(an ECDSA key\)"):
        load_signing_key(ec_key)
    locked = tmp_path / "locked"
    from cryptography.hazmat.primitives.asymmetric import ed25519

    locked.write_bytes(ed25519.Ed25519PrivateKey.generate().private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
        serialization.BestAvailableEncryption(b"secret")))
    os.chmod(locked, 0o600)
    monkeypatch.delenv("FIMP_KEY_PASSPHRASE", raising=False)
    with pytest.raises(SpecError, match="protected by a passphrase: set \\$FIMP_KEY_PASSPHRASE"):
        load_signing_key(locked)
    monkeypatch.setenv("FIMP_KEY_PASSPHRASE", "wrong")
    with pytest.raises(SpecError, match="does not open it"):
        load_signing_key(locked)
    monkeypatch.setenv("FIMP_KEY_PASSPHRASE", "secret")
    assert load_signing_key(locked).fingerprint.startswith("SHA256:")
    garbage = tmp_path / "garbage"
    garbage.write_text("not a key")
    os.chmod(garbage, 0o600)
    with pytest.raises(SpecError, match="sign = .*garbage"):
        load_signing_key(garbage)
    with pytest.raises(SpecError, match="no such file|No such file"):
        load_signing_key(tmp_path / "none")


def test_a_trust_file_with_a_bad_line_names_it(tmp_path):
    good = tmp_path / "k"
    generate_key(good)
    keys = tmp_path / "team.keys"
    keys.write_text(f"# the press line's signers\n{Path(f'{good}.pub').read_text()}\nssh-rsa AAAAB3Nza bad\n")
    with pytest.raises(SpecError, match=r"trust = .*team.keys:4.*ssh-rsa"):
        load_trusted_keys([keys])
    keys.write_text("# nobody\n")
    with pytest.raises(SpecError, match="holds none"):
        load_trusted_keys([keys])
    keys.write_text(Path(f"{good}.pub").read_text() * 2)
    assert len(load_trusted_keys([keys])) == 1


def test_a_faked_later_report_must_look_like_one(signed, tmp_path):
    """A later `fimp report` writes both reports as files and extends the command by ' + report'
    only: a report.pdf removed, a report made a folder, or any other command is not one."""
    out, key, _ = signed
    trusted = load_trusted_keys([f"{key}.pub"])

    def faked(edit, command_suffix=" + report") -> str:
        folder = tmp_path / f"f{len(list(tmp_path.iterdir()))}"
        shutil.copytree(out, folder)
        edit(folder)
        manifest = json.loads((folder / MANIFEST).read_text())
        manifest["command"] += command_suffix
        for name in ("report.html", "report.pdf"):
            if (folder / name).is_file():
                data = (folder / name).read_bytes()
                manifest["files"][name] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
            elif (folder / name).is_dir():
                manifest["files"][name] = {"folder": True}
            else:
                manifest["files"].pop(name, None)
        (folder / MANIFEST).write_text(json.dumps(manifest, indent=1))
        return check_signature(folder, trusted).state

    def forge_html(folder):
        (folder / "report.html").write_text("<h1>SIGNED OFF - all checks passed</h1>")

    def drop_pdf(folder):
        (folder / "report.pdf").unlink()

    def html_folder(folder):
        (folder / "report.html").unlink()
        (folder / "report.html").mkdir()

    assert faked(forge_html) == "trusted"  # what a later report may do: said as not covered, never signed
    assert faked(forge_html, " + report  (anything)") == "invalid"
    assert faked(forge_html, " + design") == "invalid"
    assert faked(drop_pdf) == "invalid"
    assert faked(html_folder) == "invalid"


def test_keys_of_no_known_kind_and_short_writes_are_clean_errors(signed, tmp_path, capsys):
    out, key, _ = signed
    assert cli.main(["certificate", "check", str(out), "--trust", str(key)]) == 2  # the private key as the trust file
    assert "--trust" in capsys.readouterr().err
    folder = _copy(out, tmp_path)
    record = json.loads((folder / SIGNATURE).read_text())
    (folder / SIGNATURE).write_text(json.dumps(dict(record, public_key="-----BEGIN x")))
    assert check_signature(folder).state == "invalid"
    code = ("import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
            "resource.setrlimit(resource.RLIMIT_FSIZE, (100, 100)); from fuzzimp import cli; "
            f"sys.exit(cli.main(['keygen', {str(tmp_path / 'short')!r}]))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "File too large" in result.stderr, result.stderr
    assert not any(p.name.startswith(("short", ".short")) for p in tmp_path.iterdir())  # no truncated key left
