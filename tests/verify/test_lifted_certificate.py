"""The range certificate through the sample's stages (several RK4 substeps over a tolerance box).

Oracles: the loop's own transition matrices (the simulation graph's Jacobian of the whole sample,
each plant at its own parameters, evaluated numerically by CasADi), independent of the stages'
polynomials; the spectral radius of a single matrix, below which a one-matrix certificate must
exist and above which none can; trajectories of the loop's own matrices, along which V must fall;
and, for the failing cases, an instability shown by the loop's own matrices.
"""

from __future__ import annotations

import dataclasses

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from fuzzimp.certificate import check_verdict
from fuzzimp.design.model.linear import (
    box_cell,
    box_value,
    lifted_cell,
    spectral_radii,
    transition_matrices,
)
from fuzzimp.design.model.loop import FIXED_DAMPING, loop_parameters, loop_structure
from fuzzimp.design.optimisation.space import apply_design
from fuzzimp.design.requirements import PlantCase
from fuzzimp.design.spec import spec_to_mapping
from fuzzimp.specs import load_spec
from fuzzimp.verify import range_certificate
from fuzzimp.verify.checks import check_lmi, check_range_certificate
from fuzzimp.verify.lifted import lifted_certificate
from fuzzimp.verify.verdict import Verdict
from tests.verify.witness import check_without_the_toolkit, lyapunov_witness

ROOT = Path(__file__).resolve().parents[2]
HARMONIC = ROOT / "specs" / "examples" / "harmonic_drive.toml"
FACTORS = [("inertia", 0.95, 1.05), ("damping", 0.9, 1.1), ("torque_constant", 0.975, 1.025),
           ("resistance", 0.95, 1.05), ("inductance", 0.95, 1.05)]
# the harmonic-drive axis (8 RK4 substeps) over part of its range and its inertia tolerance, through
# its stages (MAX_MONOMIALS 0: its A polynomial would do here, the whole box's would not): seconds
SMALL = ["verify.box_certificate=true", "environment.stiffness_range=[200, 600]", "uncertainty.damping=0",
         "uncertainty.torque_constant=0", "uncertainty.resistance=0", "uncertainty.inductance=0"]


@pytest.fixture(autouse=True)
def _fresh_hints(monkeypatch, tmp_path):
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path / "cache"))


def _sigma(k, a, b, scale, factors):
    """The box coordinates of stiffness k and plant factors ``scale`` (J, L through 1/factor)."""
    sigma = [(k - 0.5 * (a + b)) / (0.5 * (b - a))]
    for name, lo, hi in factors:
        if name in ("inertia", "inductance"):
            u, u_lo, u_hi = 1.0 / scale[name], 1.0 / hi, 1.0 / lo
            sigma.append((u - 0.5 * (u_lo + u_hi)) / (0.5 * (u_hi - u_lo)))
        else:
            sigma.append((scale[name] - 0.5 * (lo + hi)) / (0.5 * (hi - lo)))
    return sigma


def _product(G, S, sigma, substeps):
    g, s = box_value(G, sigma), box_value(S, sigma)
    big = np.eye(g.shape[0])
    big[:4, :4] = s
    return np.delete(np.linalg.matrix_power(big, substeps) @ g, 3, axis=0)


@pytest.mark.parametrize("path, overrides", [
    (HARMONIC, []), (None, []), (None, ["controller.delay_samples=1", "controller.force_filter_cutoff=50"]),
    (None, ["controller.substeps=3"]),
], ids=["harmonic_8_substeps", "default", "delay_filter", "three_substeps"])
def test_the_stages_multiply_to_the_loops_own_matrix_at_random_plants_of_the_box(path, overrides):
    spec = load_spec(path, overrides)
    lo, hi = spec.environment.stiffness_range
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    a, b = lo * 2.0, lo * 3.0
    G, S = lifted_cell(spec, structure, loop_parameters(spec), a, b, FACTORS)
    assert S.shape[1:6] == (5,) * 5  # one substep's degree in every factor, whatever the substeps
    rng = np.random.default_rng(11)
    for _ in range(6):
        k = rng.uniform(a, b)
        scale = {name: rng.uniform(f_lo, f_hi) for name, f_lo, f_hi in FACTORS}
        column = PlantCase(k, tuple(scale.items())).parameter_column(spec)
        own = transition_matrices(spec, [k], structure=structure, parameters=column[:, None])[0]
        got = _product(G, S, _sigma(k, a, b, scale, FACTORS), structure.substeps)
        assert np.max(np.abs(got - own)) <= 1e-10 * np.max(np.abs(own))
    if structure.substeps == 1:  # and with one substep, E S G is A's own polynomial
        C = box_cell(spec, structure, loop_parameters(spec), a, b, FACTORS)
        sigma = [0.3, -0.2, 0.9, -1.0, 0.5, 0.1]
        assert np.max(np.abs(_product(G, S, sigma, 1) - box_value(C, sigma))) <= 1e-12 * np.max(np.abs(C))


