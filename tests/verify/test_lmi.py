"""Tests of verify.lmi: common quadratic Lyapunov certificates for matrix polytopes.

Every feasible certificate is re-checked here with numpy, independently of the module's own
re-verification, and rates are compared with values known in closed form.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzimp.errors import SolverFailure, SpecError
from fuzzimp.verify import lmi
from fuzzimp.verify.lmi import STABILITY_RHO_GAP, common_lyapunov

# Test-side strictness for the independent check of a returned P (normalised to max eig 1).
CHECK_MARGIN = 1e-9
# Allowed distance between a found rate and a closed-form optimum, beyond the bisection
# bracket: covers the module's own margin and solver accuracy near the boundary.
RATE_SLACK = 1e-5


def rotation(angle: float) -> np.ndarray:
    return np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])


def spectral_radius(matrix: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


def assert_certifies(certificate: lmi.LyapunovCertificate, vertices: list[np.ndarray]) -> None:
    """Independent numpy check: P > 0 and A_i^T P A_i - rho^2 P < 0 for every vertex."""
    assert certificate.feasible
    P = np.asarray(certificate.P)
    assert P.shape == vertices[0].shape
    np.testing.assert_allclose(P, P.T, atol=1e-12)
    eigenvalues = np.linalg.eigvalsh(P)
    assert eigenvalues[-1] == pytest.approx(1.0, abs=1e-12)  # normalised as documented
    assert eigenvalues[0] > CHECK_MARGIN
    assert certificate.min_eig_P == pytest.approx(eigenvalues[0], rel=1e-9, abs=1e-15)
    rho = certificate.decay_rate
    assert 0.0 < rho < 1.0
    for matrix in vertices:
        lhs = matrix.T @ P @ matrix - rho**2 * P
        assert np.max(np.linalg.eigvalsh(0.5 * (lhs + lhs.T))) < -CHECK_MARGIN
    decrease = max(np.max(np.linalg.eigvalsh(m.T @ P @ m - P)) for m in vertices)
    assert certificate.max_eig_decrease == pytest.approx(decrease, rel=1e-9, abs=1e-15)
    assert certificate.max_eig_decrease < 0.0
    # Any certificate's rate bounds every spectral radius, also of products of two vertices.
    for first, second in itertools.product(vertices, repeat=2):
        assert spectral_radius(first @ second) <= rho**2 * (1 + 1e-12)


def similar_orthogonal_polytope(
    radii: list[float], angles: list[float], similarity: np.ndarray
) -> list[np.ndarray]:
    """A_i = r_i S R(angle_i) S^-1: P = S^-T S^-1 gives rate max r_i, which is optimal."""
    inverse = np.linalg.inv(similarity)
    return [r * similarity @ rotation(a) @ inverse for r, a in zip(radii, angles)]


# --- known optimum -------------------------------------------------------------------------


def test_scaled_rotations_have_rate_of_their_radius() -> None:
    vertices = [0.9 * rotation(angle) for angle in (0.1, 0.7, 2.0, -1.3)]
    certificate = common_lyapunov(vertices, rho_tol=1e-6)
    assert_certifies(certificate, vertices)
    assert 0.9 < certificate.decay_rate <= 0.9 + 1e-6 + RATE_SLACK
    assert certificate.status == "optimal"
    assert certificate.reason == ""
    assert certificate.bisection_steps > 0
    assert certificate.solve_time > 0.0


def test_normal_block_polytope_rate_is_largest_spectral_radius() -> None:
    rng = np.random.default_rng(7)
    basis, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    vertices = []
    for radius in (0.6, 0.75, 0.7):
        blocks = [radius * rotation(rng.uniform(0, 3)) for _ in range(3)]
        vertices.append(basis @ scipy.linalg.block_diag(*blocks) @ basis.T)
    certificate = common_lyapunov(vertices, rho_tol=1e-6)
    assert_certifies(certificate, vertices)
    assert certificate.decay_rate == pytest.approx(0.75, abs=1e-6 + RATE_SLACK)


def test_non_normal_single_matrix_rate_approaches_spectral_radius() -> None:
    # For one diagonalisable A the infimum over quadratic certificates is rho(A).
    eigenvectors = np.array([[1.0, 0.5, 0.2], [0.0, 1.0, -0.4], [0.3, 0.0, 1.0]])
    matrix = eigenvectors @ np.diag([0.8, -0.5, 0.3]) @ np.linalg.inv(eigenvectors)
    assert np.linalg.norm(matrix, 2) > 0.85  # P = I would not reach the optimum
    certificate = common_lyapunov([matrix], rho_tol=1e-6)
    assert_certifies(certificate, [matrix])
    assert certificate.decay_rate == pytest.approx(0.8, abs=1e-6 + RATE_SLACK)


@settings(derandomize=True, max_examples=8, deadline=None)
@given(
    radii=st.lists(st.floats(0.2, 0.95), min_size=1, max_size=4),
    angle_seed=st.integers(0, 2**16),
    shear=st.floats(-1.5, 1.5),
)
def test_similar_orthogonal_polytope_rate_is_largest_radius(
    radii: list[float], angle_seed: int, shear: float
) -> None:
    angles = list(np.random.default_rng(angle_seed).uniform(-math.pi, math.pi, len(radii)))
    vertices = similar_orthogonal_polytope(radii, angles, np.array([[1.0, shear], [0.0, 1.0]]))
    certificate = common_lyapunov(vertices, rho_tol=1e-6)
    assert_certifies(certificate, vertices)
    assert certificate.decay_rate == pytest.approx(max(radii), abs=1e-6 + RATE_SLACK)


def test_scaling_all_vertices_scales_the_rate() -> None:
    sheared = np.array([[0.5, 0.6], [0.0, 0.5]])
    vertices = [sheared, 0.7 * rotation(1.0)]
    base = common_lyapunov(vertices, rho_tol=1e-7)
    assert_certifies(base, vertices)
    # The optimum is strictly inside the trivial bounds (largest spectral radius below,
    # P = I above), so the property is not satisfied by a trivial answer.
    assert 0.7 + 1e-3 < base.decay_rate < np.linalg.norm(sheared, 2) - 1e-3
    for factor in (0.5, 0.8):
        scaled_vertices = [factor * m for m in vertices]
        scaled = common_lyapunov(scaled_vertices, rho_tol=1e-7)
        assert_certifies(scaled, scaled_vertices)
        assert scaled.decay_rate == pytest.approx(factor * base.decay_rate, abs=RATE_SLACK)


def test_typical_closed_loop_size() -> None:
    # Size of the caller's problem: 10 states, 8 vertices, sampled at 10 ms with states of
    # very different scale; fixed seed, so the answer is reproducible.
    rng = np.random.default_rng(0)
    states = 10
    base = rng.standard_normal((states, states))
    base -= (np.max(np.linalg.eigvals(base).real) + 1.0) * np.eye(states)
    direction = 0.3 * rng.standard_normal((states, states))
    units = np.diag(10.0 ** rng.uniform(-1.5, 1.5, states))
    vertices = [
        units @ scipy.linalg.expm(0.01 * (base + s * direction)) @ np.linalg.inv(units)
        for s in np.linspace(-1.0, 1.0, 8)
    ]
    certificate = common_lyapunov(vertices)
    assert_certifies(certificate, vertices)
    assert certificate.decay_rate >= max(certificate.spectral_radii)
    assert certificate.solve_time < 30.0  # generous: measured ~1.5 s on 2 cores


# --- infeasible ----------------------------------------------------------------------------


def test_stable_vertices_without_common_quadratic_function_are_infeasible() -> None:
    first = np.array([[0.5, 2.0], [0.0, 0.5]])
    second = first.T.copy()
    assert spectral_radius(first) < 1 and spectral_radius(second) < 1
    # A common P would make both P-norm contractions, hence their product too:
    # rho(A1 A2) <= |A1 A2|_P < 1. The product is unstable, so no CQLF exists.
    assert spectral_radius(first @ second) > 1
    certificate = common_lyapunov([first, second])
    assert not certificate.feasible
    assert certificate.P is None
    assert math.isnan(certificate.decay_rate)
    assert "does not prove instability" in certificate.reason
    assert certificate.bisection_steps == 0


@pytest.mark.parametrize(
    ("unstable", "radius_text"),
    [
        (np.array([[1.05, 0.0], [0.3, 0.2]]), "1.05"),
        (np.diag([1.0, 0.5]), "spectral radius 1 "),
        (np.array([[0.0, -1.2], [1.2, 0.0]]), "1.2"),
    ],
)
def test_vertex_with_spectral_radius_at_least_one_is_named(
    unstable: np.ndarray, radius_text: str
) -> None:
    vertices = [0.5 * np.eye(2), 0.3 * rotation(1.0), unstable]
    certificate = common_lyapunov(vertices)
    assert not certificate.feasible
    assert certificate.P is None
    assert "vertex_matrices[2]" in certificate.reason
    assert radius_text in certificate.reason
    assert ">= 1: that vertex alone is not asymptotically stable" in certificate.reason
    assert certificate.status == "not_solved"
    assert certificate.spectral_radii[2] >= 1.0


def test_vertex_within_stability_gap_is_named() -> None:
    vertices = [np.diag([1.0 - 0.1 * STABILITY_RHO_GAP, 0.0]), 0.5 * np.eye(2)]
    certificate = common_lyapunov(vertices)
    assert not certificate.feasible
    assert "vertex_matrices[0]" in certificate.reason
    assert "STABILITY_RHO_GAP" in certificate.reason


# --- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("vertices", "field"),
    [
        ([], "vertex_matrices"),
        (np.eye(2), "vertex_matrices"),  # one matrix not wrapped in a list
        (42, "vertex_matrices"),
        ([np.ones((2, 3))], "vertex_matrices[0]"),
        ([np.ones(3)], "vertex_matrices[0]"),
        ([np.zeros((0, 0))], "vertex_matrices[0]"),
        ([np.eye(2), np.eye(3)], "vertex_matrices[1]"),
        ([np.eye(2), np.array([[0.1, np.nan], [0.0, 0.1]])], "vertex_matrices[1]"),
        ([np.array([[np.inf, 0.0], [0.0, 0.1]])], "vertex_matrices[0]"),
        ([np.eye(2) * (0.5 + 0.1j)], "vertex_matrices[0]"),
        ([[["a", "b"], ["c", "d"]]], "vertex_matrices[0]"),
    ],
)
def test_bad_vertex_matrices_raise_spec_error(vertices: object, field: str) -> None:
    with pytest.raises(SpecError) as caught:
        common_lyapunov(vertices)  # type: ignore[arg-type]
    assert caught.value.field == field


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("margin", 0.0),
        ("margin", math.nan),
        ("rho_tol", 1.5),
        ("rho_tol", True),
        ("max_bisection", -1),
        ("max_bisection", 2.5),
        ("solver", "NO_SUCH_SOLVER"),
        ("modelling", "sdpa"),
    ],
)
def test_bad_options_raise_spec_error(option: str, value: object) -> None:
    with pytest.raises(SpecError) as caught:
        common_lyapunov([0.5 * np.eye(2)], **{option: value})
    assert caught.value.field == option


# --- the solver is not trusted -------------------------------------------------------------


def fake_solve(status: str, slack: float, solver_P: np.ndarray):
    def solve(self, rho: float, solver: str):
        return status, slack, solver_P.copy()

    return solve


# Both postings of the SDP (verify.lmi, "Numerical formulation"): the family whose solve the fakes
# replace, the modelling that selects it, and the error its solver raises.
POSINGS = {"direct": (lmi._ClarabelFamily, RuntimeError), "cvxpy": (lmi._LmiFamily, cp.error.SolverError)}


@pytest.fixture(params=list(POSINGS))
def posing(request):
    family, error = POSINGS[request.param]
    return request.param, family, error


@pytest.mark.parametrize(
    ("status", "solver_P", "expected"),
    [
        # "optimal" with a P that does not decrease V at vertex 0
        ("optimal", np.eye(2), "re-verification failed at vertex_matrices[0]"),
        # "optimal" with an indefinite P
        ("optimal", np.diag([1.0, -1.0]), "re-verification failed: min eig P"),
        # "optimal" with nan entries
        ("optimal", np.full((2, 2), np.nan), "re-verification failed: the solver returned a non"),
        # a valid P (computed below) is still rejected when the status is inaccurate
        ("optimal_inaccurate", None, "'optimal_inaccurate' is not 'optimal'"),
    ],
)
def test_solver_answer_failing_reverification_is_rejected(
    monkeypatch: pytest.MonkeyPatch, status: str, solver_P: np.ndarray | None, expected: str, posing
) -> None:
    modelling, family, _ = posing
    vertices = [np.array([[0.5, 1.5], [0.0, 0.5]]), np.array([[0.4, 0.0], [0.0, 0.6]])]
    genuine = common_lyapunov(vertices, modelling=modelling)
    assert_certifies(genuine, vertices)  # a certificate exists: failures below are the fakes'
    if solver_P is None:
        solver_P = np.asarray(genuine.P)
    monkeypatch.setattr(family, "solve", fake_solve(status, 0.1, solver_P))
    certificate = common_lyapunov(vertices, modelling=modelling)
    assert not certificate.feasible
    assert certificate.P is None
    assert math.isnan(certificate.decay_rate)
    assert expected in certificate.reason
    assert certificate.status == status


def test_non_positive_slack_is_reported_as_lmi_infeasibility(monkeypatch: pytest.MonkeyPatch, posing) -> None:
    modelling, family, _ = posing
    monkeypatch.setattr(family, "solve", fake_solve("optimal", -1e-3, np.eye(2)))
    certificate = common_lyapunov([np.array([[0.5, 1.5], [0.0, 0.5]])], modelling=modelling)
    assert not certificate.feasible
    assert "no strictly feasible point" in certificate.reason


def test_inaccurate_answers_during_bisection_are_not_accepted(monkeypatch: pytest.MonkeyPatch, posing) -> None:
    modelling, family, _ = posing
    genuine_solve = family.solve

    def solve(self, rho: float, solver: str):
        status, slack, solver_P = genuine_solve(self, rho, solver)
        if rho < 1.0 - STABILITY_RHO_GAP:
            return "optimal_inaccurate", slack, solver_P
        return status, slack, solver_P

    monkeypatch.setattr(family, "solve", solve)
    vertices = [0.5 * rotation(angle) for angle in (0.2, 1.1)]
    certificate = common_lyapunov(vertices, modelling=modelling)
    assert_certifies(certificate, vertices)
    # Only the stability solve was accepted, so the rate could not be improved from it.
    assert certificate.decay_rate == 1.0 - STABILITY_RHO_GAP
    assert certificate.bisection_steps > 0


def test_solver_error_in_stability_check_raises(monkeypatch: pytest.MonkeyPatch, posing) -> None:
    modelling, family, error = posing

    def solve(self, rho: float, solver: str):
        raise error("simulated crash")

    monkeypatch.setattr(family, "solve", solve)
    with pytest.raises(SolverFailure) as caught:
        common_lyapunov([0.5 * np.eye(2)], modelling=modelling)
    assert caught.value.status == "solver_error"
    assert "simulated crash" in str(caught.value)


def test_solver_error_during_bisection_keeps_verified_certificate(monkeypatch: pytest.MonkeyPatch, posing) -> None:
    modelling, family, error = posing
    genuine_solve = family.solve

    def solve(self, rho: float, solver: str):
        if rho < 0.9:
            raise error("simulated crash")
        return genuine_solve(self, rho, solver)

    monkeypatch.setattr(family, "solve", solve)
    vertices = [0.5 * np.eye(2)]
    certificate = common_lyapunov(vertices, modelling=modelling)
    assert_certifies(certificate, vertices)
    assert 0.9 <= certificate.decay_rate < 0.9 + 1e-5


def test_the_direct_posing_gives_cvxpys_decay_rates_on_the_shipped_designs_vertex_sets(monkeypatch) -> None:
    """cvxpy as the oracle of the Clarabel posing: every vertex set the LMI check solves on the
    shipped fixed and fuzzy designs is certified by both or by neither, at the same rate to the
    bisection's width (measured: the same bits), each P passing its own re-check."""
    from fuzzimp.design.optimisation.space import apply_design
    from fuzzimp.specs import load_spec
    from fuzzimp.verify import checks

    captured = []
    monkeypatch.setattr(checks, "common_lyapunov", lambda vertices: captured.append(vertices) or
                        common_lyapunov(vertices))
    for spec_file, design in (("default", "default"), ("fuzzy", "fuzzy")):
        spec = load_spec(f"specs/{spec_file}.toml")
        record = json.loads(open(f"specs/{design}.design.json", encoding="utf-8").read())
        checks.check_lmi(apply_design(spec, record["parameters"]))
    assert len(captured) >= 10
    answers = [(common_lyapunov(vertices), common_lyapunov(vertices, modelling="cvxpy")) for vertices in captured]
    assert sum(direct.feasible for direct, _ in answers) >= 8  # (the check also tries sets with no CQLF)
    for vertices, (direct, via_cvxpy) in zip(captured, answers):
        assert direct.feasible == via_cvxpy.feasible, (direct.reason, via_cvxpy.reason)
        if direct.feasible:
            assert abs(direct.decay_rate - via_cvxpy.decay_rate) <= lmi.DEFAULT_RHO_TOL
            assert_certifies(direct, vertices)
            assert_certifies(via_cvxpy, vertices)


