"""The command delay estimated from a free-space log: its profile likelihood, against logs simulated apart.

The logs come from tests/log_oracles.py (exact matrix-exponential integration of a separately
derived motor-shaft balance), each command applied a known number of rows after the log records
it. The estimate must be that number, resolved from its neighbours, and carried into the
identified spec's ``controller.delay_samples`` in control samples; a search too short, or a log
that cannot tell delays apart, must say so and keep the spec's delay.
"""

from __future__ import annotations

import json
import tomllib

import pytest

from fuzzimp.cli import main
from fuzzimp.design.spec import spec_from_mapping
from tests.log_oracles import write_free_space_log

HARMONIC = "specs/examples/harmonic_drive.toml"
HD_LINK = (0.05, 0.2)
HD_TRUTH = (1.81e-5 * 1.08, 1.86e-5 * 0.85, 0.0404 * 1.04, 0.573 * 0.93, 0.301e-3 * 1.07)
NAMES = ("motor.inertia", "motor.damping", "motor.torque_constant", "motor.resistance", "motor.inductance")


def _run(tmp_path, log, *sets):
    out = tmp_path / "out"
    code = main(["identify", "--data", str(log), "--out", str(out), "--spec", HARMONIC,
                 "--set", "identify.multistart=1", *(x for s in sets for x in ("--set", s))])
    data = json.loads((out / "identify.json").read_text())
    spec = spec_from_mapping(tomllib.loads((out / "identified.toml").read_text()))
    return code, data, spec, out


def test_a_three_sample_delay_is_estimated_resolved_and_carried_into_the_controller(tmp_path):
    # logged at the control rate (1 kHz, the example's controller.sample_time): rows are samples
    log = write_free_space_log(tmp_path / "d.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-3, rows=1000,
                               amplitude=3.0, hold=7, noise=5e-4, seed=6, delay=3)
    code, data, spec, out = _run(tmp_path, log, "identify.command_delay_samples=2",
                                 "identify.max_command_delay_samples=4")
    assert code == 0
    test = data["free_space"]["delay_test"]
    assert test["estimate_rows"] == 3 and test["identified"] and test["confidence_set_rows"] == [3]
    assert test["searched_rows"] == [2, 4] and [p["delay"] for p in test["profile"]] == [2, 3, 4]
    likelihood = {p["delay"]: p["log_likelihood"] for p in test["profile"] if p["log_likelihood"] is not None}
    assert max(likelihood, key=likelihood.get) == 3 and {2, 3} <= set(likelihood)
    params = {p["name"]: p for p in data["free_space"]["parameters"]}
    for name, truth in zip(NAMES, HD_TRUTH):
        assert params[name]["identified"] and abs(params[name]["value"] / truth - 1) < 0.03, name
    assert spec.controller.delay_samples == 3 and spec.identify.command_delay_samples == 3
    assert spec.identify.max_command_delay_samples == 0  # identified.toml reproduces the fit without a search
    header = (out / "identified.toml").read_text()
    assert "controller.delay_samples = 3" in header and "3 rows" in header


@pytest.mark.acceptance  # four fits more (about 25 s): make acceptance
def test_a_delay_beyond_the_search_is_named_and_the_spec_delay_kept(tmp_path):
    log = write_free_space_log(tmp_path / "d.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-3, rows=1000,
                               amplitude=3.0, hold=7, noise=5e-4, seed=6, delay=5)
    code, data, spec, _ = _run(tmp_path, log, "identify.command_delay_samples=1", "identify.max_command_delay_samples=3")
    test = data["free_space"]["delay_test"]
    assert test["estimate_rows"] == 3 and not test["identified"]
    assert "the search's end" in test["reason"] and "max_command_delay_samples" in test["reason"]
    assert spec.controller.delay_samples == 1  # the example's own, kept
    assert test["controller_delay_samples"] is None


@pytest.mark.acceptance  # six fits of 2,500 rows: make acceptance
def test_a_log_at_ten_times_the_control_rate_gives_the_delay_in_control_samples(tmp_path):
    # 20 rows at 10 kHz = 2 ms = 2 samples at the example's 1 kHz controller
    log = write_free_space_log(tmp_path / "d.csv", HD_TRUTH, n=0.01, link=HD_LINK, dt=1e-4, rows=2500,
                               amplitude=3.0, hold=40, noise=5e-4, seed=2, delay=20)
    code, data, spec, _ = _run(tmp_path, log, "identify.command_delay_samples=18",
                               "identify.max_command_delay_samples=22")
    test = data["free_space"]["delay_test"]
    assert code == 0 and test["estimate_rows"] == 20 and test["identified"]
    assert abs(test["estimate_seconds"] - 2e-3) < 1e-9 and spec.controller.delay_samples == 2
