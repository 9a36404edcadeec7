"""Run folders confined to themselves: no manifest entry, link or name reaches outside the folder,
and no run deletes what a user keeps inside one.

Each case is a reproduction from the fault hunt that found it: the manifest told to skip a file,
entries naming ``..`` or an absolute path (one a 1 TiB sparse file), links to files and folders
outside, ``--out`` naming a link, a user's run nested in a folder a run then replaces, and a full
disk. What is asserted is what the user sees: the exit code and message, and the bytes of every
file involved (outside the folder too) before and after.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fuzzimp import cli
from fuzzimp.errors import RunFolderError
from fuzzimp.reports import rundir
from fuzzimp.reports.rundir import MANIFEST, claim_run_folder, entry_problem, manifest_problems, run_transaction


def _tree(folder: Path) -> dict[str, str]:
    """Every entry below ``folder`` (links as their target text, never followed) and its bytes' digest."""
    out = {}
    for root, dirs, files in os.walk(folder, followlinks=False):
        for name in dirs + files:
            item = Path(root) / name
            key = item.relative_to(folder).as_posix()
            if item.is_symlink():
                out[key] = "link:" + os.readlink(item)
            elif item.is_file():
                out[key] = hashlib.sha256(item.read_bytes()).hexdigest()
            else:
                out[key] = "folder"
    return out


def _run(out: Path, files: dict[str, str], command: str = "verify") -> None:
    with run_transaction(out, command=command) as stage:
        for name, text in files.items():
            (stage / name).parent.mkdir(parents=True, exist_ok=True)
            (stage / name).write_text(text)


def _set_entry(out: Path, name: str, entry: object) -> None:
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["files"][name] = entry
    (out / MANIFEST).write_text(json.dumps(manifest))


@pytest.mark.parametrize("entry", [{"folder": True}, 1, "skip", None, [], {}, {"sha256": "0" * 64},
                                   {"sha256": "0" * 64, "bytes": True}, {"folder": 1},
                                   {"sha256": "0" * 64, "bytes": 3, "skip": True}])
def test_a_manifest_cannot_tell_the_check_to_skip_a_file(tmp_path, entry):
    out = tmp_path / "run"
    _run(out, {"verdict.json": '{"passed": false}'})
    (out / "verdict.json").write_text('{"passed": true}')  # edited, and the manifest told to look away
    _set_entry(out, "verdict.json", entry)
    problems = manifest_problems(out)
    expected = ("verdict.json: listed in manifest.json as a folder but is a file" if entry == {"folder": True} and entry["folder"] is True else
                "'verdict.json': manifest.json lists it wrongly")
    assert problems and problems[0].startswith(expected), problems
    with pytest.raises(RunFolderError, match="verdict.json"):
        from fuzzimp.reports.run_inputs import require_as_written
        require_as_written(out)


def test_a_folder_entry_must_be_a_folder(tmp_path):
    out = tmp_path / "run"
    _run(out, {"verdict.json": "{}", "points/a/design.json": "{}"})
    assert manifest_problems(out) == []  # the honest record of a nested folder
    assert json.loads((out / MANIFEST).read_text())["files"]["points"] == {"folder": True}
    (out / "points" / "a" / "design.json").write_text("edited")
    assert manifest_problems(out) == ["points/a/design.json: its contents are not the ones this run wrote "
                                      "(SHA-256 differs from manifest.json)"]


@pytest.mark.parametrize("name", ["../outside.txt", "/etc/hostname", "a/../../outside.txt", "./verdict.json",
                                  "a//b", "", "a\\..\\b", "x" * 300])
