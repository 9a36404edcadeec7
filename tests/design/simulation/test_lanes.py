"""The lockstep step (design/simulation/lanes.py) against CasADi's VM and the scalar step.

Oracles: CasADi's VM evaluating the same SX graph (every operation the emitter writes, on
ordinary values and on NaN, infinities and signed zeros), and the compiled scalar step of the
same library (``lanes=False``), which must give the same bits for every law and structure
option, for full lane groups, a padded last group and a scalar remainder, and with threads.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from fuzzimp import notices
from fuzzimp.design.model.loop import PARAMETERS, loop_parameters, loop_structure
from fuzzimp.design.model.reference import reference
from fuzzimp.design.simulation import emit, lanes, native
from fuzzimp.design.simulation.simulate import _law, initial_state
from fuzzimp.specs import load_spec

from tests.design.simulation.test_native import CASES, SHORT

SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, -2.5, 3.0, 1e-300, -1e300, np.inf, -np.inf, np.nan]


def _loop(case):
    spec = load_spec(None, [*SHORT, *CASES[case], 'compute.backend="compiled"'])
    law, q = _law(spec, False)
    structure = loop_structure(spec, law)
    loop = native.native_rollout(structure, "compiled")
    if loop.lanes == 0:
        pytest.skip("the compiler targets no vector unit of 4 or 8 doubles here (no lanes built)")
    return spec, structure, loop, q


def _columns(spec, q, runs):
    """``runs`` columns z = [x; p; q] at stiffnesses over [0.5, 90] and scaled initial states."""
    ref = reference(spec)
    x0 = initial_state(ref, 1)[:, 0]
    p = loop_parameters(spec)
    columns = []
    for k, stiffness in enumerate(np.geomspace(0.5, 90.0, runs)):
        p_k = p.copy()
        p_k[PARAMETERS["env_stiffness"]] = stiffness
        columns.append(np.concatenate([x0 * (1 + 0.01 * k) + 1e-3 * k, p_k, q]))
    return np.stack(columns, axis=1), ref.signals


@pytest.mark.parametrize("case", list(CASES))
def test_lanes_give_the_scalar_steps_bits_for_every_law_and_structure(case):
    spec, structure, loop, q = _loop(case)
    L = loop.lanes
    # a full group and a padded one of L/2 runs (both lanes); a full group and one run (scalar)
    for runs in (L + L // 2, L + 1):
        z0, R = _columns(spec, q, runs)
        lane_Y, lane_end = loop(z0, R)
        scalar_Y, scalar_end = loop(z0, R, lanes=False)
        assert np.array_equal(lane_Y, scalar_Y, equal_nan=True) and np.array_equal(lane_end, scalar_end)
        threaded_Y, threaded_end = loop(z0, R, threads=2)
        assert np.array_equal(threaded_Y, scalar_Y, equal_nan=True) and np.array_equal(threaded_end, scalar_end)
        assert len(set(map(float, lane_Y[:, :, -1].sum(axis=0)))) == runs  # no lane copied another


def test_every_operation_the_emitter_writes_matches_the_vm_bit_for_bit():
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    r = ca.SX.sym("r")
    terms = [a + b, a - b, a * b, a / b, a < b, a <= b, a == b, a != b, ca.logic_and(a, b), ca.logic_or(a, b),
             ca.logic_not(a), ca.if_else(a, b, 0), ca.fmin(a, b), ca.fmax(a, b), -a, a * a, 2 * a, 1 / a,
             ca.exp(a), ca.log(a), ca.sqrt(a), ca.fabs(a), ca.tanh(a), ca.sin(a), ca.cos(a), ca.tan(a),
             ca.floor(a), ca.ceil(a), ca.atan(a), ca.sinh(a), ca.cosh(a), ca.erf(a), ca.log1p(a), ca.expm1(a),
             a ** b, a ** 2.5, ca.atan2(a, b), ca.fmod(a, b), ca.copysign(a, b), ca.hypot(a, b),
             ca.fmin(a, r) + 0.1, 3.25 * r]
    y = ca.vertcat(*terms)
    x = ca.vertcat(a, b)
    x_next = ca.vertcat(b, a)  # two samples see (a, b) and (b, a)
    c = ca.SX.sym("c", 0)
    step = ca.Function("probe", [x, r, c], [x_next, y])
    used = {step.instruction_id(k) for k in range(step.n_instructions())}
    written = set(emit._ARITH) | set(emit._TESTS) | set(emit._UNARY) | set(emit._LIBM) | set(emit._LIBM2) \
        | {ca.OP_NOT, ca.OP_IF_ELSE_ZERO, ca.OP_FMIN, ca.OP_FMAX}
    assert written - used <= {ca.OP_ASSIGN}, sorted(emit._NAMES[op] for op in written - used)
    loop = native.compile_loop(x, ca.vertcat(r), c, x_next, y, "compiled", "a probe of every operation")
    if loop.lanes == 0:
        pytest.skip("no lanes built here")
    pairs = np.array([(p, q) for p in SPECIAL for q in SPECIAL]).T  # every pair of special values
    R = np.array([[0.75, np.nan]])
    lane_Y, lane_end = loop(pairs, R)
    scalar_Y, _ = loop(pairs, R, lanes=False)
    vm = ca.Function("vm", [x, r], [y]).map(pairs.shape[1])
    for k in range(2):
        expected = np.asarray(vm(pairs if k == 0 else pairs[::-1, :], np.full((1, pairs.shape[1]), R[0, k])).full())
        got = lane_Y[:, :, k]
        same = (got == expected) | (np.isnan(got) & np.isnan(expected))
        same &= np.isnan(expected) | (np.signbit(got) == np.signbit(expected))  # -0.0 is not +0.0
        bad = np.argwhere(~same)
        assert bad.size == 0, [(str(terms[i]), pairs[:, j].tolist(), got[i, j], expected[i, j]) for i, j in bad[:5]]
    assert np.array_equal(lane_Y, scalar_Y, equal_nan=True)
    assert np.array_equal(lane_end, pairs[:, :], equal_nan=True)  # (a, b) -> (b, a) -> (a, b)


def test_a_step_the_emitter_cannot_write_is_rolled_on_the_scalar_step():
    a = ca.SX.sym("a")
    c = ca.SX.sym("c", 0)
    y = ca.sign(a - 0.5)  # OP_SIGN: not in the emitter's table
    with pytest.raises(lanes.UnsupportedStep, match="OP_SIGN"):
        lanes.lane_source(ca.Function("f", [a, ca.SX.sym("r", 1), c, c], [a, y]))
    loop = native.compile_loop(a, ca.SX.sym("r", 1), c, a, y, "compiled", "a step without lanes")
    assert loop.lanes == 0
    z0 = np.linspace(-1.5, 1.5, 13)[None, :]
    Y, _ = loop(z0, np.zeros((1, 2)))
    expected = np.asarray(ca.Function("vm", [a], [y])(z0).full())
    assert np.array_equal(Y[0, :, 0], expected[0], equal_nan=True)


def test_a_lane_unit_that_does_not_build_falls_back_to_the_scalar_step_with_one_note(monkeypatch, tmp_path):
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(native, "LANE_CFLAGS", (*lanes.LANE_CFLAGS, "-fno-such-flag-for-this-test"))
    monkeypatch.setattr(native, "_LANES_SAID", [])
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    c = ca.SX.sym("c", 0)
    said = []
    with notices.reporting_to(said.append):  # the caller's progress gets the note, once
        loop = native.compile_loop(ca.vertcat(a, b), ca.SX.sym("r", 1), c, ca.vertcat(b, a * b), a + b, "compiled",
                                   "a probe")
        again = native.compile_loop(ca.vertcat(a, b), ca.SX.sym("r", 1), c, ca.vertcat(b, a * 2), a, "compiled",
                                    "another probe")
    notes = [text for text in said if "lockstep (vector) step did not build" in text]
    assert len(notes) == 1 and "fno-such-flag" in notes[0] and notes[0].startswith("note: ")
    assert loop.lanes == 0 and again.lanes == 0
    Y, end = loop(np.array([[1.0, 2.0], [3.0, 4.0]]), np.zeros((1, 2)))
    assert Y[0].tolist() == [[4.0, 6.0], [6.0, 12.0]] and end.tolist() == [[3.0, 8.0], [9.0, 32.0]]


def test_the_cache_key_holds_what_native_means_on_this_machine(monkeypatch, tmp_path):
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path / "cache"))
    a = ca.SX.sym("a")
    c = ca.SX.sym("c", 0)
    first = native.compile_loop(a, ca.SX.sym("r", 1), c, a * 0.5, a, "compiled", "a probe")
    if first.lanes == 0:
        pytest.skip("no lanes built here")
    monkeypatch.setattr(native, "_target_identity", lambda compiler: "another CPU")
    second = native.compile_loop(a, ca.SX.sym("r", 1), c, a * 0.5, a, "compiled", "a probe")
    assert second.library != first.library
    assert len(list((tmp_path / "cache" / "native").glob("*.so"))) == 2


def test_every_lane_count_divides_the_group_batches_are_split_on():
    # verify.checks.lane_chunks cuts batches on MAX_LANES: whole groups for every lane count
    assert lanes.LANES and all(lanes.MAX_LANES % count == 0 for _, count in lanes.LANES)
    x = ca.SX.sym("x")
    head = lanes.lane_source(ca.Function("f", [x], [2 * x]), shared=())
    for k, (macro, count) in enumerate(lanes.LANES):
        assert f"#{'elif' if k else 'if'} defined({macro})\n#define FIMP_L {count}\n" in head
