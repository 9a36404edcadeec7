"""Robust design optimisation: eq. 22, scaling, derivatives, infeasibility, warm start, worst case.

The optimiser runs on a fast variant of the default axis (force step on the surface, 2 s,
K_e in [1, 30], three samples): a full design takes a few seconds.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from fuzzimp.errors import SolverFailure, SpecError
from fuzzimp.design.fuzzy import (
    default_fis,
    fis_function,
    membership_widths,
    with_smooth_operators,
)
from fuzzimp.design.model.loop import loop_structure, required_substeps
from fuzzimp.design.optimisation.objective import evaluate_cases
from fuzzimp.design.optimisation.optimise import CONVERGED_STATUSES, Design, optimise
from fuzzimp.design.optimisation.settings import DesignSettings, NlpSettings
from fuzzimp.design.optimisation.space import apply_design, design_space, design_values
from fuzzimp.design.requirements import (
    GOALS,
    PlantCase,
    eq22_required_damping,
    eq22_required_damping_smooth,
    stiffness_grid,
    tolerance_vertices,
)
from fuzzimp.design.model.reference import reference
from fuzzimp.design.optimisation.sensitivity import torque_trajectories
from fuzzimp.design.simulation.simulate import initial_state
from fuzzimp.design.spec import DesignProblem, Spec, Uncertainty
from fuzzimp.design.optimisation.transcription import (
    chunked_max,
    nlp_spec,
    case_windows,
    transcribe,
)

from tests.oracles import integral_of_absolute_error, oracle_torque  # noqa: E402

VARIABLES = ("impedance.damping", "impedance.mass", "impedance.stiffness", "pid.kp", "pid.kd", "pid.ki")
LOWER = (0.01, 0.001, 0.0, 50.0, 10.0, 0.0)
UPPER = (5.0, 0.1, 1.0, 400.0, 200.0, 200.0)
FD_RTOL = 1e-5  # central differences of a smooth function against exact AD
SAME_DESIGN_TOL = 0.01  # in scaled coordinates u in [0, 1]


def fast_spec(goals: dict | None = None, uncertainty: Uncertainty | None = None, **design) -> Spec:
    """Force step on the surface, 2 s, K_e in [1, 30]; the default axis and seed controller."""
    base = Spec()
    problem = dict(variables=VARIABLES, lower=LOWER, upper=UPPER, stiffness_samples=3, max_rounds=2)
    problem.update(design)
    limits = dict(settling_time=1.5, steady_state_error=0.002, iae=0.04)
    limits.update(goals or {})
    return dataclasses.replace(
        base,
        # The NLP does not constrain the inner-loop margins (optimise post-checks them): this fast
        # problem's designs have a ~23° phase margin, so it asks for 15°.
        verify=dataclasses.replace(base.verify, min_phase_margin_deg=15.0),
        scenario=dataclasses.replace(base.scenario, kind="step", duration=2.0, step_time=0.1),
        environment=dataclasses.replace(base.environment, stiffness_range=(1.0, 30.0)),
        uncertainty=uncertainty if uncertainty is not None else Uncertainty(0.0, 0.0, 0.0, 0.0, 0.0),
        goals=dataclasses.replace(base.goals, **limits),
        design=DesignProblem(**problem),
    )


@pytest.fixture(scope="module")
def solved() -> tuple[Spec, Design]:
    # Three rounds: this design ends exactly on its settling limit between samples (ratio 1.000
    # at K_e = 1.63), so a restart that lands 1e-3 away needs a round to add that scenario.
    spec = fast_spec(max_rounds=3)
    return spec, optimise(spec)


# --------------------------------------------------------------------------- eq. (22)


def test_eq22_bound_is_the_xi_form_of_the_paper():
    mass = np.array([0.001, 0.01, 0.1])
    for m in mass:
        for k_t in (0.0, 0.01, 1.0):
            k_e = np.logspace(0, 2, 7)
            if k_t == 0:  # a pure mass-damper target: B >= √(2 K_e M_t)
                np.testing.assert_allclose(eq22_required_damping(m, k_t, k_e), np.sqrt(2 * k_e * m), rtol=1e-14)
            if k_t > 0:  # at B = B_required, ξ equals ½(√(1 + 2k) − 1) of eq. (22)
                xi = eq22_required_damping(m, k_t, k_e) / (2 * math.sqrt(k_t * m))
                np.testing.assert_allclose(xi, 0.5 * (np.sqrt(1 + 2 * k_e / k_t) - 1), rtol=1e-12)
    # The default axis at K_e = 100 needs ~1.41 N m s/rad, as the verification reports.
    assert eq22_required_damping(0.01, 0.01, 100.0) == pytest.approx(1.4042, abs=1e-4)


def test_eq22_nlp_form_is_conservative_and_close():
    k_e = np.logspace(0, 2, 9)
    for m in (0.001, 0.01):
        for k_t in (0.0, 1e-6, 0.01, 1.0):
            exact = eq22_required_damping(m, k_t, k_e)
            smooth = eq22_required_damping_smooth(m, k_t, k_e)
            assert np.all(smooth >= exact)
            np.testing.assert_allclose(smooth, exact, rtol=2e-5)
    # Its derivative in K_t stays finite at K_t = 0, where √K_t's does not.
    k = ca.SX.sym("k")
    slope = ca.Function("d", [k], [ca.jacobian(eq22_required_damping_smooth(0.01, k, 100.0, sqrt=ca.sqrt), k)])
    assert math.isfinite(float(slope(0.0)))


# --------------------------------------------------------------------------- problem pieces


def test_design_space_scaling_round_trips_and_is_logarithmic_for_wide_positive_bounds():
    space = design_space(fast_spec())
    assert space.logarithmic.tolist() == [True, True, False, False, True, False]
    values = np.array([0.45, 0.002, 0.3, 120.0, 45.0, 2.0])
    u = space.to_unit(values)
    assert np.all((u >= 0) & (u <= 1))
    np.testing.assert_allclose(space.from_unit(u), values, rtol=1e-12)
    np.testing.assert_allclose(space.from_unit(np.zeros(6)), LOWER, rtol=1e-12)
    np.testing.assert_allclose(space.from_unit(np.ones(6)), UPPER, rtol=1e-12)


def test_apply_design_writes_values_and_rejects_bad_names():
    spec = fast_spec()
    out = apply_design(spec, {"impedance.damping": 0.5, "pid.ki": 3.0})
    assert out.impedance.damping == 0.5 and out.pid.ki == 3.0 and out.pid.kp == spec.pid.kp
    assert design_values(out, ["impedance.damping", "pid.ki"]).tolist() == [0.5, 3.0]
    with pytest.raises(SpecError, match="design parameter"):
        apply_design(spec, {"motor.inertia": 0.02})
    with pytest.raises(SpecError, match="finite"):
        apply_design(spec, {"pid.kp": math.nan})
    with pytest.raises(SpecError, match="impedance.mass"):
        apply_design(spec, {"impedance.mass": -1.0})  # the section's own validation
    fuzzy = dataclasses.replace(spec, fuzzy=dataclasses.replace(spec.fuzzy, enabled=True))
    widened = apply_design(fuzzy, {"fuzzy.widths[3]": 0.25})
    assert widened.fuzzy.widths[3] == 0.25 and len(widened.fuzzy.widths) == 21


def test_stiffness_grid_is_log_spaced_with_both_ends():
    samples = stiffness_grid(fast_spec(), 4)
    assert samples[0] == pytest.approx(1.0) and samples[-1] == pytest.approx(30.0)
    np.testing.assert_allclose(np.diff(np.log(samples)), math.log(30.0) / 3)


def test_chunked_smooth_max_bounds_the_max_from_above():
    y = ca.DM(np.random.default_rng(1).uniform(0.5, 1.0, 230))
    ks = np.array(chunked_max(y, 50, NlpSettings().ks_sharpness)).ravel()
    true = np.array([float(np.max(np.array(y)[a:a + 50])) for a in range(0, 230, 50)])
    assert np.all(ks >= true) and np.all(ks <= true + math.log(50) / NlpSettings().ks_sharpness)


# --------------------------------------------------------------------------- derivatives


def _trajectories(spec: Spec, jacobian: str):
    space = design_space(spec)
    scenarios = [PlantCase(1.0), PlantCase(30.0)]
    ref = reference(spec)
    structure = loop_structure(spec, max_env_stiffness=30.0)
    columns = [s.parameter_column(spec) for s in scenarios]
    return space, torque_trajectories(structure, space, initial_state(ref)[:, 0], columns, np.zeros(0),
                                      ref.signals[:, :800], jacobian)


def test_sensitivity_jacobian_equals_casadi_ad_through_the_mapaccum():
    spec = fast_spec()
    space, fast = _trajectories(spec, "sensitivity")
    _, plain = _trajectories(spec, "mapaccum")
    U = ca.MX.sym("u", space.size)
    u0 = space.to_unit(np.array([0.45, 0.002, 0.01, 150.0, 60.0, 5.0]))
    J_fast = np.array(ca.Function("j", [U], [ca.jacobian(fast(U), U)])(u0))
    J_plain = np.array(ca.Function("j", [U], [ca.jacobian(plain(U), U)])(u0))
    assert np.abs(J_plain).max() > 1e-3  # the torque does depend on the design
    np.testing.assert_allclose(J_fast, J_plain, rtol=0, atol=1e-12 * np.abs(J_plain).max() + 1e-15)


def test_nlp_constraint_jacobian_matches_finite_differences():
    spec = fast_spec()
    space = design_space(spec)
    samples = [PlantCase(float(k)) for k in stiffness_grid(spec, spec.design.stiffness_samples)]
    start = apply_design(spec, {"impedance.damping": 0.45, "impedance.mass": 0.002, "pid.ki": 5.0})
    tr = transcribe(nlp_spec(start), space, samples, case_windows(start, samples, 2000))
    x0 = tr.start_point(space.to_unit(design_values(start, space.names)))
    X = ca.MX.sym("x", tr.n_x)
    jac = ca.Function("jacobian_g", [X], [ca.jacobian(tr.nlp(X)[1], X)])
    J = np.array(jac(x0))
    rng = np.random.default_rng(4)
    for _ in range(3):
        d = np.zeros(tr.n_x)
        d[tr.layout["u"]] = rng.normal(size=space.size)
        d /= np.linalg.norm(d)
        step = 1e-6
        g_plus = np.array(tr.nlp(x0 + step * d)[1]).ravel()
        g_minus = np.array(tr.nlp(x0 - step * d)[1]).ravel()
        fd = (g_plus - g_minus) / (2 * step)
        ad = J @ d
        assert np.abs(ad).max() > 1e-2
        np.testing.assert_allclose(ad, fd, rtol=1e-4, atol=1e-4 * np.abs(ad).max())


def test_smooth_operators_have_a_continuous_gradient_and_min_max_a_piecewise_one():
    """Why the NLP uses prod/sum: along a membership width, the min/max centroid has kinks."""
    fis = default_fis()
    widths = membership_widths(fis)
    x = np.array([0.3, -0.2])
    k = 17  # an output term's width
    sigma = np.linspace(widths[k] * 0.8, widths[k] * 1.2, 401)

    def curvature(function) -> tuple[float, np.ndarray]:
        values = []
        for s in sigma:
            w = widths.copy()
            w[k] = s
            values.append(float(function(x, w)))
        d2 = np.abs(np.diff(values, 2))
        return float(d2.max() / np.median(d2)), np.array(values)

    smooth = fis_function(with_smooth_operators(fis), method="smooth", symbolic_widths=True)
    matlab = fis_function(fis, method="matlab", symbolic_widths=True)
    ratio_smooth, _ = curvature(smooth)
    ratio_matlab, _ = curvature(matlab)
    assert ratio_smooth < 5.0  # second differences uniform: a smooth curve
    assert ratio_matlab > 50.0  # isolated jumps of the slope: kinks
    # The smooth law's AD gradient equals central differences.
    xs, ws = ca.SX.sym("x", 2), ca.SX.sym("w", widths.size)
    grad = ca.Function("g", [xs, ws], [ca.gradient(smooth(xs, ws), ws)])
    d = np.random.default_rng(2).normal(size=widths.size)
    ad = float(np.dot(np.array(grad(x, widths)).ravel(), d))
    fd = (float(smooth(x, widths + 1e-6 * d)) - float(smooth(x, widths - 1e-6 * d))) / 2e-6
    assert ad == pytest.approx(fd, rel=FD_RTOL)


# --------------------------------------------------------------------------- the optimiser


def test_design_meets_every_goal_by_resimulation(solved):
    spec, design = solved
    assert design.stats.status in CONVERGED_STATUSES and design.feasible and design.violated == ()
    assert set(design.parameters) == set(VARIABLES)
    assert design.eq22_ratio >= 1.0
    # Re-judged on the independent simulator (tests/oracles.py, written from the equations): the
    # window's peak torque and the IAE of every sample, which the objective and the goals report.
    substeps = required_substeps(design.spec, max(c.env_stiffness for c in design.samples))
    h, T_d = spec.controller.sample_time, spec.scenario.desired_torque
    step = int(round(spec.scenario.step_time / h))
    iae = []
    for result in design.goals:
        case = dataclasses.replace(design.spec, environment=dataclasses.replace(
            design.spec.environment, stiffness=result.case.env_stiffness))
        torque = oracle_torque(case, integrator="rk4", substeps=substeps)
        assert result.goal("peak_torque").value >= torque.max() * (1 - 1e-9)
        iae.append(integral_of_absolute_error(torque, T_d, h, step))
        assert result.goal("iae").value == pytest.approx(iae[-1], rel=1e-9)
        assert all(g.margin >= 0 for g in result.goals)
    # the default weights make the objective the worst IAE over the limit
    assert design.objective == pytest.approx(max(iae) / spec.goals.iae, rel=1e-9)
    assert {g.goal for g in design.goals[0].goals} == {g.name for g in GOALS}
    # The seed's own gains do not meet these goals: the optimiser changed something that mattered.
    seed = evaluate_cases(spec, design.samples)
    assert not all(r.feasible for r in seed)
    assert design.spec.impedance.damping == design.parameters["impedance.damping"]


def test_design_is_reproducible_from_the_same_seed(solved):
    spec, design = solved
    again = optimise(spec)
    assert dict(again.parameters) == dict(design.parameters)


def test_warm_start_reproduces_the_design_in_fewer_iterations(solved):
    spec, design = solved
    warm = optimise(spec, warm_start=design)
    space = design_space(spec)
    u = space.to_unit([design.parameters[n] for n in space.names])
    u_warm = space.to_unit([warm.parameters[n] for n in space.names])
    np.testing.assert_allclose(u_warm, u, atol=SAME_DESIGN_TOL)
    assert warm.feasible
    assert warm.stats.iterations < design.stats.iterations
    assert warm.objective == pytest.approx(design.objective, rel=0.02)


def test_infeasible_goals_come_back_infeasible_not_done():
    spec = fast_spec(goals=dict(settling_time=0.05))  # 50 ms into ±2 %: not with this motor
    design = optimise(spec)
    assert not design.feasible
    assert "settling_time" in design.violated
    assert design.stats.status == "Infeasible_Problem_Detected"
    assert any(g.margin < 0 for r in design.goals for g in r.goals)


def test_a_solver_that_does_not_converge_raises_with_status_and_stats():
    with pytest.raises(SolverFailure) as info:
        optimise(fast_spec(max_iterations=2))
    assert info.value.status == "Maximum_Iterations_Exceeded"
    assert "raise design.max_iterations (now 2" in str(info.value)  # what to do, with the value
    assert info.value.stats.iterations >= 2 and info.value.stats.solver == "ipopt"


def test_worst_case_loop_adds_the_violated_scenario():
    spec = fast_spec(stiffness_samples=1, max_rounds=3)  # one sample in the middle of [1, 30]
    design = optimise(spec)
    first = design.stats.round_log[0]
    assert first.worst_ratio > 1.0 and first.added  # round 1 violated a goal somewhere else
    assert design.stats.rounds >= 2 and len(design.samples) >= 2
    added = design.samples[1]
    assert added.origin == "worst case, round 1" and added.label == first.added
    assert design.stats.round_log[1].scenarios == len(design.samples[:2])


def test_integral_zero_row_binds_the_slow_pid_zero_and_the_exact_loop_agrees(solved):
    spec, design = solved
    rate = spec.verify.min_decay_rate
    assert design.parameters["pid.ki"] / design.parameters["pid.kp"] >= rate  # the design obeys the row
    # The row is what keeps the exact loop's slowest mode above the verification's decay rate:
    # at the same design with K_i/K_p at 0.3 of the rate the exact check fails, and it passes at
    # the design itself.
    from fuzzimp.verify.checks import check_eq22, check_exact_stability

    grid = stiffness_grid(design.spec, 5)
    ok = check_exact_stability(design.spec, grid, check_eq22(design.spec, grid))[0]
    slow = apply_design(design.spec, {"pid.ki": 0.3 * rate * design.parameters["pid.kp"]})
    bad = check_exact_stability(slow, grid, check_eq22(slow, grid))[0]
    assert ok.passed and not bad.passed
    # The NLP row itself: violated (below its lower bound) at a start with K_i/K_p < rate.
    space = design_space(spec)
    samples = [PlantCase(1.0)]
    start = apply_design(spec, {"pid.ki": 0.5 * rate * spec.pid.kp})
    tr = transcribe(nlp_spec(start), space, samples, case_windows(start, samples, 2000))
    g = np.array(tr.nlp(tr.start_point(space.to_unit(design_values(start, space.names))))[1]).ravel()
    offset = sum(n for _, _, n in tr.row_blocks[:[b[0] for b in tr.row_blocks].index("integral_zero")])
    assert g[offset] < tr.lbg[offset]


def test_corner_scenarios_enumerate_the_tolerance_box_and_the_search_uses_them():
    from fuzzimp.design.optimisation.optimise import _Optimiser
    from fuzzimp.design.optimisation.settings import DEFAULT_SETTINGS

    u = Uncertainty(0.05, 0.1, 0.025, 0.05, 0.05)
    corners = tolerance_vertices(Spec(uncertainty=u), [1.0, 100.0])
    assert len(corners) == 2 * 32 and len({c.plant_scale for c in corners}) == 32
    scales = np.array([[v for _, v in c.plant_scale] for c in corners])
    np.testing.assert_allclose(np.sort(np.unique(scales[:, 1])), [0.9, 1.1])  # damping ±10 %
    assert tolerance_vertices(Spec(uncertainty=Uncertainty(0, 0, 0, 0, 0)), [1.0]) == []
    # A tolerance-free field is not doubled.
    assert len(tolerance_vertices(Spec(uncertainty=Uncertainty(0.05, 0.0, 0.0, 0.0, 0.0)), [1.0])) == 2
    search = _Optimiser(Spec(uncertainty=u), DEFAULT_SETTINGS, lambda text: None).search_set()
    labels = {s.label for s in search}
    assert all(c.label in labels for c in corners)  # every vertex at both range ends is searched


def test_bad_inputs_are_rejected():
    spec = fast_spec()
    with pytest.raises(SpecError, match="warm_start"):
        optimise(spec, warm_start={"impedance.damping": 0.4})  # variables missing
    with pytest.raises(SpecError, match="warm_start"):
        optimise(spec, warm_start={name: 1e6 for name in VARIABLES})  # outside the bounds
    with pytest.raises(SpecError, match="within"):
        optimise(dataclasses.replace(spec, pid=dataclasses.replace(spec.pid, kp=1000.0)))  # seed outside bounds
    with pytest.raises(SpecError, match="goals.peak_torque"):
        optimise(fast_spec(goals=dict(peak_torque=0.04)))  # below T_d: can never settle
    table = dataclasses.replace(
        spec, fuzzy=dataclasses.replace(spec.fuzzy, enabled=True, controller="table"),
        design=dataclasses.replace(spec.design, variables=VARIABLES[:-1] + ("fuzzy.widths[2]",),
                                   lower=LOWER[:-1] + (0.05,), upper=UPPER[:-1] + (1.0,)))
    with pytest.raises(SpecError, match="table"):
        optimise(table)


def test_fuzzy_design_optimises_smooth_and_reports_the_target_operators():
    base = fast_spec(stiffness_samples=2, max_rounds=1)
    spec = dataclasses.replace(
        base, fuzzy=dataclasses.replace(base.fuzzy, enabled=True, damping_min=0.2, damping_max=1.0),
        design=dataclasses.replace(base.design, variables=VARIABLES[1:] + ("fuzzy.damping_min", "fuzzy.output_gain"),
                                   lower=LOWER[1:] + (0.05, 0.0), upper=UPPER[1:] + (1.0, 1.0)))
    assert nlp_spec(spec).fuzzy.operators == "smooth" and spec.fuzzy.operators == "matlab"
    design = optimise(spec)
    assert design.spec.fuzzy.operators == "matlab"  # the answer is the target controller
    # ... judged with min/max: the smooth operators the NLP used give other goal values.
    smooth = evaluate_cases(nlp_spec(design.spec), design.samples)
    assert any(abs(a.value - b.value) > 1e-6 * abs(b.value)
               for mine, theirs in zip(design.goals, smooth) for a, b in zip(mine.goals, theirs.goals))
    # eq. (22) is judged on the lowest damping the fuzzy law can reach
    assert design.eq22_ratio == pytest.approx(
        design.spec.fuzzy.damping_min / eq22_required_damping(design.spec.impedance.mass,
                                                              design.spec.impedance.stiffness, 30.0), rel=1e-9)


def test_the_goal_margin_keeps_the_re_simulated_design_inside_every_limit():
    """With a 10 % goal margin the NLP aims at 0.9 of each limit: the re-simulated goals of the
    answer sit inside 0.92 of theirs (the latch-timing noise is ~1 % of a limit)."""
    spec = fast_spec(max_rounds=1)
    design = optimise(spec, settings=DesignSettings(nlp=NlpSettings(goal_margin=0.1)))
    assert design.feasible
    worst = max(g.ratio for r in design.goals for g in r.goals)
    assert 0.5 < worst <= 0.92


def _damping_range_spec(damping_max: float, lower: tuple, upper: tuple) -> Spec:
    """fast_spec with the fuzzy law on and B_min, B_max, K_p as the design variables."""
    base = fast_spec()
    return dataclasses.replace(
        base, fuzzy=dataclasses.replace(base.fuzzy, enabled=True, damping_max=damping_max),
        design=dataclasses.replace(base.design, variables=("fuzzy.damping_min", "fuzzy.damping_max", "pid.kp"),
                                   lower=lower, upper=upper))


def test_eq22_start_repair_keeps_b_min_below_b_max():
    from fuzzimp.design.optimisation.starts import repair

    spec = _damping_range_spec(0.5, (0.01, 0.1, 50.0), (5.0, 5.0, 400.0))
    space = design_space(spec)
    u = repair(spec, space, space.to_unit(design_values(spec, space.names)))
    values = dict(zip(space.names, space.from_unit(u)))
    required = eq22_required_damping(spec.impedance.mass, spec.impedance.stiffness, 30.0)
    assert values["fuzzy.damping_min"] >= required > spec.fuzzy.damping_max  # raised past the old B_max
    assert values["fuzzy.damping_max"] > values["fuzzy.damping_min"]
    apply_design(spec, values)  # a valid spec: B_min <= B_max survived the unit-box round trip


def test_screened_draws_that_cross_b_min_over_b_max_are_repaired_not_a_crash():
    """specs/fuzzy.toml's bounds overlap ([0.2, 2] and [0.5, 5]): a Latin-hypercube draw can put
    B_min above B_max; screening once died there with a SpecError from the eq. 22 repair."""
    from fuzzimp.design.optimisation.starts import latin_hypercube, repair

    spec = _damping_range_spec(1.0, (0.2, 0.5, 50.0), (2.0, 5.0, 400.0))
    space = design_space(spec)
    draws = latin_hypercube(np.random.default_rng(3), 64, space.size)
    crossed = [u for u in draws if space.from_unit(u)[0] > space.from_unit(u)[1]]
    assert len(crossed) > 5  # the case the screening meets
    for u in crossed:
        values = dict(zip(space.names, space.from_unit(repair(spec, space, u))))
        assert values["fuzzy.damping_min"] < values["fuzzy.damping_max"]
        assert 0.2 <= values["fuzzy.damping_min"] and values["fuzzy.damping_max"] <= 5.0
        apply_design(spec, values)  # valid


def test_progress_reports_ipopt_iterations_with_objective_and_violation():
    lines: list[str] = []
    design = optimise(fast_spec(stiffness_samples=1, max_rounds=1), progress=lines.append)
    iterations = [line for line in lines if "iteration" in line and "constraint violation" in line]
    # every 10th iteration, from 0, of the one solve (IPOPT calls back once per iteration, incl. 0)
    assert len(iterations) == design.stats.iterations // 10 + 1
    assert iterations[0].startswith("round 1, start 1, iteration   0: objective ")
    assert any(line.startswith("round 1/1") for line in lines)


@pytest.mark.slow
def test_a_violation_the_adversarial_search_finds_becomes_a_sample_of_the_next_round(monkeypatch):
    """Once a round meets every goal where it looked, the design runs the verification's search;
    what it returns is judged by simulation and, if that violates a goal, solved for next round."""
    import importlib

    module = importlib.import_module("fuzzimp.design.optimisation.optimise")
    from fuzzimp.design.optimisation.adversarial import SearchResult

    calls = []
    outside = PlantCase(30.0, (("inertia", 3.0),), "fake search")  # 3x the inertia: overshoots (measured)

    def fake_search(spec, starts):
        calls.append({name: list(cases) for name, cases in starts.items()})
        return {"max_overshoot_pct": SearchResult("max_overshoot_pct", outside, 1e9, (), 1)}

    monkeypatch.setattr(module, "worst_case_search", fake_search)
    design = optimise(fast_spec(max_rounds=4, stiffness_samples=2))  # goals met from round 3 (measured)
    assert calls, "the search ran once a round met every goal"
    # as many starts as verify's search (settings.search.adversarial_starts = None), taken in turn
    # from the worst nominal-plant case and the worst draw, as verify takes grid points and draws
    assert all(len(cases) == Spec().verify.search_starts for cases in calls[0].values())
    for cases in calls[0].values():
        assert not cases[0].plant_scale and "draw" in cases[1].origin, [c.label for c in cases]
    added = [c for c in design.samples if c.plant_scale == (("inertia", 3.0),)]  # judged: it violates
    assert len(added) == 1 and added[0].env_stiffness == 30.0
    searched = [r for r in design.stats.round_log if r.added == added[0].label]
    assert searched and searched[0].round < len(design.stats.round_log)  # and a further round solved it
    # Off: the search is never called.
    calls.clear()
    off = DesignSettings(search=dataclasses.replace(DesignSettings().search, adversarial_starts=0))
    optimise(fast_spec(max_rounds=3, stiffness_samples=2), settings=off)
    assert not calls


def test_settings_travel_to_a_worker_by_pickle_unchanged_and_still_read_only():
    import pickle

    from fuzzimp.design.optimisation.settings import StartSettings

    settings = DesignSettings(nlp=NlpSettings(goal_margin=0.1, ipopt={"max_cpu_time": 5.0}),
                              starts=StartSettings(cold={"mu_init": 0.1}))
    back = pickle.loads(pickle.dumps(settings))
    assert back == settings and back != DesignSettings()
    assert back.nlp.ipopt["max_cpu_time"] == 5.0 and back.starts.cold["mu_init"] == 0.1
    with pytest.raises(TypeError):
        back.nlp.ipopt["tol"] = 1.0  # frozen again on arrival


def test_a_solvers_crossed_damping_pair_is_put_back_in_order():
    """IPOPT's acceptable point may cross B_min > B_max by a little (measured: 0.4436 against
    0.4404 on specs/fuzzy.toml's anchor B of a front), which the spec refuses: the optimiser
    restores the order before it judges the design; values in order are left alone."""
    from importlib import resources

    from fuzzimp.design.optimisation.starts import ordered, with_values
    from fuzzimp.specs import load_spec

    spec = load_spec(resources.files("fuzzimp.specs") / "fuzzy.toml")
    space = design_space(spec)
    k, m = space.names.index("fuzzy.damping_min"), space.names.index("fuzzy.damping_max")
    values = design_values(spec, space.names)
    values[k], values[m] = 0.4436476735944745, 0.4404395206968033
    with pytest.raises(SpecError, match="damping_min"):
        with_values(spec, space, values)
    fixed = ordered(spec, space, values)
    assert fixed[k] <= fixed[m] and fixed[m] == pytest.approx(0.4436476735944745, rel=1e-5)
    assert with_values(spec, space, fixed).fuzzy.damping_min == fixed[k]
    np.testing.assert_array_equal(np.delete(fixed, [k, m]), np.delete(values, [k, m]))
    in_order = design_values(spec, space.names)
    np.testing.assert_array_equal(ordered(spec, space, in_order), in_order)


@pytest.mark.parametrize("bad", [-1, True, 1.5, "3"])
def test_adversarial_starts_is_a_count_or_none(bad):
    from fuzzimp.design.optimisation.settings import SearchSettings

    assert SearchSettings().adversarial_starts is None  # verify.search_starts, as verify searches
    assert SearchSettings(adversarial_starts=0).adversarial_starts == 0
    with pytest.raises(SpecError, match="settings.search.adversarial_starts .* expected an integer >= 0, or None"):
        SearchSettings(adversarial_starts=bad)