def _random_stages(rng, kz: int, substeps: int, radius: float):
    """A random loop in stages: a 2-state plant block with its held input, kz - 2 memory states;
    the controller's stage scaled so that A = E S^n G has spectral radius ``radius``."""
    kw = kz + 1
    S = np.eye(kw)
    S[:3, :3] += 0.05 * rng.standard_normal((3, 3))
    S[2, :] = np.eye(kw)[2]  # the held input does not change in a substep
    G = rng.standard_normal((kw, kz))
    G[:2, :2] = np.eye(2) + 0.1 * rng.standard_normal((2, 2))
    G[:2, 2:] = 0.0  # the controller's stage copies the plant's states
    E = np.delete(np.eye(kw), 2, axis=0)  # the input dropped (after the plant's two states here)
    A = E @ np.linalg.matrix_power(S, substeps) @ G
    factor = radius / float(np.max(np.abs(np.linalg.eigvals(A))))
    G[2:] *= factor  # the controller's rows (input and memory)
    A = E @ np.linalg.matrix_power(S, substeps) @ G
    return G, S, E, A


@pytest.mark.parametrize("seed", range(4))
def test_one_loop_is_certified_just_above_its_spectral_radius_and_never_below(seed):
    rng = np.random.default_rng(seed)
    substeps = 4
    for _ in range(20):  # a loop whose radius the scaling can set (not every random draw)
        G, S, E, A = _random_stages(rng, 4, substeps, 0.8)
        radius = float(np.max(np.abs(np.linalg.eigvals(A))))
        if abs(radius - 0.8) < 1e-9:
            break
    H = S @ G
    above = lifted_certificate([H], [S], E, substeps, rho=1.02 * radius)
    assert above.feasible, above.reason
    assert len(above.Q) == substeps - 1
    # an independent witness: V falls by rho² along trajectories of the loop's own A
    z = rng.standard_normal((4, 50))
    for _ in range(30):
        nxt = A @ z
        v, v_next = np.einsum("ij,ik,kj->j", z, above.P, z), np.einsum("ij,ik,kj->j", nxt, above.P, nxt)
        assert np.all(v_next <= (1.02 * radius) ** 2 * v * (1 + 1e-12))
        z = nxt / np.linalg.norm(nxt, axis=0)
    below = lifted_certificate([H], [S], E, substeps, rho=0.99 * radius)  # no quadratic form can fall faster
    assert not below.feasible


def test_forms_affine_in_the_stage_hold_at_every_stage_when_found():
    # posed at the two end stages only: each answer must still hold at all of them (checked one by
    # one), and its forms step by one D; a restriction, so not every loop has them (the free forms do)
    found = 0
    for seed in range(100, 112):
        rng = np.random.default_rng(seed)
        substeps = 6
        G, S, E, A = _random_stages(rng, 4, substeps, 0.8)
        radius = float(np.max(np.abs(np.linalg.eigvals(A))))
        if not radius < 0.95:
            continue
        rho = 1.05 * radius
        cert = lifted_certificate([S @ G], [S], E, substeps, rho=rho, affine=True)
        assert lifted_certificate([S @ G], [S], E, substeps, rho=rho).feasible  # the free forms always
        if not cert.feasible:
            continue
        found += 1
        forms = [*cert.Q, E.T @ cert.P @ E]
        steps = [forms[j] - forms[j + 1] for j in range(len(forms) - 1)]
        assert all(np.allclose(d, steps[0], rtol=0, atol=1e-9 * np.max(np.abs(steps[0]))) for d in steps)
        for j in range(1, len(forms)):
            assert np.max(np.linalg.eigvalsh(S.T @ forms[j] @ S - forms[j - 1])) < -cert.margin, (seed, j)
        assert np.max(np.linalg.eigvalsh((S @ G).T @ forms[0] @ (S @ G) - rho * rho * cert.P)) < -cert.margin
        assert not lifted_certificate([S @ G], [S], E, substeps, rho=0.99 * radius, affine=True).feasible
    assert found >= 2


