"""The library as a control engineer meets it: real signatures, one rule for paths, errors that
name the library's arguments (the CLI names its flags), and nothing printed unless asked."""

from __future__ import annotations

import importlib
import inspect
import json
import os
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import fuzzimp
from fuzzimp import cli
from fuzzimp.app.inputs import design_input
from fuzzimp.errors import FisFormatError, RunFolderError, SpecError

SPECS = resources.files("fuzzimp.specs")
DEFAULT_DESIGN = SPECS / "default.design.json"


COMMANDS = {"optimise": "fimp design", "pareto": "fimp design --pareto", "verify": "fimp verify",
            "signoff": "fimp signoff", "simulate": "fimp simulate", "identify": "fimp identify",
            "export": "fimp export", "report": "fimp report", "reproduce": "fimp verify --reproduce",
            "check_certificate": "fimp certificate check", "model": "fimp model"}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_has_its_real_signature_and_a_numpydoc(name):
    function = getattr(fuzzimp, name)
    parameters = inspect.signature(function).parameters
    assert "kwargs" not in parameters and "args" not in parameters, (name, parameters)
    summary = inspect.getdoc(function).split("\n\n")[0]
    assert f"``{COMMANDS[name]}" in summary or f"{COMMANDS[name]}``" in summary, (name, summary)


def test_fuzzimp_verify_is_the_command_with_its_signature():
    assert list(inspect.signature(fuzzimp.verify).parameters) == ["spec", "design", "out", "sign", "progress"]
    import pickle

    assert pickle.loads(pickle.dumps(fuzzimp.verify)) is fuzzimp.verify  # a process pool's task pickles
    assert {"verify", "app", "optimise", "fis_eval"} <= set(dir(fuzzimp))
    checks = importlib.import_module("fuzzimp.verify.checks")  # the package stays a package
    assert callable(fuzzimp.verify) and fuzzimp.verify.checks is checks and checks.check_eq22
    assert inspect.getdoc(fuzzimp.verify).startswith("Every check of the verification: ``fimp verify``.")


def test_a_design_is_taken_as_a_design_a_record_or_a_path(tmp_path):
    from_path = design_input(DEFAULT_DESIGN)
    record = fuzzimp.read_design(DEFAULT_DESIGN)
    assert from_path.record == record and from_path.file == Path(DEFAULT_DESIGN)
    assert design_input(record).record == record and design_input(record).file is None
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "design.json").write_bytes(Path(DEFAULT_DESIGN).read_bytes())
    assert design_input(folder).record == record  # a folder holding one
    with pytest.raises(SpecError, match="design = 3.0 is invalid: expected a Design"):
        design_input(3.0)
    with pytest.raises(RunFolderError, match="schema"):
        design_input({"schema": "other"})


def test_library_errors_name_arguments_and_the_cli_names_flags(tmp_path, capsys):
    with pytest.raises(SpecError) as info:
        fuzzimp.load_spec(str(tmp_path / "missing.toml"))
    assert str(info.value).startswith("spec = ") and "--spec" not in str(info.value)
    assert cli.main(["model", "--spec", str(tmp_path / "missing.toml")]) == 2
    assert "error: --spec = " in capsys.readouterr().err
    log = tmp_path / "flat.csv"
    log.write_text("time,command,speed\n" + "".join(f"{k * 1e-3},1.0,{k}\n" for k in range(200)))
    with pytest.raises(SpecError) as info:
        fuzzimp.identify(log)
    assert str(info.value).startswith(f"log {log} column command")
    assert cli.main(["identify", "--data", str(log), "--out", str(tmp_path / "id")]) == 2
    assert f"error: --data {log} column command" in capsys.readouterr().err
    with pytest.raises(SpecError, match="^overrides = "):
        fuzzimp.load_spec(None, ["no-dot-here"])
    assert cli.main(["model", "--set", "no-dot-here"]) == 2
    assert "error: --set = 'no-dot-here'" in capsys.readouterr().err


