"""The compiled closed loop against CasADi's VM: the same numbers for every law and structure
option, a disk cache shared by processes (and safe when two build at once), and the fallback.

The VM rollout is the oracle: both evaluate the one ``closed_loop_step`` graph, so they must agree
to rounding (1e-12 relative); in practice they agree exactly.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fuzzimp import notices
from fuzzimp.design.model.loop import loop_structure
from fuzzimp.design.simulation import native
from fuzzimp.design.simulation.simulate import _law, rollout_with_state, simulate_batch
from fuzzimp.design.model.reference import reference
from fuzzimp.design.simulation.simulate import initial_state
from fuzzimp.design.model.loop import loop_parameters
from fuzzimp.errors import SpecError
from fuzzimp.specs import load_spec

SHORT = ["scenario.duration=3"]
CASES = {
    "fixed": [],
    "fuzzy-matlab": ["fuzzy.enabled=true"],
    "fuzzy-smooth": ["fuzzy.enabled=true", "fuzzy.operators=smooth"],
    "fuzzy-table": ["fuzzy.enabled=true", "fuzzy.controller=\"table\"", "fuzzy.stages=2"],
    "delay": ["controller.delay_samples=1"],
    "force-filter": ["controller.force_filter_cutoff=40.0"],
    "speed-flow": ["impedance.flow=\"speed\""],
    "backward-euler": ["impedance.discretization=\"backward_euler\"", "pid.antiwindup=\"none\""],
}
SIGNALS = ("position", "speed", "current", "torque", "measured_torque", "command", "damping")
RTOL = 1e-12


def _spec(extra, backend):
    return load_spec(None, [*SHORT, *extra, f'compute.backend="{backend}"'])


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_batches_equal_the_vm(case):
    stiffness = [0.5, 5.0, 80.0]
    vm = simulate_batch(_spec(CASES[case], "vm"), stiffness)
    compiled = simulate_batch(_spec(CASES[case], "compiled"), stiffness)
    for name in SIGNALS:
        a, b = getattr(vm, name), getattr(compiled, name)
        scale = max(float(np.max(np.abs(a))), 1e-300)
        assert float(np.max(np.abs(a - b))) <= RTOL * scale, name
    for t_vm, t_c in zip(vm.tails, compiled.tails, strict=True):  # the whole-press futures too
        assert t_vm.status == t_c.status
        if t_vm.valid:
            np.testing.assert_allclose(t_c.equilibrium, t_vm.equilibrium, rtol=RTOL, atol=1e-15)
            np.testing.assert_allclose(t_c.observed_torque, t_vm.observed_torque, rtol=RTOL, atol=1e-15)


def test_one_rollout_returns_the_same_state_and_outputs():
    spec = _spec(CASES["fuzzy-smooth"], "compiled")
    law, q = _law(spec, False)
    structure = loop_structure(spec, law)
    ref = reference(spec)
    args = (structure, initial_state(ref, 1)[:, 0], ref.signals, loop_parameters(spec), q)
    Y_vm, x_vm = rollout_with_state(*args, backend="vm")
    Y_c, x_c = rollout_with_state(*args, backend="compiled")
    assert Y_c.shape == Y_vm.shape and x_c.shape == x_vm.shape
    np.testing.assert_allclose(Y_c, Y_vm, rtol=RTOL, atol=RTOL * np.max(np.abs(Y_vm)))
    np.testing.assert_allclose(x_c, x_vm, rtol=RTOL, atol=RTOL * np.max(np.abs(x_vm)))


def test_without_a_compiler_auto_falls_back_with_one_note_and_compiled_is_an_error(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("FIMP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(native, "_FALLBACK_SAID", [])
    native.native_rollout.cache_clear()
    said = []
    try:
        structure = loop_structure(_spec([], "auto"))
        with notices.reporting_to(said.append):  # the note goes to the caller's progress, once
            assert native.native_rollout(structure, "auto") is None
            assert native.native_rollout(loop_structure(_spec(["controller.delay_samples=1"], "auto")),
                                         "auto") is None
        assert len(said) == 1 and "using CasADi's virtual machine" in said[0] and "no C compiler" in said[0]
        with pytest.raises(SpecError, match=r"compute.backend = 'compiled' is invalid: expected a working C compiler"):
            native.native_rollout(structure, "compiled")
        vm = simulate_batch(_spec([], "vm"), [2.0])
        fallback = simulate_batch(_spec([], "auto"), [2.0])
        assert np.array_equal(vm.torque, fallback.torque)
    finally:
        native.native_rollout.cache_clear()


def test_a_bad_backend_is_named():
    with pytest.raises(SpecError, match="compute.backend"):
        load_spec(None, ['compute.backend="gpu"'])


@pytest.mark.parametrize("override", ["compute.threads=-1", "compute.threads=2000", "compute.threads=1.5",
                                      "verify.search_starts=-1", "verify.search_starts=101"])
def test_out_of_range_threads_and_search_starts_are_named(override):
    key, value = override.split("=")
    with pytest.raises(SpecError, match=rf"{key} = {value} is invalid"):
        load_spec(None, [override])


_CHILD = textwrap.dedent("""
    import sys
    from fuzzimp import notices
    from fuzzimp.specs import load_spec
    from fuzzimp.design.simulation.simulate import simulate
    with notices.reporting_to(lambda text: print(text, file=sys.stderr)):  # as the CLI asks for them
        r = simulate(load_spec(None, ["scenario.duration=2", "controller.delay_samples=1",
                                      'compute.backend="compiled"']))
    print(float(r.torque.sum()).hex())
""")


def _children(cache, count):
    env = {**os.environ, "FIMP_CACHE_DIR": str(cache)}
    env.pop("CC", None)
    procs = [subprocess.Popen([sys.executable, "-c", _CHILD], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(count)]
    return [(p.wait(timeout=300), *p.communicate()) for p in procs]


def test_the_cache_is_shared_by_processes_and_safe_when_two_build_at_once(tmp_path):
    cache = tmp_path / "cache"
    first = _children(cache, 2)  # two processes building the same entry at the same time
    assert [code for code, _, _ in first] == [0, 0], first
    assert first[0][1] == first[1][1]
    # they took turns: one compiled, the other waited and loaded its library
    assert sorted("compiling" in err for _, _, err in first) == [False, True], [err for _, _, err in first]
    libraries = sorted(p for p in (cache / "native").iterdir() if p.name != ".locks")
    # one entry and its digest, no half-built or temporary file left
    assert [p.suffix for p in libraries] == [".so", ".sha256"] and libraries[1].name == libraries[0].name + ".sha256"
    [(code, out, err)] = _children(cache, 1)
    assert code == 0 and out == first[0][1] and "compiling" not in err  # a cache hit: nothing rebuilt
