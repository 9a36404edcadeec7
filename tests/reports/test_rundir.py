"""Run folders as transactions: all of a new run or all of the old one, never a mixture.

Each property is checked on the folder's bytes (SHA-256 of every entry) against what it held
before, not on what the code says it did: a failed or interrupted transaction leaves the old
bytes, a committed one holds exactly the new files and a manifest that matches them.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from fuzzimp import cli
from fuzzimp.errors import RunFolderError
from fuzzimp.reports import rundir
from fuzzimp.reports.rundir import (
    FIMP_FILES,
    MANIFEST,
    claim_run_folder,
    manifest_problems,
    read_manifest,
    run_transaction,
)

SMALL = ["--set", "verify.grid_points=3", "--set", "verify.monte_carlo_samples=2", "--set", "scenario.duration=5"]


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _write_run(out: Path, files: dict[str, str], command: str = "verify") -> None:
    with run_transaction(out, command=command) as stage:
        for name, text in files.items():
            (stage / name).write_text(text)


def _hidden_beside(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}"))


def test_a_transaction_replaces_the_whole_folder_and_records_it(tmp_path):
    out = tmp_path / "run"
    _write_run(out, {"verdict.json": "old", "junit.xml": "old"})
    _write_run(out, {"verdict.json": "new"})
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "verdict.json"]  # the old junit.xml is gone
    manifest = read_manifest(out)
    assert manifest["command"] == "verify" and set(manifest["files"]) == {"verdict.json"}
    assert manifest["files"]["verdict.json"]["sha256"] == hashlib.sha256(b"new").hexdigest()
    assert manifest_problems(out) == [] and _hidden_beside(out) == []


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two renames"])
def test_an_error_inside_leaves_the_old_folder_byte_for_byte(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(rundir, "_exchange", lambda a, b: False)
    out = tmp_path / "run"
    _write_run(out, {"verdict.json": "old", "traces.npz": "old"})
    before = _digest(out)
    with pytest.raises(RuntimeError, match="a check crashed"):
        with run_transaction(out, command="verify") as stage:
            (stage / "verdict.json").write_text("half of a new run")
            raise RuntimeError("a check crashed")
    assert _digest(out) == before and _hidden_beside(out) == []
    _write_run(out, {"verdict.json": "new"})  # and the swap itself works either way
    assert _digest(out)["verdict.json"] == hashlib.sha256(b"new").hexdigest()


def test_keep_adds_to_a_run_and_carry_records_where_a_file_came_from(tmp_path):
    out, design = tmp_path / "run", tmp_path / "mine.design.json"
    design.write_text('{"a design": 1}')
    with run_transaction(out, command="verify", carry={"design.json": design}) as stage:
        (stage / "verdict.json").write_text("v")
    with run_transaction(out, command="report", keep=True) as stage:
        (stage / "report.html").write_text("r")
    manifest = read_manifest(out)
    assert manifest["command"] == "verify + report"
    assert set(manifest["files"]) == {"design.json", "verdict.json", "report.html"}
    assert manifest["files"]["design.json"]["carried_from"] == str(design)
    assert (out / "design.json").read_bytes() == design.read_bytes() and manifest_problems(out) == []


def test_a_folder_with_files_no_run_wrote_is_refused_before_any_work(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("the operator's notes")
    with pytest.raises(RunFolderError, match=r"holds files no fimp run wrote \(notes.txt\)"):
        with claim_run_folder(out):
            pytest.fail("the claim must refuse before the run starts")
    assert (out / "notes.txt").read_text() == "the operator's notes"


def test_a_file_is_not_a_run_folder(tmp_path):
    out = tmp_path / "run"
    out.write_text("a file")
    with pytest.raises(RunFolderError, match="is a file, not a folder"):
        with claim_run_folder(out):
            pass
    assert out.read_text() == "a file"


def test_a_second_writer_is_refused_while_the_first_holds_the_folder(tmp_path):
    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from fuzzimp.reports.rundir import claim_run_folder
            with claim_run_folder({str(out)!r}):
                print("held", flush=True)
                time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunFolderError, match=f"another fimp run \\(process {holder.pid}\\) is writing"):
            with claim_run_folder(out):
                pass
    finally:
        holder.kill()
        holder.wait()
    with claim_run_folder(out):  # the kernel dropped the dead holder's lock: no stale lock file blocks
        pass


def test_debris_of_a_killed_run_is_cleared_and_an_old_run_caught_between_renames_restored(tmp_path):
    out = tmp_path / "run"
    _write_run(out, {"verdict.json": "old"})
    before = _digest(out)
    # SIGKILL at the worst moments: a stage half-written, and the old run moved aside with the
    # new one not yet in place (the two-rename fallback).
    (tmp_path / ".run.partial-x1").mkdir()
    (tmp_path / ".run.partial-x1" / "verdict.json").write_text("half")
    aside = tmp_path / ".run.old-x2"
    aside.mkdir()
    os.rename(out, aside / "run")
    with claim_run_folder(out):
        assert _digest(out) == before
    assert _hidden_beside(out) == [] and manifest_problems(out) == []


def test_every_file_a_command_writes_is_known_to_the_run_folder_rules(tmp_path):
    """FIMP_FILES decides which folders a run may replace: it must name everything commands write."""
    written: set[str] = set()
    for command, extra in (("simulate", ["--set", "scenario.duration=2"]), ("verify", SMALL),
                           ("export", []), ("fis show", [])):
        out = tmp_path / command.replace(" ", "_")
        args = command.split()
        if command == "fis show":
            fis = tmp_path / "a.fis"
            assert cli.main(["fis", "export", str(fis)]) == 0
            args = ["fis", "show", str(fis)]
        assert cli.main([*args, "--out", str(out), *extra]) in (0, 1)
        if command == "verify":
            assert cli.main(["report", "--run", str(out)]) in (0, 1)
        assert manifest_problems(out) == []
        written |= {p.name for p in out.iterdir()} - {MANIFEST}
    assert written <= FIMP_FILES, sorted(written - FIMP_FILES)
    assert {"verdict.json", "junit.xml", "traces.npz", "report.html", "report.pdf", "timeseries.csv"} <= written
