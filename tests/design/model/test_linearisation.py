"""The one linearisation of the loop: its Jacobians against finite differences of the step, its
views against the whole function, and the one state selection its users share.

Oracles: central differences of :func:`closed_loop_step` itself (no Jacobian involved), and the
whole function's own outputs for its views (a view must compute the same bits).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fuzzimp.design.model.damping import fuzzy_damping_law
from fuzzimp.design.model.linear import operating_point
from fuzzimp.design.model.linearisation import (
    LINEAR_INDICES,
    LINEAR_OUTPUTS,
    LINEAR_STATES,
    linearisation_view,
    loop_linearisation,
)
from fuzzimp.design.model.loop import (
    FIXED_DAMPING,
    OUTPUTS,
    PARAMETERS,
    STATE_NAMES,
    STATES,
    closed_loop_step,
    loop_parameters,
    loop_structure,
)

FD_STEP = 1e-7  # relative size of the finite-difference perturbation of the state
FD_RTOL = 1e-5  # central differences of an affine map: rounding alone


def _fuzzy(spec):
    return dataclasses.replace(spec, fuzzy=dataclasses.replace(spec.fuzzy, enabled=True))


def _point(spec, env_stiffness: float):
    p = loop_parameters(spec)
    p[PARAMETERS["env_stiffness"]] = env_stiffness
    x, r = operating_point(spec, env_stiffness)
    return x, r, p


def test_the_latch_alone_is_left_out():
    assert [STATE_NAMES[k] for k in LINEAR_INDICES] == list(LINEAR_STATES)
    assert set(STATE_NAMES) - set(LINEAR_STATES) == {"engaged"}


@pytest.mark.parametrize("variant", [{}, {"delay_samples": 1}])
def test_jacobians_equal_finite_differences_of_the_step(spec, variant):
    """On the fixed-damping loop, where the step is affine (a fuzzy law has kinks at zero force
    error, the operating point, where central differences average two slopes)."""
    spec = dataclasses.replace(spec, controller=dataclasses.replace(spec.controller, **variant))
    structure = loop_structure(spec, FIXED_DAMPING)
    q = np.zeros(0)
    x0, r, p = _point(spec, 20.0)
    _, _, A, C = (np.array(v) for v in loop_linearisation(structure)(x0, r, p, q))
    step = closed_loop_step(structure)
    rows = OUTPUTS.indices(LINEAR_OUTPUTS)

    def f(x):
        x_next, y = step(x, r, p, q)
        return np.concatenate([np.array(x_next).ravel(), np.array(y).ravel()[rows]])

    rng = np.random.default_rng(3)
    for _ in range(3):
        d = np.zeros(len(STATE_NAMES))
        d[LINEAR_INDICES] = rng.standard_normal(LINEAR_INDICES.size) * FD_STEP * (1.0 + np.abs(x0[LINEAR_INDICES]))
        fd = (f(x0 + d) - f(x0 - d)) / 2
        np.testing.assert_allclose(fd, np.concatenate([A @ d, C @ d]), rtol=FD_RTOL, atol=1e-12)


@pytest.mark.parametrize("outputs, inputs", [(("A",), ("x", "r", "p", "q")), (("x_next", "A", "y"), ("x", "r", "p")),
                                             (("C", "x_next"), ("x", "r", "p", "q"))])
def test_a_view_computes_the_whole_functions_bits(spec, outputs, inputs):
    structure = loop_structure(spec)
    whole = loop_linearisation(structure)
    view = linearisation_view(structure, outputs, inputs)
    assert view.name_out() == list(outputs)
    rng = np.random.default_rng(5)
    for k in (1.0, 37.0, 100.0):
        x, r, p = _point(spec, k)
        x = x + 1e-3 * rng.standard_normal(x.size) * (np.arange(x.size) != STATES["engaged"])
        full = dict(zip(whole.name_out(), whole(x, r, p, np.zeros(0))))
        args = {"x": x, "r": r, "p": p, "q": np.zeros(0)}
        got = view(*[args[name] for name in inputs])
        for name, value in zip(outputs, got if len(outputs) > 1 else [got]):
            assert np.array_equal(np.array(value), np.array(full[name]))


def test_a_view_cannot_leave_out_an_input_the_loop_reads(spec):
    structure = loop_structure(_fuzzy(spec), fuzzy_damping_law(_fuzzy(spec).fuzzy))
    with pytest.raises(ValueError, match=r"leave out \['q'\]"):
        linearisation_view(structure, ("A",), ("x", "r", "p"))


def test_one_function_per_structure(spec):
    structure = loop_structure(spec)
    assert loop_linearisation(structure) is loop_linearisation(dataclasses.replace(structure))
    assert linearisation_view(structure, ("A",)) is linearisation_view(structure, ("A",))
