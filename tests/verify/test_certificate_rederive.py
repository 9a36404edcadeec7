"""``fimp certificate check`` re-derives the loop from the verdict's spec and ties the record to it.

The checker's own loop (:mod:`fuzzimp.certificate_loop`, numpy) is judged against the CasADi graph's
Jacobian (design/model/linear.py), an independent derivation, on loop variants. Then a verdict of
a fuzzy loop over a small tolerance box is written as a run folder with its manifest (the toolkit's
own ``run_transaction``), and each kind of forgery a reviewer tried is applied *consistently*: spec,
points, cells and pieces edited together and the folder re-written with a fresh manifest, so no
label disagrees with another and the hashes hold. Each must be refused by the re-derivation, for
its own reason; the honest verdict must pass.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fuzzimp import cli
from fuzzimp.certificate import check_run
from fuzzimp.certificate_claims import TIE_RTOL
from fuzzimp.certificate_loop import LOOP_STATES, sampled_loop
from fuzzimp.design.model.linear import (LINEAR_STATES, box_point, lifted_cell, linear_states, spectral_radii,
                                         transition_matrices)
from fuzzimp.design.model.loop import FIXED_DAMPING, PARAMETERS, loop_parameters, loop_structure
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.requirements import PlantCase
from fuzzimp.design.spec import spec_from_mapping, spec_to_mapping
from fuzzimp.reports.rundir import run_transaction
from fuzzimp.specs import load_spec
from fuzzimp.verify.checks import check_lmi, check_range_certificate
from fuzzimp.verify.verdict import Verdict

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DESIGN = json.loads((ROOT / "specs" / "default.design.json").read_text())["parameters"]

# ----------------------------------------------------------------------------- the checker's own loop

VARIANTS = {
    "default": [],
    "fuzzy_box": ["fuzzy.enabled=true"],
    "delay_filter_speed_flow": ["controller.delay_samples=1", "controller.force_filter_cutoff=50",
                                'impedance.flow="speed"', 'impedance.discretization="backward_euler"'],
    "impedance_mode_seed_convention": ['impedance.mode="impedance"', 'transmission.convention="seed"',
                                       "transmission.speed_ratio=0.5", "environment.damping=0.02",
                                       'pid.antiwindup="none"'],
    "nonlinear_loads": ["loads.coulomb_friction=0.01", 'loads.gravity_mode="cosine"', "loads.gravity_torque=0.3",
                        "loads.viscous_friction=0.01"],
    "three_substeps": ["environment.stiffness_range=[1, 3000]"],
    "delay_lines": ["controller.delay_samples=3", "controller.force_delay_samples=2",
                    "controller.force_filter_cutoff=50"],
    "second_order_filter": ["controller.delay_samples=2", "controller.force_filter_cutoff=40",
                            "controller.force_filter_order=2", "controller.force_filter_damping=0.5"],
}


@pytest.mark.parametrize("overrides", list(VARIANTS.values()), ids=list(VARIANTS))
def test_the_checkers_loop_is_the_graphs_jacobian(overrides):
    # the oracle: CasADi's Jacobian of the simulation's own step, at random plants of a ±5 % box
    spec = apply_design(load_spec(None, overrides), DEFAULT_DESIGN)
    loop = sampled_loop(json.loads(json.dumps(spec_to_mapping(spec))))
    lo, hi = spec.environment.stiffness_range
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    assert loop.substeps == structure.substeps
    rng = np.random.default_rng(7)
    k = np.exp(rng.uniform(math.log(lo), math.log(hi), 6))
    b = rng.uniform(0.05, 2.0, 6)
    factors = {n: 1.0 + 0.05 * rng.uniform(-1.0, 1.0, 6)
               for n in ("inertia", "damping", "torque_constant", "resistance", "inductance")}
    columns = np.array([PlantCase(kk, tuple((n, float(f[i])) for n, f in factors.items())).parameter_column(spec)
                        for i, kk in enumerate(k)]).T
    graph = transition_matrices(spec, k, b, structure=structure, parameters=columns)
    own = loop.transition(k, b, factors)
    assert list(loop.states) == list(linear_states(structure))
    assert list(LOOP_STATES) == list(LINEAR_STATES)  # a loop without delay lines: the toolkit's states
    scale = np.max(np.abs(graph), axis=(1, 2))
    assert np.all(np.max(np.abs(own - graph), axis=(1, 2)) <= 1e-12 * scale)  # 1e-15 measured: 1,000 x below TIE_RTOL
    assert np.array_equal(own == 0.0, graph == 0.0)  # the same states feed nothing


@pytest.mark.parametrize("overrides", [[], ["controller.delay_samples=4", "controller.force_delay_samples=1",
                                             "controller.force_filter_order=2", "controller.force_filter_cutoff=80"]],
                         ids=["own", "delay_lines_and_second_order_filter"])
def test_the_checkers_stages_are_the_graphs_lifted_stages(overrides):
    spec = load_spec(ROOT / "specs" / "examples" / "harmonic_drive.toml", overrides)
    loop = sampled_loop(json.loads(json.dumps(spec_to_mapping(spec))))
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=spec.environment.stiffness_range[1])
    assert loop.substeps == structure.substeps == 8
    box = [("inertia", 0.95, 1.05), ("inductance", 0.9, 1.1)]
    p = loop_parameters(spec)
    G, S = lifted_cell(spec, structure, p, 300.0, 900.0, box)
    sigma = (0.3, -0.7, 0.4)
    f = box_point(sigma, box)
    k = 600.0 + 300.0 * sigma[0]
    from fuzzimp.certificate import polynomial_values

    own_G, own_S = loop.stages([k], p[PARAMETERS["impedance_damping"]], f)
    for own, graph in ((own_G[0], polynomial_values(G, [sigma])[0]), (own_S[0], polynomial_values(S, [sigma])[0])):
        np.testing.assert_allclose(own, graph, rtol=0, atol=1e-11 * np.abs(graph).max())


# ----------------------------------------------------------------------------- a verdict and its forgeries

SETTINGS = ["fuzzy.enabled=true", "fuzzy.damping_min=0.2", "fuzzy.damping_max=1.0", "verify.lmi_stiffness_points=2",
            "verify.box_certificate=true", "uncertainty.inertia=0.02", "uncertainty.damping=0.0",
            "uncertainty.torque_constant=0.0", "uncertainty.resistance=0.0", "uncertainty.inductance=0.02"]
# what a consistent forgery keeps in agreement: none of these may be the reason it is refused
LABEL_REASONS = ("manifest.json", "the law's range is", "the spec asks for", "is in no certified cell",
                 "the spec's tolerance box has", "the spec's grid", "the spec's are", "malformed",
                 "lmi_range_certificate labels")


@pytest.fixture(scope="module")
def spec():
    return apply_design(load_spec(ROOT / "specs" / "default.toml", SETTINGS), DEFAULT_DESIGN)


@pytest.fixture(scope="module")
def honest(spec) -> dict:
    checks = (check_lmi(spec), check_range_certificate(spec))
    assert all(c.passed for c in checks)  # the loop is certified on [0.2, 1.0]
    return json.loads(json.dumps(Verdict(checks=checks, provenance={"spec": spec_to_mapping(spec)}).to_dict()))


def _write(folder: Path, verdict: dict) -> Path:
    """The folder as a run writes it: verdict.json and a manifest hashing it (a forger re-hashes)."""
    with run_transaction(folder, command="verify") as stage:
        (stage / "verdict.json").write_text(json.dumps(verdict))
    return folder


def _points(v: dict) -> list[dict]:
    return next(c for c in v["checks"] if c["name"] == "lmi_common_lyapunov")["evidence"]["points"]


def _range(v: dict) -> dict:
    return next(c for c in v["checks"] if c["name"] == "lmi_range_certificate")["evidence"]


def _refusals(tmp_path: Path, verdict: dict) -> list[str]:
    findings = check_run(_write(tmp_path / "run", verdict))
    assert any(f.where == "manifest.json" and f.ok for f in findings)  # the hashes hold: refused on the loop
    failures = [f.line() for f in findings if not f.ok]
    assert failures, "the forgery was accepted"
    assert not [line for line in failures if any(r in line for r in LABEL_REASONS)], failures
    return failures


def test_an_honest_verdict_passes_with_every_record_tied_to_the_spec(honest, tmp_path, capsys):
    folder = _write(tmp_path / "run", honest)
    findings = check_run(folder)
    assert all(f.ok for f in findings), [f.line() for f in findings if not f.ok]
    texts = [f.text for f in findings]
    assert sum("recorded vertex matrices are the spec's loop" in t for t in texts) == 2  # both points
    assert sum("the recorded polynomial is the spec's loop" in t for t in texts) == 2 * len(_range(honest)["pieces"])
    assert sum("its piece" in t and "is the spec's loop" in t for t in texts) == len(_range(honest)["cells"])
    assert any("lies on the ends' segment" in t for t in texts)
    assert cli.main(["certificate", "check", str(folder)]) == 0
    assert "CERTIFICATE RE-VERIFIED" in capsys.readouterr().out


def _relabel_dampings(v: dict, lo: float, hi: float) -> None:
    """The law's damping range is [lo, hi] everywhere a label says it: the spec, the points' vertex
    dampings (verify.lmi_damping_points evenly), the range certificate's and its cells' ends."""
    v["provenance"]["spec"]["fuzzy"]["damping_min"], v["provenance"]["spec"]["fuzzy"]["damping_max"] = lo, hi
    n = int(v["provenance"]["spec"]["verify"]["lmi_damping_points"])
    for p in _points(v):
        p["vertex_damping"] = np.linspace(lo, hi, n).tolist()
    lmi = next(c for c in v["checks"] if c["name"] == "lmi_common_lyapunov")["evidence"]
    lmi["vertex_damping"] = np.linspace(lo, hi, n).tolist()
    _range(v)["dampings"] = [lo, hi]
    for cell in _range(v)["cells"]:
        cell["dampings"] = [lo, hi]


def test_relabelled_damping_ends_are_refused(honest, tmp_path):
    forged = copy.deepcopy(honest)
    _relabel_dampings(forged, 0.2, 1.5)  # claims B_max = 1.5 with B_max = 1.0's matrices
    failures = _refusals(tmp_path, forged)
    assert any("vertex B = 1.5: the recorded matrix differs from the spec's loop" in line
               for line in failures), failures
    assert any(line.startswith("FAIL piece 0") and "A at B = 1.5: the recorded polynomial" in line
               for line in failures), failures


def test_an_unstable_damping_range_relabelled_as_stable_is_refused(honest, tmp_path):
    forged = copy.deepcopy(honest)
    _relabel_dampings(forged, 0.02, 1.0)  # [0.2, 1.0]'s certificate claimed for [0.02, 1.0]
    # the oracle, independent of the checker: the graph's own matrices of the forged spec at B = 0.02
    claimed = spec_from_mapping(forged["provenance"]["spec"])
    lo, hi = claimed.environment.stiffness_range
    k = np.geomspace(lo, hi, 40)
    radius = float(np.max(spectral_radii(transition_matrices(claimed, k, np.full(k.size, 0.02)))))
    assert radius > 1.0  # the loop with B = 0.02 is unstable somewhere in the range
    failures = _refusals(tmp_path, forged)
    assert any("vertex B = 0.02: the recorded matrix differs from the spec's loop" in line for line in failures)
    assert any("A at B = 0.02: the recorded polynomial" in line for line in failures), failures
    # and what the checker proves is its own loop's: the recorded P does not make B = 0.02's matrix fall
    assert any("vertex B = 0.02: max eig(AᵀPA - rho² P)" in line and "is not <" in line for line in failures)
    assert any(line.startswith("FAIL cell ") and "max eig(AᵀPA" in line for line in failures), failures


def _relabel_box(v: dict, name: str, new: float) -> None:
    """The tolerance of factor ``name`` is ``new`` everywhere: each interval's ends mapped linearly from
    [1 - t, 1 + t] onto [1 - new, 1 + new] (the box's own ends exactly), so the cells still cover it."""
    t = float(v["provenance"]["spec"]["uncertainty"][name])
    v["provenance"]["spec"]["uncertainty"][name] = new

    def moved(x: float) -> float:
        return 1.0 - new if x == 1.0 - t else 1.0 + new if x == 1.0 + t else 1.0 + (x - 1.0) * new / t

    ev = _range(v)
    ev["plant_box"][name] = [moved(x) for x in ev["plant_box"][name]]
    for record in [*ev["cells"], *ev["pieces"]]:
        record["plant_box"][name] = [moved(x) for x in record["plant_box"][name]]


def test_relabelled_tolerance_bounds_are_refused(honest, tmp_path):
    forged = copy.deepcopy(honest)
    _relabel_box(forged, "inertia", 0.04)  # claims ±4 % of J with ±2 %'s polynomial
    failures = _refusals(tmp_path, forged)
    assert any(line.startswith("FAIL piece 0") and "the recorded polynomial at" in line
               and ("inertia x 0.96" in line or "inertia x 1.04" in line) for line in failures), failures
    assert not [line for line in failures if line.startswith("FAIL point")]  # the points are of the nominal plant


def test_relabelled_stiffness_ranges_are_refused(honest, tmp_path):
    forged = copy.deepcopy(honest)
    power = math.log(200.0) / math.log(100.0)  # [1, 100] -> [1, 200], log-affinely: the cells still cover it

    def moved(k: float) -> float:
        return 200.0 if k == 100.0 else 1.0 if k == 1.0 else k ** power

    forged["provenance"]["spec"]["environment"]["stiffness_range"] = [1.0, 200.0]
    for p in _points(forged):
        p["env_stiffness"] = moved(p["env_stiffness"])
    ev = _range(forged)
    ev["stiffness_range"] = [moved(k) for k in ev["stiffness_range"]]
    for record in [*ev["cells"], *ev["pieces"]]:
        record["stiffness"] = [moved(k) for k in record["stiffness"]]
    failures = _refusals(tmp_path, forged)
    assert any(line.startswith("FAIL point 1 (K_e = 200.0)") and "the recorded matrix differs" in line
               for line in failures), failures
    assert any(line.startswith("FAIL piece 0 (K_e in [1, ") and "the recorded polynomial at" in line
               for line in failures), failures


def test_a_scaled_polynomial_piece_is_refused(honest, tmp_path):
    forged = copy.deepcopy(honest)
    for poly in _range(forged)["pieces"][0]["polynomials"]:
        for term in poly["terms"]:
            term[1] *= 0.9999  # a slightly faster loop: the cells' P's still hold for it
    failures = _refusals(tmp_path, forged)
    assert any(line.startswith("FAIL piece 0") and "A at B = 0.2: the recorded polynomial" in line
               and "relative to its largest entry" in line for line in failures), failures
    # the cells are proved on the checker's own polynomial, and say their piece is not the loop
    assert any(line.startswith("FAIL cell 0") and "its piece 0 is not the spec's loop" in line for line in failures)
    assert not [line for line in failures if "max eig" in line]


def test_a_scaled_vertex_matrix_is_refused(honest, tmp_path):
    forged = copy.deepcopy(honest)
    A = np.array(_points(forged)[0]["vertex_matrices"][1])
    _points(forged)[0]["vertex_matrices"][1] = (0.999 * A).tolist()  # contracts faster: P still holds for it
    failures = _refusals(tmp_path, forged)
    assert failures == [line for line in failures if line.startswith(("FAIL point 0", "FAIL verdict"))], failures
    assert any("vertex B = 0.6: the recorded matrix differs from the spec's loop by 0.001" in line
               for line in failures), failures


def test_a_spec_edited_to_another_plant_is_refused(honest, tmp_path):
    forged = copy.deepcopy(honest)
    forged["provenance"]["spec"]["motor"]["inertia"] *= 1.5  # the certificate left as it was
    failures = _refusals(tmp_path, forged)
    assert any(line.startswith("FAIL point 0") and "the recorded matrix differs from the spec's loop" in line
               for line in failures), failures
    assert any(line.startswith("FAIL piece 0") and "the recorded polynomial at" in line for line in failures)


def test_the_evidence_s_own_labels_are_tied_to_the_spec(honest):
    from fuzzimp.certificate import check_verdict

    forged = copy.deepcopy(honest)
    _range(forged)["dampings"] = [0.2, 1.5]  # what the evidence says it covers, beside the cells' labels
    _range(forged)["plant_box"]["inertia"] = [0.9, 1.1]
    failures = [f.line() for f in check_verdict(forged) if not f.ok]
    assert failures == ["FAIL lmi_range_certificate labels: dampings [0.2, 1.5], the spec's damping ends [0.2, 1.0]; "
                        "plant_box {'inertia': [0.9, 1.1], 'inductance': [0.98, 1.02]}, the spec's tolerance box "
                        "{'inertia': [0.98, 1.02], 'inductance': [0.98, 1.02]}"], failures


def test_a_spec_edited_to_another_integration_is_refused(honest, tmp_path):
    forged = copy.deepcopy(honest)
    forged["provenance"]["spec"]["controller"]["substeps"] = 2  # two RK4 substeps claimed, one's matrices left
    assert _range(forged)["substeps"] == 1
    failures = _refusals(tmp_path, forged)
    assert any("lmi_range_certificate substeps: 1 RK4 substeps per sample recorded, the spec's loop takes 2" in line
               for line in failures), failures
    assert any(line.startswith("FAIL point 1") and "the recorded matrix differs from the spec's loop" in line
               for line in failures), failures
    # at K_e = 1 one and two substeps give matrices within TIE_RTOL of each other (RK4's error on slow
    # modes): the tie cannot tell them apart there, the substep count can; what is proved is the spec's
    assert not [line for line in failures if line.startswith("FAIL point 0")]


def test_a_delayed_loops_certificate_relabelled_as_undelayed_is_refused(tmp_path):
    # one sample of command delay keeps the undelayed loop's state names (previous_command is in
    # both): relabelling the spec's delay is the only edit, every label agrees and the hashes hold
    spec = apply_design(load_spec(ROOT / "specs" / "default.toml",
                                  ["controller.delay_samples=1", "verify.box_certificate=false",
                                   "verify.lmi_stiffness_points=2"]), DEFAULT_DESIGN)
    checks = (check_lmi(spec), check_range_certificate(spec))
    assert all(c.passed for c in checks)
    delayed = json.loads(json.dumps(Verdict(checks=checks, provenance={"spec": spec_to_mapping(spec)}).to_dict()))
    findings = check_run(_write(tmp_path / "honest", delayed))
    assert all(f.ok for f in findings), [f.line() for f in findings if not f.ok]  # the delayed loop's own: holds
    forged = copy.deepcopy(delayed)
    forged["provenance"]["spec"]["controller"]["delay_samples"] = 0
    failures = _refusals(tmp_path, forged)
    assert any("the recorded matrix differs from the spec's loop" in line for line in failures), failures
    assert any(line.startswith("FAIL piece 0") and "the recorded polynomial" in line for line in failures), failures


def test_the_refusal_names_the_entry_the_value_found_and_the_spec_s():
    from fuzzimp.certificate_claims import _tie, _tie_text

    own = np.array([[[1.0, 2.0], [0.0, 4.0]]])
    found = own.copy()
    found[0, 1, 1] = 4.02
    deviation, p, entry = _tie(found, own, ("a", "b"), ("a", "b"))
    assert p == 0 and abs(deviation - 0.005) < 1e-15 and deviation > TIE_RTOL
    assert _tie_text(deviation, entry) == ("differs from the spec's loop by 0.005 relative to its largest entry, "
                                           "balanced (entry b <- b: recorded 4.02, the spec's loop 4), more than "
                                           "TIE_RTOL = 1e-09")


# ----------------------------------------------------------------------------- a piece of high degree

HIGH_DEGREE = ["verify.box_certificate=true", "environment.stiffness_range=[200, 600]", "uncertainty.inertia=0",
               "uncertainty.damping=0", "uncertainty.torque_constant=0", "uncertainty.resistance=0",
               "uncertainty.inductance=0.05", "verify.lmi_stiffness_points=2"]


@pytest.fixture(scope="module")
def high_degree() -> dict:
    # the harmonic drive's eight RK4 substeps over one factor: A of degree 16 in K_e and 32 in 1/L, not lifted
    spec = load_spec(ROOT / "specs" / "examples" / "harmonic_drive.toml", HIGH_DEGREE)
    checks = (check_lmi(spec), check_range_certificate(spec))
    assert all(c.passed for c in checks) and not checks[1].evidence["lifted"]
    return json.loads(json.dumps(Verdict(checks=checks, provenance={"spec": spec_to_mapping(spec)}).to_dict()))


def test_a_high_degree_piece_is_tied_through_the_grids_lebesgue_bound(high_degree, tmp_path):
    # monomials of degree 32 interpolate badly; the record, tied at every point of the Lobatto grid, is then
    # within the grid's Lebesgue constant times its largest difference of the loop on its whole box
    findings = check_run(_write(tmp_path / "run", high_degree))
    assert all(f.ok for f in findings), [f.line() for f in findings if not f.ok]
    stood_in = [f.text for f in findings if "the recorded polynomial, tied at the grid, is within" in f.text]
    assert stood_in and all("degrees [16, 32]" in t for t in stood_in)
    spread = float(stood_in[0].split("is within ")[1].split(" ")[0])
    assert spread <= TIE_RTOL


def test_a_scaled_high_degree_piece_is_refused(high_degree, tmp_path):
    forged = copy.deepcopy(high_degree)
    for poly in _range(forged)["pieces"][0]["polynomials"]:
        for term in poly["terms"]:
            term[1] *= 0.9999
    failures = _refusals(tmp_path, forged)
    assert any(line.startswith("FAIL piece 0") and "A at B = 20: the recorded polynomial at" in line
               for line in failures), failures


def test_a_cell_outside_the_box_its_record_stands_for_is_refused(high_degree, tmp_path):
    forged = copy.deepcopy(high_degree)  # the range claimed to 700 N m/rad, the last cell stretched to it
    forged["provenance"]["spec"]["environment"]["stiffness_range"] = [200.0, 700.0]
    _range(forged)["stiffness_range"] = [200.0, 700.0]
    _points(forged)[-1]["env_stiffness"] = 700.0
    top = max(_range(forged)["cells"], key=lambda c: c["stiffness"][1])
    top["stiffness"][1] = 700.0
    failures = _refusals(tmp_path, forged)
    assert any("reaches outside its piece 0's box along env_stiffness" in line and "only inside it" in line
               for line in failures), failures
    assert any(line.startswith("FAIL point 1 (K_e = 700.0)") and "the recorded matrix differs" in line
               for line in failures), failures


# ----------------------------------------------------------------------------- a lifted verdict

@pytest.fixture(scope="module")
def lifted() -> dict:
    # the same axis through the sample's stages (the toolkit lifts a box whose A would be too large)
    from fuzzimp.verify import range_certificate

    spec = load_spec(ROOT / "specs" / "examples" / "harmonic_drive.toml", HIGH_DEGREE)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(range_certificate, "MAX_MONOMIALS", 0)
        checks = (check_lmi(spec), check_range_certificate(spec))
    assert all(c.passed for c in checks) and checks[1].evidence["lifted"]
    return json.loads(json.dumps(Verdict(checks=checks, provenance={"spec": spec_to_mapping(spec)}).to_dict()))


def test_a_lifted_verdict_ties_its_stages_and_a_foreign_admittance_is_refused(lifted, tmp_path):
    findings = check_run(_write(tmp_path / "honest", lifted))
    assert all(f.ok for f in findings), [f.line() for f in findings if not f.ok]
    texts = [f.text for f in findings]
    assert any("the controller stage G at B = 20: the recorded polynomial is the spec's loop" in t for t in texts)
    assert any("the RK4 substep S: the recorded polynomial is the spec's loop" in t for t in texts)
    assert any("records 8 RK4 substeps per sample, the spec's" in t for t in texts)
    forged = copy.deepcopy(lifted)  # the admittance's mass edited in the spec, the stages left
    forged["provenance"]["spec"]["impedance"]["mass"] *= 2.0
    failures = _refusals(tmp_path, forged)
    assert any(line.startswith("FAIL piece 0") and "the controller stage G at B = 20: the recorded polynomial at"
               in line for line in failures), failures
    assert not [line for line in failures if "the RK4 substep S:" in line]  # the plant is the spec's still


@pytest.mark.parametrize("path, value, fragment", [
    ("delay_samples", 11, "controller.delay_samples = 11: not a whole number in [0, 10]"),
    ("force_delay_samples", True, "controller.force_delay_samples = True: not a whole number in [0, 10]"),
    ("force_filter_order", 3, "controller.force_filter_order = 3: not one of (1, 2)"),
])
def test_the_checker_refuses_a_delay_line_or_filter_its_loop_cannot_build(path, value, fragment):
    mapping = json.loads(json.dumps(spec_to_mapping(load_spec(None, ["controller.force_filter_cutoff=40"]))))
    mapping["controller"][path] = value
    with pytest.raises(ValueError) as info:
        sampled_loop(mapping)
    assert fragment in str(info.value)


def test_the_checker_refuses_a_second_order_filter_without_a_cutoff():
    mapping = json.loads(json.dumps(spec_to_mapping(load_spec(None, []))))
    mapping["controller"]["force_filter_order"] = 2  # the cutoff stays 0
    with pytest.raises(ValueError, match="second-order force filter with cutoff 0.0 Hz"):
        sampled_loop(mapping)