def test_direct_modelling_takes_clarabel_alone() -> None:
    with pytest.raises(SpecError) as caught:
        common_lyapunov([0.5 * np.eye(2)], solver="SCS", modelling="direct")
    assert caught.value.field == "solver" and "modelling = 'cvxpy'" in str(caught.value)


def test_max_bisection_limits_the_solves() -> None:
    vertices = [0.5 * rotation(0.4)]
    certificate = common_lyapunov(vertices, max_bisection=3)
    assert_certifies(certificate, vertices)
    assert certificate.bisection_steps == 3
    # Three halvings of (0.5, 1 - gap) leave the rate within 1/8 of that bracket.
    assert certificate.decay_rate <= 0.5 + (0.5 - STABILITY_RHO_GAP) / 8 + 1e-12


# --- result bundle -------------------------------------------------------------------------


def test_certificate_serialises_to_strict_json() -> None:
    vertices = [0.9 * rotation(0.1), 0.8 * np.eye(2)]
    feasible = common_lyapunov(vertices)
    data = json.loads(json.dumps(feasible.to_dict(), allow_nan=False))
    assert data["feasible"] is True
    np.testing.assert_allclose(np.array(data["P"]), feasible.P)
    np.testing.assert_allclose(np.array(data["vertex_matrices"]), np.array(vertices))
    assert data["decay_rate"] == feasible.decay_rate
    assert data["margin"] == lmi.DEFAULT_MARGIN

    infeasible = common_lyapunov([np.diag([1.2, 0.1])])
    data = json.loads(json.dumps(infeasible.to_dict(), allow_nan=False))
    assert data["feasible"] is False
    assert data["P"] is None and data["decay_rate"] is None
    assert "vertex_matrices[0]" in data["reason"]


