"""Delay lines on the command and on the force sensor's reading, against a loop written apart.

The oracle composes the undelayed controller (the delay-free loop's own controller step) with a
Python deque for each delay and the plant step, sample by sample: a second way of writing the same
loop, which shares the controller and the plant with the graph but not the delay lines. The
simulation (compiled rollouts of the one loop graph) must give its trajectory. Then the delay
margin's matrices (the loop broken at the command and closed through the line in numpy) are held to
the graph's own transition matrices with that delay, and the margin's witness to the graph.
"""

from __future__ import annotations

import copy
import dataclasses
from collections import deque

import numpy as np
import pytest

from fuzzimp.design.model.linear import (command_delay_matrices, command_delay_split, delay_tolerance,
                                         spectral_radii, transition_matrices)
from fuzzimp.design.model.loop import (FIXED_DAMPING, STATE_NAMES, controller_step, loop_parameters, loop_structure,
                                       plant_step)
from fuzzimp.design.model.plant import contact_torque
from fuzzimp.design.requirements import stiffness_grid
from fuzzimp.design.simulation.simulate import simulate
from fuzzimp.errors import SpecError
from fuzzimp.specs import load_spec
from fuzzimp.verify.stability_checks import check_delay_margin


def _oracle(spec, delay: int, force_delay: int, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """(applied command, contact torque) of the loop with a deque per delay around the delay-free
    controller: the plant gets the command of ``delay`` samples ago, the controller the reading of
    ``force_delay`` samples ago (zeros before the run, as the lines are cleared at power-up)."""
    bare = dataclasses.replace(spec, controller=dataclasses.replace(spec.controller, delay_samples=0,
                                                                    force_delay_samples=0))
    structure = loop_structure(bare, FIXED_DAMPING)
    ctrl, plant = controller_step(structure), plant_step(structure)
    p = loop_parameters(spec)
    ref = simulate(bare).reference
    theta_e, k_e, d_e = spec.environment.position, spec.environment.stiffness, spec.environment.damping
    x = np.array([ref.start_position, 0.0, 0.0])
    c = np.zeros(len(STATE_NAMES) - 3)
    c[STATE_NAMES.index("engaged") - 3] = 1.0 if ref.start_engaged else 0.0
    commands, readings = deque([0.0] * delay), deque([0.0] * force_delay)
    applied, torques = [], []
    for k in range(samples):
        torque = float(contact_torque(x[0], x[1], theta_e, k_e, d_e))
        readings.append(torque)
        seen = readings.popleft()
        signals = ref.signals[:, k]
        c_next, command, _ = ctrl(c, [x[0], x[1], seen], [signals[0], signals[1], signals[3]], p, [])
        commands.append(float(command))
        u = commands.popleft()
        applied.append(u)
        torques.append(torque)
        x = np.array(plant(x, u, theta_e, p)).ravel()
        c = np.array(c_next).ravel()
    return np.array(applied), np.array(torques)


@pytest.mark.parametrize("delay, force_delay", [(3, 0), (0, 2), (4, 3)])
def test_the_simulated_delay_lines_are_the_undelayed_loop_with_a_queue_on_each_side(delay, force_delay):
    spec = load_spec(None, ['scenario.kind="step"', "scenario.duration=0.8", f"controller.delay_samples={delay}",
                            f"controller.force_delay_samples={force_delay}", "controller.force_filter_cutoff=30"])
    r = simulate(spec)
    n = r.command.size
    applied, torque = _oracle(spec, delay, force_delay, n)
    scale = max(1.0, float(np.max(np.abs(applied))))
    assert np.max(np.abs(r.command - applied)) <= 1e-10 * scale
    assert np.max(np.abs(r.torque - torque)) <= 1e-10 * max(1e-3, float(np.max(np.abs(torque))))
    assert np.all(r.command[:delay] == 0.0)  # the first samples get the cleared line
    undelayed = simulate(dataclasses.replace(spec, controller=dataclasses.replace(
        spec.controller, delay_samples=0, force_delay_samples=0)))
    assert np.max(np.abs(undelayed.torque - r.torque)) > 1e-4 * np.max(np.abs(r.torque))  # a delay the test sees


@pytest.mark.parametrize("overrides", [[], ["controller.force_delay_samples=2", "controller.force_filter_cutoff=50"]])
@pytest.mark.parametrize("delay", [0, 1, 2, 5])
def test_the_margins_matrices_are_the_graphs_own_loop_with_that_delay(overrides, delay):
    spec = load_spec(None, [*overrides, f"controller.delay_samples={delay}"])
    k = np.array([1.0, 30.0, 100.0])
    built = command_delay_matrices(command_delay_split(spec, k), delay)
    own = transition_matrices(spec, k)  # the graph with its delay line
    j = [n for n in STATE_NAMES if n != "engaged"].index("previous_command")
    if delay == 0:  # the delay-free loop keeps previous_command, which feeds nothing
        own = np.delete(np.delete(own, j, axis=1), j, axis=2)
    else:  # the split's order: the loop's states and the force line, then the command line from its newest
        n, f = len(STATE_NAMES) - 1, spec.controller.force_delay_samples
        lines = list(range(n, n + delay - 1))  # command_delay_2 … in the graph's order
        order = [i for i in range(n) if i != j] + list(range(n + delay - 1, n + delay - 1 + f)) + [j] + lines
        own = own[:, order][:, :, order]
    assert built.shape == own.shape
    assert np.max(np.abs(built - own)) <= 1e-12 * np.max(np.abs(own))


def test_the_delay_margins_witness_is_unstable_in_the_graph_and_the_delay_before_it_stable():
    spec = load_spec("specs/examples/harmonic_drive.toml", [])
    grid = stiffness_grid(spec, 9)
    largest, first = delay_tolerance(spec, grid, [float(spec.impedance.damping)], 32)
    assert first is not None and first["delay"] == largest + 1 and largest >= spec.controller.delay_samples
    at = [first["env_stiffness"]]
    for d, unstable in ((largest, False), (first["delay"], True)):
        graph = load_spec("specs/examples/harmonic_drive.toml", [f"controller.delay_samples={min(d, 10)}"])
        if d > 10:  # beyond the spec's limit: the graph's loop built from a structure with the longer line
            # (a spec refuses it; the graph takes any line: set past the spec's validation)
            controller, longer = copy.copy(graph.controller), copy.copy(graph)
            object.__setattr__(controller, "delay_samples", d)
            object.__setattr__(longer, "controller", controller)
            A = transition_matrices(longer, at)
        else:
            A = transition_matrices(graph, at)
        assert bool(spectral_radii(A)[0] >= 1.0) is unstable


def test_the_delay_margin_check_fails_where_the_loop_does_not_tolerate_one_more_sample():
    spec = load_spec("specs/examples/harmonic_drive.toml", ["controller.delay_samples=10"])
    grid = stiffness_grid(spec, spec.verify.grid_points)
    check = check_delay_margin(spec, grid)
    assert not check.passed and check.value == 0.0 and check.evidence["first_unstable"]["delay"] == 11
    relaxed = dataclasses.replace(spec, verify=dataclasses.replace(spec.verify, min_delay_margin=0))
    assert check_delay_margin(relaxed, grid).passed
    short = load_spec("specs/examples/harmonic_drive.toml", ["controller.delay_samples=2"])
    margin = check_delay_margin(short, grid)
    assert margin.passed and margin.value == 8.0 and margin.evidence["largest_stable_delay"] == 10


def test_a_delay_longer_than_the_line_is_refused_naming_the_field():
    with pytest.raises(SpecError) as info:
        load_spec(None, ["controller.delay_samples=11"])
    assert info.value.field == "controller.delay_samples" and "[0, 10]" in str(info.value)


# ----------------------------------------------------------------------------- the second-order force filter

@pytest.mark.parametrize("cutoff, zeta", [(40.0, 0.7071), (120.0, 0.3)])
def test_the_second_order_force_filter_is_scipys_prewarped_bilinear_transform(cutoff, zeta):
    from scipy import signal

    spec = load_spec(None, [f"controller.force_filter_cutoff={cutoff}", "controller.force_filter_order=2",
                            f"controller.force_filter_damping={zeta}"])
    structure = loop_structure(spec, FIXED_DAMPING)
    ctrl, p = controller_step(structure), loop_parameters(spec)
    h, w = spec.controller.sample_time, 2 * np.pi * cutoff
    # the oracle: scipy's bilinear transform at the prewarped rate fs = ω / (2 tan(ω h / 2))
    b, a = signal.bilinear([w * w], [1.0, 2 * zeta * w, w * w], fs=w / (2 * np.tan(w * h / 2)))
    rng = np.random.default_rng(3)
    x = rng.normal(0.0, 1.0, 300)
    expected = signal.lfilter(b, a, x)
    c = np.zeros(len(structure.controller_state_names))
    c[list(structure.controller_state_names).index("engaged")] = 1.0
    got = []
    for v in x:
        c_next, _, info = ctrl(c, [0.0, 0.0, v], [0.0, 0.0, 0.0], p, [])
        got.append(float(info[0]))  # the measured torque
        c = np.array(c_next).ravel()
    assert np.max(np.abs(np.array(got) - expected)) <= 1e-12 * np.max(np.abs(expected))
    # prewarped: the discrete filter's gain at the cutoff is the continuous one's, 1 / (2 ζ)
    _, response = signal.freqz(b, a, worN=[w * h])
    assert abs(abs(response[0]) - 1 / (2 * zeta)) < 1e-9


def test_a_second_order_filter_needs_a_cutoff_and_a_sane_damping():
    for sets, field in ((["controller.force_filter_order=2"], "controller.force_filter_cutoff"),
                        (["controller.force_filter_order=3"], "controller.force_filter_order"),
                        (["controller.force_filter_cutoff=40", "controller.force_filter_order=2",
                          "controller.force_filter_damping=0"], "controller.force_filter_damping")):
        with pytest.raises(SpecError) as info:
            load_spec(None, sets)
        assert info.value.field == field
