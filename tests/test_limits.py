"""Bounded cost: the runs that used to hang, run for many minutes or fill the memory now stop at
once with exit 2, naming the estimate, the spec keys behind it and how to raise the limit.

Each case's own numbers are re-derived here from the spec (R/L, samples, bytes), not read back
from the message's producer.
"""

from __future__ import annotations

import json
import time

import pytest

from fuzzimp import cli
from fuzzimp.errors import CostLimitError, SpecError
from fuzzimp.limits import DEFAULT, Limits, applied, charge, limits_from_options

PROMPT_S = 20.0  # imports and spec checks only: these runs must never reach their first rollout


def _refused(capsys, args: list[str]) -> str:
    started = time.monotonic()
    assert cli.main(args) == 2
    assert time.monotonic() - started < PROMPT_S
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


def test_a_huge_resistance_is_refused_instead_of_hanging(tmp_path, capsys):
    err = _refused(capsys, ["simulate", "--out", str(tmp_path / "s"), "--set", "motor.resistance=1e300"])
    # R/L = 1e300 / 0.5 = 2e300 rad/s; T_s|λ|/0.25 = 8e297 substeps
    assert "|λ| = 2e+300 rad/s" in err and "motor.resistance = 1e+300" in err and "8e+297 RK4 substeps" in err
    assert "--limit substeps=N" in err and not (tmp_path / "s").exists()


def test_a_tiny_inductance_is_refused_before_the_first_stage_and_the_limit_can_be_raised(tmp_path, capsys):
    err = _refused(capsys, ["verify", "--out", str(tmp_path / "v"), "--set", "motor.inductance=1e-6"])
    assert "motor.inductance = 1e-06" in err and "needs 4,000 RK4 substeps" in err and "limit is substeps = 1000" in err
    assert "eq. 22 bound" not in err  # no stage started
    # Raised substeps: the whole plan (41 sweep runs + 64 Monte Carlo draws + the worst-case search's
    # 288 corner starts (2^5 tolerance vertices at 9 stiffnesses across the range) and 6 goals x 3
    # starts x (12 rollouts + 2 judged runs), 10,000 samples, 4,000 substeps = 2.6e10 sample-substeps)
    # is over the default work limit, and is refused as such.
    err = _refused(capsys, ["verify", "--out", str(tmp_path / "v"), "--set", "motor.inductance=1e-6",
                            "--limit", "substeps=5000"])
    runs = 41 + 64 + 9 * 2**5 + 6 * 3 * (12 + 2)
    assert f"would roll out {runs * 10_000 * 4000:.3g} sample-substeps" in err and f"{runs} runs" in err
    assert "--limit work=N" in err and not (tmp_path / "v").exists()


def test_a_tiny_sample_time_is_refused_for_its_memory_before_any_work(tmp_path, capsys):
    err = _refused(capsys, ["verify", "--out", str(tmp_path / "v"), "--set", "controller.sample_time=1e-5"])
    gib = 12 * 64 * 1_000_000 * 8 / 2**30  # the Monte Carlo batch: 64 draws of 1e6 samples
    assert f"{gib:.3g} GiB of traces" in err and "--limit memory_gib=N" in err


@pytest.mark.parametrize(("option", "fragment"), [
    ("speed=3", "expected one of substeps, work, memory_gib"), ("work=-1", "a finite number > 0"),
    ("work=nan", "a finite number > 0"), ("memory_gib=lots", "expected a number"), ("work", "KEY=VALUE"),
    ("substeps=2.5", "a whole number"),
])
def test_bad_limits_are_named(tmp_path, capsys, option, fragment):
    assert fragment in _refused(capsys, ["simulate", "--out", str(tmp_path / "s"), "--limit", option])


def test_limits_never_change_a_result(tmp_path):
    """A limit decides whether a run may go; the verdict (and the spec hash) are the same."""
    small = ["--set", "verify.grid_points=3", "--set", "verify.monte_carlo_samples=2", "--set", "scenario.duration=5"]
    assert cli.main(["verify", "--out", str(tmp_path / "a"), *small]) == 1
    assert cli.main(["verify", "--out", str(tmp_path / "b"), *small, "--limit", "work=1e12",
                     "--limit", "substeps=50"]) == 1
    a, b = (json.loads((tmp_path / x / "verdict.json").read_text()) for x in "ab")
    assert a["provenance"]["spec_hash"] == b["provenance"]["spec_hash"]
    assert [(c["name"], c["value"], c["passed"]) for c in a["checks"]] == [(c["name"], c["value"], c["passed"])
                                                                          for c in b["checks"]]


def test_work_is_counted_across_the_batches_of_one_command_only():
    with applied(Limits(work=3e4)):
        charge(runs=2, samples=10_000, substeps=1, outputs=1)
        with pytest.raises(CostLimitError, match="after 2e\\+04 already rolled out"):
            charge(runs=2, samples=10_000, substeps=1, outputs=1)
    for _ in range(3):  # outside applied(): each batch on its own
        charge(runs=2, samples=10_000, substeps=1, outputs=1)
    assert limits_from_options([]) == DEFAULT
    with pytest.raises(SpecError, match="limits substeps"):
        Limits(substeps=0)


def test_work_counted_from_forked_processes_is_held_to_the_limit():
    from fuzzimp.limits import count_spent

    with applied(Limits(work=1e4)):
        count_spent(6e3)
        with pytest.raises(CostLimitError, match="rolled out 1.2e\\+04 sample-substeps, more than the limit work = 1e\\+04"):
            count_spent(6e3)