def test_certificate_arrays_are_read_only_copies() -> None:
    source = 0.5 * np.eye(2)
    certificate = common_lyapunov([source])
    source[0, 0] = 5.0
    assert certificate.vertex_matrices[0][0, 0] == 0.5
    with pytest.raises(ValueError):
        certificate.P[0, 0] = 2.0  # type: ignore[index]
    with pytest.raises(ValueError):
        certificate.vertex_matrices[0][0, 0] = 2.0


# --- the direct Clarabel formulation (the range certificate's many small SDPs) --------------


def _random_family(seed: int, feasible_hint: float) -> list[np.ndarray]:
    """Vertices A_i = r S R(θ_i) S⁻¹ (common P when r < 1) perturbed by a non-normal term."""
    rng = np.random.default_rng(seed)
    similarity = np.eye(3) + 0.5 * rng.standard_normal((3, 3))
    inverse = np.linalg.inv(similarity)
    out = []
    for angle in rng.uniform(0, math.pi, 3):
        block = np.zeros((3, 3))
        block[:2, :2] = rotation(angle)
        block[2, 2] = 0.5
        out.append(feasible_hint * similarity @ block @ inverse + 0.05 * rng.standard_normal((3, 3)))
    return out


@pytest.mark.parametrize("seed", range(12))
def test_the_direct_clarabel_sdp_agrees_with_the_cvxpy_one(seed: int) -> None:
    """Peer oracle: the cvxpy formulation of the same SDP (common_lyapunov at the stability rate).
    A P it returns is checked independently; where the two disagree the case must lie within the
    solvers' tolerance of the feasibility boundary (never seen on these seeds)."""
    vertices = _random_family(seed, feasible_hint=[0.8, 0.95, 1.0, 1.05][seed % 4])
    direct = lmi.stability_certificate(vertices)
    peer = common_lyapunov(vertices, max_bisection=0)
    assert direct.feasible == peer.feasible, (direct.reason, peer.reason)
    if direct.feasible:
        P = np.asarray(direct.P)
        assert np.min(np.linalg.eigvalsh(P)) > CHECK_MARGIN
        rho = 1.0 - STABILITY_RHO_GAP
        for matrix in vertices:
            assert np.max(np.linalg.eigvalsh(matrix.T @ P @ matrix - rho**2 * P)) < -CHECK_MARGIN
    else:
        assert direct.P is None and direct.reason


