"""Specs: defaults, TOML round trip, strict parsing, every kind of bad value."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzimp.errors import SpecError
from fuzzimp.design.spec import (
    Environment,
    ImpedanceTarget,
    Motor,
    Spec,
    apply_overrides,
    parse_override,
    spec_from_mapping,
    spec_hash,
    spec_to_toml,
)

DEFAULT_TOML = Path(__file__).resolve().parents[2] / "specs" / "default.toml"


def test_embedded_default_is_the_seed():
    spec = spec_from_mapping(tomllib.loads(DEFAULT_TOML.read_text()))
    assert spec == Spec()
    assert (spec.motor.inertia, spec.motor.damping, spec.motor.emf_constant,
            spec.motor.resistance, spec.motor.inductance) == (0.01, 0.1, 0.01, 1.0, 0.5)
    assert (spec.impedance.mass, spec.impedance.damping, spec.impedance.stiffness) == (0.01, 0.1, 0.01)
    assert spec.controller.sample_time == 0.001
    assert spec.scenario.kind == "approach_and_press"


positive = st.floats(min_value=1e-6, max_value=1e6, allow_nan=False, allow_infinity=False)


@settings(derandomize=True, max_examples=60, deadline=None)
@given(J=positive, R=positive, kp=positive, lo=positive, span=positive,
       kind=st.sampled_from(["step", "ramp", "approach_and_press", "retract", "moving_surface"]))
def test_toml_round_trip(J, R, kp, lo, span, kind):
    base = Spec()
    spec = dataclasses.replace(
        base, motor=dataclasses.replace(base.motor, inertia=J, resistance=R),
        pid=dataclasses.replace(base.pid, kp=kp),
        environment=dataclasses.replace(base.environment, stiffness_range=(lo, lo + span)),
        scenario=dataclasses.replace(base.scenario, kind=kind),
    )
    again = spec_from_mapping(tomllib.loads(spec_to_toml(spec)))
    assert again == spec
    assert spec_hash(again) == spec_hash(spec)


def test_hash_changes_with_any_value():
    assert spec_hash(Spec()) != spec_hash(Spec().with_stiffness(11.0))


@pytest.mark.parametrize(
    ("mapping", "field", "fragment"),
    [
        ({"motor": {"inertia": -1.0}}, "motor.inertia", "> 0"),
        ({"motor": {"inertia": math.nan}}, "motor.inertia", "finite"),
        ({"motor": {"resistance": math.inf}}, "motor.resistance", "finite"),
        ({"motor": {"inertia": "heavy"}}, "motor.inertia", "a number"),
        ({"motor": {"inertia": True}}, "motor.inertia", "a number"),
        ({"motor": {"mass": 1.0}}, "motor.mass", "known key"),
        ({"motors": {"inertia": 1.0}}, "motors", "known section"),
        ({"motor": 3}, "motor", "table"),
        ({"environment": {"stiffness_range": [10.0, 1.0]}}, "environment.stiffness_range", "min <= max"),
        ({"environment": {"stiffness_range": [0.0, 1.0]}}, "environment.stiffness_range", "0 < min"),
        ({"environment": {"stiffness_range": [1.0]}}, "environment.stiffness_range", "2 numbers"),
        ({"impedance": {"mode": "admittance"}}, "impedance.mode", "one of"),
        ({"impedance": {"mode": "impedance", "stiffness": 0.0}}, "impedance.stiffness", "impedance mode"),
        ({"impedance": {"mass": 0.0}}, "impedance.mass", "> 0"),
        ({"controller": {"substeps": 1.5}}, "controller.substeps", "integer"),
        ({"controller": {"delay_samples": 11}}, "controller.delay_samples", "[0, 10]"),
        ({"controller": {"force_delay_samples": -1}}, "controller.force_delay_samples", "[0, 10]"),
        ({"controller": {"force_delay_samples": 1.5}}, "controller.force_delay_samples", "integer"),
        ({"verify": {"min_delay_margin": 33}}, "verify.min_delay_margin", "[0, 32]"),
        ({"controller": {"force_filter_cutoff": 600.0}}, "controller.force_filter_cutoff", "Nyquist"),
        ({"pid": {"antiwindup": "clamp"}}, "pid.antiwindup", "one of"),
        ({"scenario": {"kind": "retract", "retract_time": 20.0}}, "scenario.retract_time", "duration"),
        ({"design": {"stability": "lmi"}}, "design.stability", "one of 'eq22', 'exact', 'none'"),
        ({"design": {"eq22_constraint": False}}, "design.eq22_constraint", 'design.stability = "eq22" (for true)'),
    ],
)
def test_bad_values_are_named(mapping, field, fragment):
    with pytest.raises(SpecError) as info:
        spec_from_mapping(mapping)
    assert info.value.field == field
    assert fragment in str(info.value)
    assert field in str(info.value)


def test_dataclasses_validate_on_construction():
    with pytest.raises(SpecError, match="motor.damping"):
        Motor(damping=-0.1)
    with pytest.raises(SpecError, match="environment.stiffness"):
        Environment(stiffness=0.0)
    with pytest.raises(SpecError, match="impedance.damping"):
        dataclasses.replace(ImpedanceTarget(), damping=math.nan)


def test_damping_ratio_of_eq_22():
    target = ImpedanceTarget(mass=0.01, damping=0.1, stiffness=0.01)
    assert target.damping_ratio == pytest.approx(0.1 / (2 * math.sqrt(0.01 * 0.01)))
    assert ImpedanceTarget(stiffness=0.0).damping_ratio == math.inf


def test_overrides_parse_toml_values():
    assert parse_override("environment.stiffness_range=[1,100]") == ("environment", "stiffness_range", [1, 100])
    assert parse_override("impedance.mode=impedance") == ("impedance", "mode", "impedance")
    assert parse_override('impedance.mode="impedance"') == ("impedance", "mode", "impedance")
    data = apply_overrides({"motor": {"inertia": 1.0}}, ["motor.inertia=2.5", "pid.kp=3"])
    assert data == {"motor": {"inertia": 2.5}, "pid": {"kp": 3}}
    for bad in ("motor.inertia", "inertia=1", "a.b.c=1", "motor.inertia=[1,"):
        with pytest.raises(SpecError):
            parse_override(bad)


@pytest.mark.parametrize(
    ("design", "field"),
    [
        ({"variables": ["motor.inertia"], "lower": [0.0], "upper": [1.0]}, "design.variables[0]"),
        ({"variables": ["pid.kp"], "lower": [0.0, 1.0], "upper": [1.0]}, "design.lower"),
        ({"variables": ["pid.kp"], "lower": [5.0], "upper": [1.0]}, "design.lower[0]"),
        ({"variables": ["pid.kp"], "lower": [1.0], "upper": [5.0], "initial": [9.0]}, "design.initial[0]"),
        ({"variables": ["pid.kp", "pid.kp"], "lower": [1.0, 1.0], "upper": [5.0, 5.0]}, "design.variables"),
        ({"variables": ["fuzzy.output_gain"], "lower": [0.0], "upper": [1.0]}, "design.variables[0]"),
        ({"variables": "pid.kp"}, "design.variables"),
    ],
)
def test_design_problem_inconsistencies_are_named(design, field):
    with pytest.raises(SpecError) as info:
        spec_from_mapping({"design": design})
    assert info.value.field == field


def test_design_problem_accepts_fuzzy_variables_when_enabled():
    spec = spec_from_mapping({"fuzzy": {"enabled": True},
                              "design": {"variables": ["fuzzy.output_gain", "fuzzy.widths[3]"],
                                         "lower": [0.0, 0.05], "upper": [2.0, 1.0]}})
    assert spec.design.variables == ("fuzzy.output_gain", "fuzzy.widths[3]")
