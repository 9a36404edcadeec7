"""The range certificate: stability proved for every stiffness of the range, every plant of the
tolerance box and every damping.

Oracles: the loop's own transition matrices (the simulation graph's Jacobian, each stiffness and
plant at its own operating point, evaluated numerically by CasADi), independent of the polynomial
evaluation and of the Bernstein hull; numpy eigenvalues; and, for the failing cases, an instability
or a missing certificate shown by those matrices themselves.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import re
import time
import types
from pathlib import Path

import numpy as np
import pytest

from fuzzimp.certificate import check_verdict
from fuzzimp.design.model.linear import (
    box_cell,
    box_value,
    spectral_radii,
    stiffness_cell,
    transition_matrices,
)
from fuzzimp.design.model.loop import FIXED_DAMPING, loop_parameters, loop_structure
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.requirements import PlantCase, stiffness_grid
from fuzzimp.design.spec import spec_to_mapping
from fuzzimp.specs import load_spec
from fuzzimp.verify import range_certificate, range_hints, range_pieces
from fuzzimp.verify.checks import check_lmi, check_range_certificate
from fuzzimp.verify.range_settings import DEFAULT_RANGE_SETTINGS
from fuzzimp.verify.verdict import Verdict, to_jsonable
from tests.verify.witness import check_without_the_toolkit, lyapunov_witness

ROOT = Path(__file__).resolve().parents[2]


SHARES_HINTS = {"test_the_fixed_damping_design_is_proved_over_its_whole_tolerance_box"}  # the shipped design's


@pytest.fixture(autouse=True)
def _fresh_hints(request, monkeypatch, tmp_path):
    """Each test starts with no hints of earlier runs (their reuse is tested on its own, below):
    the SDP's own behaviour, budgets and failures are what the others exercise. The shipped
    design's proof leaves its hints where the verify tests of that design find them."""
    if request.node.originalname not in SHARES_HINTS:
        monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path / "cache"))


def _design(toml: str, design: str, overrides=()):
    spec = load_spec(ROOT / "specs" / toml, list(overrides))
    return apply_design(spec, json.loads((ROOT / "specs" / design).read_text())["parameters"])


# The shipped fuzzy design over a small box of its two reciprocal factors (J, L ±2 %): the whole
# box takes minutes (it must be cut at high stiffness; benchmarks/bench_range_certificate.py
# measures it) and the re-check tests below read its verdict many times. The fixed-damping
# design's test proves the whole five-factor box.
SMALL_BOX = ["verify.box_certificate=true", "uncertainty.inertia=0.02", "uncertainty.damping=0.0",
             "uncertainty.torque_constant=0.0", "uncertainty.resistance=0.0", "uncertainty.inductance=0.02"]


@pytest.fixture(scope="module")
def fuzzy_design():
    return _design("fuzzy.toml", "fuzzy.design.json", SMALL_BOX)


@pytest.fixture(scope="module")
def fuzzy_check(fuzzy_design):
    return check_range_certificate(fuzzy_design)


@pytest.mark.parametrize("overrides", [
    [], ["controller.delay_samples=1", "controller.force_filter_cutoff=50"], ['impedance.flow="speed"'],
    ['impedance.discretization="backward_euler"'], ["environment.stiffness_range=[1, 3000]"],
    ["controller.delay_samples=3", "controller.force_delay_samples=2", "controller.force_filter_cutoff=50",
     "controller.force_filter_order=2"],
], ids=["default", "delay_filter", "speed_flow", "backward_euler", "three_substeps", "delay_lines_biquad"])
def test_the_cell_polynomial_is_the_loops_own_matrix_everywhere_in_the_cell(overrides):
    spec = load_spec(None, overrides)
    lo, hi = spec.environment.stiffness_range
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    a = lo * 1.3
    b = a * 1.5
    C = stiffness_cell(spec, structure, loop_parameters(spec), a, b)
    assert C.shape[0] - 1 <= 2 * structure.substeps  # two powers of K_e per RK4 substep, at most
    sigma = np.linspace(-1.0, 1.0, 9)
    own = transition_matrices(spec, 0.5 * (a + b) + 0.5 * (b - a) * sigma, structure=structure)
    for s, A in zip(sigma, own):
        poly = np.polynomial.polynomial.polyval(s, C)  # C[j] multiplies σ^j
        assert np.max(np.abs(poly - A)) <= 1e-11 * np.max(np.abs(A))