def test_the_direct_sdp_on_the_loops_own_vertices_agrees_with_cvxpy() -> None:
    from fuzzimp.design.model.linear import minimal_coordinates, transition_matrices
    from fuzzimp.specs import load_spec

    spec = load_spec(Path(__file__).resolve().parents[2] / "specs" / "fuzzy.toml", [])  # the seed, fuzzy
    b = np.array([spec.fuzzy.damping_min, spec.fuzzy.damping_max])
    for k, expected in ((31.6, True), (1.0, False)):  # README: certified at 31.6, not at 1 N m/rad
        vertices, _, _ = minimal_coordinates(transition_matrices(spec, [k, k], b))
        direct = lmi.stability_certificate(list(vertices)).feasible
        assert direct == common_lyapunov(list(vertices), max_bisection=0).feasible == expected


def _certificate_in_child(conn) -> None:
    import numpy as np

    from fuzzimp.verify.lmi import stability_certificate

    rng = np.random.default_rng(1)
    base = rng.normal(size=(10, 10))  # 25 matrices of 10 states: faer factorises it in parallel
    base *= 0.9 / max(abs(np.linalg.eigvals(base)))
    cert = stability_certificate([base + 0.01 * rng.normal(size=(10, 10)) for _ in range(25)], rho=0.999)
    conn.send(bool(cert.feasible))