def test_entries_naming_paths_outside_the_folder_are_refused_and_never_read(tmp_path, monkeypatch, name):
    out = tmp_path / "run"
    _run(out, {"verdict.json": "{}"})
    (tmp_path / "outside.txt").write_text("not the run's")
    digest = hashlib.sha256(b"not the run's").hexdigest()
    _set_entry(out, name, {"sha256": digest, "bytes": 13})
    opened = []
    real = rundir.file_sha256
    monkeypatch.setattr(rundir, "file_sha256", lambda p: opened.append(Path(p)) or real(p))
    problems = manifest_problems(out)
    assert f"{name!r}: manifest.json lists it wrongly: not a plain relative path inside the folder" in problems
    assert all(out in p.parents for p in opened), opened


def test_a_huge_file_outside_is_not_hashed(tmp_path, monkeypatch):
    """The fault hunt's 200 GiB sparse file hung `fimp report` for 12 minutes: now refused unread."""
    out = tmp_path / "run"
    _run(out, {"verdict.json": "{}"})
    big = tmp_path / "big.bin"
    with open(big, "wb") as stream:
        stream.truncate(1 << 40)  # 1 TiB, sparse
    _set_entry(out, "../big.bin", {"sha256": "0" * 64, "bytes": 1 << 40})
    real = rundir.file_sha256
    monkeypatch.setattr(rundir, "file_sha256", lambda p: pytest.fail(f"hashed {p}") if Path(p) == big else real(p))
    assert manifest_problems(out) == ["'../big.bin': manifest.json lists it wrongly: not a plain relative path "
                                      "inside the folder"]


def test_a_huge_file_inside_with_the_wrong_size_is_not_hashed(tmp_path, monkeypatch):
    out = tmp_path / "run"
    _run(out, {"verdict.json": "{}"})
    with open(out / "verdict.json", "wb") as stream:
        stream.truncate(1 << 40)
    monkeypatch.setattr(rundir, "file_sha256", lambda p: pytest.fail(f"hashed {p}"))
    assert manifest_problems(out) == ["verdict.json: its contents are not the ones this run wrote "
                                      "(SHA-256 differs from manifest.json)"]


@pytest.mark.parametrize("target_kind", ["file", "folder"])
@pytest.mark.parametrize("with_manifest", [True, False])
def test_links_inside_a_run_folder_are_refused_never_followed_or_copied(tmp_path, target_kind, with_manifest, capsys):
    out, secret = tmp_path / "run", tmp_path / "secret"
    _run(out, {"verdict.json": "{}"})
    if not with_manifest:
        (out / MANIFEST).unlink()
    if target_kind == "file":
        secret.write_text("a private key")
    else:
        secret.mkdir()
        (secret / "inner.txt").write_text("private")
    os.symlink(secret, out / "report.html")  # a name a run writes: a stale report to remove
    before, outside = _tree(out), _tree(tmp_path)
    assert cli.main(["report", "--run", str(out)]) == 2
    err = capsys.readouterr().err
    assert "report.html" in err and "symbolic link" in err, err
    assert _tree(out) == before and _tree(tmp_path) == outside  # nothing copied in, nothing removed
    problems = manifest_problems(out)
    assert problems and all("symbolic link" in p for p in problems), problems
    with pytest.raises(RunFolderError, match="symbolic link"):
        with claim_run_folder(out):
            pass


def test_a_link_deeper_in_the_folder_is_refused(tmp_path):
    out = tmp_path / "run"
    _run(out, {"verdict.json": "{}", "points/a/design.json": "{}"})
    os.symlink("/etc/hostname", out / "points" / "a" / "report.html")
    assert "points/a/report.html: a symbolic link (a run folder holds none; not followed)" in manifest_problems(out)
    with pytest.raises(RunFolderError, match="points/a/report.html -> /etc/hostname"):
        with claim_run_folder(out):
            pass


