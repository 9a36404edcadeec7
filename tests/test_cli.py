"""cli.main in-process: exit codes, messages, files written."""

from __future__ import annotations

import csv
import json

import pytest

from fuzzimp import cli
from fuzzimp.errors import SpecError


def test_model_prints_transfer_functions(capsys):
    assert cli.main(["model"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["speed_tf"]["num"] == pytest.approx([0.01])
    assert data["speed_tf"]["den"] == pytest.approx([0.005, 0.06, 0.1001])
    assert data["position_tf"]["den"] == pytest.approx([0.005, 0.06, 0.1001, 0.0])


def test_model_honours_overrides(capsys):
    assert cli.main(["model", "--set", "transmission.pwm_gain=2"]) == 0
    assert json.loads(capsys.readouterr().out)["speed_tf"]["num"] == pytest.approx([0.02])


def test_simulate_writes_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["simulate", "--out", str(out), "--set", "scenario.duration=4"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"timeseries.csv", "metrics.json", "position.png", "speed.png", "torque.png"} <= names
    with open(out / "timeseries.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4000
    assert {"time", "position", "speed", "torque"} <= set(rows[0])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["metrics"]["peak_torque"] == pytest.approx(max(float(r["torque"]) for r in rows), rel=1e-9)
    assert "peak torque" in capsys.readouterr().out
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # staging removed


def test_simulate_linear_units_with_screw_lead(tmp_path):
    out = tmp_path / "lin"
    assert cli.main(["simulate", "--out", str(out), "--set", "scenario.duration=3",
                     "--set", "transmission.screw_lead=0.001"]) == 0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "linear_force_N" in header and "linear_position_m" in header


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--set", "motor.inertia=-1"], "motor.inertia = -1.0"),
        (["--set", "motor.inertia=nan"], "finite"),
        (["--set", "motor.mass=1"], "unknown key"),
        (["--set", "motor.inertia=\"x\""], "a number"),
        (["--set", "environment.stiffness_range=[100,1]"], "min <= max"),
        (["--set", "bogus"], "section.key=value"),
        (["--spec", "/nonexistent/spec.toml"], "readable UTF-8 TOML file (no such file)"),
    ],
)
def test_bad_input_exits_2_with_a_named_message(tmp_path, capsys, args, fragment):
    out = tmp_path / "never"
    assert cli.main(["simulate", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err
    assert "Traceback" not in err
    assert not out.exists()


def test_malformed_toml_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[motor\ninertia = 1\n")
    assert cli.main(["model", "--spec", str(bad)]) == 2
    assert "valid TOML" in capsys.readouterr().err


def test_spec_file_is_used(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text("[motor]\ntorque_constant = 0.02\nemf_constant = 0.02\n")
    assert cli.main(["model", "--spec", str(spec)]) == 0
    assert json.loads(capsys.readouterr().out)["speed_tf"]["num"] == pytest.approx([0.02])


def test_a_spec_file_whose_name_holds_an_equals_sign_is_read_as_a_file(tmp_path, capsys, monkeypatch):
    """`--spec k=1.toml` names a file; it was parsed as the TOML text `k=1.toml`."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "k=1.toml").write_text("[motor]\ntorque_constant = 0.02\nemf_constant = 0.02\n")
    assert cli.main(["model", "--spec", "k=1.toml"]) == 0
    assert json.loads(capsys.readouterr().out)["speed_tf"]["num"] == pytest.approx([0.02])
    from fuzzimp.specs import load_spec

    assert load_spec("k=1.toml").motor.torque_constant == 0.02  # the library: a str naming a file is a file
    assert load_spec(text="[motor]\ntorque_constant = 0.03\nemf_constant = 0.03").motor.torque_constant == 0.03
    with pytest.raises(SpecError, match=r"spec = .*line breaks.*load_spec\(text=\.\.\.\)"):
        load_spec("[motor]\ntorque_constant = 0.03")  # TOML text only by keyword: a str is a path
    with pytest.raises(SpecError, match="spec = 'torque=3' .*no such file"):
        load_spec("torque=3")
    assert cli.main(["model", "--spec", "pid.kp=1"]) == 2  # no such file: never TOML text on the command line
    assert "--spec = 'pid.kp=1' is invalid: expected a readable UTF-8 TOML file" in capsys.readouterr().err


def test_unknown_command_exits_2(capsys):
    assert cli.main(["frobnicate"]) == 2


def test_simulate_with_fuzzy_damping_plots_b_of_k(tmp_path, capsys):
    out = tmp_path / "fz"
    assert cli.main(["simulate", "--out", str(out), "--set", "scenario.duration=4", "--set", "fuzzy.enabled=true"]) == 0
    assert (out / "damping.png").stat().st_size > 5_000
    plain = tmp_path / "plain"
    assert cli.main(["simulate", "--out", str(plain), "--set", "scenario.duration=4"]) == 0
    assert not (plain / "damping.png").exists()
