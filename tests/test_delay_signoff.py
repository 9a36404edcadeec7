"""A loop with three samples of command delay, from the spec to C on the drive (acceptance).

``fimp signoff --set controller.delay_samples=3`` designs with the delay, verifies with it (the range
certificate over the tolerance box, the delay's states included), and the checker re-derives the
certificate with its own delayed loop; the exported C then replays the verified simulation bit for
bit. Beside it, the shipped default design (made without delay) verified with the same delay: what
the delay costs a design that ignored it.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess

import numpy as np
import pytest

from fuzzimp import cli
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.simulation.simulate import simulate
from fuzzimp.specs import load_spec
from tests.design.codegen.test_controller import CFLAGS, HARNESS, _inputs, replay

pytestmark = pytest.mark.acceptance
DELAY = "controller.delay_samples=3"


def _checks(folder):
    verdict = json.loads((folder / "verdict.json").read_text())
    return verdict, {c["name"]: c for c in verdict["checks"]}


def test_a_three_sample_delay_is_designed_verified_rederived_and_exported(tmp_path, capsys):
    run = tmp_path / "signoff"
    # three samples of delay need more IPOPT iterations than the default 300 (round 2 takes about 820)
    assert cli.main(["signoff", "--set", DELAY, "--set", "design.max_iterations=1500", "--out", str(run)]) == 0
    verdict, checks = _checks(run)
    assert verdict["passed"] and verdict["provenance"]["spec"]["controller"]["delay_samples"] == 3
    certificate = checks["lmi_range_certificate"]["evidence"]
    assert certificate["plant_box"] and {"command_delay_2", "command_delay_3"} <= set(certificate["states"])
    assert checks["delay_margin"]["passed"] and checks["delay_margin"]["evidence"]["own_delay"] == 3
    assert checks["delay_margin"]["evidence"]["largest_stable_delay"] >= 4
    assert cli.main(["certificate", "check", str(run)]) == 0
    assert "CERTIFICATE RE-VERIFIED" in capsys.readouterr().out

    out = tmp_path / "c"
    assert cli.main(["export", "--design", str(run / "design.json"), "--set", DELAY, "--out", str(out)]) == 0
    exe = tmp_path / "harness"
    cc = shutil.which("gcc") or shutil.which("cc")
    subprocess.run([cc, *CFLAGS, "-I", str(out), str(HARNESS), str(out / "fimp_core.c"), str(out / "fimp_controller.c"),
                    "-lm", "-o", str(exe)], check=True, capture_output=True)
    record = json.loads((run / "design.json").read_text())
    spec = apply_design(load_spec(None, [DELAY]), record["parameters"])
    r = simulate(dataclasses.replace(spec, scenario=dataclasses.replace(spec.scenario, duration=4.0)))
    got = replay(exe, _inputs(r), r.reference.start_engaged)
    assert np.array_equal(got[:, 0], r.command)  # bit for bit
    assert np.all(r.command[:3] == 0.0) and np.ptp(r.command) > 0.1


def test_the_design_made_without_the_delay_is_verified_with_it_and_the_verdict_says_what_fails(tmp_path):
    run = tmp_path / "v"
    code = cli.main(["verify", "--design", "specs/default.design.json", "--set", DELAY, "--out", str(run)])
    verdict, checks = _checks(run)
    assert code == 1 and not verdict["passed"]
    assert not checks["design_feasible"]["passed"]
    assert "controller.delay_samples" in checks["design_feasible"]["reason"]
    # the loop itself stays proved stable over the box with the delay: what fails is a goal, named
    assert checks["lmi_range_certificate"]["passed"] and checks["delay_margin"]["passed"]
    failed_goals = [name for name, c in checks.items() if not c["passed"] and name != "design_feasible"]
    assert failed_goals and all(name.startswith(("search_", "sweep_", "monte_carlo")) for name in failed_goals)
