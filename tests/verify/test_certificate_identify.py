"""The checker's re-derivation of a commissioned box (certificate_identify.py), field by field.

The records are built here from their definition (docs/identify.md: half-width c √Σ_kk,
tolerance exp(half-width) − 1, coverage χ²_m(c²) — its value from scipy, a peer), not from
the toolkit's writer; each recorded field is then edited, consistently where a forger would keep
it so, and the claim must fail.
"""

from __future__ import annotations

import copy
import math

import pytest
from scipy.stats import chi2

from fuzzimp.certificate_identify import chi2_cdf, identification_findings

SIGMA = 3.0
MOTOR = {"inertia": 1.95e-5, "damping": 1.58e-5, "torque_constant": 0.042, "resistance": 0.533, "inductance": 3.2e-4}
ERRORS = {"inertia": 4.5e-5, "damping": 3.9e-3, "torque_constant": 2.1e-5, "resistance": 1.3e-5}  # L not estimated


def _records():
    rows, parameters = [], []
    for field, value in MOTOR.items():
        name = f"motor.{field}"
        if field in ERRORS:
            se = ERRORS[field]
            rows.append({"field": field, "parameter": name, "value": value, "tolerance": math.expm1(SIGMA * se),
                         "source": "estimate", "standard_error_log": se, "half_width_log": SIGMA * se})
            parameters.append({"name": name, "value": value, "relative_error": se, "identified": True})
        else:
            rows.append({"field": field, "parameter": name, "value": value, "tolerance": 0.05, "source": "spec",
                         "standard_error_log": None, "half_width_log": None})
    identification = {
        "schema": "fuzzimp.commission-identify/1",
        "free_space": {"free_space": {"model_fits": True, "parameters": parameters, "uncertainty_box": {
            "built": True, "confidence_sigma": SIGMA, "coverage_at_least": float(chi2.cdf(SIGMA**2, len(ERRORS))),
            "fields": rows}}},
        "contact": {"contact": {"suggested_stiffness_range": [1199.77, 3750.3], "stiffness": {"value": 2255.0}}}}
    spec = {"motor": dict(MOTOR), "uncertainty": {r["field"]: r["tolerance"] for r in rows},
            "environment": {"stiffness_range": [1199.77, 3750.3], "stiffness": 2255.0}}
    return identification, {"provenance": {"spec": spec}}


def _failed(identification, verdict):
    return [f.text for f in identification_findings(identification, verdict) if not f.ok]


def test_an_honest_record_holds():
    assert _failed(*_records()) == []


@pytest.mark.parametrize("k", range(1, 9))
def test_the_stdlib_chi_square_is_scipys(k):
    for x in (0.5, 4.0, 9.0, 25.0):
        assert chi2_cdf(x, k) == pytest.approx(float(chi2.cdf(x, k)), rel=1e-12, abs=1e-15)


def _edit_row(identification, verdict, field, key, value):
    row = next(r for r in identification["free_space"]["free_space"]["uncertainty_box"]["fields"] if r["field"] == field)
    row[key] = value


EDITS = {
    # the box widened in identify.json and in the verified spec together: the arithmetic refuses it
    "tolerance widened consistently": lambda i, v: (_edit_row(i, v, "damping", "tolerance", 0.2),
                                                    v["provenance"]["spec"]["uncertainty"].update(damping=0.2)),
    "half-width and tolerance widened": lambda i, v: (
        _edit_row(i, v, "damping", "half_width_log", math.log1p(0.2)), _edit_row(i, v, "damping", "tolerance", 0.2),
        v["provenance"]["spec"]["uncertainty"].update(damping=0.2)),
    "standard error raised in the row": lambda i, v: (
        _edit_row(i, v, "damping", "standard_error_log", 0.06), _edit_row(i, v, "damping", "half_width_log", 0.18),
        _edit_row(i, v, "damping", "tolerance", math.expm1(0.18)),
        v["provenance"]["spec"]["uncertainty"].update(damping=math.expm1(0.18))),
    "verified box narrower": lambda i, v: v["provenance"]["spec"]["uncertainty"].update(inertia=1e-9),
    "verified motor moved": lambda i, v: v["provenance"]["spec"]["motor"].update(resistance=0.6),
    "spec row's tolerance edited": lambda i, v: v["provenance"]["spec"]["uncertainty"].update(inductance=0.01),
    "a row dropped": lambda i, v: i["free_space"]["free_space"]["uncertainty_box"]["fields"].pop(),
    "coverage overstated": lambda i, v: i["free_space"]["free_space"]["uncertainty_box"].update(coverage_at_least=0.99),
    "model does not fit": lambda i, v: i["free_space"]["free_space"].update(model_fits=False),
    "box not built": lambda i, v: i["free_space"]["free_space"]["uncertainty_box"].update(built=False),
    "range widened in the verified spec": lambda i, v: v["provenance"]["spec"]["environment"].update(
        stiffness_range=[1000.0, 3750.3]),
    "nominal stiffness moved": lambda i, v: v["provenance"]["spec"]["environment"].update(stiffness=3000.0),
    "schema": lambda i, v: i.update(schema="fuzzimp.identify/1"),
}


@pytest.mark.parametrize("edit", sorted(EDITS))
def test_every_edited_field_is_refused(edit):
    identification, verdict = _records()
    EDITS[edit](identification, verdict)
    assert _failed(identification, verdict), edit


def test_a_record_missing_its_sections_is_refused_not_raised():
    identification, verdict = _records()
    broken = copy.deepcopy(identification)
    del broken["free_space"]["free_space"]["uncertainty_box"]
    (finding,) = identification_findings(broken, verdict)
    assert not finding.ok and "uncertainty_box" in finding.text
