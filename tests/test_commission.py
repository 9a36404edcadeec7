"""``fimp commission``: two logs of the machine to a signed-off controller in C (app/commissioning.py).

The logs are simulated independently of the toolkit (tests/log_oracles.py: the motor by matrix
exponentials or DOP853, the surface as an analytic spring-damper press), so the truth the proved
box must contain is known here and nowhere in the toolkit. The worked example (a whole design,
verification and export, about a minute) is an acceptance run; the stages that stop are fast.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tomllib

import pytest

from fuzzimp.cli import main
from fuzzimp.design.identify.box import BOX_FIELDS
from fuzzimp.design.spec import spec_from_mapping, spec_hash
from fuzzimp.specs import load_spec
from tests.log_oracles import COMMISSION_STIFFNESS, EXAMPLE_MOTOR, write_commission_logs, write_free_space_log

HARMONIC = "specs/examples/harmonic_drive.toml"
HD_LINK = (0.05, 0.2)


def _commission(tmp_path, free, contact, *args):
    out = tmp_path / "run"
    code = main(["commission", "--spec", HARMONIC, "--free-space", str(free), "--contact", str(contact),
                 "--out", str(out), *args])
    return code, out


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    write_free_space_log(folder / "harmonic_drive_log.csv", EXAMPLE_MOTOR, n=0.01, link=HD_LINK, dt=1e-4,
                         rows=1500, amplitude=3.0, hold=40, noise=5e-4, seed=7, digits=9)
    return write_commission_logs(folder)


def _stopped(out, stage):
    record = json.loads((out / "commission.json").read_text())
    assert record["signed_off"] is False and record["stopped"]["stage"] == stage, record
    names = {p.name for p in out.iterdir()}
    assert not names & {"verdict.json", "report.html", "report.pdf", "controller", "design.json"}, names
    return record


def test_a_log_the_model_does_not_fit_stops_at_the_motor_and_nothing_downstream_is_written(tmp_path, logs, capsys):
    """The drive applies each command one row late: the residual carries the command."""
    free = write_free_space_log(tmp_path / "late.csv", EXAMPLE_MOTOR, n=0.01, link=HD_LINK, dt=1e-4, rows=2500,
                                amplitude=3.0, hold=40, noise=5e-4, seed=6, delay=1)
    code, out = _commission(tmp_path, free, logs[1], "--set", "identify.multistart=1")
    assert code == 1
    record = _stopped(out, "identify motor")
    assert record["stopped"]["reason"].startswith("the model does not fit the free-space log")
    assert "NOT SIGNED OFF: stopped at identify motor" in capsys.readouterr().err
    identified = json.loads((out / "identify.json").read_text())
    assert identified["free_space"]["free_space"]["model_fits"] is False and identified["contact"] is None
    # a run stopped at its first stage still records the spec it started from, not the fit's
    start = load_spec(HARMONIC, ["identify.multistart=1"])
    assert identified["start_spec"]["hash"] == identified["free_space"]["spec"]["hash"] == spec_hash(start)
    assert (out / "logs" / "free_space.csv").read_bytes() == free.read_bytes()


def test_an_implausible_damping_stops_the_run_rather_than_design_for_it(tmp_path, logs):
    """0.4 N m of Coulomb friction the fit is told not to look for: b_m comes out 6 times the
    datasheet's, which a design would take for damping the real axis does not have."""
    free = write_free_space_log(tmp_path / "f.csv", EXAMPLE_MOTOR, n=0.01, link=HD_LINK, dt=1e-4, rows=2500,
                                amplitude=3.0, hold=40, noise=5e-4, seed=11, coulomb=(0.4, 0.01))
    code, out = _commission(tmp_path, free, logs[1], "--set", 'identify.friction="fixed"')
    assert code == 1
    reason = _stopped(out, "identify motor")["stopped"]["reason"]
    assert "motor.damping" in reason and "implausible" in reason and "Coulomb friction" in reason


