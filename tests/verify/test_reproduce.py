"""``fimp verify --reproduce``: a recorded verification recomputed from its own spec and design.

An honest folder reproduces (exit 0); a consistent forgery the audit and the manifest cannot see
(a search's value lowered under its limit, a failing check set passing with ``passed`` recomputed,
a witness edited, each folder re-written with a fresh manifest as a forger would) is caught by the
recomputation, which names the field (exit 1).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from fuzzimp import cli
from fuzzimp.reports.rundir import MANIFEST, manifest_problems, run_transaction

SMALL = ["--set", "verify.grid_points=3", "--set", "verify.monte_carlo_samples=2", "--set", "scenario.duration=3",
         "--set", "verify.box_certificate=false", "--set", "environment.stiffness_range=[1.0, 30.0]",
         "--set", "verify.search_starts=1", "--set", "uncertainty.damping=0", "--set", "uncertainty.resistance=0",
         "--set", "uncertainty.torque_constant=0"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """A real verification of the seed's parameters (it fails checks: overshoot, eq. 22, ...)."""
    folder = tmp_path_factory.mktemp("reproduce") / "run"
    assert cli.main(["verify", "--out", str(folder), *SMALL]) == 1
    return folder


def _forged(recorded: Path, target: Path, edit) -> Path:
    """The folder re-written whole with an edited verdict and a manifest hashing what it now holds."""
    with run_transaction(target, command="verify") as stage:
        for item in recorded.iterdir():
            if item.name != MANIFEST:
                shutil.copy2(item, stage / item.name)
        verdict = json.loads((stage / "verdict.json").read_text())
        edit(verdict)
        verdict["passed"] = all(c["passed"] for c in verdict["checks"])
        (stage / "verdict.json").write_text(json.dumps(verdict))
    assert manifest_problems(target) == []  # the hashes hold: only recomputation can tell
    return target


def _check(verdict: dict, name: str) -> dict:
    return next(c for c in verdict["checks"] if c["name"] == name)


def test_an_honest_folder_reproduces(recorded, capsys):
    assert cli.main(["verify", "--reproduce", str(recorded)]) == 0
    assert "REPRODUCED:" in capsys.readouterr().out


def _lower_search(verdict: dict) -> None:  # the search "found" a worst inside the limit
    check = _check(verdict, "search_max_overshoot_pct")
    check.update(value=0.5 * check["limit"], passed=True, reason="")


def _flip(verdict: dict) -> None:
    check = _check(verdict, "sweep_max_overshoot_pct")
    check.update(value=0.9 * check["limit"], passed=True, reason="")


def _witness(verdict: dict) -> None:
    _check(verdict, "search_peak_torque")["worst_case"] = "K_e=2, nominal plant"


def test_a_consistent_forgery_is_caught_by_recomputation(recorded, tmp_path, capsys):
    """Three forgeries in one folder (one recomputation): each is named for its own field."""
    forged = _forged(recorded, tmp_path / "forged", lambda v: (_lower_search(v), _flip(v), _witness(v)))
    assert cli.main(["report", "--run", str(forged)]) == 0  # the audit and the manifest cannot see it
    capsys.readouterr()
    assert cli.main(["verify", "--reproduce", str(forged)]) == 1
    out = capsys.readouterr().out
    assert "NOT REPRODUCED" in out
    for named in ("search_max_overshoot_pct.passed: recorded true, recomputed false",
                  "sweep_max_overshoot_pct.value: recorded", "sweep_max_overshoot_pct.passed: recorded true",
                  "search_peak_torque.worst_case: recorded 'K_e=2, nominal plant'"):
        assert named in out, named


def test_where_the_folder_was_computed_is_not_part_of_what_it_reproduces(recorded, tmp_path, capsys):
    """A folder from a machine with a cluster (its spec names a scheduler this machine cannot use,
    or more local workers than it has) reproduces here, in this process: compute.scheduler is
    where a run goes, not what it computes (it is not in the spec hash)."""
    def elsewhere(verdict: dict) -> None:
        verdict["provenance"]["spec"]["compute"]["scheduler"] = "local:9999"

    forged = _forged(recorded, tmp_path / "cluster", elsewhere)
    capsys.readouterr()
    assert cli.main(["verify", "--reproduce", str(forged)]) == 0
    assert "REPRODUCED:" in capsys.readouterr().out


def test_reproduce_takes_the_folders_own_spec_only(recorded, capsys):
    assert cli.main(["verify", "--reproduce", str(recorded), "--set", "pid.kp=1"]) == 2
    assert "--reproduce" in capsys.readouterr().err


def test_a_verdict_is_the_same_from_an_empty_cache_and_beside_another_designs(tmp_path, monkeypatch):
    """The same spec verified with an empty cache (compiled loops and certificate cells), and again
    after another design's verification has filled it with hints on (the cells of a near loop over
    the same range and box): the two verdicts are the same, timings aside."""
    from fuzzimp.reports.reproduce import verdict_differences
    from fuzzimp.specs import load_spec
    from fuzzimp.verify import run as run_module
    from fuzzimp.verify import verify

    overrides = [o.split("=", 1)[0] + "=" + o.split("=", 1)[1] for o in SMALL[1::2]]
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path / "cache"))

    def verdict(*extra) -> dict:
        run_module._RANGE_CHECKS.clear()  # this process's memo of certificates: not a cache under test
        return json.loads(json.dumps(verify(load_spec(None, [*overrides, *extra])).verdict.to_dict()))

    empty = verdict()
    verdict("impedance.damping=0.11", "compute.certificate_hints=true")  # another design, leaving its cells
    verdict("compute.certificate_hints=true")  # and this loop's own, as a hinted run leaves them
    assert any((tmp_path / "cache").rglob("*.json"))
    beside = verdict()
    assert verdict_differences(empty, beside) == []