@pytest.mark.parametrize("overrides", [
    [], ["controller.delay_samples=1", "controller.force_filter_cutoff=50"], ['impedance.flow="speed"'],
    ["transmission.speed_ratio=0.1", "transmission.link_inertia=0.02"],
    ["controller.delay_samples=3", "controller.force_delay_samples=2"],
], ids=["default", "delay_filter", "speed_flow", "gearing", "delay_lines"])
def test_the_box_polynomial_is_the_loops_own_matrix_at_random_plants_of_the_box(overrides):
    # J and L enter through their reciprocals; b, K_T with K_em and R as themselves: the oracle is
    # the graph's own Jacobian at the plant of PlantCase (the Monte Carlo's parameter columns)
    spec = load_spec(None, overrides)
    lo, hi = spec.environment.stiffness_range
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    factors = [("inertia", 0.9, 1.1), ("damping", 0.8, 1.2), ("torque_constant", 0.95, 1.05),
               ("resistance", 0.9, 1.1), ("inductance", 0.85, 1.1)]
    a, b = lo * 2.0, lo * 3.0
    C = box_cell(spec, structure, loop_parameters(spec), a, b, factors)
    assert C.ndim == 2 + 1 + len(factors)
    rng = np.random.default_rng(5)
    for _ in range(6):
        k = rng.uniform(a, b)
        scale = {name: rng.uniform(f_lo, f_hi) for name, f_lo, f_hi in factors}
        sigma = [(k - 0.5 * (a + b)) / (0.5 * (b - a))]
        for name, f_lo, f_hi in factors:  # the box coordinate of the factor (J, L: linear in 1/factor)
            if name in ("inertia", "inductance"):
                u, u_lo, u_hi = 1.0 / scale[name], 1.0 / f_hi, 1.0 / f_lo
                sigma.append((u - 0.5 * (u_lo + u_hi)) / (0.5 * (u_hi - u_lo)))
            else:
                sigma.append((scale[name] - 0.5 * (f_lo + f_hi)) / (0.5 * (f_hi - f_lo)))
        column = PlantCase(k, tuple(scale.items())).parameter_column(spec)
        own = transition_matrices(spec, [k], structure=structure, parameters=column[:, None])[0]
        assert np.max(np.abs(box_value(C, sigma) - own)) <= 1e-10 * np.max(np.abs(own))


def test_a_damping_inside_the_range_is_on_the_segment_between_its_ends(fuzzy_design):
    s = fuzzy_design
    b_lo, b_hi = s.fuzzy.damping_min, s.fuzzy.damping_max
    dampings = np.linspace(b_lo, b_hi, 9)
    for k in (1.0, 7.0, 100.0):
        A = transition_matrices(s, [k] * dampings.size, dampings)
        step = A[-1] - A[0]
        lam = np.array([np.sum((M - A[0]) * step) / np.sum(step * step) for M in A])
        assert np.all(np.diff(lam) > 0) and abs(lam[0]) < 1e-12 and abs(lam[-1] - 1) < 1e-12
        off = max(np.max(np.abs(M - A[0] - t * step)) for M, t in zip(A, lam))
        assert off <= 1e-12 * np.max(np.abs(A))


def test_the_shipped_fuzzy_design_is_proved_over_the_whole_range(fuzzy_design, fuzzy_check):
    check = fuzzy_check
    assert check.passed and check.value == 0.0, check.reason
    ev = check.evidence
    assert set(ev["plant_box"]) == {"inertia", "inductance"}
    # Witness of the enclosure, independent of the hull: the loop's own A at random stiffnesses,
    # dampings and plants of the box (each from the graph) decreases its cell's recorded V.
    worst, radius = lyapunov_witness(fuzzy_design, ev["cells"], 240, 3)
    assert worst < 0.0
    assert radius < 1.0  # and the loop is stable there (a necessary condition the certificate implies)


@pytest.mark.slow
def test_the_fixed_damping_design_is_proved_over_its_whole_tolerance_box():
    spec = _design("default.toml", "default.design.json")
    check = check_range_certificate(spec)
    assert check.passed, check.reason
    assert check.evidence["dampings"] == [spec.impedance.damping]
    assert check.evidence["plant_box"]["inertia"] == [0.95, 1.05]
    # every cell proves the decay requirement, so the share is exactly 1 (not a sum rounding below it)
    assert all(c["decay_rate"] <= check.evidence["rate"] for c in check.evidence["cells"])
    assert check.evidence["decay_share"] == 1.0
    worst, _ = lyapunov_witness(spec, check.evidence["cells"], 120, 4)
    assert worst < 0.0
    assert check_lmi(spec).passed  # the points the range covers are certified as points too


def test_an_unstable_plant_of_the_box_fails_the_check_with_that_plant():
    # The seed's loop is stable at every stiffness with its nominal motor; with a fifth of its
    # viscous damping b it is not (ρ about 1.0009 near K_e = 2). A tolerance box of ±80 % on b holds
    # that motor: the certificate must find it, not certify the box.
    spec = load_spec(None, ["uncertainty.damping=0.8"])
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=spec.environment.stiffness_range[1])
    grid = stiffness_grid(spec, 33)
    assert np.max(spectral_radii(transition_matrices(spec, grid, structure=structure))) < 1.0  # nominal: stable
    check = check_range_certificate(spec)
    assert not check.passed and check.value > 0
    found = check.evidence["counterexample"]
    assert found and found["plant_scale"]["damping"] < 0.5, check.reason
    column = PlantCase(found["env_stiffness"], tuple(found["plant_scale"].items())).parameter_column(spec)
    own = transition_matrices(spec, [found["env_stiffness"]], [found["damping"]], structure=structure,
                              parameters=column[:, None])
    assert spectral_radii(own)[0] >= 1.0  # the counterexample is the loop's own, re-derived
    assert "damping x 0.2" in check.worst_case