def test_out_naming_a_link_is_refused_before_any_work_and_nothing_is_swapped(tmp_path, capsys, monkeypatch):
    run, link = tmp_path / "run", tmp_path / "latest"
    _run(run, {"verdict.json": "{}"}, command="simulate")
    os.symlink(run, link)
    before = _tree(tmp_path)
    import importlib

    simulation = importlib.import_module("fuzzimp.design.simulation.simulate")  # (the module, not the function)
    monkeypatch.setattr(simulation, "simulate", lambda *a, **k: pytest.fail("simulated before the claim"))
    assert cli.main(["simulate", "--out", str(link), "--set", "scenario.duration=0.5"]) == 2
    err = capsys.readouterr().err
    assert f"{link}: is a symbolic link (to {run})" in err, err
    assert _tree(tmp_path) == before  # the link is still a link, the run untouched, nothing left beside them


def test_a_users_run_nested_in_a_folder_is_never_deleted(tmp_path, capsys):
    """`fimp simulate --out p/real/points`, then `--out p/real`: `points` is a name runs write,
    but what is in it is a run of its own (a manifest): the outer run is refused."""
    inner, outer = tmp_path / "p" / "real" / "points", tmp_path / "p" / "real"
    assert cli.main(["simulate", "--out", str(inner), "--set", "scenario.duration=0.5"]) == 0
    before = _tree(inner)
    assert cli.main(["simulate", "--out", str(outer), "--set", "scenario.duration=0.5"]) == 2
    err = capsys.readouterr().err
    assert f"{outer}: holds files no fimp run wrote (points/" in err and "points/manifest.json" in err, err
    assert _tree(inner) == before


def test_a_pareto_points_folder_a_run_wrote_is_replaced(tmp_path):
    """The nested rule still lets a run replace its own nested output, manifest or not."""
    from fuzzimp.reports.pareto import point_folder

    for law, k, name in (("pid", 0, "design.json"), ("fuzzy", 12, "design.infeasible.json")):  # where pareto writes
        assert rundir.FIMP_NESTED.fullmatch(f"{point_folder(law, k)}/{name}"), (law, k, name)
    out = tmp_path / "run"
    _run(out, {"pareto.json": "{}", "points/pid-0/design.json": "{}", "points/fuzzy-3/design.infeasible.json": "x"})
    (out / MANIFEST).unlink()  # an older run: judged by the names alone
    _run(out, {"pareto.json": "[]"})
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "pareto.json"]