def test_where_the_affine_forms_find_nothing_the_free_ones_are_tried(monkeypatch):
    from fuzzimp.verify import lifted

    monkeypatch.setattr(range_certificate, "MAX_MONOMIALS", 0)
    calls = []

    def affine_never(*args, affine=False, **kwargs):
        calls.append(affine)
        if affine:
            return lifted.LiftedCertificate(False, None, (), 0.5, 1e-9, "no affine forms here")
        return lifted.lifted_certificate(*args, affine=False, **kwargs)

    monkeypatch.setattr(range_certificate, "lifted_certificate", affine_never)
    check = check_range_certificate(load_spec(HARMONIC, SMALL))
    assert check.passed, check.reason
    assert True in calls and False in calls and calls.index(False) > calls.index(True)


@pytest.fixture(scope="module")
def small_box(tmp_path_factory):
    """The small harmonic-drive box through its stages, a verdict holding it, and the cache
    folder holding its hints."""
    cache = tmp_path_factory.mktemp("lifted-hints")
    mp = pytest.MonkeyPatch()
    mp.setattr(range_certificate, "MAX_MONOMIALS", 0)
    mp.setenv("FIMP_CACHE_DIR", str(cache))
    try:
        spec = load_spec(HARMONIC, SMALL)
        check = check_range_certificate(spec)
        verdict = Verdict(checks=(check_lmi(spec), check), provenance={"spec": spec_to_mapping(spec)})
    finally:
        mp.undo()
    return spec, check, json.loads(json.dumps(verdict.to_dict())), cache


def test_a_box_with_eight_substeps_is_proved_through_its_stages(small_box):
    spec, check, _, _ = small_box
    e = check.evidence
    assert check.passed, check.reason
    assert e["lifted"] and e["substeps"] == 8 and e["decay_share"] == 1.0
    assert all(c["lifted"] and len(c["Q"]) == 7 for c in e["cells"])
    assert "through the sample's stages" in e["method"] and "through the sample's stages (8 RK4 substeps)" in check.worst_case
    worst, radius = lyapunov_witness(spec, e["cells"], 60, 3)
    assert worst < 0.0 and radius < e["rate"]  # each cell's own P falls along the loop's own matrices


def _cells(v):
    return next(c for c in v["checks"] if c["name"] == "lmi_range_certificate")["evidence"]["cells"]


def _pieces(v):
    return next(c for c in v["checks"] if c["name"] == "lmi_range_certificate")["evidence"]["pieces"]


def _failures(v):
    return [f.line() for f in check_verdict(v) if not f.ok]


def test_every_lifted_cell_is_re_verified_from_the_verdict_alone(small_box):
    _, check, verdict, _ = small_box
    findings = check_verdict(verdict)
    assert all(f.ok for f in findings), [f.line() for f in findings if not f.ok]
    assert sum("7 later substeps at" in f.text for f in findings) == len(check.evidence["cells"])
    assert sum("controller sample and first substep" in f.text for f in findings) == len(check.evidence["cells"])


def test_lifted_cells_are_re_checked_with_casadi_cvxpy_and_scipy_unimportable(small_box, tmp_path):
    result = check_without_the_toolkit(small_box[2], tmp_path / "run")
    assert result.returncode == 0, result.stderr
    assert "CODE 0" in result.stdout
    assert result.stdout.count("7 later substeps at") == len(_cells(small_box[2]))