def test_a_plant_of_the_box_decaying_slower_than_required_fails_the_check_though_the_grid_passes():
    # The certificate proves the spec's decay requirement rho <= exp(-min_decay_rate T_s), not only
    # rho < 1. The seed's slowest mode: rho 0.99955162 at K_e = 1 for the nominal plant, 0.99955324
    # at a corner of the box there (J x 0.95, b x 1.1, ...). A requirement between the two passes
    # every grid point of the nominal plant; the certificate must find the corner.
    nominal, corner = 0.99955162, 0.99955324
    rate = -math.log(0.5 * (nominal + corner)) / 0.001
    spec = load_spec(None, [f"verify.min_decay_rate={rate!r}"])
    limit = math.exp(-rate * spec.controller.sample_time)
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=spec.environment.stiffness_range[1])
    grid = stiffness_grid(spec, spec.verify.grid_points)
    assert np.max(spectral_radii(transition_matrices(spec, grid, structure=structure))) < limit  # the grid passes
    check = check_range_certificate(spec)
    assert not check.passed and check.evidence["rate"] == limit
    found = check.evidence["counterexample"]
    assert found and "slower than the decay verify.min_decay_rate requires" in check.reason
    column = PlantCase(found["env_stiffness"], tuple(found["plant_scale"].items())).parameter_column(spec)
    own = transition_matrices(spec, [found["env_stiffness"]], [found["damping"]], structure=structure,
                              parameters=column[:, None])
    assert limit <= spectral_radii(own)[0] < 1.0  # stable, too slow: the loop's own matrix, re-derived


def test_where_the_decay_cannot_be_proved_and_nothing_decays_slower_stability_alone_is_proved():
    # The shipped fuzzy design near K_e = 100 with a requirement of 0.1045 1/s: every matrix of the
    # loop there decays faster (the loop's own, below), but no common P falls that fast at both
    # damping ends, so the cells prove stability alone and say so (decay_share 0); not a failure.
    spec = _design("fuzzy.toml", "fuzzy.design.json", ["environment.stiffness_range=[90.0, 100.0]",
                                                       "verify.min_decay_rate=0.1045", "verify.lmi_stiffness_points=2"])
    limit = math.exp(-0.1045 * spec.controller.sample_time)
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=100.0)
    k = np.repeat(np.geomspace(90.0, 100.0, 200), 5)
    b = np.tile(np.linspace(spec.fuzzy.damping_min, spec.fuzzy.damping_max, 5), 200)
    assert np.max(spectral_radii(transition_matrices(spec, k, b, structure=structure))) < limit  # nothing slower
    check = check_range_certificate(spec)
    assert check.passed and check.evidence["counterexample"] is None
    assert check.evidence["decay_share"] == 0.0 and check.evidence["rate"] == limit
    assert {c["decay_rate"] for c in check.evidence["cells"]} == {1.0 - 1e-6}
    assert "the decay rate proved on 0 of it" in check.worst_case
    verdict = json.loads(json.dumps(Verdict(checks=(check_lmi(spec), check),
                                            provenance={"spec": spec_to_mapping(spec)}).to_dict()))
    findings = check_verdict(verdict)
    assert all(f.ok for f in findings if f.where.startswith(("cell ", "lmi_range"))), [
        f.line() for f in findings if not f.ok]


def test_the_checker_and_the_certificate_share_their_stability_rate():
    # certificate.py keeps its own copy (it must import without the toolkit's solvers); a drift
    # would make it demand a rate the certificate does not seek
    from fuzzimp import certificate_cells as certificate  # the checker's rate lives with its cells
    from fuzzimp.verify import lmi

    assert certificate.STABILITY_RHO_GAP == lmi.STABILITY_RHO_GAP
    assert range_certificate.STABILITY_RATE == 1.0 - lmi.STABILITY_RHO_GAP


def test_once_the_decay_solves_are_spent_new_cells_seek_stability_alone_and_say_so(monkeypatch):
    # The decay attempts may not eat the budget stability needs (the shipped fuzzy design's whole
    # box needs most of it): past DECAY_SOLVES, cells are tried at the stability rate only.
    monkeypatch.setattr(range_certificate, "DECAY_SOLVES", 0)
    check = check_range_certificate(load_spec(None, ["verify.box_certificate=false"]))
    assert check.passed and check.evidence["decay_share"] == 0.0
    assert {c["decay_rate"] for c in check.evidence["cells"]} == {1.0 - 1e-6}