def test_the_foreign_folder_refusal_names_the_folder(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(RunFolderError) as info:
        with claim_run_folder(out):
            pass
    assert str(info.value).startswith(f"{out}: holds files no fimp run wrote (notes.txt)")


def test_a_full_disk_names_the_path_and_leaves_no_lock(tmp_path, monkeypatch):
    out = tmp_path / "run"
    _run(out, {"verdict.json": "old"})
    before = _tree(tmp_path)

    def full(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(rundir.os, "pwrite", full)
    with pytest.raises(RunFolderError, match=r"could not write .*\.run\.lock: No space left on device; the folder is "
                                             "left as it was"):
        with claim_run_folder(out):
            pass
    assert _tree(tmp_path) == before


def test_a_run_that_fills_the_disk_says_where_and_leaves_the_old_run(tmp_path):
    """A real write failure (the file-size limit: EFBIG, as a full disk gives ENOSPC) in a child."""
    out = tmp_path / "run"
    _run(out, {"timeseries.csv": "old"}, command="simulate")
    before = _tree(tmp_path)
    code = ("import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
            "resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000)); from fuzzimp import cli; "
            f"sys.exit(cli.main(['simulate', '--out', {str(out)!r}, '--set', 'scenario.duration=2']))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2, result.stderr
    assert f"error: {out}: could not write " in result.stderr and "the folder is left as it was" in result.stderr
    assert "Traceback" not in result.stderr
    assert _tree(tmp_path) == before  # the old run, and no lock or staging folder beside it


def test_entry_problem_accepts_only_what_a_run_writes():
    assert entry_problem("a.txt", {"sha256": "a" * 64, "bytes": 0, "carried_from": "/x"}) is None
    assert entry_problem("a.txt", {"sha256": "A" * 64, "bytes": 0}) is not None  # hexdigest is lower case
    assert entry_problem("a.txt", {"sha256": "a" * 64, "bytes": -1}) is not None
    assert entry_problem(3, {"folder": True}) is not None


@pytest.mark.parametrize("command", [["certificate", "check", "{out}"], ["verify", "--reproduce", "{out}"]])
def test_the_readers_of_a_run_folder_refuse_links_too(tmp_path, capsys, command):
    out = tmp_path / "run"
    _run(out, {"junit.xml": "<x/>"})
    (tmp_path / "elsewhere.json").write_text('{"passed": true, "checks": []}')
    os.symlink(tmp_path / "elsewhere.json", out / "verdict.json")
    assert cli.main([part.format(out=out) for part in command]) == 2
    err = capsys.readouterr().err
    assert "verdict.json ->" in err and "symbolic link" in err, err


def test_a_users_dot_partial_folder_is_not_debris(tmp_path, capsys):
    """Only the staging names older versions wrote are debris (`.report.partial-*`, `.<a fimp
    file>.partial`); a user's `.thesis.partial` is theirs: the run is refused and it stays."""
    out = tmp_path / "run"
    _run(out, {"timeseries.csv": "old"}, command="simulate")
    (out / ".thesis.partial").mkdir()
    (out / ".thesis.partial" / "chapter1.tex").write_text("important")
    with pytest.raises(RunFolderError, match=r"\.thesis\.partial"):
        with claim_run_folder(out):
            pass
    assert (out / ".thesis.partial" / "chapter1.tex").read_text() == "important"
    (out / ".thesis.partial" / "chapter1.tex").unlink()
    (out / ".thesis.partial").rmdir()
    (out / ".timeseries.csv.partial").write_text("debris of an old version")
    with claim_run_folder(out):
        assert not (out / ".timeseries.csv.partial").exists()  # cleared


@pytest.mark.parametrize("special", ["fifo", "device"])
def test_inputs_are_read_only_from_regular_files(tmp_path, capsys, special):
    """A FIFO blocked for ever, /dev/zero was read until memory ran out: both refused at once."""
    path = tmp_path / "input"
    if special == "fifo":
        os.mkfifo(path)
    else:
        path = Path("/dev/zero")
    for argv in (["simulate", "--spec", str(path), "--out", str(tmp_path / "s")],
                 ["identify", "--data", str(path), "--out", str(tmp_path / "i")],
                 ["fis", "show", str(path)],
                 ["certificate", "check", str(tmp_path), "--trust", str(path)]):
        assert cli.main(argv) == 2, argv
        assert "not a regular file" in capsys.readouterr().err, argv


def test_certificate_check_holds_the_whole_folder_to_its_manifest(tmp_path, capsys):
    """It checked only verdict.json's hash: an entry that skips the hash, or an edited junit.xml, passed."""
    out = tmp_path / "run"
    _run(out, {"verdict.json": "{}", "junit.xml": "<x/>"})
    (out / "junit.xml").write_text("<edited/>")
    from fuzzimp.reports.rundir import evidence_problems

    assert evidence_problems(out) == ["junit.xml: its contents are not the ones this run wrote "
                                      "(SHA-256 differs from manifest.json)"]
    (out / "report.html").write_text("a report drawn later is output, not evidence")
    assert len(evidence_problems(out)) == 1


def test_without_a_manifest_a_points_folder_holds_only_design_records(tmp_path):
    """The hostile re-check's `points/mine/verdict.json` (a fimp name, but not where a run writes it)."""
    out = tmp_path / "run"
    (out / "points" / "mine").mkdir(parents=True)
    (out / "points" / "mine" / "verdict.json").write_text("precious")
    with pytest.raises(RunFolderError, match="points/mine/verdict.json"):
        with claim_run_folder(out):
            pass
    assert (out / "points" / "mine" / "verdict.json").read_text() == "precious"