def test_a_box_the_log_cannot_support_stops_and_names_the_signal_to_log(tmp_path, logs):
    """Position alone: J, b, K_T, R and L reach it through three coefficients only."""
    free = write_free_space_log(tmp_path / "p.csv", EXAMPLE_MOTOR, n=0.01, link=HD_LINK, dt=1e-4, rows=1000,
                                amplitude=3.0, hold=40, noise=5e-4, seed=3, signals=("position",))
    code, out = _commission(tmp_path, free, logs[1], "--set", 'identify.friction="fixed"',
                            "--set", "identify.multistart=1")
    assert code == 1
    reason = _stopped(out, "identify motor")["stopped"]["reason"]
    assert reason.startswith("no [uncertainty] box from the fit") and "log the motor current too" in reason
    # every name a commission writes is a run's (reports/rundir.py): its folder is replaced even without
    # the manifest that lists them, and a stranger's file in it is still refused
    (out / "manifest.json").unlink()
    assert _commission(tmp_path, free, logs[1], "--set", 'identify.friction="fixed"',
                       "--set", "identify.multistart=1")[0] == 1
    (out / "logs" / "notes.txt").write_text("mine")
    assert _commission(tmp_path, free, logs[1])[0] == 2 and (out / "logs" / "notes.txt").exists()


@pytest.mark.parametrize("args, expected", [
    (["--rounds", "0"], "--rounds = 0 is invalid"),
    (["--set", "identify.confidence_sigma=20"], "identify.confidence_sigma = 20"),
])
def test_bad_arguments_exit_2_and_write_nothing(tmp_path, logs, capsys, args, expected):
    code, out = _commission(tmp_path, *logs, *args)
    assert code == 2 and expected in capsys.readouterr().err
    assert not out.exists()


def test_an_unreadable_log_exits_2_and_leaves_an_earlier_run_as_it_was(tmp_path, logs, capsys):
    out = tmp_path / "run"
    out.mkdir()
    code, _ = _commission(tmp_path, logs[0], tmp_path / "missing.csv")
    err = capsys.readouterr().err
    assert code == 2 and "--contact = " in err and "missing.csv" in err and "a readable CSV log file" in err
    assert list(out.iterdir()) == []


@pytest.mark.acceptance
def test_goals_no_design_meets_stop_at_the_design_with_its_record_and_no_verdict(tmp_path, logs):
    """An overshoot limit of 1 % on the example axis: one round, infeasible, stopped there."""
    code, out = _commission(tmp_path, *logs, "--rounds", "1", "--set", "goals.max_overshoot_pct=1.0")
    assert code == 1
    names = {p.name for p in out.iterdir()}
    assert "design.infeasible.json" in names and not names & {"verdict.json", "report.html", "controller"}
    record = json.loads((out / "commission.json").read_text())
    assert record["stopped"]["stage"] == "design" and record["design_rounds_budget"] == 1
    assert record["stopped"]["reason"].startswith("the design is infeasible within 1 round on the identified box")
    assert "max_overshoot_pct" in record["stopped"]["reason"]