def _edit_Q(v):
    Q = np.array(_cells(v)[2]["Q"][3])
    Q *= 0.9  # symmetric still: one stage's form no longer bounds the next
    _cells(v)[2]["Q"][3] = Q.tolist()


def _edit_first_Q(v):
    Q = np.array(_cells(v)[1]["Q"][0])
    Q *= 1.1  # the first stage's bound by rho² P no longer holds
    _cells(v)[1]["Q"][0] = Q.tolist()


def _drop_Q(v):
    del _cells(v)[0]["Q"][-1]


def _edit_input_scaling(v):
    _cells(v)[3]["input_scaling"] *= 3.0


def _edit_substep(v):
    terms = _pieces(v)[_cells(v)[4]["piece"]]["substep"]["terms"]
    assert terms[0][0] == 0  # the substep's θ -> θ entry at the cell's centre (1 + a little)
    terms[0][1] *= 1.01  # the substep now stretches θ by 1 %: far more than any cell's decrease


def _edit_substeps(v):
    _pieces(v)[_cells(v)[0]["piece"]]["substeps"] = 7


def _edit_not_lifted(v):
    del _cells(v)[5]["lifted"]


def _edit_plant_state(v):
    cell = _cells(v)[6]  # a plant state left out (the substep acts on it)
    del cell["states"][0]
    del cell["state_scaling"][0]
    cell["P"] = [row[1:] for row in cell["P"][1:]]
    cell["Q"] = [[row[1:] for row in Q[1:]] for Q in cell["Q"]]


def _swap_plant_states(v):
    cell = _cells(v)[6]  # θ and ω recorded the other way round (P permuted to match)
    cell["states"][0], cell["states"][1] = cell["states"][1], cell["states"][0]
    P = np.array(cell["P"])
    order = [1, 0] + list(range(2, P.shape[0]))
    cell["P"] = P[np.ix_(order, order)].tolist()


def _edit_asymmetric_Q(v):
    Q = np.array(_cells(v)[7]["Q"][1])
    Q[0, 1] += 1e-3
    _cells(v)[7]["Q"][1] = Q.tolist()


@pytest.mark.parametrize("edit, reason", [
    (_edit_Q, "cell 2 ("),
    (_edit_first_Q, "max eig(HᵀQ_1H - rho² P)"),
    (_drop_Q, "6 stage forms Q for 8 substeps"),
    (_edit_input_scaling, "cell 3 ("),
    (_edit_substep, "cell 4 ("),
    (_edit_substeps, "stage forms Q for 7 substeps"),
    (_edit_not_lifted, "the cell is not lifted but piece"),
    (_edit_plant_state, "are not all kept first"),
    (_swap_plant_states, "are not all kept first"),
    (_edit_asymmetric_Q, "Q[1] is not symmetric"),
], ids=lambda f: f.__name__ if callable(f) else "")
def test_each_kind_of_edit_to_a_lifted_cell_fails_the_re_check(small_box, edit, reason):
    edited = copy.deepcopy(small_box[2])
    edit(edited)
    failures = _failures(edited)
    assert any(reason in line for line in failures), failures


def test_a_lifted_runs_cells_are_re_verified_not_trusted(small_box, monkeypatch):
    spec, first, _, cache = small_box
    monkeypatch.setattr(range_certificate, "MAX_MONOMIALS", 0)
    monkeypatch.setenv("FIMP_CACHE_DIR", str(cache))  # where the fixture's run left its hints
    assert first.evidence["solves"] > 0
    spec = dataclasses.replace(spec, compute=dataclasses.replace(spec.compute, certificate_hints=True))
    again = range_certificate.certify_range(spec)
    assert again.hints_reused and again.solves == first.evidence["solves"] and not again.failed
    assert [c["stiffness"] for c in again.cells] == [c["stiffness"] for c in first.evidence["cells"]]
    path = range_certificate._hint_path(spec)
    hint = json.loads(path.read_text())
    Q = np.array(hint["cells"][2]["Q"][0])
    hint["cells"][2]["Q"][0] = (Q * 1.2).tolist()  # the first stage no longer bounded by rho² P
    path.write_text(json.dumps(hint))
    refused = range_certificate.certify_range(spec)
    assert not refused.hints_reused and refused.solves > 0 and not refused.failed


