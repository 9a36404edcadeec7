"""Trade-off fronts (``fimp design --pareto``): the ε-constraint method, its files and its report.

One front is traced through the CLI on the quick problem (IAE against settling time, 3 points,
up to 3 worst-case rounds) and judged from the folder it wrote: the method's own definition
(anchor A least in A, anchor B least in B, every point within its ε, no point beaten on its own
problem), the independent simulator (tests/oracles.py) for the values, and the verification for
a point's design record. The repair of local optima is tested on made-up points.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import math
from importlib import resources
from types import SimpleNamespace

import numpy as np
import pytest

from fuzzimp.cli import main
from fuzzimp.design.model.loop import required_substeps
from fuzzimp.design.optimisation.pareto import (
    FrontPoint,
    _mark_dominated,
    _repair,
    fixed_counterpart,
    parse_goal_pair,
    trace_front,
)
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SpecError
from fuzzimp.reports.pareto import PARETO_FILE, read_pareto
from fuzzimp.reports.rundir import FIMP_FILES, manifest_problems
from fuzzimp.specs import load_spec
from fuzzimp.verify.checks import check_design_record
from tests.oracles import integral_of_absolute_error, oracle_torque

pytestmark = pytest.mark.slow  # the front's fixture: start it early

QUICK = str(resources.files("fuzzimp.specs") / "quick.toml")
ROUNDS = "design.max_rounds=3"
TOL = 1e-9


@pytest.fixture(scope="module")
def study(tmp_path_factory, worker_id):
    """The front, traced once for the session: under xdist the first worker to get here traces it
    into the session's shared temporary folder while the other waits on the lock (pytest-xdist's
    recipe for a session-wide fixture)."""
    shared = tmp_path_factory.getbasetemp() if worker_id == "master" else tmp_path_factory.getbasetemp().parent
    out = shared / "pareto-front"
    with open(shared / "pareto-front.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / PARETO_FILE).exists():
            code = main(["design", "--spec", QUICK, "--set", ROUNDS, "--pareto", "iae,settling_time",
                         "--pareto-points", "3", "--out", str(out)])
            assert code == 0
    return out, read_pareto(out)


def _points(record):
    (front,) = record["fronts"]  # a fixed-damping spec: one front
    return front["points"]


def test_front_folder_holds_the_study_and_every_points_design(study):
    out, record = study
    assert sorted(p.name for p in out.iterdir()) == ["front.csv", "manifest.json", "pareto.json", "points",
                                                      "report.html", "report.pdf"]
    assert {p.name for p in out.iterdir()} - {"manifest.json"} <= FIMP_FILES  # a later run may replace it
    assert manifest_problems(out) == []
    points = _points(record)
    assert [p["role"] for p in points] == ["anchor A", "ε", "anchor B"]
    assert record["objective"]["name"] == "iae" and record["constrained"]["name"] == "settling_time"
    for p in points:
        design = json.loads((out / p["design"]).read_text())
        assert design["parameters"] == p["parameters"] and design["feasible"] == p["feasible"]
    rows = (out / "front.csv").read_text().splitlines()
    assert len(rows) == 1 + len(points) and rows[0].startswith("law,point,role,epsilon_settling_time,worst_iae")


def test_front_obeys_the_epsilon_constraint_method(study):
    _, record = study
    points = _points(record)
    assert all(p["feasible"] for p in points)
    a, mid, b = points
    limits = load_spec(QUICK).goals
    # anchor A's problem is the loosest on B: nothing on the front has less A; anchor B least B
    assert all(a["objective_value"] <= p["objective_value"] * (1 + TOL) for p in points)
    assert all(b["constrained_value"] <= p["constrained_value"] * (1 + TOL) for p in points)
    # ε runs from anchor A's B down to anchor B's; each point within its ε and every limit
    assert mid["epsilon"] == pytest.approx((a["constrained_value"] + b["constrained_value"]) / 2, rel=1e-12)
    assert mid["constrained_value"] <= mid["epsilon"] * (1 + TOL)
    for p in points:
        assert p["objective_value"] <= limits.iae and p["constrained_value"] <= limits.settling_time
    # a real trade-off on this problem: the least settling costs IAE
    assert b["objective_value"] > a["objective_value"] * 1.05 and b["constrained_value"] < a["constrained_value"] * 0.95
    # no point is beaten on its own problem, and none is dominated
    for p in points:
        for q in points:
            if p["role"] == "anchor B":
                assert not q["constrained_value"] < p["constrained_value"] * (1 - TOL)
            else:
                assert not (q["constrained_value"] <= p["epsilon"] and q["objective_value"] < p["objective_value"] * (1 - TOL))
        assert not p["dominated"]


def test_front_values_agree_with_the_independent_simulator(study):
    """Every point's worst IAE is the largest of the independent simulator's IAE over its design's
    sample stiffnesses and its worst case (the quick problem has no tolerance box)."""
    out, record = study
    spec = load_spec(QUICK, [ROUNDS])
    h, T_d = spec.controller.sample_time, spec.scenario.desired_torque
    step = int(round(spec.scenario.step_time / h))
    for p in {p["design"]: p for p in _points(record)}.values():  # coincident points once
        design = json.loads((out / p["design"]).read_text())
        stiffness = {g["env_stiffness"] for g in design["goals"]} | {design["worst_case"]["env_stiffness"]}
        designed = apply_design(spec, p["parameters"])
        substeps = required_substeps(designed, max(stiffness))
        iae = [integral_of_absolute_error(oracle_torque(dataclasses.replace(designed, environment=dataclasses.replace(
            designed.environment, stiffness=k)), integrator="rk4", substeps=substeps), T_d, h, step) for k in stiffness]
        assert max(iae) == pytest.approx(p["objective_value"], rel=1e-7)


def test_a_point_of_the_front_signs_off_against_the_spec(study, tmp_path):
    out, record = study
    mid = _points(record)[1]
    code = main(["verify", "--spec", QUICK, "--design", str(out / mid["design"]), "--out", str(tmp_path / "v"),
                 "--set", "verify.grid_points=5"])
    verdict = json.loads((tmp_path / "v" / "verdict.json").read_text())
    check = next(c for c in verdict["checks"] if c["name"] == "design_feasible")
    assert check["passed"], check["reason"]
    assert code == 0


def test_report_shows_pareto_json_values_and_rerenders(study, tmp_path):
    import shutil

    out, record = study
    html = (out / "report.html").read_text()
    assert 'data-verdict="study"' in html and "TRADE-OFF STUDY" in html and 'id="fig-pareto_front"' in html
    for p in _points(record):
        assert f'data-objective="{json.dumps(p["objective_value"])}"' in html
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "report.html").unlink()
    assert main(["report", "--run", str(copy)]) == 0 and (copy / "report.html").read_text() == html
    # a point's design edited by hand: the folder is no longer the study's
    point = copy / _points(record)[1]["design"]
    original = point.read_bytes()
    point.write_bytes(original.replace(b'"feasible": true', b'"feasible": false'))
    assert main(["report", "--run", str(copy)]) == 2
    assert not (copy / "report.html").exists()
    point.write_bytes(original)
    (point.parent / "notes.txt").write_text("not the study's")
    assert main(["report", "--run", str(copy)]) == 2
    (point.parent / "notes.txt").unlink()
    assert main(["report", "--run", str(copy)]) == 0
    # a tampered study (manifest removed, so the file itself is judged): no report that looks valid
    (copy / "manifest.json").unlink()
    data = json.loads((copy / PARETO_FILE).read_text())
    data["fronts"][0]["points"][0]["objective_value"] = "0.01"
    (copy / PARETO_FILE).write_text(json.dumps(data))
    assert main(["report", "--run", str(copy)]) == 2
    assert not (copy / "report.html").exists() and not (copy / "report.pdf").exists()


@pytest.mark.parametrize("argv, field", [
    (["--pareto", "iae"], "--pareto"),
    (["--pareto", "iae,iae"], "--pareto"),
    (["--pareto", "iae,torque"], "--pareto"),
    (["--pareto", "iae,settling_time", "--pareto-points", "1"], "--pareto-points"),
    (["--pareto", "iae,settling_time", "--pareto-points", "26"], "--pareto-points"),
    (["--pareto-points", "4"], "--pareto-points"),
])
def test_bad_front_requests_exit_2_and_write_nothing(tmp_path, capsys, argv, field):
    out = tmp_path / "front"
    assert main(["design", "--spec", QUICK, "--out", str(out), *argv]) == 2
    assert field in capsys.readouterr().err
    assert not out.exists()


def test_goal_pairs_are_parsed_strictly():
    assert parse_goal_pair(" peak_torque ,iae") == ("peak_torque", "iae")
    with pytest.raises(SpecError, match="two different goals"):
        parse_goal_pair("iae,settling_time,peak_torque")
    with pytest.raises(SpecError, match="whole number"):
        trace_front(Spec(), "iae", "settling_time", True)


def test_fixed_counterpart_needs_a_damping_to_design():
    spec = load_spec(str(resources.files("fuzzimp.specs") / "fuzzy.toml"))
    fixed = fixed_counterpart(spec)
    assert not fixed.fuzzy.enabled and not any(n.startswith("fuzzy.") for n in fixed.design.variables)
    assert fixed.design.lower[0] == spec.design.lower[0] and fixed.motor == spec.motor
    d = spec.design
    keep = [k for k, n in enumerate(d.variables) if n != "impedance.damping"]
    without = dataclasses.replace(spec, design=dataclasses.replace(d, variables=tuple(d.variables[k] for k in keep),
                                  lower=tuple(d.lower[k] for k in keep), upper=tuple(d.upper[k] for k in keep)))
    with pytest.raises(SpecError, match="impedance.damping"):
        fixed_counterpart(without)


# --------------------------------------------------------------------------- local optima, on made-up points


def _fake(role, epsilon, a, b, feasible=True):
    design = SimpleNamespace(feasible=feasible, violated=(), name=f"{role}:{a}:{b}")
    return FrontPoint(role, epsilon, a, b, design, "Solve_Succeeded", problem=f"problem {role} {epsilon}")


def test_a_point_beaten_on_its_own_problem_is_solved_again_or_takes_the_better_design(monkeypatch):
    # IPOPT stopped anchor A at A = 1.0 while the ε point found A = 0.9 within anchor A's ε (= B's limit)
    points = [_fake("anchor A", 10.0, 1.0, 5.0), _fake("ε", 4.0, 0.9, 4.0), _fake("anchor B", 10.0, 2.0, 2.0)]
    calls = []

    def run(label, problem, warm):  # the re-solve from the beating design ends worse than it
        calls.append((label, problem, warm.name))
        return SimpleNamespace(feasible=True, violated=(), name="again", stats=SimpleNamespace(status="ok"),
                               goals=(), worst_case=None)

    worse = {"iae": 0.95, "settling_time": 4.5}
    monkeypatch.setattr("fuzzimp.design.optimisation.pareto.worst_value", lambda design, name: worse[name])
    repaired = _repair(points, "iae", "settling_time", run)
    assert calls and calls[0][1] == "problem anchor A 10.0" and calls[0][2] == "ε:0.9:4.0"
    first = repaired[0]
    assert first.role == "anchor A" and first.epsilon == 10.0 and first.repaired
    assert first.objective_value == 0.9 and first.design.name == "ε:0.9:4.0"  # took the better design
    assert not any(p.dominated for p in repaired)


def test_dominated_points_are_flagged_and_infeasible_ones_never_dominate():
    points = _mark_dominated([_fake("anchor A", 10, 1.0, 5.0), _fake("ε", 4, 1.2, 5.0),
                              _fake("ε", 3, 0.5, 1.0, feasible=False), _fake("anchor B", 10, 2.0, 2.0)])
    assert [p.dominated for p in points] == [False, True, False, False]
    assert math.isfinite(points[1].objective_value) and np.isclose(points[1].constrained_value, 5.0)


def test_looser_goal_limits_make_a_design_someone_elses():
    spec = load_spec(QUICK)
    record = {"parameters": {}, "feasible": True, "violated": []}
    from fuzzimp.design.spec import spec_to_mapping

    def problems(design_spec):
        record["spec"] = spec_to_mapping(design_spec)
        return check_design_record(spec, record).evidence["problems"]

    tighter = dataclasses.replace(spec, goals=dataclasses.replace(spec.goals, settling_time=1.2, iae_weight=0.0,
                                                                  settling_weight=1.0))
    looser = dataclasses.replace(spec, goals=dataclasses.replace(spec.goals, iae=0.08))
    assert problems(tighter) == []
    assert problems(looser) == ["the verified spec differs from the design's in goals.iae"]


def test_a_two_law_study_with_infeasible_and_dominated_points_renders_each_mark(study, tmp_path):
    """The report of a fuzzy spec's study: two fronts, one with a dominated point, one whose only
    point is infeasible (fixed damping under exact stability, measured): each law gets its table and
    its marks, and the plot is drawn from pareto.json alone."""
    import copy

    from fuzzimp.reports.html import render_html
    from fuzzimp.reports.pareto import build_pareto_document

    _, record = study
    two = copy.deepcopy(record)
    fuzzy = copy.deepcopy(two["fronts"][0])
    fuzzy["law"] = "fuzzy"
    fuzzy["points"][1]["dominated"] = True
    fixed = two["fronts"][0]
    fixed["points"] = [dict(fixed["points"][0], feasible=False, violated=["inner_gain_margin"])]
    fixed["note"] = "no design meets every goal (anchor A: Solved_To_Acceptable_Level, violated inner_gain_margin)"
    two["fronts"] = [fuzzy, fixed]
    (tmp_path / PARETO_FILE).write_text(json.dumps(two))
    document = build_pareto_document(read_pareto(tmp_path))
    html = render_html(document)
    assert document.study and not document.signed_off and "1 of 4 designs feasible" not in document.verdict_detail
    assert "3 of 4 designs feasible" in document.verdict_detail
    assert 'id="front_fuzzy"' in html and 'id="front_fixed"' in html and "infeasible: inner_gain_margin" in html
    assert html.count(">dominated") == 1 and "no design meets every goal" in html  # the flags cell


def test_a_fixed_design_embedded_in_the_fuzzy_problem_is_the_same_loop():
    """B_min = B_max = B_t makes the fuzzy law that fixed damping: the embedded start of
    seed_from_fixed simulates to the fixed design's contact torque exactly."""
    from fuzzimp.design.optimisation.pareto import _embedded
    from fuzzimp.design.simulation.simulate import simulate
    from fuzzimp.reports.design_file import read_design

    params = read_design(resources.files("fuzzimp.specs") / "default.design.json")["parameters"]
    fixed = apply_design(load_spec(None), params)
    problem = load_spec(str(resources.files("fuzzimp.specs") / "fuzzy.toml"))
    start = _embedded(SimpleNamespace(parameters=params), problem)
    assert start["fuzzy.damping_min"] == start["fuzzy.damping_max"] == params["impedance.damping"]
    fuzzy = apply_design(problem, start)
    assert fuzzy.fuzzy.enabled
    np.testing.assert_array_equal(simulate(fuzzy).torque, simulate(fixed).torque)