def test_an_instability_between_the_grid_points_is_found_with_its_stiffness():
    # The direct-drive example with a smaller derivative gain is unstable only for K_e in about
    # [4,400, 5,700] N m/rad, which falls between two points of a 9-point grid.
    spec = load_spec(ROOT / "specs" / "examples" / "direct_drive.toml", ["pid.kd=0.7", "verify.grid_points=9"])
    grid = stiffness_grid(spec, spec.verify.grid_points)
    assert np.max(spectral_radii(transition_matrices(spec, grid))) < 1.0  # the grid sees a stable loop
    check = check_range_certificate(spec)
    assert not check.passed and check.value > 0
    found = check.evidence["counterexample"]
    assert 4000 < found["env_stiffness"] < 6000, found
    column = PlantCase(found["env_stiffness"], tuple(found["plant_scale"].items())).parameter_column(spec)
    own = transition_matrices(spec, [found["env_stiffness"]], [found["damping"]], parameters=column[:, None])
    assert spectral_radii(own)[0] >= 1.0  # the counterexample is the loop's own, re-derived
    assert "counterexample" in check.reason and f"{found['env_stiffness']:.6g}" in check.worst_case


def test_a_range_with_no_common_lyapunov_function_fails_without_claiming_instability():
    # the seed's parameters under the fuzzy law, nominal plant (the box has a counterexample, below)
    spec = load_spec(ROOT / "specs" / "fuzzy.toml", ["verify.box_certificate=false"])
    check = check_range_certificate(spec)
    assert not check.passed and check.value > 0
    assert "no common quadratic Lyapunov function" in check.reason
    assert check.evidence["failed_cells"] and check.evidence["plant_box"] == {}
    assert "nominal plant" in check.title


def test_the_seeds_fuzzy_law_is_unstable_at_a_corner_of_the_tolerance_box():
    # With the box certified, the same loop has a counterexample: frozen at B_min = 0.05 with the
    # heavy, lightly resisted motor the loop itself is unstable (so no certificate could exist)
    spec = load_spec(ROOT / "specs" / "fuzzy.toml", [])  # the spec proves the box
    assert spec.verify.box_certificate
    check = check_range_certificate(spec)
    assert not check.passed
    found = check.evidence["counterexample"]
    assert found["damping"] == spec.fuzzy.damping_min and found["plant_scale"]
    column = PlantCase(found["env_stiffness"], tuple(found["plant_scale"].items())).parameter_column(spec)
    own = transition_matrices(spec, [found["env_stiffness"]], [found["damping"]], parameters=column[:, None])
    assert spectral_radii(own)[0] >= 1.0


def test_a_loop_not_polynomial_in_the_stiffness_is_not_proved():
    spec = load_spec(None, ["loads.coulomb_friction=0.01"])
    check = check_range_certificate(spec)
    assert not check.passed and check.value == 1.0
    assert "not proved" in check.reason and "tanh" in check.reason


def test_a_linearisation_whose_branches_change_inside_a_cell_is_not_proved_rather_than_a_crash():
    # 100 N m of gravity: in the stiffer half of the range the RK4 stages of the operating point
    # leave contact within the sample, so the loop's own A is another polynomial there
    check = check_range_certificate(load_spec(None, ["loads.gravity_torque=100", "verify.box_certificate=false"]))
    assert not check.passed and 0 < check.value <= 1
    assert "branch" in check.reason


def test_box_certificate_must_be_true_or_false():
    from fuzzimp.errors import SpecError

    with pytest.raises(SpecError, match="verify.box_certificate"):
        load_spec(None, ["verify.box_certificate=1"])


def test_a_spent_budget_fails_the_check_and_names_the_cells_left(monkeypatch):
    monkeypatch.setattr(range_certificate, "MAX_SOLVES", 3)
    check = check_range_certificate(load_spec(None, []))
    assert not check.passed and 0 < check.value < 1
    assert any("budget" in c["reason"] for c in check.evidence["failed_cells"])


def test_a_p_carried_from_another_cell_is_taken_only_where_it_holds(monkeypatch):
    """Before its own SDP a cell tries the last SDPs' P's. Each cell here is first offered a P
    that fails it (the last P scaled towards the identity until it fails at a control point, tried
    first): the cell must not take it (a later cell may, where it holds), and every cell recorded
    must pass the numpy re-check."""
    original = range_certificate._certify_cell
    offered, taken = [], []

    def offering(out, cell):
        points, recent = cell["vertices"], out.recent.setdefault(cell["piece"], [])
        base = recent[-1].P if recent else np.eye(points.shape[1])
        for weight in (0.0, 0.5, 0.9, 1.0):
            P = (1 - weight) * base + weight * np.eye(points.shape[1])
            if not range_certificate._all_hold(points, P, 1 - 1e-6, 1e-9):
                offered.append(P)
                recent.append(range_certificate._Hinted(P, 1 - 1e-6, 1e-9))
                break
        cert, note = original(out, cell)
        if cert is not None and offered and np.array_equal(cert.P, offered[-1]):
            taken.append(cell["box"])
        return cert, note

    monkeypatch.setattr(range_certificate, "_certify_cell", offering)
    spec = load_spec(None, [*HINT_SPEC, "verify.lmi_stiffness_points=2"])
    check = check_range_certificate(spec)
    assert check.passed and len(offered) >= len(check.evidence["cells"])
    assert not taken, taken
    verdict = json.loads(json.dumps(Verdict(checks=(check_lmi(spec), check), provenance={"spec": spec_to_mapping(spec)}).to_dict()))
    assert not [f.line() for f in check_verdict(verdict) if not f.ok and f.where.startswith("cell ")]


