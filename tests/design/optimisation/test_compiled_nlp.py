"""The NLP's torque trajectories and their Jacobian on the compiled loop against the VM path.

The VM path (CasADi's ``mapaccum`` rollout with the sensitivity rollout as custom Jacobian) is
itself held to CasADi's AD through the rollout (test_optimise.py); the compiled path evaluates
the same per-sample expressions in C, so both must agree to rounding: 1e-12 relative, on the
values, on the Jacobian with respect to every design value (impedance, PID, fuzzy gains and
membership widths), and on the whole NLP's constraint Jacobian.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from fuzzimp.design.model.damping import LAW_PARAMETERS, fuzzy_damping_law, law_parameters_for
from fuzzimp.design.model.loop import FIXED_DAMPING, loop_structure
from fuzzimp.design.model.reference import reference
from fuzzimp.design.model.loop import OUTPUTS, PARAMETERS
from fuzzimp.design.optimisation.sensitivity import NativeTrajectories, sensitivity_rollout, torque_trajectories
from fuzzimp.design.optimisation.space import design_space, design_values
from fuzzimp.design.optimisation.transcription import case_windows, nlp_spec, transcribe
from fuzzimp.design.requirements import PlantCase
from fuzzimp.design.simulation.simulate import ROLLOUT_BLOCK, _padded, initial_state, rollout_function
from fuzzimp.specs import load_spec

RTOL = 1e-12
FIXED = ["scenario.duration=1.5", "scenario.kind=\"step\"", "scenario.step_time=0.1"]
FUZZY = [*FIXED, "fuzzy.enabled=true", "fuzzy.operators=\"smooth\"",
         'design.variables=["impedance.damping", "pid.kp", "fuzzy.change_range", "fuzzy.output_gain",'
         ' "fuzzy.error_range", "fuzzy.widths[3]", "fuzzy.widths[17]"]',
         "design.lower=[0.2, 50.0, 0.1, 0.1, 0.01, 0.1, 0.1]", "design.upper=[1.0, 300.0, 2.0, 1.0, 0.2, 0.6, 0.6]"]


def _trajectories(overrides, backend, threads=2, jacobian="sensitivity"):
    spec = nlp_spec(load_spec(None, [*overrides, f'compute.backend="{backend}"']))
    space = design_space(spec)
    cases = [PlantCase(1.0), PlantCase(40.0)]
    law = fuzzy_damping_law(spec.fuzzy) if spec.fuzzy.enabled else FIXED_DAMPING
    structure = loop_structure(spec, law, max_env_stiffness=40.0)
    ref = reference(spec)
    q0 = law_parameters_for(spec) if spec.fuzzy.enabled else np.zeros(0)
    f = torque_trajectories(structure, space, initial_state(ref)[:, 0], [c.parameter_column(spec) for c in cases],
                            q0, ref.signals, jacobian, threads, backend)
    u0 = np.clip(space.to_unit(design_values(spec, space.names)), 0.05, 0.95)
    return space, f, u0


@pytest.mark.parametrize("overrides", [FIXED, FUZZY], ids=["fixed", "fuzzy-widths"])
def test_compiled_trajectories_and_jacobian_equal_the_vm(overrides):
    space, vm, u0 = _trajectories(overrides, "vm")
    _, compiled, _ = _trajectories(overrides, "compiled")
    assert isinstance(compiled, NativeTrajectories) and not isinstance(vm, NativeTrajectories)
    U = ca.MX.sym("u", space.size)
    values = [np.array(ca.Function("f", [U], [f(U)])(u0)).ravel() for f in (vm, compiled)]
    jacobians = [np.array(ca.Function("j", [U], [ca.jacobian(f(U), U)])(u0)) for f in (vm, compiled)]
    scale = np.abs(values[0]).max()
    assert scale > 1e-3 and values[0].size == values[1].size
    np.testing.assert_allclose(values[1], values[0], rtol=0, atol=RTOL * scale)
    J_scale = np.abs(jacobians[0]).max(axis=0)
    assert np.all(J_scale > 1e-9)  # every design value moves the torque
    np.testing.assert_allclose(jacobians[1], jacobians[0], rtol=0, atol=RTOL * J_scale.max())
    # A second point: the memo of the last point must not answer for a new one.
    u1 = np.clip(u0 + 0.1, 0.0, 1.0)
    again = [np.array(ca.Function("j", [U], [ca.jacobian(f(U), U)])(u1)) for f in (vm, compiled)]
    assert np.abs(again[0] - jacobians[0]).max() > 1e-6
    np.testing.assert_allclose(again[1], again[0], rtol=0, atol=RTOL * np.abs(again[0]).max())


@pytest.mark.parametrize("operators", ["smooth", "matlab"])
def test_the_fuzzy_laws_chain_rule_equals_casadi_ad_through_the_rollout(operators):
    """``hold_law`` (the worst-case search's form) holds the law out of the sensitivity step and
    applies its gradient by the chain rule (sensitivity._sample); CasADi's own AD through the
    plain rollout, law and all, is the oracle. Seeds: plant, stiffness and the law's nominal
    damping (p), its output gain and a width (q)."""
    spec = load_spec(None, [*FIXED, "fuzzy.enabled=true", f'fuzzy.operators="{operators}"'])
    structure = loop_structure(spec, fuzzy_damping_law(spec.fuzzy), max_env_stiffness=40.0)
    ref = reference(spec)
    signals = _padded(ref.signals)
    blocks = signals.shape[1] // ROLLOUT_BLOCK
    p0 = PlantCase(20.0).parameter_column(spec)
    q0 = law_parameters_for(spec)
    x0 = initial_state(ref)[:, 0]
    p_seeds = (PARAMETERS["env_stiffness"], PARAMETERS["motor_inertia"], PARAMETERS["impedance_damping"], -1, -1)
    q_seeds = (-1, -1, -1, LAW_PARAMETERS.index("output_gain"), len(LAW_PARAMETERS) + 3)
    S0 = np.zeros(x0.size * len(p_seeds))
    _, _, dT = sensitivity_rollout(structure, p_seeds, q_seeds, blocks, True)(np.concatenate([x0, S0, p0, q0]), signals)
    P, Q = ca.MX.sym("p", p0.size), ca.MX.sym("q", q0.size)
    _, Y = rollout_function(structure, blocks)(ca.vertcat(x0, P, Q), signals)
    T = Y[OUTPUTS["torque"], :].T
    plain = ca.Function("j", [P, Q], [ca.jacobian(T, ca.vertcat(P, Q))])(p0, q0)
    columns = [i if i >= 0 else p0.size + j for i, j in zip(p_seeds, q_seeds)]
    J_plain, J_held = np.array(plain)[:, columns], np.array(dT).T
    J_scale = np.abs(J_plain).max(axis=0)
    assert np.all(J_scale > 1e-9)  # every seeded value, the law's included, moves the torque
    np.testing.assert_allclose(J_held, J_plain, rtol=0, atol=1e-12 * J_scale.max())


def test_the_compiled_nlp_has_the_vm_nlps_constraints_and_jacobian():
    jacobians = []
    for backend in ("vm", "compiled"):
        spec = load_spec(None, [*FIXED, f'compute.backend="{backend}"'])
        space = design_space(spec)
        cases = [PlantCase(1.0), PlantCase(40.0)]
        tr = transcribe(nlp_spec(spec), space, cases, case_windows(spec, cases, 1500))
        x0 = tr.start_point(np.full(space.size, 0.4))
        X = ca.MX.sym("x", tr.n_x)
        g = np.array(tr.nlp(x0)[1]).ravel()
        J = np.array(ca.Function("j", [X], [ca.jacobian(tr.nlp(X)[1], X)])(x0))
        jacobians.append((g, J))
    (g_vm, J_vm), (g_c, J_c) = jacobians
    np.testing.assert_allclose(g_c, g_vm, rtol=0, atol=RTOL * np.abs(g_vm).max())
    np.testing.assert_allclose(J_c, J_vm, rtol=0, atol=RTOL * np.abs(J_vm).max())


def test_scenarios_split_over_threads_give_the_serial_answer_bit_for_bit():
    _, threaded, u0 = _trajectories(FIXED, "compiled", threads=2)
    _, serial, _ = _trajectories(FIXED, "compiled", threads=1)
    assert np.array_equal(threaded.jacobian_at(u0), serial.jacobian_at(u0))
    assert np.array_equal(threaded.torque(u0), serial.torque(u0))


def test_a_cases_quantization_factors_scale_its_law_in_the_values_and_the_jacobian():
    """A case with the fuzzy law's T_E or T_EC off nominal ([uncertainty] fuzzy_*_range; here
    both are design values too): its trajectory is the loop with q = design value x factor, on
    both backends. Oracles: each case simulated alone by simulate_batch with its own law column
    (the spec with the design applied, no NLP code), and central differences of the VM function
    in every design value."""
    from fuzzimp.design.optimisation.space import apply_design
    from fuzzimp.design.requirements import case_columns, scaled_law
    from fuzzimp.design.simulation.simulate import simulate_batch

    cases = [PlantCase(1.0, (("fuzzy_error_range", 1.3),)),
             PlantCase(40.0, (("inertia", 1.05), ("fuzzy_change_range", 0.7)))]
    built = {}
    for backend in ("vm", "compiled"):
        spec = nlp_spec(load_spec(None, [*FUZZY, f'compute.backend="{backend}"']))
        space = design_space(spec)
        structure = loop_structure(spec, fuzzy_damping_law(spec.fuzzy), max_env_stiffness=40.0)
        ref = reference(spec)
        q0 = law_parameters_for(spec)
        scale = np.column_stack([scaled_law(np.ones(q0.size), c.plant_scale) for c in cases])
        assert scale[0, 0] == 1.3 and scale[1, 1] == 0.7 and np.count_nonzero(scale != 1.0) == 2
        built[backend] = torque_trajectories(structure, space, initial_state(ref)[:, 0],
                                             [c.parameter_column(spec) for c in cases], q0, ref.signals,
                                             "sensitivity", 2, backend, scale)
    u0 = np.clip(space.to_unit(design_values(spec, space.names)), 0.05, 0.95)
    U = ca.MX.sym("u", space.size)
    values = {b: np.array(ca.Function("f", [U], [f(U)])(u0)).ravel() for b, f in built.items()}
    jacobians = {b: np.array(ca.Function("j", [U], [ca.jacobian(f(U), U)])(u0)) for b, f in built.items()}
    # The witness: the design applied to the spec, each case's own P and Q, simulated.
    designed = apply_design(spec, dict(zip(space.names, space.from_unit(list(u0)))))
    P, Q = case_columns(designed, cases)
    assert Q[0, 0] == pytest.approx(1.3 * designed.fuzzy.error_range, rel=1e-15)
    batch = simulate_batch(designed, parameters=P, law_parameters=Q, tails=False)
    N = ref.signals.shape[1]
    witness = np.concatenate([batch.torque[j][:N] for j in range(len(cases))])
    scale_T = np.abs(witness).max()
    np.testing.assert_allclose(values["vm"], witness, rtol=0, atol=1e-10 * scale_T)
    np.testing.assert_allclose(values["compiled"], values["vm"], rtol=0, atol=RTOL * scale_T)
    # ... and unscaled, the trajectories differ: the factors are really applied.
    plain = simulate_batch(designed, parameters=P, tails=False)
    assert np.abs(plain.torque[0][:N] - witness[:N]).max() > 1e-4 * scale_T
    J_scale = np.abs(jacobians["vm"]).max()
    np.testing.assert_allclose(jacobians["compiled"], jacobians["vm"], rtol=0, atol=RTOL * J_scale)
    f = ca.Function("f", [U], [built["vm"](U)])
    step = 1e-6
    fd = np.column_stack([(np.array(f(u0 + step * e)).ravel() - np.array(f(u0 - step * e)).ravel()) / (2 * step)
                          for e in np.eye(space.size)])
    np.testing.assert_allclose(jacobians["vm"], fd, rtol=0, atol=1e-5 * J_scale)
