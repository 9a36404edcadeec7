"""The shipped default design (specs/default.design.json) and the design_feasible check.

This is the project's CI stability check: the design `fimp design` found for the embedded
default spec must still pass every verification check on that spec. A change to the default
spec, the model or the checks that breaks it fails here, with the command to regenerate.
"""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

import pytest

from design.problem import apply_design
from design.spec import Spec, spec_from_mapping, spec_hash
from reports.design_file import read_design
from verify import verify
from verify.checks import check_design_record

SPECS = Path(__file__).resolve().parents[2] / "specs"
SHIPPED = SPECS / "default.design.json"
REGENERATE = "regenerate: fimp design --out /tmp/d && cp /tmp/d/design.json specs/default.design.json"
FUZZY_SPEC, FUZZY_DESIGN = SPECS / "fuzzy.toml", SPECS / "fuzzy.design.json"
REGENERATE_FUZZY = ("regenerate: fimp design --spec specs/fuzzy.toml --out /tmp/f && "
                    "cp /tmp/f/design.json specs/fuzzy.design.json")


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
    # ... and the same checks fail the seed's own parameters on the same spec.
    assert not verify(Spec()).verdict.passed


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


def test_shipped_design_file_is_small_and_plain_json():
    text = SHIPPED.read_text()
    assert len(text) < 100_000
    assert json.loads(text)["feasible"] is True


def test_shipped_fuzzy_design_passes_every_check_including_the_lmi_over_its_damping_range():
    """The seed's self-adjusting damping, designed (specs/fuzzy.toml) and signed off."""
    base = spec_from_mapping(tomllib.loads(FUZZY_SPEC.read_text()))
    record = read_design(FUZZY_DESIGN)
    assert record["spec_hash"] == spec_hash(base), f"specs/fuzzy.toml changed since the design; {REGENERATE_FUZZY}"
    spec = apply_design(base, record["parameters"])
    assert spec.fuzzy.enabled and spec.fuzzy.operators == "matlab"
    assert spec.fuzzy.damping_max > spec.fuzzy.damping_min  # B(k) really varies
    verdict = verify(spec, design=record).verdict
    failing = [(c.name, c.reason) for c in verdict.checks if not c.passed]
    assert verdict.passed, f"the shipped fuzzy design no longer verifies: {failing}; {REGENERATE_FUZZY}"
    lmi = verdict.check("lmi_common_lyapunov")
    assert lmi.passed and len(lmi.evidence["vertex_matrices"]) > 0  # certified for arbitrary B(k) in [B_min, B_max]