# ----------------------------------------------------------------------------- the numpy re-check

@pytest.fixture(scope="module")
def verdict(fuzzy_design, fuzzy_check) -> dict:
    spec = load_spec(ROOT / "specs" / "fuzzy.toml", ["verify.lmi_stiffness_points=2", *SMALL_BOX])
    spec = apply_design(spec, json.loads((ROOT / "specs" / "fuzzy.design.json").read_text())["parameters"])
    checks = (check_lmi(spec), fuzzy_check)
    return json.loads(json.dumps(Verdict(checks=checks, provenance={"spec": spec_to_mapping(spec)}).to_dict()))


def _evidence(v: dict) -> dict:
    return next(c for c in v["checks"] if c["name"] == "lmi_range_certificate")["evidence"]


def _cells(v: dict) -> list[dict]:
    return _evidence(v)["cells"]


def _failures(v: dict) -> list[str]:
    return [f.line() for f in check_verdict(v) if not f.ok]


def test_every_cell_is_re_verified_from_the_verdict_alone(verdict):
    findings = check_verdict(verdict)
    assert all(f.ok for f in findings), [f.line() for f in findings if not f.ok]
    cells = _cells(verdict)
    assert sum(f.where.startswith("cell ") and "max eig" in f.text for f in findings) == len(cells)
    assert any("cover the box" in f.text for f in findings)


def _edit_P(v):
    P = np.array(_cells(v)[3]["P"])
    P[1, 1] *= 0.5
    _cells(v)[3]["P"] = P.tolist()


def _edit_bound(v):
    cell = _cells(v)[5]
    cell["stiffness"][1] = 0.5 * (cell["stiffness"][0] + cell["stiffness"][1])  # leaves a gap to the next


def _edit_range_end(v):
    cell = _cells(v)[-1]  # stops short of the range's end
    cell["stiffness"][1] = 0.5 * (cell["stiffness"][0] + cell["stiffness"][1])


def _edit_plant_box(v):
    _cells(v)[2]["plant_box"]["inertia"][1] = 1.0  # its plants above the nominal inertia: in no cell


def _edit_margin(v):
    _cells(v)[0]["margin"] = 1e-3


def _edit_coefficient(v):
    terms = _evidence(v)["pieces"][_cells(v)[2]["piece"]]["polynomials"][1]["terms"]
    terms[0][1] += 0.05  # the constant term of A's first non-zero entry at B_max: no longer the loop's
    # (a P of the cell cannot absorb it: the matrices move by far more than its decrease)


def _edit_states(v):
    cell = _cells(v)[1]  # a state that feeds the loop dropped from P: its certificate says nothing
    i = 0
    del cell["states"][i]
    del cell["state_scaling"][i]
    cell["P"] = [row[1:] for row in cell["P"][1:]]


def _edit_axes(v):
    del _evidence(v)["axes"][-1]  # a factor of the tolerance box missing from the coordinates


def _edit_negative_rate(v):
    _cells(v)[1]["decay_rate"] = -2.0  # rho² = 4: A^T P A < 4 P holds for an unstable A


def _edit_slower_rate(v):
    _cells(v)[1]["decay_rate"] = 0.9999999  # still stable, but no longer in the share proved at the rate


def _edit_check_rate(v):
    _evidence(v)["rate"] = 0.9999999  # every cell within it, but it is not the spec's decay requirement


def _edit_tiny_margin(v):
    _cells(v)[1]["margin"] = 1e-300  # a strictness that stands on rounding


def _edit_range_sliver(v):
    _cells(v)[0]["stiffness"][0] = 1.0 + 1e-13  # leaves [1, 1 + 1e-13] uncovered


def _edit_malformed_bounds(v):
    _cells(v)[2]["stiffness"] = [1.0, 2.0, 3.0]


def _drop_cell(v):
    del _cells(v)[4]


def _edit_value(v):
    next(c for c in v["checks"] if c["name"] == "lmi_range_certificate")["passed"] = False