def test_a_string_is_always_a_path(tmp_path):
    with pytest.raises(SpecError, match="^text = .*not both"):
        fuzzimp.load_spec("a.toml", text="[motor]\n")
    with pytest.raises(SpecError, match="^spec = 3 is invalid: expected the path of a TOML file"):
        fuzzimp.load_spec(3)
    with pytest.raises(FisFormatError, match="text= takes the .fis contents as a str"):
        fuzzimp.read_fis(text=b"[System]")
    with pytest.raises(SpecError, match="line breaks.*load_spec\\(text=\\.\\.\\.\\)"):
        fuzzimp.load_spec("[motor]\ninertia = 0.02\n")
    assert fuzzimp.load_spec(text="[motor]\ninertia = 0.02\n").motor.inertia == 0.02
    from fuzzimp.design.fuzzy import default_fis

    text = fuzzimp.write_fis(default_fis())
    with pytest.raises(FisFormatError, match="read_fis\\(text=\\.\\.\\.\\)"):
        fuzzimp.read_fis(text)
    assert fuzzimp.read_fis(text=text) == default_fis()


def test_cli_conventions(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"fimp {fuzzimp.__version__} (fuzzimp)"
    assert cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "exit codes:" in text and "130" in text and "Design, verify and sign off" in text
    assert cli.main(["verify", "--help"]) == 0
    assert "exit codes:" in capsys.readouterr().out
    assert cli.main(["model"]) == 0
    out = capsys.readouterr().out
    assert "ω_n" in out and "\\u03c9" not in out  # real Unicode
    assert "0.060000000000000005" not in out and json.loads(out)["speed_tf"]["den"] == [0.005, 0.06, 0.1001]


_QUIET_CHILD = """
import sys, fuzzimp
said = []
run = fuzzimp.simulate(fuzzimp.load_spec(None, ["scenario.duration=1"]), progress=said.append if sys.argv[1] else None)
if sys.argv[1]:
    assert any(line.startswith("compiling ") for line in said), said  # a cold cache: the loop was compiled
"""


@pytest.mark.slow
@pytest.mark.parametrize("asked", ["", "progress"])
def test_nothing_prints_unless_asked(tmp_path, asked):
    """From an empty compile cache: the compile lines reach the progress callback when one is given,
    and nothing is printed either way."""
    env = {**os.environ, "FIMP_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run([sys.executable, "-c", _QUIET_CHILD, asked], env=env, capture_output=True, text=True,
                          timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout == "" and proc.stderr == "", (proc.stdout[-2000:], proc.stderr[-2000:])
    assert list((tmp_path / "cache" / "native").rglob("*.so")), "the test did not compile anything"


QUICK = str(SPECS / "quick.toml")
TINY = ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5", "verify.search_starts=0"]


def test_bad_arguments_are_refused_by_name_before_any_work(tmp_path):
    said = []
    with pytest.raises(SpecError, match="^sign = 3 is invalid"):
        fuzzimp.verify(None, out=tmp_path / "v", sign=3, progress=said.append)
    with pytest.raises(SpecError, match="^sign = .*no such file"):
        fuzzimp.signoff(None, tmp_path / "s", sign=tmp_path / "no-key", progress=said.append)
    with pytest.raises(SpecError, match="^out = 3 is invalid"):
        fuzzimp.optimise(QUICK, out=3, progress=said.append)
    with pytest.raises(SpecError, match="^out = None is invalid"):
        fuzzimp.signoff(None, None, design=None)
    with pytest.raises(SpecError, match="^draft = True is invalid"):
        fuzzimp.signoff(None, tmp_path / "s", design=DEFAULT_DESIGN, draft=True)
    with pytest.raises(SpecError, match="^kind = 'foo' is invalid"):
        fuzzimp.identify(tmp_path / "log.csv", kind="foo")
    with pytest.raises(SpecError, match="^warm_start = 3 is invalid"):
        fuzzimp.optimise(QUICK, warm_start=3)
    assert said == [] and not list(tmp_path.iterdir())  # nothing said, nothing written
    fis = tmp_path / "damping.fis"
    fuzzimp.fis_export(None, fis)
    with pytest.raises(SpecError, match="^rows = 'an array of shape \\(2,\\)' is invalid"):
        fuzzimp.fis_eval(fis, np.zeros(2))


def test_an_empty_trust_list_is_refused_not_read_as_no_trust(tmp_path):
    folder = tmp_path / "run"
    fuzzimp.verify(fuzzimp.load_spec(None, TINY), out=folder)
    assert fuzzimp.check_certificate(folder).passed  # unsigned, no trust asked: the claims hold
    with pytest.raises(SpecError, match="^trust = \\[\\] is invalid: expected at least one public key file"):
        fuzzimp.check_certificate(folder, trust=[])
    with pytest.raises(SpecError, match="^trust = \\[\\]"):
        fuzzimp.report(folder, trust=[])
    with pytest.raises(SpecError, match="^trust = 3 is invalid: expected public key file paths"):
        fuzzimp.check_certificate(folder, trust=3)
    link = tmp_path / "link"
    link.symlink_to(folder)
    for reader in (fuzzimp.check_certificate, fuzzimp.report, fuzzimp.reproduce):
        with pytest.raises(RunFolderError, match="symbolic link"):
            reader(link)


def test_a_warm_start_record_restarts_as_the_optimiser_does(tmp_path):
    from fuzzimp.design.optimisation.optimise import optimise
    from fuzzimp.verify.run import certify_design

    fuzzimp.optimise(QUICK, out=tmp_path / "d")
    record = fuzzimp.read_design(tmp_path / "d")
    spec = fuzzimp.load_spec(QUICK)
    by_command = fuzzimp.optimise(spec, warm_start=tmp_path / "d")
    by_hand = certify_design(optimise(spec, warm_start=record))  # the record, restart block included
    assert dict(by_command.parameters) == dict(by_hand.parameters)
    assert by_command.stats.iterations == by_hand.stats.iterations


def test_export_refuses_a_design_made_for_another_spec(tmp_path):
    fuzzimp.optimise(QUICK, out=tmp_path / "d")
    assert fuzzimp.export(QUICK, design=tmp_path / "d").files  # its own spec: exported
    with pytest.raises(SpecError, match="^design = .* is invalid: expected a design made for this spec"):
        fuzzimp.export(None, design=tmp_path / "d")  # the default spec: another axis and goals
    assert cli.main(["export", "--design", str(tmp_path / "d"), "--out", str(tmp_path / "c")]) == 2
    assert not (tmp_path / "c").exists()


def test_results_that_hold_text_show_a_summary():
    from fuzzimp.design.fuzzy import default_fis

    generated = fuzzimp.export()
    assert len(repr(generated)) < 500 and "fimp_controller.h" in repr(generated)
    assert sum(len(t) for t in generated.files.values()) > 5000  # the sources are all still there
    assert len(repr(default_fis())) < 500 and "49 rules" in repr(default_fis())
    rows = fuzzimp.app.FisEvaluation(default_fis(), np.zeros((10_000, 1)), {})
    assert len(repr(rows)) < 200 and "10000 rows of damping from 'damping_adjustment'" in repr(rows)


@pytest.mark.parametrize("chosen, expected", [("svg", "svg"), ("", "agg")])
def test_the_figures_keep_a_backend_the_program_chose(chosen, expected):
    """A notebook's kernel sets MPLBACKEND to its inline backend: the toolkit keeps it (Agg otherwise)."""
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    if chosen:
        env["MPLBACKEND"] = chosen
    code = "import matplotlib; import fuzzimp.reports.mpl; print(matplotlib.get_backend().lower())"
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == expected