def test_with_one_substep_the_stages_prove_the_shipped_design_s_box(monkeypatch):
    # the first stage H = S G is A's own polynomial with one substep: the lifted proof is the
    # one-sample one, and proves the box (J and L here) at the decay rate as it does
    monkeypatch.setattr(range_certificate, "MAX_MONOMIALS", 0)
    spec = apply_design(load_spec(ROOT / "specs" / "default.toml", ["uncertainty.damping=0", "uncertainty.resistance=0",
                                                                    "uncertainty.torque_constant=0"]),
                        json.loads((ROOT / "specs" / "default.design.json").read_text())["parameters"])
    check = check_range_certificate(spec)
    assert check.passed, check.reason
    assert check.evidence["lifted"] and check.evidence["decay_share"] == 1.0
    assert all(c["Q"] == [] for c in check.evidence["cells"])


def test_a_lifted_cell_without_a_certificate_fails_the_check(monkeypatch):
    from fuzzimp.verify.lifted import LiftedCertificate

    monkeypatch.setattr(range_certificate, "MAX_MONOMIALS", 0)
    monkeypatch.setattr(range_certificate, "lifted_certificate",
                        lambda *a, **k: LiftedCertificate(False, None, (), 0.5, 1e-9, "infeasible here"))
    check = check_range_certificate(load_spec(HARMONIC, SMALL))
    assert not check.passed and check.value > 0
    assert "infeasible here" in check.reason and not check.evidence["cells"]


def test_the_direct_drive_box_fails_with_an_unstable_plant_of_its_box():
    # 6 RK4 substeps: its box is taken on through the stages, and the scan before any cell finds a
    # plant of the box that is unstable; the oracle is the loop's own matrix at that plant
    spec = load_spec(ROOT / "specs" / "examples" / "direct_drive.toml", ["verify.box_certificate=true"])
    check = check_range_certificate(spec)
    assert not check.passed and check.evidence["lifted"] and check.evidence["substeps"] == 6
    ce = check.evidence["counterexample"]
    column = PlantCase(ce["env_stiffness"], tuple(ce["plant_scale"].items())).parameter_column(spec)
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=spec.environment.stiffness_range[1])
    own = transition_matrices(spec, [ce["env_stiffness"]], [ce["damping"]], structure=structure,
                              parameters=column[:, None])
    assert float(spectral_radii(own)[0]) >= 1.0
    assert "counterexample" in check.reason


def test_a_box_with_more_substeps_than_the_stages_take_on_is_refused_saying_what_to_do():
    spec = load_spec(HARMONIC, ["controller.substeps=17"])
    check = check_range_certificate(spec)
    assert not check.passed and check.value == 1.0
    assert "17 RK4 substeps" in check.reason and "verify.box_certificate = false" in check.reason
    assert check.evidence["solves"] == 0 and not check.evidence["cells"]


def test_with_a_fuzzy_law_the_controller_stage_must_lie_on_its_damping_segment(monkeypatch):
    # a lifted cell takes G's control points at B_min and B_max: G itself (not only A) must be affine
    # in 1/det(B); on the real loop it is to rounding, judged here against a tolerance nothing meets
    monkeypatch.setattr(range_certificate, "MAX_MONOMIALS", 0)
    spec = load_spec(None, ["fuzzy.enabled=true", "controller.substeps=2", "verify.box_certificate=true"])
    lo, hi = spec.environment.stiffness_range
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    dampings = (spec.fuzzy.damping_min, spec.fuzzy.damping_max)
    residual = range_certificate._damping_segment_residual(spec, structure, dampings, lo, hi, stage=True)
    assert residual < 1e-12
    real = range_certificate._damping_segment_residual  # A on its segment as it is; G as if it were not
    monkeypatch.setattr(range_certificate, "_damping_segment_residual",
                        lambda *args, stage=False: 1e-3 if stage else real(*args))
    check = check_range_certificate(spec)
    assert not check.passed and check.value == 1.0
    assert "the controller's stage G(K_e, B) at interior dampings is off the segment" in check.reason