@pytest.mark.parametrize("edit, reason", [
    (_edit_P, "cell 3 ("),
    (_edit_bound, "is in no certified cell"),
    (_edit_range_end, "not 1.0 to 100.0"),
    (_edit_plant_box, "is in no certified cell"),
    (_edit_margin, "-margin -0.001"),
    (_edit_coefficient, "cell 2 ("),
    (_edit_states, "feed the loop"),
    (_edit_axes, "the spec's tolerance box has"),
    (_drop_cell, "is in no certified cell"),
    (_edit_negative_rate, "is not in [0, 1)"),
    (_edit_slower_rate, "not the recorded decay_share"),
    (_edit_check_rate, "not the spec's decay requirement"),
    (_edit_tiny_margin, "a certificate needs a margin in [1e-09, 1)"),
    (_edit_range_sliver, "not 1.0 to 100.0"),
    (_edit_malformed_bounds, "malformed cell: stiffness bounds"),
    (_edit_value, "the recorded verdict does not follow from its cells"),
], ids=lambda f: f.__name__ if callable(f) else "")
def test_each_kind_of_edit_to_a_cell_fails_the_re_check(verdict, edit, reason):
    edited = copy.deepcopy(verdict)
    edit(edited)
    failures = _failures(edited)
    assert any(reason in line for line in failures), failures


def test_the_cells_are_re_checked_with_casadi_cvxpy_and_scipy_unimportable(verdict, tmp_path):
    result = check_without_the_toolkit(verdict, tmp_path / "run")
    assert result.returncode == 0, result.stderr
    assert "CODE 0" in result.stdout and "every cell of the range certificate's box" in result.stdout
    assert result.stdout.count("ok   cell ") >= len(_cells(verdict))


def test_dampings_off_the_segment_of_the_ends_fail_the_check():
    # the witness of the damping segment (2e-16 on real loops) judged against a tolerance it does not meet
    exact = dataclasses.replace(DEFAULT_RANGE_SETTINGS, segment_rtol=0.0)
    cert = range_certificate.certify_range(load_spec(None, ["fuzzy.enabled=true"]), settings=exact)
    assert 0.0 < cert.segment_residual < 1e-12
    assert cert.uncertified_share == 1.0 and not cert.cells and cert.solves == 0
    assert "off the segment between B_min and B_max" in cert.reason


def test_an_sdp_solver_that_fails_certifies_nothing(monkeypatch):
    from fuzzimp.errors import SolverFailure

    def broken(vertices, rho):
        raise SolverFailure("the solver crashed", status="solver_error")

    monkeypatch.setattr(range_certificate, "stability_certificate", broken)
    check = check_range_certificate(load_spec(None, []))
    assert not check.passed and check.value > 0
    assert "the SDP solver failed" in check.reason


# ----------------------------------------------------------------------------- hints of an earlier run

HINT_SPEC = ["uncertainty.inertia=0.02", "uncertainty.damping=0.0", "uncertainty.torque_constant=0.0",
             "uncertainty.resistance=0.0", "uncertainty.inductance=0.02", "compute.certificate_hints=true"]


def test_without_leave_the_cache_never_changes_what_a_run_records(monkeypatch, tmp_path):
    """compute.certificate_hints = false (the default): a run beside an earlier run's cells of this
    loop (replayed: faster) and a near neighbour's (not taken) records exactly what a run on an empty
    cache records."""
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path))
    plain = [o for o in HINT_SPEC if not o.startswith("compute.")]
    empty = range_certificate.certify_range(load_spec(None, plain)).evidence()
    range_certificate.certify_range(load_spec(None, HINT_SPEC))  # leaves its hint (stored either way)
    range_certificate.certify_range(load_spec(None, [*HINT_SPEC, "pid.kp=165.0"]))  # and a near loop's
    assert any(tmp_path.rglob("*.json"))
    replayed = range_certificate.certify_range(load_spec(None, plain))
    assert replayed.hints_reused  # the fresh run's own record, every inequality re-verified: a speed-up only
    beside = replayed.evidence()
    near = range_certificate.certify_range(load_spec(None, [*plain, "pid.kp=165.0"])).evidence()
    for record in (empty, beside):
        record.pop("wall_time")
    assert json.dumps(to_jsonable(beside), sort_keys=True) == json.dumps(to_jsonable(empty), sort_keys=True)
    assert near["first_cells"] == "log-equal"


def test_an_earlier_runs_cells_are_re_verified_not_trusted(monkeypatch, tmp_path):
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path))
    spec = load_spec(None, HINT_SPEC)
    first = range_certificate.certify_range(spec)
    assert not first.failed and first.solves > 0 and not first.hints_reused
    again = range_certificate.certify_range(spec)
    # the hint is a fresh run's: replayed as that run (its counts, cells and P's), every P re-verified
    assert again.hints_reused and again.solves == first.solves and not again.failed
    assert [c["stiffness"] for c in again.cells] == [c["stiffness"] for c in first.cells]
    # a hint whose P no longer holds (an edited cache file) is refused: the cells are found again
    path = range_certificate._hint_path(spec)
    hint = json.loads(path.read_text())
    P = np.array(hint["cells"][2]["P"])
    P[0, 0] *= 0.01
    hint["cells"][2]["P"] = P.tolist()
    path.write_text(json.dumps(hint))
    refused = range_certificate.certify_range(spec)
    assert not refused.hints_reused and refused.solves > 0 and not refused.failed
    # nor are cells that no longer cover the box
    hint = json.loads(path.read_text())
    del hint["cells"][1]
    path.write_text(json.dumps(hint))
    assert not range_certificate.certify_range(spec).hints_reused


