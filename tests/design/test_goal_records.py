"""Every goal in one record (design.requirements.Goal): each consumer reads its piece there, and a
goal with a piece missing or unknown is an error when the registry is checked, never a fallback."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from fuzzimp.design.optimisation import adversarial, transcription
from fuzzimp.design.requirements import GOALS, METRICS, Goal, check_goal_table, goal
from fuzzimp.design.simulation.metrics import ForceMetrics
from fuzzimp.reports.design_section import _goal_header

RECORD = dict(name="iae", metric="iae", weight="iae_weight", unit="N m s", title="integral of absolute force error",
              label="IAE", column="IAE", whole_press=False, surrogate="iae", nlp_rows="iae")


def test_every_goal_names_a_metric_and_an_entry_of_each_consumers_table():
    fields = {f.name for f in dataclasses.fields(ForceMetrics)}
    assert all(g.metric in fields for g in GOALS)
    check_goal_table("surrogate", adversarial._SURROGATES, "the search")  # what each module does at import
    check_goal_table("nlp_rows", transcription._GOAL_ROWS, "the NLP")
    assert {adversarial.surrogate_of(g).value for g in GOALS} == {s.value for s in adversarial._SURROGATES.values()}


def test_the_records_hold_what_the_consumers_held_before():
    """The whole-press goals (verify.checks' list), the report's headers and the surrogates are the
    ones each consumer kept by name before the record."""
    assert [g.name for g in GOALS if g.whole_press] == [
        "max_overshoot_pct", "settling_time", "steady_state_error", "peak_torque", "max_contact_loss"]
    assert {g.name: _goal_header(g.name) for g in GOALS} == {
        "max_overshoot_pct": "overshoot [%]", "settling_time": "settling [s]",
        "steady_state_error": "steady-state error [N m]", "peak_torque": "peak torque [N m]",
        "iae": "IAE [N m s]", "max_contact_loss": "out of contact [s]"}
    assert {g.name: adversarial.surrogate_of(g).value.__name__ for g in GOALS} == {
        "max_overshoot_pct": "_overshoot_surrogate", "settling_time": "_settling_surrogate",
        "steady_state_error": "_steady_state_surrogate", "peak_torque": "_peak_surrogate",
        "iae": "_iae_surrogate", "max_contact_loss": "_contact_loss_surrogate"}
    assert {g.name: transcription._GOAL_ROWS[g.nlp_rows].__name__ for g in GOALS} == {
        "max_overshoot_pct": "_peak_rows", "settling_time": "_settling_rows",
        "steady_state_error": "_steady_state_rows", "peak_torque": "_peak_rows", "iae": "_iae_row",
        "max_contact_loss": "_contact_rows"}


def test_the_console_metrics_are_the_labels_and_units_fimp_simulate_prints():
    """METRICS, what a console prints of one run: the goals' metrics carry their goals' label and unit."""
    assert [(m.label, m.name, m.unit) for m in METRICS] == [
        ("contact at", "contact_time", "s"), ("peak torque", "peak_torque", "N m"),
        ("impact peak", "impact_peak", "N m"), ("overshoot", "overshoot_pct", "%"),
        ("settling time", "settling_time", "s"), ("steady-state error", "steady_state_error", "N m"),
        ("final torque", "final_torque", "N m"), ("IAE", "iae", "N m s")]
    by_metric = {g.metric: g for g in GOALS}
    for m in METRICS:
        if m.name in by_metric:
            assert (m.label, m.unit) == (by_metric[m.name].label, by_metric[m.name].unit)
    from fuzzimp.design.display import unit_of
    from fuzzimp.design.simulation.metrics import ForceMetrics

    for g in GOALS:  # a goal's unit is its metric's, as ForceMetrics writes it once
        assert g.unit == unit_of(ForceMetrics, g.metric), g.name


def test_a_goal_missing_a_piece_cannot_be_built():
    assert Goal(**RECORD) == goal("iae")
    without = {k: v for k, v in RECORD.items() if k != "surrogate"}
    with pytest.raises(TypeError, match="surrogate"):
        Goal(**without)
    for piece, bad in (("surrogate", ""), ("nlp_rows", None), ("label", ""), ("whole_press", "yes"),
                       ("name", "no_such_limit"), ("weight", "no_such_weight")):
        with pytest.raises(ValueError, match=piece):
            Goal(**(RECORD | {piece: bad}))


def test_a_registry_with_a_goal_missing_its_surrogate_is_an_error_when_checked():
    unsearched = dataclasses.replace(goal("iae"), name="max_contact_loss", weight="contact_loss_weight",
                                     surrogate="not_in_the_table")
    with pytest.raises(ImportError, match="max_contact_loss .*'not_in_the_table'"):
        check_goal_table("surrogate", adversarial._SURROGATES, "the search", (*GOALS[:-1], unsearched))
    with pytest.raises(ImportError, match="no goal names .*'contact_loss'"):  # an entry left without its goal
        check_goal_table("surrogate", adversarial._SURROGATES, "the search", GOALS[:-1])


def test_dispatch_on_an_unknown_surrogate_raises_instead_of_falling_back():
    """Before the record, the search treated any goal it did not know as settling time."""
    stray = dataclasses.replace(goal("iae"), surrogate="stray")
    with pytest.raises(KeyError, match="'stray' for the goal 'iae'"):
        adversarial.surrogate_of(stray)
    with pytest.raises(KeyError, match="'stray'"):
        adversarial._surrogate(stray, None, None, None, None)  # before it reads the loop or the window


def test_an_unknown_goal_name_is_a_key_error_naming_the_goals():
    with pytest.raises(KeyError, match="no_such_goal.*max_overshoot_pct"):
        goal("no_such_goal")
    assert _goal_header("no_such_goal") == "no_such_goal (unknown goal)"  # a design.json of another version


@pytest.mark.parametrize("module, change, message", [
    ("fuzzimp.design.optimisation.transcription", "nlp_rows='none'", "the design NLP"),
    ("fuzzimp.design.optimisation.adversarial", "surrogate='none'", "the worst-case search"),
], ids=["NLP rows", "surrogate"])
def test_a_goal_without_its_entry_stops_the_consumers_import(module, change, message):
    code = ("import dataclasses\n"
            "import fuzzimp.design.requirements as r\n"
            f"r.GOALS = r.GOALS[:-1] + (dataclasses.replace(r.GOALS[-1], {change}),)\n"
            f"import {module}\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode != 0
    assert "ImportError" in run.stderr and "max_contact_loss" in run.stderr and message in run.stderr
