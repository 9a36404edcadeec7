"""design.json: round trip, NaN/inf as null, corrupt and missing files, infeasible designs."""

from __future__ import annotations

import dataclasses
import json
import math
from importlib import metadata

import pytest

from fuzzimp.errors import RunFolderError
from fuzzimp.design.optimisation.objective import GoalValue
from fuzzimp.design.optimisation.optimise import optimise
from fuzzimp.design.spec import spec_hash
from fuzzimp.reports.design_file import (
    DESIGN_FILE,
    DESIGN_SCHEMA,
    INFEASIBLE_DESIGN_FILE,
    TOOL_VERSION,
    read_design,
    write_design,
)
from tests.design.optimisation.test_optimise import fast_spec


@pytest.fixture(scope="module")
def found():
    spec = fast_spec()
    return spec, optimise(spec)


def test_round_trip_keeps_every_number(tmp_path, found):
    spec, design = found
    path = write_design(tmp_path, design, spec)
    assert path == tmp_path / DESIGN_FILE
    data = read_design(path)
    assert data["schema"] == DESIGN_SCHEMA and data["tool_version"] == TOOL_VERSION == metadata.version("fuzzimp")
    assert data["spec_hash"] == spec_hash(spec) and data["design_spec_hash"] == spec_hash(design.spec)
    assert data["feasible"] is True and data["violated"] == []
    assert data["parameters"] == dict(design.parameters)
    assert data["objective"] == design.objective and data["eq22_ratio"] == design.eq22_ratio
    assert len(data["goals"]) == len(design.goals)
    for entry, result in zip(data["goals"], design.goals):
        assert entry["env_stiffness"] == result.case.env_stiffness
        for g in result.goals:
            assert entry["goals"][g.goal] == {"value": g.value, "limit": g.limit, "margin": g.margin}
    solver = data["solver"]
    assert solver["status"] == design.stats.status and solver["iterations"] == design.stats.iterations
    assert solver["rounds"] == design.stats.rounds and solver["wall_time"] == design.stats.wall_time
    assert read_design(tmp_path) == data  # a folder finds its design.json


def test_file_restarts_the_design(tmp_path, found):
    spec, design = found
    record = read_design(write_design(tmp_path, design, spec))
    again = optimise(spec, warm_start=record)
    assert again.stats.iterations < design.stats.iterations
    for name, value in design.parameters.items():
        assert again.parameters[name] == pytest.approx(value, rel=0.05, abs=0.01)


def test_nan_and_inf_are_written_as_null(tmp_path, found):
    spec, design = found
    first = design.goals[0]
    goals = tuple(GoalValue(g.goal, math.inf, g.limit, -math.inf) if g.goal == "settling_time" else g
                  for g in first.goals)
    broken = dataclasses.replace(design, goals=(dataclasses.replace(first, goals=goals, contact_time=math.nan),)
                                 + design.goals[1:], feasible=False, violated=("settling_time",))
    path = write_design(tmp_path, broken, spec)
    assert path.name == INFEASIBLE_DESIGN_FILE and not (tmp_path / DESIGN_FILE).exists()
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    data = read_design(path, require_feasible=False)
    assert data["goals"][0]["goals"]["settling_time"] == {"value": None, "limit": spec.goals.settling_time,
                                                          "margin": None}
    assert data["goals"][0]["contact_time"] is None


def test_an_infeasible_design_is_refused_unless_asked_for(tmp_path, found):
    spec, design = found
    bad = dataclasses.replace(design, feasible=False, violated=("max_overshoot_pct",))
    path = write_design(tmp_path, bad, spec)
    with pytest.raises(RunFolderError, match="infeasible.*max_overshoot_pct"):
        read_design(path)
    assert read_design(path, require_feasible=False)["feasible"] is False


def test_missing_file_is_named(tmp_path):
    with pytest.raises(RunFolderError, match=str(tmp_path / DESIGN_FILE)):
        read_design(tmp_path)


@pytest.mark.parametrize("mutate, message", [
    (lambda d: "{not json", "not valid JSON"),
    (lambda d: json.dumps([1, 2]), "expected an object"),
    (lambda d: json.dumps({**d, "schema": "other/1"}), "schema"),
    (lambda d: json.dumps({**d, "spec_hash": "abc"}), "spec_hash"),
    (lambda d: json.dumps({**d, "feasible": "yes"}), "feasible"),
    (lambda d: json.dumps({**d, "parameters": {"pid.kp": "fast"}}), "parameters.pid.kp"),
    (lambda d: json.dumps({**d, "parameters": {}}), "parameters"),
    (lambda d: json.dumps({**d, "goals": [{"goals": {"iae": {"value": 1}}}]}), "goals\\[0\\].goals.iae"),
    (lambda d: json.dumps({**d, "solver": {**d["solver"], "iterations": 1.5}}), "solver.iterations"),
    (lambda d: json.dumps({k: v for k, v in d.items() if k != "worst_case"}), "worst_case"),
])
def test_corrupt_files_are_rejected_with_the_file_named(tmp_path, found, mutate, message):
    spec, design = found
    path = write_design(tmp_path, design, spec)
    data = json.loads(path.read_text())
    path.write_text(mutate(data))
    with pytest.raises(RunFolderError, match=message) as info:
        read_design(path)
    assert str(path) in str(info.value)