def test_another_loops_cells_are_a_first_cut_only_for_a_near_neighbour(monkeypatch, tmp_path):
    """A loop with no hint of its own starts from the newest hint's cells over the same range and
    box only if that hint's loop is within nearby_loop of it in every loop parameter and damping
    end (a far loop's cells cost more solves than log-equal ones: docs/verify.md); either way
    every cell is certified here from scratch."""
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path))
    first = range_certificate.certify_range(load_spec(None, HINT_SPEC))
    assert first.first_cells == "log-equal" and not first.failed
    near = range_certificate.certify_range(load_spec(None, [*HINT_SPEC, "pid.kp=165.0"]))  # K_p 10 % off
    assert near.first_cells == "another loop's" and not near.hints_reused and near.solves > 0
    assert near.evidence()["first_cells"] == "another loop's"
    far = range_certificate.certify_range(load_spec(None, [*HINT_SPEC, "pid.ki=5.0"]))  # K_i 90 % off
    assert far.first_cells == "log-equal"
    assert range_hints.nearby([150.0, 50.0], [165.0, 50.0]) and not range_hints.nearby(
        [150.0, 50.0], [150.0, 5.0])


# ----------------------------------------------------------------------------- checking a P on a cell

def _stack_with_failures(rng, n: int, size: int, failing: list[int]):
    """A stable P (the identity) and n matrices of norm 0.5, except ``failing``, scaled to spectral
    norm 1.2 (max eig(VᵀV - ρ²I) > 0 there)."""
    V = rng.normal(size=(n, size, size))
    V *= 0.5 / np.linalg.norm(V, ord=2, axis=(1, 2))[:, None, None]
    V[failing] *= 1.2 / 0.5
    return V, np.eye(size)


@pytest.mark.parametrize("failing", [[], [0], [2500], [1023, 1024], [17, 2999], list(range(40, 3000, 97))])
def test_a_p_is_checked_at_every_control_point_in_batches_and_its_failures_found(failing):
    # the oracle: every matrix's own largest eigenvalue of VᵀPV - ρ²P against -margin
    rng = np.random.default_rng(len(failing))
    V, P = _stack_with_failures(rng, 3000, 6, failing)
    rho, margin = 1 - 1e-6, 1e-9
    M = V.transpose(0, 2, 1) @ P @ V - rho * rho * P
    tops = np.linalg.eigvalsh(M)[:, -1]
    want = np.flatnonzero(~(tops < -margin))
    assert want.tolist() == sorted(failing)
    assert range_pieces._all_hold(V, P, rho, margin) == (want.size == 0)
    for first in (None, np.array([5, 6, 7]), np.array([3, 900, 2500])):  # where to look first changes nothing
        assert range_pieces._all_hold(V, P, rho, margin, first) == (want.size == 0)
    bad, found = range_pieces._violations(V, P, rho, margin)
    assert bad.tolist() == want.tolist()
    np.testing.assert_allclose(found, tops[want], rtol=1e-12, atol=1e-15)


def test_a_p_that_fails_is_rejected_after_the_batch_where_it_fails(monkeypatch):
    # fail-fast: a failure among the points looked at first ends the check there
    rng = np.random.default_rng(3)
    chunk = DEFAULT_RANGE_SETTINGS.hold_chunk
    V, P = _stack_with_failures(rng, 5 * chunk, 6, [4000])
    factorised = []
    real = np.linalg.cholesky
    monkeypatch.setattr(np.linalg, "cholesky", lambda M: factorised.append(len(M)) or real(M))
    assert not range_pieces._all_hold(V, P, 1 - 1e-6, 1e-9, np.array([10, 4000]))
    assert factorised == [2]
    factorised.clear()
    assert not range_pieces._all_hold(V, P, 1 - 1e-6, 1e-9)  # no hint: the batches in turn, to the 4th
    assert factorised == [chunk] * 4
    factorised.clear()
    assert not range_pieces._all_hold(V, P, 1 - 1e-6, 1e-9, chunk=2048)  # the 4001st point: the 2nd of 2048
    assert factorised == [2048] * 2


# ----------------------------------------------------------------------------- where a cell is cut

