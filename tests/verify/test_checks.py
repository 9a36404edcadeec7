"""Every verification check: a case where it passes and one where it fails, with the reason."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from fuzzimp.design.model.loop import (
    FIXED_DAMPING,
    PARAMETERS,
    STATES,
    STATE_NAMES,
    closed_loop_step,
    loop_parameters,
    loop_structure,
)
from fuzzimp.design.spec import Spec
from tests.design.model.test_loop import replace
from fuzzimp.design.requirements import eq22_required_damping, stiffness_grid
from fuzzimp.verify.checks import (
    check_stiffness_margin,
    check_eq22,
    check_exact_stability,
    check_inner_margins,
    check_lmi,
    check_monte_carlo,
    check_response_sweep,
)
from fuzzimp.design.model.linear import LINEAR_STATES, minimal_coordinates, operating_point, spectral_radii, transition_matrices
from fuzzimp.verify.verdict import Check, Verdict

FAST = {"scenario": {"duration": 5.0}, "verify": {"grid_points": 5, "monte_carlo_samples": 6}}


def fast(spec: Spec, **sections) -> Spec:
    merged = {k: dict(v) for k, v in FAST.items()}
    for k, v in sections.items():
        merged.setdefault(k, {}).update(v)
    return replace(spec, **merged)


# ----------------------------------------------------------------------------- verdict mechanics


def test_check_passes_only_when_the_comparison_holds():
    assert Check.decide("a", "t", 1.0, 2.0, "<=").passed
    assert not Check.decide("a", "t", 3.0, 2.0, "<=").passed
    assert not Check.decide("a", "t", 2.0, 2.0, "<").passed
    assert not Check.decide("a", "t", math.nan, 2.0, "<=").passed  # nan never passes
    assert not Check.decide("a", "t", math.inf, 2.0, ">=").passed  # non-finite never passes
    forced = Check.decide("a", "t", 1.0, 2.0, "<=", require=False, reason="solver failed")
    assert not forced.passed and forced.reason == "solver failed"
    failed = Check.decide("a", "t", 3.0, 2.0, "<=", unit="s", worst_case="K_e = 5")
    assert "3 s is not <= 2 s at K_e = 5" in failed.reason


def test_verdict_passes_only_if_every_check_passes():
    ok = Check.decide("a", "t", 1.0, 2.0, "<=")
    bad = Check.decide("b", "t", 3.0, 2.0, "<=")
    assert Verdict((ok,)).passed
    assert not Verdict((ok, bad)).passed
    assert not Verdict(()).passed  # nothing checked is not a pass
    assert Verdict((ok, bad)).ordered()[0] is bad
    d = Verdict((ok, bad)).to_dict()
    assert d["passed"] is False and [c["name"] for c in d["checks"]] == ["a", "b"]


# ----------------------------------------------------------------------------- eq. 22


def test_eq22_required_damping_is_the_papers_bound():
    M, K = 0.01, 0.02
    ke = np.array([0.5, 5.0, 500.0])
    xi_min = 0.5 * (np.sqrt(1 + 2 * ke / K) - 1)
    np.testing.assert_allclose(eq22_required_damping(M, K, ke) / (2 * math.sqrt(K * M)), xi_min, rtol=1e-12)
    # K_t -> 0 limit: B >= sqrt(2 K_e M)
    np.testing.assert_allclose(eq22_required_damping(M, 0.0, ke), np.sqrt(2 * ke * M), rtol=1e-12)


def test_eq22_fails_for_the_seed_and_passes_with_enough_damping(spec):
    grid = stiffness_grid(spec, spec.verify.grid_points)
    seed = check_eq22(spec, grid)
    assert not seed.passed
    assert "K_e = 100" in seed.worst_case and "not >= 1" in seed.reason
    # seed: ξ = 5 meets eq. 22 only for k <= 60, i.e. K_e <= 0.6 — below the whole range
    assert not np.any(seed.evidence["stable_by_eq22"])
    strong = check_eq22(replace(spec, impedance={"damping": 1.5}), grid)  # needs 1.404 at K_e = 100
    assert strong.passed and strong.value == pytest.approx(1.5 / 1.4042, rel=1e-3)


def test_eq22_uses_the_lowest_fuzzy_damping(spec):
    grid = stiffness_grid(spec, spec.verify.grid_points)
    spec = replace(spec, impedance={"damping": 1.5}, fuzzy={"enabled": True, "damping_min": 0.2, "damping_max": 2.0})
    assert not check_eq22(spec, grid).passed


# ----------------------------------------------------------------------------- exact stability


def test_transition_matrix_equals_finite_differences_of_the_step(spec):
    ke = 20.0
    structure = loop_structure(spec, FIXED_DAMPING)
    A = transition_matrices(spec, [ke], structure=structure)[0]
    step = closed_loop_step(structure)
    p = loop_parameters(spec)
    p[PARAMETERS["env_stiffness"]] = ke
    x0, r = operating_point(spec, ke)
    keep = STATES.indices(LINEAR_STATES)
    rng = np.random.default_rng(1)
    for _ in range(3):
        d = np.zeros(len(STATE_NAMES))
        d[keep] = rng.standard_normal(len(keep)) * 1e-7
        f = lambda x: np.array(step(x, r, p, ca.DM.zeros(0, 1))[0]).ravel()  # noqa: E731
        fd = (f(x0 + d) - f(x0 - d)) / 2
        np.testing.assert_allclose(fd[keep], A @ d[keep], rtol=1e-5, atol=1e-12)


def test_exact_stability_passes_for_the_seed_loop_and_names_eq22_conservatism(spec):
    grid = stiffness_grid(spec, 5)
    eq22 = check_eq22(spec, grid)
    spectral, margin, _ = check_exact_stability(spec, grid, eq22)
    assert spectral.passed and margin.passed
    assert spectral.value < 1.0
    # eq. 22 (ideal inner loop) calls every point unstable; the real sampled loop is stable.
    np.testing.assert_array_equal(spectral.evidence["eq22_conservative"], grid)
    assert spectral.evidence["eq22_optimistic"].size == 0


def test_exact_stability_fails_for_an_unstable_inner_loop_where_eq22_is_optimistic(spec):
    spec = replace(spec, pid={"kp": 2000.0}, impedance={"damping": 2.0})
    grid = stiffness_grid(spec, 5)
    eq22 = check_eq22(spec, grid)
    assert eq22.passed  # the idealised bound is satisfied...
    spectral, margin, _ = check_exact_stability(spec, grid, eq22)
    assert not spectral.passed and spectral.value > 1.0  # ...but the real loop is unstable
    unstable = grid[np.asarray(spectral.evidence["spectral_radius"]) >= 1.0]
    assert unstable.size > 0
    np.testing.assert_array_equal(spectral.evidence["eq22_optimistic"], unstable)
    assert spectral.worst_case.startswith("K_e = 1 ")
    # the margin is a claim above the range's end, where this loop is stable again (ρ 0.99997 from
    # K_e = 3 on): proved there, while the range's own instability fails the checks of the range
    hi = spec.environment.stiffness_range[1]
    assert margin.passed and margin.value > hi and margin.evidence["first_unstable"] is None
    assert spectral_radii(transition_matrices(spec, np.geomspace(hi, margin.value, 2001))).max() < 1.0


def test_a_stiffness_margin_is_a_proved_lower_bound_not_a_value(spec):
    grid = stiffness_grid(spec, 5)
    _, margin, _ = check_exact_stability(spec, grid, check_eq22(spec, grid))
    hi = spec.environment.stiffness_range[1]
    assert margin.passed and margin.lower_bound and margin.limit == spec.verify.min_stiffness_margin * hi
    proved = margin.evidence["k_e_max_proved"]
    assert margin.value == proved >= margin.limit and margin.value_text == f"≥ {proved:.6g}"
    assert margin.evidence["first_unstable"] is None and "no instability found by a scan" in margin.worst_case
    # the proof is a claim about every stiffness up to its end: a dense scan (4x the check's) agrees
    k = np.geomspace(hi, proved, 8001)
    assert spectral_radii(transition_matrices(spec, k)).max() < 1.0
    with pytest.raises(ValueError, match="lower bound"):  # a lower bound cannot prove an upper limit
        Check.decide("x", "x", 1.0, 2.0, "<=", lower_bound=True)


# A direct-drive axis (specs/examples/direct_drive.toml) with a softer derivative gain: unstable on a
# window [~3,900, ~9,300] N m/rad just above a range ending at 3,600, stable again above it up to
# ~129,000. A margin stepped up by x4 (3,600 -> 14,400) jumped over the window and reported 129,000.
WINDOW = ["pid.kd=1.0", "pid.kp=30.0", "environment.stiffness_range=[200.0, 3600.0]"]


def _direct_drive(overrides):
    from fuzzimp.specs import load_spec

    return load_spec(str(__import__("pathlib").Path(__file__).parents[2] / "specs/examples/direct_drive.toml"),
                     overrides=overrides)


def test_an_unstable_window_just_above_the_range_fails_the_stiffness_margin():
    spec = _direct_drive(WINDOW)
    hi = spec.environment.stiffness_range[1]
    # the witness, independently of the check: A at the window's middle, each fixed damping, ρ > 1
    assert spectral_radii(transition_matrices(spec, [5000.0]))[0] > 1.0
    assert spectral_radii(transition_matrices(spec, [hi * 4.0]))[0] < 1.0  # where a x4 step lands: stable
    check = check_stiffness_margin(spec)
    assert not check.passed
    first = check.evidence["first_unstable"]
    assert hi < first < 5000.0 and check.value <= first
    # the reported point brackets the onset, in the scan's discretisation (the RK4 substeps of its
    # 100 x range: at fewer substeps, the onset moves by 0.25 %)
    from fuzzimp.design.model.loop import loop_structure

    structure = loop_structure(spec, max_env_stiffness=100.0 * hi)
    k = np.array([first * (1 - 1e-6), first * (1 + 1e-6)])
    radii = spectral_radii(transition_matrices(spec, k, structure=structure))
    assert radii[0] < 1.0 <= radii[1]
    assert f"unstable at K_e = {first:.6g}" in check.worst_case


def test_the_stiffness_margin_passes_a_required_factor_it_proves():
    """The same window with a required margin of 1.02 x the range's end: the proof (5 % short of
    the onset at 1.086 x) reaches it, and the first unstable K_e is still named."""
    ok = check_stiffness_margin(_direct_drive([*WINDOW, "verify.min_stiffness_margin=1.02"]))
    assert ok.passed and 3600.0 * 1.02 <= ok.value < ok.evidence["first_unstable"] < 5000.0
    assert f"unstable at K_e = {ok.evidence['first_unstable']:.6g}" in ok.worst_case


def test_linearisation_predicts_the_simulated_decay(spec):
    """ρ(A) from the Jacobian matches the decay of a simulated perturbation in contact."""
    from fuzzimp.design.simulation.simulate import simulate

    spec = replace(spec, scenario={"kind": "step", "duration": 30.0, "step_time": 0.0})
    ke = spec.environment.stiffness
    rho = spectral_radii(transition_matrices(spec, [ke]))[0]
    r = simulate(spec)
    T_d, K_t = spec.scenario.desired_torque, spec.impedance.stiffness
    final = T_d / (1 + K_t / ke)  # static force error of a K_t != 0 target
    err = np.abs(r.torque - final)
    k1, k2 = 15_000, 25_000
    observed = (err[k2] / err[k1]) ** (1 / (k2 - k1))
    assert observed == pytest.approx(rho, abs=2e-5)


# ----------------------------------------------------------------------------- sweep


def test_sweep_fails_the_seed_overshoot_and_passes_loose_goals(spec):
    spec = fast(spec)
    grid = stiffness_grid(spec, spec.verify.grid_points)
    checks, traces = check_response_sweep(spec, grid)
    by_name = {c.name: c for c in checks}
    over = by_name["sweep_max_overshoot_pct"]
    assert not over.passed and over.value > 50
    assert over.value == pytest.approx(np.max(traces["metrics"]["overshoot_pct"]))
    loose = fast(spec, goals={"max_overshoot_pct": 1000.0, "peak_torque": 1.0, "settling_time": 100.0,
                              "steady_state_error": 1.0, "iae": 10.0})
    assert all(c.passed for c in check_response_sweep(loose, grid)[0])


def test_sweep_fails_a_force_that_only_looks_settled_in_the_window(spec):
    spec = fast(spec, scenario={"duration": 10.0}, impedance={"damping": 1.5, "stiffness": 0.04}, pid={"ki": 16.0},
                goals={"max_overshoot_pct": 1000.0, "peak_torque": 1.0, "settling_time": 100.0, "iae": 10.0})
    checks, traces = check_response_sweep(spec, np.array([1.0]))
    by_name = {c.name: c for c in checks}
    window_mean = np.mean(traces["torque"][0, -1000:]) - spec.scenario.desired_torque  # last 10 % of the window
    assert abs(window_mean) < spec.goals.steady_state_error
    assert not by_name["sweep_steady_state_error"].passed
    assert not by_name["sweep_settling_time"].passed and "never settles" in by_name["sweep_settling_time"].reason
    assert by_name["sweep_iae"].passed and by_name["sweep_peak_torque"].passed


def test_sweep_reports_a_never_reached_contact_as_a_failure(spec):
    spec = fast(spec, environment={"position": 50.0})  # surface out of reach
    checks, _ = check_response_sweep(spec, stiffness_grid(spec, spec.verify.grid_points))
    over = next(c for c in checks if c.name == "sweep_max_overshoot_pct")
    assert not over.passed and "undefined" in over.reason


# ----------------------------------------------------------------------------- LMI


def test_lmi_certifies_a_single_stiffness(spec):
    spec = replace(spec, environment={"stiffness_range": (10.0, 10.0)})
    check = check_lmi(spec)
    assert check.passed, check.reason
    P = np.asarray(check.evidence["P"])
    assert np.min(np.linalg.eigvalsh(P)) > 0
    for A in check.evidence["vertex_matrices"]:
        A = np.asarray(A)
        assert np.max(np.linalg.eigvalsh(A.T @ P @ A - P)) < 0


def _switching_growth(A1: np.ndarray, a: int, A2: np.ndarray, b: int) -> float:
    """Per-sample growth of the periodic switching a samples at A1, then b at A2: a value above 1
    is a witness that no common quadratic Lyapunov function of A1 and A2 exists (one would make
    every switching sequence decay)."""
    product = np.linalg.matrix_power(A1, a) @ np.linalg.matrix_power(A2, b)
    return float(np.max(np.abs(np.linalg.eigvals(product))) ** (1.0 / (a + b)))


def test_lmi_certifies_fixed_damping_at_every_stiffness_but_not_joint_switching(spec):
    check = check_lmi(spec)
    assert check.passed, check.reason
    assert len(check.evidence["points"]) == spec.verify.lmi_stiffness_points
    # the joint polytope (stiffness also switching every sample) has no common P on this range ...
    assert check.evidence["joint"]["feasible"] is False
    # ... and none can exist: 64 samples at K_e = 1 then 16 at K_e = 100, repeated, grows (witness)
    soft, stiff = transition_matrices(spec, [1.0, 100.0])
    assert max(np.max(np.abs(np.linalg.eigvals(A))) for A in (soft, stiff)) < 1  # each alone is stable
    assert _switching_growth(soft, 64, stiff, 16) > 1.01


def test_lmi_fails_where_switching_the_damping_destabilises_the_loop(spec):
    """K_p = 400, K_d = 40, B(k) in [0.1, 3] at K_e = 100: every frozen damping is stable, but
    256 samples at B_min then 512 at B_max, repeated, grow the state: the check must fail, and the
    witness proves that no certificate could exist."""
    spec = replace(spec, pid={"kp": 400.0, "kd": 40.0}, environment={"stiffness_range": (100.0, 100.0)},
                   fuzzy={"enabled": True, "damping_min": 0.1, "damping_max": 3.0})
    check = check_lmi(spec)
    assert not check.passed and "Lyapunov" in check.reason
    vertices = [np.asarray(A) for A in check.evidence["points"][0]["vertex_matrices"]]  # B = 0.1, 1.55, 3
    assert max(np.max(np.abs(np.linalg.eigvals(A))) for A in vertices) < 1
    assert _switching_growth(vertices[0], 256, vertices[-1], 512) > 1.0005


def test_lmi_certifies_a_narrow_fuzzy_damping_range(spec):
    spec = replace(spec, fuzzy={"enabled": True, "damping_min": 0.05, "damping_max": 1.0})
    narrow = check_lmi(replace(spec, fuzzy={"enabled": True, "damping_min": 0.05, "damping_max": 0.2},
                               environment={"stiffness_range": (3.0, 100.0)}))
    assert narrow.passed, narrow.reason
    P = np.asarray(narrow.evidence["P"])
    for A in narrow.evidence["vertex_matrices"]:
        A = np.asarray(A)
        assert np.max(np.linalg.eigvalsh(A.T @ P @ A - P)) < 0


def test_lmi_fails_when_a_vertex_is_unstable(spec):
    check = check_lmi(replace(spec, pid={"kp": 2000.0}))
    assert not check.passed and "spectral radius" in check.reason


def test_minimal_coordinates_keep_the_spectrum(spec):
    A = transition_matrices(spec, [3.0, 30.0])
    reduced, kept, scale = minimal_coordinates(A)
    assert len(kept) < A.shape[1]
    for full, small in zip(A, reduced):
        big = np.sort_complex(np.linalg.eigvals(full)[np.abs(np.linalg.eigvals(full)) > 1e-9])
        sm = np.sort_complex(np.linalg.eigvals(small)[np.abs(np.linalg.eigvals(small)) > 1e-9])
        np.testing.assert_allclose(sm, big, rtol=1e-9)


# ----------------------------------------------------------------------------- Monte Carlo


def test_monte_carlo_is_seeded_and_fails_strict_goals(spec):
    spec = fast(spec)
    a, b = check_monte_carlo(spec), check_monte_carlo(spec)
    assert a.evidence["pass_rates"] == b.evidence["pass_rates"]
    np.testing.assert_array_equal(a.evidence["parameters"]["env_stiffness"], b.evidence["parameters"]["env_stiffness"])
    assert not a.passed and a.value < 1.0
    other = check_monte_carlo(fast(spec, verify={"seed": 7}))
    assert not np.array_equal(other.evidence["parameters"]["env_stiffness"], a.evidence["parameters"]["env_stiffness"])


def test_monte_carlo_passes_loose_goals(spec):
    spec = fast(spec, goals={"max_overshoot_pct": 1000.0, "peak_torque": 1.0, "settling_time": 100.0,
                             "steady_state_error": 1.0, "iae": 10.0})
    check = check_monte_carlo(spec)
    assert check.passed and check.value == 1.0


def test_monte_carlo_in_chunks_gives_the_one_batch_answer_and_reports_progress(spec, monkeypatch):
    import fuzzimp.verify.checks as checks

    spec = fast(spec, verify={"monte_carlo_samples": 8})
    monkeypatch.setattr(checks, "MONTE_CARLO_CHUNK", 100)
    whole = check_monte_carlo(spec)
    monkeypatch.setattr(checks, "MONTE_CARLO_CHUNK", 3)  # 3 + 3 + 2 draws
    heard = []
    chunked = check_monte_carlo(spec, heard.append)
    assert chunked.value == whole.value and chunked.evidence["pass_rates"] == whole.evidence["pass_rates"]
    for goal, values in whole.evidence["values"].items():
        np.testing.assert_array_equal(chunked.evidence["values"][goal], values)
    assert [h.split(",")[0] for h in heard] == ["Monte Carlo: 3 of 8 draws", "Monte Carlo: 6 of 8 draws",
                                                "Monte Carlo: 8 of 8 draws"]
    assert heard[-1] == "Monte Carlo: 8 of 8 draws"


def test_monte_carlo_with_no_samples_is_not_a_pass(spec):
    assert not check_monte_carlo(fast(spec, verify={"monte_carlo_samples": 0})).passed


# ----------------------------------------------------------------------------- margins


def test_inner_margins_pass_by_default_and_fail_for_high_gain(spec):
    checks, data = check_inner_margins(spec)
    assert all(c.passed for c in checks)
    assert data["gain_margin_db"]["free space"] > 6
    p = spec.pid
    hot, _ = check_inner_margins(replace(spec, pid={"kp": 6 * p.kp, "ki": 6 * p.ki, "kd": 6 * p.kd}))
    gm = next(c for c in hot if c.name == "inner_gain_margin")
    assert not gm.passed and gm.value < 6.0


def _closed_radius(loop, gain: float) -> float:
    """Spectral radius of the inner loop closed with ``gain`` x L (negative feedback)."""
    import control

    return float(np.max(np.abs(np.linalg.eigvals(control.feedback(gain * loop, 1).A))))


def test_inner_margins_fail_inside_the_range_and_at_its_end_as_the_closed_loop_says(spec):
    """A direct-drive axis (docs/examples.md): the inner loop resonates with the surfaces it presses
    on. The check fails there, and every margin it records is the gain at which the closed inner
    loop loses stability. Oracle: the closed loop's spectral radius, with the loop's gain scaled 1 %
    below and above the margin (stable below, unstable above). python-control's spline margin
    (the method before) passed K_e,max at +35 dB here; the closed loop there is unstable."""
    from fuzzimp.design.model.linear import inner_loop, inner_margins

    axis = replace(spec, motor={"inertia": 1.8e-4 + 0.01, "damping": 1.0e-4 + 0.01, "emf_constant": 0.49,
                                "torque_constant": 0.49, "resistance": 3.07, "inductance": 6.57e-3},
                   environment={"stiffness_range": (200.0, 20000.0), "stiffness": 2000.0},
                   pid={"kp": 100.0, "kd": 8.0, "ki": 20.0, "output_limit": 310.0})
    margins = inner_margins(axis)
    assert margins.gain_margin_db["free space"] > 6.0
    assert _closed_radius(inner_loop(axis, 20000.0), 1.0) > 1.0  # unstable pressing on K_e,max ...
    assert margins.gain_margin_db["contact K_e,max"] < 0.0  # ... which the margin says
    checks, _ = check_inner_margins(axis)
    gain = next(c for c in checks if c.name == "inner_gain_margin")
    contact = gain.evidence["contact"]
    # read on the grid every other check reads
    np.testing.assert_array_equal(contact["env_stiffness"], stiffness_grid(axis, axis.verify.grid_points))
    worst = int(np.argmin(contact["gain_margin_db"]))
    assert not gain.passed and gain.value == contact["gain_margin_db"][worst] < 6.0
    assert 200.0 < contact["env_stiffness"][worst] < 20000.0  # the worst is inside the range
    for k, db in zip(contact["env_stiffness"][::8], contact["gain_margin_db"][::8]):
        loop, factor = inner_loop(axis, float(k)), 10.0 ** (db / 20.0)
        assert _closed_radius(loop, 0.99 * factor) < 1.0 < _closed_radius(loop, 1.01 * factor), (k, db)


def _textbook_inner_loop(spec, env_stiffness: float):
    """The oracle: the plant's state space (design/model/plant.py's linear view) with the
    environment spring added by hand, sampled with an exact ZOH, times the discrete PID written
    from its textbook difference equations (and z^-1 for the one-sample delay)."""
    import control

    from fuzzimp.design.model.plant import state_space

    ss = state_space(spec)
    A = np.array(ss.A, float)
    J, n = spec.motor.inertia, spec.transmission.speed_ratio
    A[1, 0] -= n * env_stiffness / J
    A[1, 1] -= n * spec.environment.damping / J
    h = spec.controller.sample_time
    plant = control.sample_system(control.ss(A, np.array(ss.B)[:, :1], np.array(ss.C)[:1], 0), h, method="zoh")
    p, z, tf = spec.pid, control.tf([1.0, 0.0], [1.0], h), spec.pid.derivative_filter
    controller = p.kp + h * p.ki / (z - 1) + p.kd * (z - 1) / ((tf + h) * z - tf)
    if spec.controller.delay_samples:
        controller = controller / z
    return control.ss(controller) * plant


# The graph integrates the plant with RK4 substeps, the oracle with the exact exponential: at
# K_e = 100 they differ by up to 2e-3 of |L| near Nyquist (measured), where the gain margin is read,
# which moves the phase crossover: 0.065 dB at K_p = 300 (measured), against a 6 dB requirement.
MARGIN_ABS = {"free space": (1e-4, 1e-3), "contact K_e,max": (0.1, 0.01)}  # (dB, deg)


@pytest.mark.filterwarnings("ignore:stability_margins:UserWarning")  # the oracle's own method note
@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")  # scipy, on the oracle's z^-1
@pytest.mark.parametrize("variant", [{}, {"controller": {"delay_samples": 1}}, {"pid": {"kp": 300.0, "kd": 40.0}}])
def test_inner_margins_from_the_graph_equal_the_textbook_loop(spec, variant):
    import control

    from fuzzimp.design.model.linear import inner_loop, inner_margins

    spec = replace(spec, **variant)
    margins = inner_margins(spec)
    h = spec.controller.sample_time
    omega = np.logspace(-1, math.log10(math.pi / h * 0.99), 200)
    for label, k in (("free space", 0.0), ("contact K_e,max", spec.environment.stiffness_range[1])):
        oracle = _textbook_inner_loop(spec, k)
        graph = np.asarray(inner_loop(spec, k)(np.exp(1j * omega * h))).ravel()
        textbook = np.asarray(oracle(np.exp(1j * omega * h))).ravel()
        np.testing.assert_allclose(graph, textbook, rtol=2e-3)
        gm, pm, _, _ = control.margin(oracle)
        db, deg = MARGIN_ABS[label]
        assert margins.gain_margin_db[label] == pytest.approx(20 * math.log10(gm), abs=db)
        assert margins.phase_margin_deg[label] == pytest.approx(pm, abs=deg)


def test_sweep_with_fuzzy_damping_shows_the_fixed_loop_beside_it(spec):
    spec = fast(spec, fuzzy={"enabled": True})
    grid = stiffness_grid(spec, spec.verify.grid_points)
    checks, traces = check_response_sweep(spec, grid)
    over = next(c for c in checks if c.name == "sweep_max_overshoot_pct")
    assert over.evidence["damping"] == "fuzzy"
    fixed = np.asarray(over.evidence["fixed_damping_values"])
    assert fixed.shape == grid.shape and not np.allclose(fixed, over.evidence["values"])
    assert traces["torque_fixed"].shape == traces["torque"].shape
    assert np.ptp(traces["damping"]) > 0  # B(k) really varies


def test_sweeps_and_monte_carlo_split_over_forked_processes_equal_the_one_process_answer(spec, monkeypatch):
    """Compiled and local on two cores, both sweeps of a fuzzy law (its own and the fixed damping
    beside it) go to two forked processes in chunks, and the Monte Carlo's draws too: every value,
    trace and draw equals the one-process computation (compute.threads = 1) exactly, and the
    rollouts the children did are counted in this process's budget."""
    import fuzzimp.verify.checks as checks
    from fuzzimp.design.simulation.native import compiles
    from fuzzimp.limits import applied, spent

    if not compiles("auto"):
        pytest.skip("no C compiler: batches are not split over processes on the VM")
    monkeypatch.setattr(checks, "LOCAL_SPLIT_MIN_RUNS", 16)  # the mechanics on a short sweep
    base = fast(spec, fuzzy={"enabled": True}, verify={"grid_points": 40, "monte_carlo_samples": 40})
    one, two = replace(base, compute={"threads": 1}), replace(base, compute={"threads": 2})
    assert checks._local_processes(one, 40) == 1 and checks._local_processes(two, 40) == 2
    forked = []
    real = checks._forked_map
    monkeypatch.setattr(checks, "_forked_map", lambda n, fn, tasks, *a: forked.append((n, len(tasks))) or real(n, fn, tasks, *a))
    monkeypatch.setattr(checks, "SWEEP_PROGRESS_RUNS", 1)  # a long sweep's progress lines, on a short one
    grid = stiffness_grid(base, 40)
    answers, heard = {}, []
    for name, s in (("one", one), ("two", two)):
        with applied():
            sweep, traces = check_response_sweep(s, grid, heard.append)
            monte = check_monte_carlo(s)
            answers[name] = (sweep, traces, monte, spent())
    # both sweeps in one pool, each in chunks of whole lane groups: 40 runs are five groups of 8, so five
    # chunks (of the 2 x SPLIT_CHUNKS asked for) a sweep; the Monte Carlo's 20 + 20 draws
    assert checks.MAX_LANES == 8 and 2 * checks.SPLIT_CHUNKS >= 5
    assert forked == [(2, 2 * 5), (2, 2)]
    assert heard[-1] == "sweep: 80 of 80 runs on 2 local processes" and len(heard) >= 5, heard  # every tenth
    (s1, t1, m1, w1), (s2, t2, m2, w2) = answers["one"], answers["two"]
    assert w1 == w2 > 0
    for a, b in zip(s1, s2):
        assert a.name == b.name and a.value == b.value and a.worst_case == b.worst_case
        np.testing.assert_array_equal(a.evidence["values"], b.evidence["values"])
        np.testing.assert_array_equal(a.evidence["fixed_damping_values"], b.evidence["fixed_damping_values"])
    for key in ("torque", "position", "damping", "torque_fixed"):
        np.testing.assert_array_equal(t1[key], t2[key])
    assert m1.value == m2.value
    for goal, values in m1.evidence["values"].items():
        np.testing.assert_array_equal(m2.evidence["values"][goal], values)


def _charging(runs: int) -> int:
    from fuzzimp.limits import charge

    charge(runs=runs, samples=1000, substeps=1, outputs=1)
    return runs


@pytest.mark.parametrize("forks", [True, False], ids=["forked", "no fork"])
def test_forked_work_is_counted_once_whether_or_not_the_platform_forks(monkeypatch, forks):
    """Children charge copies of the budget, so their work is added here; where this process cannot
    fork the tasks run here, have charged this budget already, and must not be added again."""
    import fuzzimp.executor as executor
    import fuzzimp.verify.checks as checks
    from fuzzimp.limits import applied, spent

    monkeypatch.setattr(executor, "can_fork", lambda: forks)
    with applied():
        assert checks._forked_map(2, _charging, [(3,), (5,)]) == [3, 5]
        assert spent() == 8 * 1000
    monkeypatch.setattr(checks, "can_fork", lambda: forks)
    spec = replace(Spec(), compute={"threads": 2})
    assert checks._local_processes(spec, 2 * checks.LOCAL_SPLIT_MIN_RUNS) == (2 if forks and checks.compiles("auto") else 1)
    assert checks._local_processes(spec, 2 * checks.LOCAL_SPLIT_MIN_RUNS - 1) == 1  # too short to pay for a fork
