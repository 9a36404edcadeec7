"""`design` and `verify --design` through cli.main (small problems; the optimiser has its own tests)."""

from __future__ import annotations

import json

from fuzzimp import cli

SMALL = ["--draft", "--set", "scenario.duration=4", "--set", "design.stiffness_samples=2",
         "--set", 'design.variables=["impedance.damping"]', "--set", "design.lower=[0.05]",
         "--set", "design.upper=[3.0]", "--set", 'design.stability="none"',
         "--set", "verify.grid_points=5"]
# The nominal plant only: the robust search over the tolerance box has its own tests.
NOMINAL = [arg for field in ("inertia", "damping", "torque_constant", "resistance", "inductance")
           for arg in ("--set", f"uncertainty.{field}=0")]
SMALL += NOMINAL
LOOSE = ["--set", "goals.max_overshoot_pct=500", "--set", "goals.peak_torque=1", "--set", "goals.settling_time=50",
         "--set", "goals.steady_state_error=1", "--set", "goals.iae=10", "--set", "goals.max_contact_loss=10"]


def test_design_writes_a_design_that_verify_accepts(tmp_path, capsys):
    out = tmp_path / "d"
    assert cli.main(["design", "--out", str(out), *SMALL, *LOOSE]) == 0
    data = json.loads((out / "design.json").read_text())
    assert data["feasible"] is True and "impedance.damping" in data["parameters"]
    assert "worst (samples)" in capsys.readouterr().out
    ver = tmp_path / "v"
    code = cli.main(["verify", "--out", str(ver), "--design", str(out / "design.json"), *LOOSE,
                     "--set", "scenario.duration=4", "--set", "verify.grid_points=5",
                     "--set", "verify.monte_carlo_samples=4"])
    verdict = json.loads((ver / "verdict.json").read_text())
    spec_b = verdict["provenance"]["spec"]["impedance"]["damping"]
    assert spec_b == data["parameters"]["impedance.damping"]  # the design's value was verified
    checks = {c["name"]: c for c in verdict["checks"]}
    # Verified over another tolerance box and with other search settings: still this design.
    assert checks["design_feasible"]["passed"]
    # Designed without eq. 22 (design.stability = "none"), the low damping fails it: exit 1.
    assert not checks["eq22_stability_bound"]["passed"] and checks["eq22_stability_bound"]["value"] < 0.2
    assert code == 1 and [n for n, c in checks.items() if not c["passed"]] == ["eq22_stability_bound"]


def test_infeasible_goals_exit_1_without_a_design_json(tmp_path, capsys):
    out = tmp_path / "inf"
    out.mkdir()
    (out / "design.json").write_text("{}")  # an earlier run's file must not survive beside this one
    assert cli.main(["design", "--out", str(out), *SMALL, "--set", "goals.max_overshoot_pct=0.01"]) == 1
    assert not (out / "design.json").exists()
    assert (out / "design.infeasible.json").exists()
    assert "INFEASIBLE" in capsys.readouterr().out


def test_verify_rejects_a_corrupt_design_file(tmp_path, capsys):
    bad = tmp_path / "design.json"
    bad.write_text("{oops")
    assert cli.main(["verify", "--out", str(tmp_path / "v"), "--design", str(bad)]) == 2
    assert "design.json" in capsys.readouterr().err


def test_a_design_failing_the_inner_margin_post_check_is_infeasible(tmp_path, capsys):
    out = tmp_path / "pm"
    code = cli.main(["design", "--out", str(out), *SMALL, *LOOSE, "--set", "verify.min_phase_margin_deg=89"])
    assert code == 1
    data = json.loads((out / "design.infeasible.json").read_text())
    assert data["feasible"] is False and "inner_phase_margin" in data["violated"]
    assert not (out / "design.json").exists()
    assert "inner_phase_margin FAILED" in capsys.readouterr().out