def _cut_cell(width: float, rate: float, k_change: float, inertia_change: float) -> dict:
    """A cell [100, 100 (1 + width)] x J x L whose control points change by ``k_change`` across
    K_e and by ``inertia_change`` across J (by a tenth of that across L)."""
    box = range_pieces._Box(100.0, 100.0 * (1.0 + width), (("inertia", 0.95, 1.05), ("inductance", 0.95, 1.05)))
    grid = np.zeros((3, 5, 5, 2, 2))
    grid += k_change * np.linspace(0.0, 1.0, 3)[:, None, None, None, None]
    grid += inertia_change * np.linspace(0.0, 1.0, 5)[None, :, None, None, None]
    grid += 0.1 * inertia_change * np.linspace(0.0, 1.0, 5)[None, None, :, None, None]
    return {"box": box, "rate": rate, "control": [grid]}


def test_a_narrow_cell_proving_stability_alone_is_cut_along_the_plant_box(monkeypatch):
    asked = []
    monkeypatch.setattr(range_certificate, "_point_fails", lambda *a, **k: asked.append(a[2]) or False)
    stability, decay = range_certificate.STABILITY_RATE, 0.9999
    settings = DEFAULT_RANGE_SETTINGS
    narrow = 0.5 * settings.plant_split_width
    wide = 0.5 * (settings.plant_split_width + settings.box_point_width)
    out = types.SimpleNamespace(settings=settings)  # all _split_axis reads of the certificate (besides _point_fails)
    axes = [0, 1, 2]
    # narrow, stability alone: along the factor across which A changes most (J), with no point test
    assert range_certificate._split_axis(out, None, _cut_cell(narrow, stability, 10.0, 1.0), axes) == 1
    assert asked == []
    # wider, or at the decay rate: along K_e while the box at its ends has a certificate as a point ...
    assert range_certificate._split_axis(out, None, _cut_cell(wide, stability, 0.0, 1.0), axes) == 0
    assert range_certificate._split_axis(out, None, _cut_cell(narrow, decay, 0.0, 1.0), axes) == 0
    assert asked == [100.0, 100.0 * (1.0 + wide), 100.0, 100.0 * (1.0 + narrow)]  # both ends, each time
    # ... and along the plant box where it has none
    monkeypatch.setattr(range_certificate, "_point_fails", lambda *a, **k: True)
    assert range_certificate._split_axis(out, None, _cut_cell(wide, stability, 10.0, 1.0), axes) == 1
    # a cell that can no longer be cut along K_e is cut along the plant box; one with no plant box along K_e
    assert range_certificate._split_axis(out, None, _cut_cell(wide, decay, 10.0, 1.0), [1, 2]) == 1
    assert range_certificate._split_axis(out, None, _cut_cell(narrow, stability, 0.0, 1.0), [0]) == 0


# ----------------------------------------------------------------------------- progress while it runs

@pytest.mark.parametrize("threads", [2, 1])
def test_verify_says_how_far_the_range_certificate_has_got_while_it_waits_for_it(monkeypatch, tmp_path, threads):
    """With two cores the certificate runs in a second process and its progress comes back through a
    file the waiting process reads; with one it is said at once. Either way: texts of the cells
    certified so far, counting up, before the result.

    Nothing here depends on the machine's speed: the second process waits, after each text it
    writes, until the waiting process has read it (an acknowledgement file), so every text is seen
    however the two processes are scheduled; a busy machine only makes the test slower."""
    from fuzzimp.verify import run

    ack = tmp_path / "ack"
    relay_text, relay_poll = run._Relay.__call__, run._Relay.poll

    def poll(self):
        relay_poll(self)
        ack.write_text(self.last, encoding="utf-8")

    def tell(self, text):
        relay_text(self, text)
        if os.getpid() != self.pid:  # the second process: hold on until the waiting one has read it
            deadline = time.monotonic() + 120  # (a safety net against a hang, never what is judged)
            while time.monotonic() < deadline and not (ack.exists() and ack.read_text(encoding="utf-8") == text):
                time.sleep(0.002)

    monkeypatch.setattr(run._Relay, "poll", poll)
    monkeypatch.setattr(run._Relay, "__call__", tell)
    monkeypatch.setattr(range_certificate, "PROGRESS_EVERY", 0.0)
    monkeypatch.setattr(run, "WAIT_POLL", 0.005)
    monkeypatch.setattr(run, "_RANGE_CHECKS", {})  # (not the certificate an earlier verify here made)
    spec = load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "verify.search_starts=0",
                            "verify.box_certificate=false", f"compute.threads={threads}"])
    said = []
    verdict = run.verify(spec, progress=said.append).verdict
    assert verdict.check("lmi_range_certificate").passed
    counts = [int(re.match(r"range certificate: (\d+) cells certified, \d+% of the stiffness range, \d+ SDP solves$",
                           text).group(1)) for text in said if text.startswith("range certificate")]
    cells = len(verdict.check("lmi_range_certificate").evidence["cells"])
    assert len(counts) >= min(3, cells) and counts == sorted(counts), said
    assert counts[-1] < cells  # said before each cell: the last text comes before the last cell
