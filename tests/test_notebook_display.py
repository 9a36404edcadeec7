"""The result objects in a notebook: short reprs, small escaped HTML, units, and the plot helpers.

The reprs are measured on the real objects of a quick default verification (its evidence runs
to hundreds of kilobytes) and a quick design; the plots are checked against the objects' own
arrays, not against pictures.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest

import fuzzimp
import fuzzimp.app
from fuzzimp.design.display import unit_of
from fuzzimp.design.optimisation.optimise import optimise
from fuzzimp.design.simulation.metrics import ForceMetrics, force_metrics
from fuzzimp.design.simulation.simulate import simulate, simulate_batch
from fuzzimp.design.spec import Environment, Goals, Motor, Spec, field_unit, spec_to_mapping
from fuzzimp.specs import load_spec
from fuzzimp.verify import verify
from fuzzimp.verify.run import VerificationRun
from fuzzimp.verify.verdict import Check, Verdict

from tests.design.optimisation.test_optimise import fast_spec

QUICK = ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5"]
MAX_REPR = 2000  # characters: a repr must stay readable whatever the evidence
SHORT_REPR = 1000  # what the reprs measure well under (the longest, a verdict's, ~850)
MAX_HTML = 20_000  # characters of a notebook table: small
SCRIPT = "<script>alert('x')</script>"


@pytest.fixture(scope="module")
def run() -> VerificationRun:
    return verify(load_spec(None, QUICK))


@pytest.fixture(scope="module")
def response():
    return simulate(load_spec(None, QUICK))


@pytest.fixture(scope="module")
def design():
    return optimise(fast_spec(max_rounds=1))


def _well_formed(text: str) -> ElementTree.Element:
    """The HTML parsed as XML (strict: every tag closed, every entity known), in one root."""
    return ElementTree.fromstring(f"<div>{text}</div>")


# --------------------------------------------------------------------------- reprs and HTML


@pytest.mark.slow
def test_reprs_of_the_real_verification_are_short_whatever_the_evidence(run, response, design):
    assert len(repr(run.verdict.to_dict())) > 100 * MAX_REPR  # the evidence the reprs leave out
    objects = [run, run.verdict, *run.verdict.checks, response, force_metrics(response), design]
    lengths = {type(obj).__name__ + (f" {obj.name}" if isinstance(obj, Check) else ""): len(repr(obj))
               for obj in objects}
    assert max(lengths.values()) < SHORT_REPR < MAX_REPR, lengths
    for obj in objects:
        assert len(obj._repr_html_()) < MAX_HTML, type(obj).__name__
        _well_formed(obj._repr_html_())


@pytest.mark.slow
def test_the_verdict_table_is_every_check_with_its_decision(run):
    verdict = run.verdict
    table = _well_formed(verdict._repr_html_())
    rows = [[cell.text or "" for cell in row] for row in table.iter("tr")][1:]
    assert len(rows) == len(verdict.checks)
    by_name = {row[0]: row for row in rows}
    for check in verdict.checks:
        name, status, value, comparison, limit, unit, margin, worst, _ = by_name[check.name]
        assert status.startswith("PASS" if check.passed else "FAIL")
        assert (value, comparison, unit, worst) == (check.value_text, check.comparison, check.unit, check.worst_case)
        assert float(limit) == pytest.approx(check.limit, rel=1e-5)
        if np.isfinite(check.value):  # the margin is on the passing side of the limit exactly when it passes
            assert float(margin.split()[0]) == pytest.approx(check.margin, rel=1e-3, abs=1e-12)
            assert (check.margin >= 0) == check.passed or check.lower_bound
    assert verdict.summary() in repr(verdict) and verdict.summary() in table.find("table/caption").text
    failing = [c.name for c in verdict.checks if not c.passed]
    assert [row[0] for row in rows][:len(failing)] == failing  # failing first
    assert all(name in repr(verdict) for name in failing)


@pytest.mark.slow
def test_a_verification_run_says_what_traces_it_holds(run):
    text = repr(run)
    assert run.verdict.summary() in text
    for name, value in run.traces.items():
        assert f"traces[{name!r}]" in text
        if isinstance(value, np.ndarray):
            assert f"array {value.shape}" in text
    html = run._repr_html_()
    assert run.verdict._repr_html_() in html


def test_html_escapes_names_and_reasons():
    check = Check.decide(SCRIPT, f"title {SCRIPT}", 2.0, 1.0, "<=", unit="<b>", worst_case=SCRIPT,
                         reason=f"because {SCRIPT} & more")
    verdict = Verdict((check,), {"spec_hash": SCRIPT})
    run = VerificationRun(verdict, {SCRIPT: np.zeros(3)})
    for html in (check._repr_html_(), verdict._repr_html_(), run._repr_html_()):
        assert "<script>" not in html and "<b>" not in html
        assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;" in html
        root = _well_formed(html)
        assert any(SCRIPT in (cell.text or "") for cell in root.iter("td"))  # shown, as text
        assert not list(root.iter("script"))


def test_check_repr_shows_the_decision_not_the_evidence():
    check = Check.decide("sweep_iae", "IAE", 0.02, 0.05, "<=", "N m s", "K_e = 1 N m/rad",
                         evidence={"values": np.arange(100_000.0)})
    text = repr(check)
    assert text.startswith("Check(sweep_iae: PASS, 0.02 <= 0.05 N m s, margin +0.03 N m s (+60 %)")
    assert "worst case K_e = 1 N m/rad" in text and "evidence: values" in text and len(text) < 200
    assert check.margin == pytest.approx(0.03)
    assert Check.decide("g", "g", 3.0, 2.0, ">=").margin == 1.0


def test_equality_and_fields_are_unchanged_by_the_reprs():
    assert [f.name for f in dataclasses.fields(Check)] == [
        "name", "title", "passed", "value", "limit", "unit", "comparison", "worst_case", "reason", "evidence",
        "lower_bound", "marginal"]
    a, b = Check.decide("x", "x", 1.0, 2.0, "<="), Check.decide("x", "x", 1.0, 2.0, "<=")
    assert a == b and Verdict((a,)) == Verdict((b,)) and VerificationRun(Verdict((a,))) == VerificationRun(Verdict((b,)))
    assert Motor() == Motor(inertia=0.01) and Motor() != Motor(inertia=0.02)
    assert spec_to_mapping(Spec())["motor"] == {"inertia": 0.01, "damping": 0.1, "emf_constant": 0.01,
                                                "torque_constant": 0.01, "resistance": 1.0, "inductance": 0.5}


# --------------------------------------------------------------------------- units


def test_spec_sections_show_their_units():
    assert repr(Motor()).startswith("Motor(inertia=0.01 kg m², damping=0.1 N m s/rad, emf_constant=0.01 V s/rad")
    assert "stiffness_range=(1.0, 100.0) N m/rad" in repr(Environment())
    assert "max_overshoot_pct=20.0 %" in repr(Goals()) and "iae=0.05 N m s" in repr(Goals())
    assert "kind='approach_and_press'" in repr(Spec().scenario)
    assert field_unit("pid.kd") == "command units s/rad" and field_unit("controller.sample_time") == "s"
    # every numeric field of the physical sections has a unit, except the named dimensionless ones
    dimensionless = {"transmission.speed_ratio"}
    for section in ("motor", "transmission", "loads", "impedance", "environment", "pid", "scenario"):
        for f in dataclasses.fields(getattr(Spec(), section)):
            if f.type in ("float", "tuple[float, float]") and f"{section}.{f.name}" not in dimensionless:
                assert field_unit(f"{section}.{f.name}"), f"{section}.{f.name}"


@pytest.mark.slow
def test_force_metrics_show_each_metric_with_its_unit(response):
    metrics = force_metrics(response)
    text = repr(metrics)
    assert f"env_stiffness={metrics.env_stiffness:.6g} N m/rad" in text
    assert f"overshoot_pct={metrics.overshoot_pct:.6g} %" in text and f"iae={metrics.iae:.6g} N m s" in text
    assert unit_of(ForceMetrics, "settling_time") == "s" and unit_of(ForceMetrics, "tail_status") == ""
    rows = {row[0].text: (row[1].text, row[2].text) for row in _well_formed(metrics._repr_html_()).iter("tr")
            if row[0].tag == "td"}
    assert rows["peak_torque"] == (f"{metrics.peak_torque:.6g}", "N m")


@pytest.mark.slow
def test_time_response_and_design_reprs(response, design):
    text = repr(response)
    assert "samples: 5000 at T_s = 0.001 s" in text and "K_e: 10 N m/rad" in text
    assert "fixed B = 0.1 N m s/rad" in text and "force_metrics(response)" in text
    html = response._repr_html_()
    assert "<table" in html and "force_metrics(response)" in html  # how to get the metrics, not them
    simulation = fuzzimp.app.Simulation(None, response, fuzzimp.force_metrics(response))
    assert "ForceMetrics" in simulation._repr_html_()  # fuzzimp.simulate's result shows them
    text = repr(design)
    for name, value in design.parameters.items():
        assert f"{name} = {float(value):.6g}" in text
    assert "impedance.damping = " in text and " N m s/rad" in text and design.stats.status in text
    assert ("feasible" if design.feasible else "INFEASIBLE") in text


# --------------------------------------------------------------------------- plots


def test_matplotlib_is_not_imported_by_the_package_nor_a_simulation():
    code = ("import sys, fuzzimp; from fuzzimp.design.simulation.simulate import simulate; "
            "from fuzzimp.specs import load_spec; r = simulate(load_spec(None, ['scenario.duration=1'])); "
            "repr(r); r._repr_html_(); print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip() == "False"


@pytest.fixture(scope="module")
def notebook():
    from fuzzimp.reports import notebook
    import matplotlib

    assert matplotlib.get_backend().lower() == "agg"
    yield notebook
    notebook.plt.close("all")


def test_plot_response_draws_the_response_arrays(notebook):
    batch = simulate_batch(load_spec(None, ["scenario.duration=2"]), [1.0, 30.0])
    for ax_given in (False, True):
        given = notebook.plt.subplots()[1] if ax_given else None
        ax = notebook.plot_response(batch, ax=given)
        assert given is None or ax is given
        lines = ax.get_lines()
        assert [line.get_label() for line in lines] == ["T_L (K_e = 1 N m/rad)", "T_L (K_e = 30 N m/rad)", "T_d"]
        for k in range(2):
            np.testing.assert_array_equal(lines[k].get_xdata(), batch.time)
            np.testing.assert_array_equal(lines[k].get_ydata(), batch.torque[k])
        np.testing.assert_array_equal(lines[2].get_ydata(), batch.reference.signals[3])  # T_d
        twin = next(other for other in ax.figure.axes if other is not ax and other.get_shared_x_axes().joined(ax, other))
        for k, line in enumerate(twin.get_lines()):
            np.testing.assert_array_equal(line.get_ydata(), batch.position[k])


@pytest.mark.slow
def test_plot_sweep_draws_the_runs_traces(notebook, run):
    given = notebook.plt.subplots()[1]
    for ax in (notebook.plot_sweep(run), notebook.plot_sweep(run, ax=given)):
        lines = ax.get_lines()
        grid, torque = run.traces["grid"], run.traces["torque"]
        assert len(lines) == grid.size + 1  # and T_d
        for k in range(grid.size):
            np.testing.assert_array_equal(lines[k].get_xdata(), run.traces["time"])
            np.testing.assert_array_equal(lines[k].get_ydata(), torque[k])
        desired = run.verdict.provenance["spec"]["scenario"]["desired_torque"]
        assert lines[-1].get_label() == "T_d" and set(lines[-1].get_ydata()) == {desired}
    assert ax is given


@pytest.mark.slow
def test_plot_worst_cases_draws_each_goals_worst_share_of_its_limit(notebook, run):
    from fuzzimp.design.requirements import GOALS

    # independently: each goal's largest value / limit over its sweep and search checks (every goal is "<=")
    expected = {}
    for goal in GOALS:
        checks = [c for c in run.verdict.checks if c.name in (f"sweep_{goal.name}", f"search_{goal.name}")]
        expected[goal.name] = max(c.value / c.limit for c in checks)
    given = notebook.plt.subplots()[1]
    for ax in (notebook.plot_worst_cases(run), notebook.plot_worst_cases(run.verdict, ax=given)):
        widths = [bar.get_width() for bar in ax.patches]
        labels = [t.get_text().split(" (")[0] for t in ax.get_yticklabels()]
        assert labels == [g.name for g in GOALS]
        np.testing.assert_allclose(widths, [expected[name] for name in labels], rtol=1e-12)
        colours = [bar.get_facecolor() for bar in ax.patches]
        failing = [expected[name] > 1.0 for name in labels]
        assert len({c for c, f in zip(colours, failing) if f}) <= 1 and any(failing) and not all(failing)
    assert ax is given
