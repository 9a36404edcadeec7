"""Fault injection: real ``fimp`` processes stopped by SIGINT, SIGTERM or SIGKILL at many moments.

The property, checked on the folder's bytes: after any stop the run folder holds either the old
run exactly (every SHA-256 as before) or a complete new one (its manifest matches every file),
never a mixture; SIGINT and SIGTERM exit 130 and 143 within seconds and leave no staging folder
(SIGKILL cannot clean up: the next run on the folder clears what it left, which is checked too).
"""

from __future__ import annotations

import hashlib
import importlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fuzzimp import cli
from fuzzimp.reports.rundir import MANIFEST, claim_run_folder, manifest_problems, read_manifest

SMALL = ["--set", "verify.grid_points=3", "--set", "verify.monte_carlo_samples=2", "--set", "scenario.duration=5"]
EXIT_SECONDS = 10.0  # from the signal to the process's exit (a Python process, a CasADi call in flight)


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _fimp(*args: str) -> subprocess.Popen:
    # its own process group, so the test can see that no forked worker outlives it
    return subprocess.Popen([sys.executable, "-m", "fuzzimp.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            start_new_session=True)


def _group_gone(process: subprocess.Popen, seconds: float = EXIT_SECONDS) -> bool:
    """No process of the command's group is left (its forked sweep, Monte Carlo or margins workers)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            os.killpg(process.pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def _stop_after(process: subprocess.Popen, signum: int, marker: str) -> tuple[int, float, str]:
    """Send ``signum`` once stderr shows ``marker``; return (exit code, seconds to exit, stderr)."""
    seen = []
    for line in process.stderr:
        seen.append(line)
        if marker in line:
            break
    sent = time.monotonic()
    process.send_signal(signum)
    out, err = process.communicate(timeout=120)
    return process.returncode, time.monotonic() - sent, "".join(seen) + err


def _old_or_complete_new(out: Path, before: dict[str, str]) -> str:
    after = _digest(out)
    if after == before:
        return "old"
    assert manifest_problems(out) == [] and read_manifest(out)["command"] == "verify", after
    return "new"


@pytest.fixture(scope="module")
def old_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("old") / "run"
    assert cli.main(["verify", "--out", str(out), *SMALL]) == 1  # the seed's parameters fail checks
    assert cli.main(["report", "--run", str(out)]) == 0  # written; the verdict inside fails
    return out


def _fresh_copy(old_run: Path, tmp_path: Path) -> tuple[Path, dict[str, str]]:
    import shutil

    out = shutil.copytree(old_run, tmp_path / "run")
    return out, _digest(out)


# Stages of a verify, as its progress lines name them, and a verify whose sweep and Monte Carlo
# take seconds, so the signal lands inside the stage it follows (a process of the suite's own
# SMALL size finishes faster than a pipe is read on a busy machine).
STOPS = [(signal.SIGINT, "nonlinear response sweep"), (signal.SIGINT, "LMI certificate"),
         (signal.SIGTERM, "Monte Carlo")]
SLOW = ["--set", "verify.grid_points=81", "--set", "verify.monte_carlo_samples=160",
        "--set", "compute.threads=2"]  # the sweeps, Monte Carlo and margins in forked processes, pinned or not


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "stage"), STOPS, ids=[f"{s.name}-{stage}" for s, stage in STOPS])
def test_verify_stopped_at_any_stage_leaves_the_old_run_exactly(old_run, tmp_path, signum, stage):
    out, before = _fresh_copy(old_run, tmp_path)
    process = _fimp("verify", "--out", str(out), *SLOW)
    code, seconds, err = _stop_after(process, signum, stage)
    assert code == 128 + signum, err
    assert seconds < EXIT_SECONDS
    assert f"interrupted ({signal.Signals(signum).name})" in err and f"{out}: left as it was" in err
    assert _old_or_complete_new(out, before) == "old"
    assert not [p.name for p in out.parent.iterdir() if p.name.startswith(".run")]  # no stage, no lock
    assert _group_gone(process), "a worker process outlived the interrupted command"


@pytest.mark.slow
@pytest.mark.acceptance
def test_sigkill_at_many_moments_never_leaves_a_mixture(old_run, tmp_path):
    """SIGKILL runs no handler: at every delay the folder is old or complete-new, and the next
    claim clears the debris (a staging folder, a lock file) the killed process left."""
    outcomes = []
    for number, delay in enumerate((1.0, 2.6, 3.4, 6.0)):
        out, before = _fresh_copy(old_run, tmp_path / f"k{number}")
        process = _fimp("verify", "--out", str(out), *SMALL)
        try:
            process.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            process.kill()
        process.communicate(timeout=60)
        outcomes.append(_old_or_complete_new(out, before))
        with claim_run_folder(out):
            pass
        assert not [p.name for p in out.parent.iterdir() if p.name.startswith(".run")]
        assert _old_or_complete_new(out, before) == outcomes[-1]
    assert "old" in outcomes  # the delays do reach inside the run (and, on most machines, past it)


@pytest.mark.slow
@pytest.mark.parametrize("stage", ["nonlinear response sweep", "Monte Carlo", "LMI certificate"])
def test_a_command_killed_with_sigkill_takes_its_forked_workers_with_it(old_run, tmp_path, stage):
    """SIGKILL runs no clean-up in the command, so its sweep, Monte Carlo and margins workers must
    die with it by themselves (else they wait on their task queue for ever, holding its pipes)."""
    out, before = _fresh_copy(old_run, tmp_path)
    process = _fimp("verify", "--out", str(out), *SLOW)
    code, _, err = _stop_after(process, signal.SIGKILL, stage)
    assert code == -signal.SIGKILL, err
    assert _group_gone(process), "a worker process outlived the killed command"
    assert _old_or_complete_new(out, before) == "old"


@pytest.mark.slow
def test_design_interrupted_inside_ipopt_stops_at_once_and_keeps_the_old_run(old_run, tmp_path):
    """IPOPT catches Ctrl-C itself and reports a failed start; the run must stop, not go on."""
    out, before = _fresh_copy(old_run, tmp_path)
    code, seconds, err = _stop_after(_fimp("design", "--draft", "--out", str(out)), signal.SIGINT, "objective")
    assert code == 130, err
    assert seconds < EXIT_SECONDS and "NOT SIGNED OFF" not in err
    assert _digest(out) == before and not (out / "design.json").exists()
    assert MANIFEST in before


@pytest.mark.slow
def test_identify_interrupted_inside_ipopt_stops_at_once_and_keeps_the_old_run(old_run, tmp_path):
    """The same for identify's least squares: Ctrl-C inside IPOPT ends the run (exit 130), the
    folder it would have replaced is left as it was."""
    from tests.log_oracles import write_free_space_log

    log = write_free_space_log(tmp_path / "log.csv", (0.012, 0.085, 0.0105, 1.1, 0.45), rows=20000,
                               signals=("position", "speed", "current"))
    out, before = _fresh_copy(old_run, tmp_path)
    code, seconds, err = _stop_after(_fimp("identify", "--data", str(log), "--out", str(out)), signal.SIGINT,
                                     "start 1 of")
    assert code == 130, err
    assert seconds < EXIT_SECONDS and "wrote" not in err
    assert _digest(out) == before and not (out / "identify.json").exists()


SHIPPED_DESIGN = str(Path(__file__).resolve().parents[1] / "specs" / "default.design.json")


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "stage"), [(signal.SIGINT, "nonlinear response sweep"),
                                               (signal.SIGTERM, "Monte Carlo")], ids=["SIGINT", "SIGTERM"])
def test_signoff_stopped_inside_its_verification_leaves_the_old_run_exactly(old_run, tmp_path, signum, stage):
    out, before = _fresh_copy(old_run, tmp_path)
    process = _fimp("signoff", "--design", SHIPPED_DESIGN, "--out", str(out), *SLOW)
    code, seconds, err = _stop_after(process, signum, stage)
    assert code == 128 + signum and seconds < EXIT_SECONDS, err
    assert _digest(out) == before and "SIGNED OFF" not in err


@pytest.mark.slow
@pytest.mark.acceptance
def test_signoff_killed_at_any_moment_is_old_or_complete_new(old_run, tmp_path):
    outcomes = []
    for number, delay in enumerate((2.5, 4.5, 12.0)):
        out, before = _fresh_copy(old_run, tmp_path / f"k{number}")
        process = _fimp("signoff", "--design", SHIPPED_DESIGN, "--out", str(out), *SMALL)
        try:
            process.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            process.kill()
        process.communicate(timeout=60)
        after = _digest(out)
        if after != before:
            assert manifest_problems(out) == [] and read_manifest(out)["command"] == "signoff"
            assert {"report.html", "report.pdf", "verdict.json", "design.json"} <= set(after)
        outcomes.append("old" if after == before else "new")
    assert "old" in outcomes


def _old_simulate_folder(tmp_path):
    """A run folder an earlier ``fimp simulate`` wrote (its timeseries.csv reads "old"), and the
    simulation module whose ``simulate`` a test replaces."""
    from fuzzimp.reports import rundir

    out = tmp_path / "run"
    with rundir.run_transaction(out, command="simulate") as stage:
        (stage / "timeseries.csv").write_text("old")
    return out, importlib.import_module("fuzzimp.design.simulation.simulate")


def test_an_interrupt_a_c_extension_turned_into_a_system_error_is_still_an_interrupt(tmp_path, monkeypatch, capsys):
    """SIGTERM landing inside CasADi's ``DM.__array__`` came back as ``SystemError`` (a traceback,
    exit 1): it is the interrupt, exit 143, and the folder the run claimed is named as left as it was."""
    from fuzzimp.errors import RunInterrupted

    out, simulation = _old_simulate_folder(tmp_path)

    def interrupted_inside_c(*args, **kwargs):
        try:
            raise RunInterrupted(signal.SIGTERM)
        except RunInterrupted as exc:
            raise SystemError("<built-in method __array__> returned a result with an exception set") from exc

    monkeypatch.setattr(simulation, "simulate", interrupted_inside_c)
    assert cli.main(["simulate", "--out", str(out), "--set", "scenario.duration=0.5"]) == 143
    err = capsys.readouterr().err
    assert f"interrupted (SIGTERM): {out}: left as it was" in err and "Traceback" not in err, err
    assert (out / "timeseries.csv").read_text() == "old"


def test_an_interrupt_swig_replaced_by_a_wrong_arguments_error_is_still_an_interrupt(tmp_path, monkeypatch, capsys):
    """SIGINT landing while SWIG's overload dispatch converts an argument (CasADi's
    ``Function.__call__``) is dropped, and the call fails with ``NotImplementedError("Wrong number
    or type of arguments ...")``, no interrupt in its chain (seen as a traceback and exit 1 in
    the stopped-verify test): it is the interrupt the CLI's handler raised, exit 130, the folder
    named as left as it was. An error without a signal stays an error."""
    out, simulation = _old_simulate_folder(tmp_path)

    def interrupted_inside_dispatch(*args, **kwargs):
        try:
            signal.raise_signal(signal.SIGINT)  # the CLI's handler raises here
        except KeyboardInterrupt:
            pass  # what the dispatch does with it
        raise NotImplementedError("Wrong number or type of arguments for function 'Function_call'.")

    monkeypatch.setattr(simulation, "simulate", interrupted_inside_dispatch)
    assert cli.main(["simulate", "--out", str(out), "--set", "scenario.duration=0.5"]) == 130
    err = capsys.readouterr().err
    assert f"interrupted (SIGINT): {out}: left as it was" in err and "Traceback" not in err, err
    assert (out / "timeseries.csv").read_text() == "old"

    def plain_failure(*args, **kwargs):
        raise NotImplementedError("a real error")

    monkeypatch.setattr(simulation, "simulate", plain_failure)  # the next run's: no signal came
    with pytest.raises(NotImplementedError, match="a real error"):
        cli.main(["simulate", "--out", str(out), "--set", "scenario.duration=0.5"])
    assert (out / "timeseries.csv").read_text() == "old"