@pytest.mark.acceptance
def test_the_worked_example_signs_off_a_box_that_holds_the_true_axis(tmp_path, logs, capsys):
    """The harmonic-drive joint's two logs (docs/identify.md, "Commissioning"): exit 0, one folder
    with the report, the identification, the design, the verdict and the C sources; the proved
    box holds the simulated motor's true parameters and the range the true surfaces; the folder
    re-derives (the certificate checker and the reproduction)."""
    code, out = _commission(tmp_path, *logs)
    printed = capsys.readouterr().out
    assert code == 0, printed
    names = {p.name for p in out.iterdir()}
    assert {"report.html", "report.pdf", "identify.json", "identified.toml", "design.json", "verdict.json",
            "commission.json", "controller", "logs"} <= names
    assert sorted(p.name for p in (out / "controller").iterdir()) == ["fimp_controller.c", "fimp_controller.h",
                                                                      "fimp_core.c", "fimp_core.h"]
    verdict = json.loads((out / "verdict.json").read_text())
    assert verdict["passed"] is True
    spec = spec_from_mapping(verdict["provenance"]["spec"])  # the identified spec with the design applied
    identified = spec_from_mapping(tomllib.loads((out / "identified.toml").read_text()))
    design = json.loads((out / "design.json").read_text())
    assert design["spec_hash"] == spec_hash(identified) and design["feasible"] is True
    assert spec.motor == identified.motor and spec.uncertainty == identified.uncertainty
    assert spec.environment == identified.environment
    assert spec.verify.box_certificate is True
    box = next(c for c in verdict["checks"] if c["name"] == "lmi_range_certificate")
    assert box["passed"] and box["value"] == 0.0
    for field, truth in zip(BOX_FIELDS, EXAMPLE_MOTOR):
        value, tol = getattr(spec.motor, field), getattr(spec.uncertainty, field)
        assert value * (1 - tol) <= truth <= value * (1 + tol), (field, value, tol, truth)
    lo, hi = spec.environment.stiffness_range
    assert lo <= min(COMMISSION_STIFFNESS) and max(COMMISSION_STIFFNESS) <= hi
    record = json.loads((out / "commission.json").read_text())
    assert record["signed_off"] is True and [s["status"] for s in record["stages"]] == ["done"] * 5
    html = (out / "report.html").read_text()
    assert "Identification: from the machine" in html and 'id="identified_parameters"' in html
    assert main(["certificate", "check", str(out)]) == 0
    assert main(["verify", "--reproduce", str(out)]) == 0
    assert "its identification re-derived from its own logs" in capsys.readouterr().out
    _forgeries_are_refused(out, tmp_path, capsys)


def _rehashed(folder, *names):
    """The manifest re-written to hash ``names`` as they now are (a consistent forgery)."""
    manifest = json.loads((folder / "manifest.json").read_text())
    for name in names:
        data = (folder / name).read_bytes()
        manifest["files"][name] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")


def _forgeries_are_refused(out, tmp_path, capsys):
    """The identification re-derives from the folder's own logs and start spec: a log edited, or
    the box widened in identify.json and identified.toml together, each with the manifest
    re-hashed, is refused by the reproduction."""
    log = tmp_path / "forged-log"
    shutil.copytree(out, log)
    lines = (log / "logs" / "free_space.csv").read_text().splitlines()
    cells = lines[700].split(",")
    cells[-1] = repr(float(cells[-1]) * 1.5)
    lines[700] = ",".join(cells)
    (log / "logs" / "free_space.csv").write_text("\n".join(lines) + "\n")
    _rehashed(log, "logs/free_space.csv")
    assert main(["verify", "--reproduce", str(log)]) == 1
    assert "identification.free_space" in capsys.readouterr().out
    box = tmp_path / "forged-box"
    shutil.copytree(out, box)
    data = json.loads((box / "identify.json").read_text())
    row = next(r for r in data["free_space"]["free_space"]["uncertainty_box"]["fields"] if r["field"] == "damping")
    old = row["tolerance"]
    row["tolerance"] = 0.2
    (box / "identify.json").write_text(json.dumps(data, indent=2) + "\n")
    text = (box / "identified.toml").read_text()
    assert f"damping = {old!r}" in text
    (box / "identified.toml").write_text(text.replace(f"damping = {old!r}", "damping = 0.2"))
    _rehashed(box, "identify.json", "identified.toml")
    assert main(["verify", "--reproduce", str(box)]) == 1
    printed = capsys.readouterr().out
    assert "uncertainty_box.fields[1].tolerance: recorded 0.2" in printed and "identified.toml is not" in printed
    # the numpy checker, without re-running the fit: the box's arithmetic and the verified spec refuse it
    assert main(["certificate", "check", str(box)]) == 1
    assert "FAIL identify.json box damping" in capsys.readouterr().out
