"""`verify` end to end: verdict.json schema, junit.xml, exit codes 0 / 1 / 2."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

from fuzzimp import cli

QUICK = ["--set", "verify.grid_points=5", "--set", "verify.monte_carlo_samples=4", "--set", "scenario.duration=5"]
PASSING = QUICK + [
    "--set", "scenario.duration=10", "--set", "environment.stiffness_range=[10.0, 10.0]", "--set", "impedance.damping=0.5",
    "--set", "goals.max_overshoot_pct=1000", "--set", "goals.peak_torque=1", "--set", "goals.settling_time=100",
    "--set", "goals.steady_state_error=1", "--set", "goals.iae=10",
]


@pytest.fixture(scope="module")
def failing_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("verify") / "seed"
    code = cli.main(["verify", "--out", str(out), *QUICK])
    return code, out


def test_seed_parameters_fail_with_exit_1(failing_run):
    code, out = failing_run
    assert code == 1
    data = json.loads((out / "verdict.json").read_text())
    assert data["schema"] == "fimp.verdict/2"
    assert data["passed"] is False
    names = {c["name"]: c for c in data["checks"]}
    for required in ("eq22_stability_bound", "exact_spectral_radius", "stiffness_margin", "sweep_max_overshoot_pct",
                     "lmi_common_lyapunov", "monte_carlo", "inner_gain_margin", "inner_phase_margin"):
        assert required in names
    assert names["eq22_stability_bound"]["passed"] is False
    assert names["eq22_stability_bound"]["reason"]
    for c in data["checks"]:
        assert set(c) >= {"name", "passed", "value", "limit", "evidence"}
    assert len(data["provenance"]["spec_hash"]) == 64


def test_junit_has_one_testcase_per_check(failing_run):
    _, out = failing_run
    data = json.loads((out / "verdict.json").read_text())
    suite = ET.parse(out / "junit.xml").getroot()
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == [c["name"] for c in data["checks"]]
    failed = {c.get("name") for c in cases if c.find("failure") is not None}
    assert failed == {c["name"] for c in data["checks"] if not c["passed"]}
    assert suite.get("failures") == str(len(failed))


def test_a_passing_controller_exits_0(tmp_path, capsys):
    out = tmp_path / "ok"
    assert cli.main(["verify", "--out", str(out), *PASSING]) == 0
    data = json.loads((out / "verdict.json").read_text())
    assert data["passed"] is True and all(c["passed"] for c in data["checks"])
    assert "VERDICT: PASS" in capsys.readouterr().out


def test_bad_spec_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "bad"
    assert cli.main(["verify", "--out", str(out), "--set", "verify.grid_points=1"]) == 2
    assert "verify.grid_points" in capsys.readouterr().err
    assert not out.exists()


# A press that only looks settled: K_t = 0.04 and a slow PID zero at K_e = 1 leave the 10 s
# window's last-10 % mean at 4.9e-4 N m, while the force tends to 1.15e-3 N m (goal 1e-3).
LOOKS_SETTLED = QUICK + [
    "--set", "scenario.duration=10", "--set", "environment.stiffness_range=[1.0, 1.0]",
    "--set", "impedance.damping=1.5", "--set", "impedance.stiffness=0.04", "--set", "pid.ki=16",
    "--set", "goals.max_overshoot_pct=1000", "--set", "goals.peak_torque=1", "--set", "goals.settling_time=100",
    "--set", "goals.iae=10",
]


def test_a_press_that_only_looks_settled_in_its_window_fails(tmp_path, capsys):
    out = tmp_path / "unsettled"
    assert cli.main(["verify", "--out", str(out), *LOOKS_SETTLED]) == 1
    checks = {c["name"]: c for c in json.loads((out / "verdict.json").read_text())["checks"]}
    sse, settling = checks["sweep_steady_state_error"], checks["sweep_settling_time"]
    assert not sse.get("passed") and sse["value"] == pytest.approx(1.154e-3, rel=1e-3)
    assert abs(sse["evidence"]["window_end_error"][0]) < 0.5e-3  # the window's end looks fine
    assert not settling["passed"] and "never settles" in settling["reason"]
    assert "outside the ±2% band" in settling["reason"]


@pytest.mark.parametrize("tamper", ["flip", "single", "null"])
def test_report_refuses_a_tampered_or_incomplete_verdict(failing_run, tmp_path, tamper, capsys):
    import shutil

    _, out = failing_run
    folder = tmp_path / "run"
    shutil.copytree(out, folder)
    data = json.loads((folder / "verdict.json").read_text())
    if tamper == "flip":  # every check flipped to passed, failing values unchanged ("PASS 0.0923 <= 0.075")
        for check in data["checks"]:
            check["passed"] = True
    elif tamper == "single":
        data["checks"] = [dict(data["checks"][0], passed=True)]
    else:
        peak = next(c for c in data["checks"] if c["name"] == "sweep_peak_torque")
        peak["value"], peak["passed"] = None, True
        data["checks"] = [dict(c, passed=True) if c["name"] == "sweep_peak_torque" else c for c in data["checks"]]
    data["passed"] = all(c["passed"] for c in data["checks"])
    (folder / "verdict.json").write_text(json.dumps(data))
    (folder / "manifest.json").unlink()  # else the manifest refuses the edit before the audit sees it
    assert cli.main(["report", "--run", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "inconsistent" in err
    assert not (folder / "report.html").exists() and not (folder / "report.pdf").exists()


def test_verify_of_a_design_carries_that_design_into_its_folder(tmp_path):
    """The folder holds the design its verdict is about: the same bytes, recorded as carried."""
    from pathlib import Path

    from fuzzimp.reports.rundir import manifest_problems, read_manifest

    shipped = Path(__file__).resolve().parents[2] / "specs" / "default.design.json"
    design_folder = tmp_path / "des"
    design_folder.mkdir()
    (design_folder / "design.json").write_bytes(shipped.read_bytes())
    out = tmp_path / "ver"
    assert cli.main(["verify", "--design", str(design_folder), "--out", str(out), *QUICK]) in (0, 1)
    assert (out / "design.json").read_bytes() == shipped.read_bytes()
    manifest = read_manifest(out)
    assert manifest["files"]["design.json"]["carried_from"] == str(design_folder / "design.json")
    assert manifest_problems(out) == []
