"""One program, two faces: each command run through ``fimp`` and through ``fuzzimp.<command>()``
on one spec writes the same files, byte for byte.

The clock is the only input the two runs do not share (a record states when it was written and
how long each stage took), so both run under one frozen clock: ``time.perf_counter``,
``time.gmtime`` and ``time.localtime`` return constants, and every other byte of every file must
agree. The CLI runs first, so the library's run meets a warm compile cache and whatever the range
certificate's hint cache holds: the files must not notice.
"""

from __future__ import annotations

import time
from importlib import resources
from pathlib import Path

import pytest

import fuzzimp
from fuzzimp import cli

SPECS = resources.files("fuzzimp.specs")
QUICK = str(SPECS / "quick.toml")  # a 1 s design problem
DEFAULT_DESIGN = str(SPECS / "default.design.json")
ROOT = Path(__file__).resolve().parents[1]
# a verification that still runs every check, in seconds: what may differ from the design's spec
SMALL = ["verify.grid_points=5", "verify.monte_carlo_samples=4", "verify.search_starts=1",
         "verify.box_certificate=false"]
FIXED_TIME = time.struct_time((2026, 12, 25, 12, 0, 0, 4, 359, 0))


@pytest.fixture
def frozen_clock(monkeypatch):
    monkeypatch.setattr(time, "perf_counter", lambda: 1000.0)
    monkeypatch.setattr(time, "gmtime", lambda *seconds: FIXED_TIME)
    monkeypatch.setattr(time, "localtime", lambda *seconds: FIXED_TIME)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _same_folders(by_cli: Path, by_library: Path) -> list[str]:
    a, b = _files(by_cli), _files(by_library)
    assert sorted(a) == sorted(b), (sorted(a), sorted(b))
    assert a, "the command wrote nothing"
    return [name for name in a if a[name] != b[name]]


def test_design(tmp_path, frozen_clock, capsys):
    assert cli.main(["design", "--spec", QUICK, "--out", str(tmp_path / "cli")]) == 0
    found = fuzzimp.optimise(QUICK, out=tmp_path / "lib")
    assert found.feasible
    assert _same_folders(tmp_path / "cli", tmp_path / "lib") == []
    assert "design.json" in capsys.readouterr().out


def test_verify_with_a_design_file(tmp_path, frozen_clock):
    argv = ["verify", "--design", DEFAULT_DESIGN, "--out", str(tmp_path / "cli")]
    assert cli.main(argv + [f"--set={s}" for s in SMALL]) in (0, 1)
    run = fuzzimp.verify(fuzzimp.load_spec(None, SMALL), DEFAULT_DESIGN, out=tmp_path / "lib")
    assert _same_folders(tmp_path / "cli", tmp_path / "lib") == []
    assert run.verdict.check("design_feasible").passed


def test_verify_of_a_design_object_equals_verify_of_its_file(tmp_path, frozen_clock):
    """The Design fuzzimp.optimise returns verifies as the design.json fimp design writes."""
    found = fuzzimp.optimise(QUICK, out=tmp_path / "design")
    spec = fuzzimp.load_spec(QUICK, SMALL)
    from_file = fuzzimp.verify(spec, tmp_path / "design" / "design.json")
    from_object = fuzzimp.verify(spec, found)
    from_record = fuzzimp.verify(spec, fuzzimp.read_design(tmp_path / "design" / "design.json"))
    assert from_object.verdict.to_dict() == from_file.verdict.to_dict() == from_record.verdict.to_dict()
    assert from_object.verdict.check("design_feasible").passed


def test_signoff(tmp_path, frozen_clock):
    argv = ["signoff", "--design", DEFAULT_DESIGN, "--out", str(tmp_path / "cli")]
    code = cli.main(argv + [f"--set={s}" for s in SMALL])
    result = fuzzimp.signoff(fuzzimp.load_spec(None, SMALL), tmp_path / "lib", design=DEFAULT_DESIGN)
    assert code == (0 if result.passed else 1)
    assert _same_folders(tmp_path / "cli", tmp_path / "lib") == []
    assert {"report.html", "report.pdf", "design.json"} <= set(_files(tmp_path / "lib"))


@pytest.mark.parametrize("log, spec", [("docs/examples/contact_log.csv", None),
                                       ("docs/examples/harmonic_drive_log.csv", "specs/examples/harmonic_drive.toml")])
def test_identify(tmp_path, frozen_clock, log, spec):
    argv = ["identify", "--data", str(ROOT / log), "--out", str(tmp_path / "cli")]
    assert cli.main(argv + (["--spec", str(ROOT / spec)] if spec else [])) == 0
    found = fuzzimp.identify(ROOT / log, str(ROOT / spec) if spec else None, out=tmp_path / "lib")
    assert found.model_fits and found.files
    assert _same_folders(tmp_path / "cli", tmp_path / "lib") == []


def test_simulate_and_export(tmp_path, frozen_clock):
    assert cli.main(["simulate", "--out", str(tmp_path / "cli")]) == 0
    fuzzimp.simulate(out=tmp_path / "lib")
    assert _same_folders(tmp_path / "cli", tmp_path / "lib") == []
    assert cli.main(["export", "--design", DEFAULT_DESIGN, "--out", str(tmp_path / "cli-c")]) == 0
    fuzzimp.export(design=DEFAULT_DESIGN, out=tmp_path / "lib-c")
    assert _same_folders(tmp_path / "cli-c", tmp_path / "lib-c") == []


def test_the_cli_imports_no_computation():
    """cli.py parses, prints and maps exit codes: nothing of design/optimisation or verify/ directly."""
    import ast

    tree = ast.parse((ROOT / "cli.py").read_text(encoding="utf-8"))
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    imported |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    assert imported, "the test found no import at all"
    forbidden = sorted(m for m in imported if m.startswith(("fuzzimp.design.optimisation", "fuzzimp.verify")))
    assert forbidden == []
