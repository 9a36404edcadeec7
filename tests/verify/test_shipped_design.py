"""The shipped default design (specs/default.design.json) and the design_feasible check.

This is the project's CI stability check: the design `fimp design` found for the embedded
default spec must still pass every verification check on that spec. A change to the default
spec, the model or the checks that breaks it fails here, with the command to regenerate.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fuzzimp.design.simulation.metrics import SETTLING_BAND, force_metrics
from fuzzimp.design.optimisation.space import apply_design, design_values
from fuzzimp.design.simulation.simulate import simulate_batch
from fuzzimp.design.spec import Spec, spec_from_mapping, spec_hash
from fuzzimp.reports.design_file import read_design
from fuzzimp.verify import verify
from fuzzimp.verify.checks import check_design_record

SPECS = Path(__file__).resolve().parents[2] / "specs"
SHIPPED = SPECS / "default.design.json"
REGENERATE = "regenerate: fimp design --out /tmp/d && cp /tmp/d/design.json specs/default.design.json"
FUZZY_SPEC, FUZZY_DESIGN = SPECS / "fuzzy.toml", SPECS / "fuzzy.design.json"
REGENERATE_FUZZY = ("regenerate: fimp design --spec specs/fuzzy.toml --out /tmp/f && "
                    "cp /tmp/f/design.json specs/fuzzy.design.json")
WIDTHS_SPEC, WIDTHS_DESIGN = SPECS / "fuzzy_widths.toml", SPECS / "fuzzy_widths.design.json"
REGENERATE_WIDTHS = ("regenerate: fimp design --spec specs/fuzzy_widths.toml --out /tmp/w && "
                     "cp /tmp/w/design.json specs/fuzzy_widths.design.json")


@pytest.fixture(scope="module")
def record() -> dict:
    return read_design(SHIPPED)  # schema-validated, and refuses an infeasible design


def test_shipped_design_belongs_to_the_current_default_spec(record):
    spec = apply_design(Spec(), record["parameters"])
    assert record["spec_hash"] == spec_hash(Spec()), f"specs/default.toml changed since the design; {REGENERATE}"
    assert record["design_spec_hash"] == spec_hash(spec), REGENERATE


def test_shipped_design_passes_every_check_on_the_default_spec(record):
    spec = apply_design(Spec(), record["parameters"])
    verdict = verify(spec, design=record).verdict
    failing = [(c.name, c.reason) for c in verdict.checks if not c.passed]
    assert verdict.passed, f"the shipped design no longer verifies: {failing}; {REGENERATE}"
    names = {c.name for c in verdict.checks}
    assert {"design_feasible", "eq22_stability_bound", "exact_spectral_radius", "lmi_common_lyapunov",
            "monte_carlo", "sweep_max_overshoot_pct", "inner_phase_margin"} <= names
    # ... and the same checks fail the seed's own parameters on the same spec (a coarser grid and
    # fewer draws than the spec's: its eq. 22 and its overshoot fail at any)
    seed = dataclasses.replace(Spec(), verify=dataclasses.replace(Spec().verify, grid_points=5, monte_carlo_samples=4))
    failing = {c.name for c in verify(seed).verdict.checks if not c.passed}
    assert {"eq22_stability_bound", "sweep_max_overshoot_pct"} <= failing, failing


def test_design_feasible_check_fails_an_infeasible_or_foreign_design(record):
    spec = apply_design(Spec(), record["parameters"])
    assert check_design_record(spec, record).passed
    infeasible = copy.deepcopy(record)
    infeasible["feasible"], infeasible["violated"] = False, ["max_overshoot_pct"]
    bad = check_design_record(spec, infeasible)
    assert not bad.passed and "max_overshoot_pct" in bad.reason and bad.value == 1
    # The verified spec is not the design's: another damping than the record's.
    other = apply_design(spec, {"impedance.damping": record["parameters"]["impedance.damping"] * 1.01})
    foreign = check_design_record(other, record)
    assert not foreign.passed and "impedance.damping" in foreign.reason
    assert foreign.evidence["design_spec_hash_matches"] is False
    # A name the verified spec cannot carry (a width with the fuzzy law off) is a mismatch too.
    widths = copy.deepcopy(record)
    widths["parameters"]["fuzzy.widths[0]"] = 0.3
    assert not check_design_record(spec, widths).passed
    # A record without the spec it was found for cannot be tied to this one.
    anonymous = copy.deepcopy(record)
    del anonymous["spec"]
    assert not check_design_record(spec, anonymous).passed


def test_a_design_made_under_eq22_cannot_be_verified_without_it(record):
    """design.stability may differ between design and verification ([design] is the optimiser's),
    but not so that eq. 22 drops out of the checks of a design that was never made without it."""
    spec = apply_design(Spec(), record["parameters"])
    exact = dataclasses.replace(spec, design=dataclasses.replace(spec.design, stability="exact"))
    check = check_design_record(exact, record)
    assert not check.passed and 'design.stability = "eq22"' in check.reason and "drop eq. 22" in check.reason
    widths = read_design(WIDTHS_DESIGN)  # made under "exact": verifying it under "eq22" only adds a check
    base = spec_from_mapping(tomllib.loads(WIDTHS_SPEC.read_text()))
    stricter = apply_design(base, widths["parameters"])
    stricter = dataclasses.replace(stricter, design=dataclasses.replace(stricter.design, stability="eq22"))
    assert check_design_record(stricter, widths).passed


def test_design_feasible_names_every_difference_but_the_verified_ranges(record):
    spec = apply_design(Spec(), record["parameters"])
    goals = dataclasses.replace(spec, goals=dataclasses.replace(spec.goals, iae=0.04))
    check = check_design_record(goals, record)
    assert not check.passed and "goals.iae" in check.reason and check.value == 1
    # Verifying over a wider stiffness range, a wider tolerance box, a finer grid or another
    # optimiser setting is verifying the same design: allowed, recorded in the evidence.
    wider = dataclasses.replace(
        spec, environment=dataclasses.replace(spec.environment, stiffness_range=(0.5, 200.0)),
        uncertainty=dataclasses.replace(spec.uncertainty, inertia=0.1),
        verify=dataclasses.replace(spec.verify, grid_points=200),
        design=dataclasses.replace(spec.design, max_rounds=1))
    check = check_design_record(wider, record)
    assert check.passed, check.reason
    assert set(check.evidence["spec_differences"]) == {"environment.stiffness_range", "uncertainty.inertia",
                                                        "verify.grid_points", "design.max_rounds"}


def test_a_fuzzy_design_is_not_verified_as_a_fixed_damping_one():
    """specs/fuzzy.design.json applied to the default spec (fuzzy law off) is not the design the
    optimiser found: its numbers on a fixed-damping loop."""
    record = read_design(FUZZY_DESIGN)
    params = {k: v for k, v in record["parameters"].items() if not k.startswith("fuzzy.")}
    spec = apply_design(Spec(), params)
    check = check_design_record(spec, {**record, "parameters": params})
    assert not check.passed
    assert "the design is for fuzzy damping (continuous, matlab operators), the verified spec has fixed damping" \
        in check.reason
    assert "fuzzy.enabled" in check.reason


LONG_RUN = 100.0  # [s] the press simulated for ten times the designs' slowest time constant
LONG_STIFFNESS = (1.0, 3.16, 10.0, 31.6, 100.0)
LONG_RUN_RESIDUE = 1e-6  # of T_d: what is left of the slowest mode (τ ≈ 9.5 s) after 100 s


@pytest.mark.slow
@pytest.mark.parametrize("path", [SHIPPED, FUZZY_DESIGN], ids=["default", "fuzzy"])
def test_shipped_designs_meet_their_goals_over_a_100_s_press(path):
    """The done-when of the whole-press sign-off: 100 s simulations (no closed-form tail) meet the
    steady-state and settling goals, and verify's steady-state error does not understate them."""
    record = read_design(path)
    spec = spec_from_mapping(record["spec"])
    long_spec = dataclasses.replace(spec, scenario=dataclasses.replace(spec.scenario, duration=LONG_RUN))
    batch = simulate_batch(long_spec, LONG_STIFFNESS, tails=False)
    reported = simulate_batch(spec, LONG_STIFFNESS)
    T_d, g = spec.scenario.desired_torque, spec.goals
    band = SETTLING_BAND * T_d
    for k, stiffness in enumerate(LONG_STIFFNESS):
        t, torque = batch.time, batch.torque[k]
        final_error = torque[-1] - T_d
        assert abs(final_error) <= g.steady_state_error, f"K_e = {stiffness}"
        contact = t[np.argmax(batch.in_contact[k] > 0.5)]
        outside = np.flatnonzero(np.abs(torque - T_d) > band)
        assert t[outside[-1]] + (t[1] - t[0]) - contact <= g.settling_time, f"K_e = {stiffness}"
        # e^-10 of the slowest mode is left at 100 s: the limit and the long run agree to 1e-6 T_d
        verified = force_metrics(reported.run(k))
        assert abs(verified.steady_state_error) >= abs(final_error) - LONG_RUN_RESIDUE * T_d, f"K_e = {stiffness}"
        assert verified.steady_state_error == pytest.approx(final_error, abs=LONG_RUN_RESIDUE * T_d)


@pytest.mark.slow
@pytest.mark.acceptance
def test_shipped_fuzzy_design_passes_every_check_including_the_lmi_over_its_damping_range():
    """The seed's self-adjusting damping, designed (specs/fuzzy.toml) and signed off. The spec
    proves the whole tolerance box (about a minute): `make stability`, which CI runs after the
    suite, verifies the design as shipped; here the range certificate proves the nominal plant."""
    base = spec_from_mapping(tomllib.loads(FUZZY_SPEC.read_text()))
    record = read_design(FUZZY_DESIGN)
    assert record["spec_hash"] == spec_hash(base), f"specs/fuzzy.toml changed since the design; {REGENERATE_FUZZY}"
    spec = apply_design(base, record["parameters"])
    assert spec.fuzzy.enabled and spec.fuzzy.operators == "matlab"
    assert spec.fuzzy.damping_max > spec.fuzzy.damping_min  # B(k) really varies
    assert spec.verify.box_certificate
    spec = dataclasses.replace(spec, verify=dataclasses.replace(spec.verify, box_certificate=False))
    verdict = verify(spec, design=record).verdict
    failing = [(c.name, c.reason) for c in verdict.checks if not c.passed]
    assert verdict.passed, f"the shipped fuzzy design no longer verifies: {failing}; {REGENERATE_FUZZY}"
    lmi = verdict.check("lmi_common_lyapunov")
    # Every certified stiffness can be re-verified with numpy from verdict.json alone: P > 0 and
    # A_iᵀ P A_i − ρ² P < 0 at each damping vertex of that point, with the recorded margin.
    points = json.loads(json.dumps(lmi.to_dict()))["evidence"]["points"]
    assert len(points) == spec.verify.lmi_stiffness_points and all(p["feasible"] for p in points)
    for point in points:
        P = np.array(point["P"])
        vertices = [np.array(A) for A in point["vertex_matrices"]]
        assert len(vertices) == spec.verify.lmi_damping_points
        assert np.linalg.eigvalsh(P).min() > point["margin"]
        for A in vertices:
            decrease = A.T @ P @ A - point["decay_rate"] ** 2 * P
            assert np.linalg.eigvalsh(0.5 * (decrease + decrease.T)).max() < -point["margin"]


@pytest.mark.slow
@pytest.mark.acceptance
def test_shipped_widths_design_verifies_under_exact_stability_with_eq22_as_information():
    """specs/fuzzy_widths.toml: the output membership widths designed with the impedance, PID and
    fuzzy gains, under design.stability = "exact". Its verification passes with every goal
    re-checked with the target (MATLAB) operators over the grid, the draws and a searched worst
    case (one start per goal and the range certificate on the nominal plant here, to keep the
    suite short; `make stability`, which CI runs after the suite, verifies it as shipped, the whole
    tolerance box proved); eq. 22 is information, and the design relies on it being conservative."""
    base = spec_from_mapping(tomllib.loads(WIDTHS_SPEC.read_text()))
    record = read_design(WIDTHS_DESIGN)
    assert record["spec_hash"] == spec_hash(base), f"specs/fuzzy_widths.toml changed since the design; {REGENERATE_WIDTHS}"
    spec = apply_design(base, record["parameters"])
    assert spec.design.stability == "exact" and spec.fuzzy.operators == "matlab"
    names = [f"fuzzy.widths[{k}]" for k in range(14, 21)]
    designed, seed = np.array([record["parameters"][n] for n in names]), design_values(base, names)
    assert np.abs(designed - seed).max() > 0.01 * seed.max()  # the widths really moved from the seed's
    assert spec.verify.box_certificate
    quick = dataclasses.replace(spec, verify=dataclasses.replace(spec.verify, search_starts=1, box_certificate=False))
    verdict = verify(quick, design=record).verdict
    failing = [(c.name, c.reason) for c in verdict.checks if not c.passed]
    assert verdict.passed, f"the shipped widths design no longer verifies: {failing}; {REGENERATE_WIDTHS}"
    names = {c.name for c in verdict.checks}
    assert "eq22_stability_bound" not in names and {"lmi_common_lyapunov", "exact_spectral_radius"} <= names
    exact = verdict.check("exact_spectral_radius").evidence
    assert exact["eq22_required"] is False and exact["eq22_min_ratio"] < 1 and len(exact["eq22_conservative"]) > 0