def test_a_fuzzy_point_the_fixed_front_beats_is_solved_again_from_it(monkeypatch):
    from fuzzimp.design.optimisation import pareto
    from fuzzimp.design.optimisation.pareto import Front, seed_from_fixed

    spec = load_spec(str(resources.files("fuzzimp.specs") / "fuzzy.toml"))
    fuzzy = [_fake("anchor A", 20.0, 0.030, 19.0), _fake("ε", 15.0, 0.034, 14.0), _fake("anchor B", 20.0, 0.040, 11.0)]
    fuzzy = [dataclasses.replace(p, problem=spec) for p in fuzzy]
    fixed_design = SimpleNamespace(feasible=True, violated=(), parameters={"impedance.damping": 0.44, "pid.kp": 140.0})
    fixed = [FrontPoint("ε", 15.0, 0.031, 14.5, fixed_design, "ok", problem="fixed problem")]
    starts = []

    def runner(law, progress, settings, finish):
        def run(label, problem, warm):
            starts.append(warm)
            return SimpleNamespace(feasible=True, violated=(), name="again", stats=SimpleNamespace(status="ok"))
        return run

    monkeypatch.setattr(pareto, "_runner", runner)
    monkeypatch.setattr(pareto, "worst_value", lambda design, name: {"iae": 0.0305, "settling_time": 14.2}[name])
    out = seed_from_fixed(Front("fuzzy", "iae", "settling_time", tuple(fuzzy), "", spec),
                          Front("fixed", "iae", "settling_time", tuple(fixed), "", spec))
    # only the ε point is beaten (the fixed point's B 14.5 <= its ε 15 and A 0.031 < 0.034)
    assert len(starts) == 1 and starts[0]["fuzzy.damping_min"] == starts[0]["fuzzy.damping_max"] == 0.44
    assert starts[0]["pid.kp"] == 140.0
    assert [p.objective_value for p in out.points] == [0.030, 0.0305, 0.040] and out.points[1].repaired
    # a re-solve that ends worse leaves the point as it was
    starts.clear()
    monkeypatch.setattr(pareto, "worst_value", lambda design, name: {"iae": 0.035, "settling_time": 14.0}[name])
    same = seed_from_fixed(Front("fuzzy", "iae", "settling_time", tuple(fuzzy), "", spec),
                           Front("fixed", "iae", "settling_time", tuple(fixed), "", spec))
    assert len(starts) == 1 and [p.objective_value for p in same.points] == [0.030, 0.034, 0.040]


def test_a_front_without_a_feasible_design_exits_1_and_says_why(tmp_path, capsys):
    """An IAE goal no design meets on the quick problem: anchor A is infeasible, the front is that
    one point, the study is written (it is the answer) and the command exits 1."""
    out = tmp_path / "front"
    code = main(["design", "--spec", QUICK, "--set", "goals.iae=0.009", "--pareto", "iae,settling_time",
                 "--out", str(out)])
    assert code == 1
    record = read_pareto(out)
    (front,) = record["fronts"]
    assert [p["role"] for p in front["points"]] == ["anchor A"] and not front["points"][0]["feasible"]
    assert front["note"].startswith("no design meets every goal") and "iae" in front["note"]
    assert (out / front["points"][0]["design"]).name == "design.infeasible.json"
    assert "no design meets every goal" in capsys.readouterr().out