def test_a_certificate_in_a_process_forked_after_the_parent_used_clarabels_threads_finishes(monkeypatch):
    """The verification forks its second process (the range certificate) after its first has
    solved SDPs; Clarabel's faer factorisation runs on rayon's thread pool, whose threads a fork
    does not copy, so a child's faer solve waited forever (a commission run hung). The
    certificates factorise with QDLDL: the child finishes. The parent here solves with faer on
    purpose (a 30-state SDP: large enough for faer to start rayon's pool), as any library in the
    process might."""
    import multiprocessing

    import numpy as np

    import fuzzimp.verify.lmi as lmi

    rng = np.random.default_rng(0)
    family = []
    for _ in range(4):
        A = rng.normal(size=(30, 30))
        family.append(A * 0.9 / max(abs(np.linalg.eigvals(A))))
    with monkeypatch.context() as patch:
        patch.setattr(lmi, "_CLARABEL_METHOD", {"direct_solve_method": "faer"})
        lmi.stability_certificate(family, rho=0.999)
    parent, child = multiprocessing.get_context("fork").Pipe()
    process = multiprocessing.get_context("fork").Process(target=_certificate_in_child, args=(child,))
    process.start()
    process.join(60)
    hung = process.is_alive()
    if hung:
        process.kill()
        process.join()
    assert not hung, "the forked certificate did not finish in 60 s"
    assert parent.recv() is True
