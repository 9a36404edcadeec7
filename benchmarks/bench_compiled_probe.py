"""Issue 15's first measurement: the closed-loop rollout compiled to C and called without copies,
against CasADi's virtual machine, side by side in one run.

For each damping law (fixed B_t; fuzzy MATLAB mode: min/max and the 101-point centroid; fuzzy
smooth: prod/sum, exact centroid) and each rollout block (ROLLOUT_BLOCK samples inlined per
mapaccum iteration, as the VM path uses, and 1), one 10 s run of the default spec at 1 kHz:

* ``vm``: ``rollout(z0, R)`` on CasADi's VM plus ``.full()`` (what simulate_batch pays today);
* ``vm_call``: the VM call alone (what remains if the DM -> numpy copy were free);
* ``compiled``: the same Function emitted by ``CodeGenerator`` (fmin/fmax inlined as the C
  controller export does), built with ``cc -std=c99 -O3 -fPIC -shared``, loaded with ctypes and
  called on numpy buffers directly: no DM on either side.

Agreement (max |Y_compiled - Y_vm| / max |Y_vm|) and the compile time are recorded. Then the
shipped entry point itself, ``simulate_batch`` with ``compute.backend = "vm"`` against
``"compiled"`` (design/simulation/native.py: the step compiled once, a C loop over samples and
runs), warm cache, tails included: one run, and batches of 100 and 1000 stiffness values, per law.
Ratios are the result; absolute times are context (the machine is shared).

Run: ``.venv/bin/python benchmarks/bench_compiled_probe.py`` -> ``benchmarks/results/compiled_probe.json``.
"""

from __future__ import annotations

import ctypes
import json
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.codegen.controller import inline_min_max  # noqa: E402  (the export's own C rewrite)
from fuzzimp.design.model.loop import OUTPUT_NAMES, closed_loop_step, loop_parameters, loop_structure  # noqa: E402
from fuzzimp.design.model.reference import reference  # noqa: E402
from fuzzimp.design.simulation.simulate import ROLLOUT_BLOCK, _law, initial_state, rollout_function  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "compiled_probe.json"
LAWS = {"fixed": [], "fuzzy_matlab": ["fuzzy.enabled=true"],
        "fuzzy_smooth": ["fuzzy.enabled=true", "fuzzy.operators=smooth"]}
REPEATS = 5
CFLAGS = ["-std=c99", "-O3", "-fPIC", "-shared"]


def _rollout(structure, n_samples: int, block: int) -> ca.Function:
    if block == ROLLOUT_BLOCK:
        return rollout_function(structure, -(-n_samples // ROLLOUT_BLOCK))
    step = closed_loop_step(structure)
    nx, nr, n_p, nq = (step.size1_in(k) for k in range(4))
    x, r, p, q = ca.SX.sym("x", nx), ca.SX.sym("r", nr), ca.SX.sym("p", n_p), ca.SX.sym("q", nq)
    x_next, y = step(x, r, p, q)
    one = ca.Function("one", [ca.vertcat(x, p, q), r], [ca.vertcat(x_next, p, q), y])
    return one.mapaccum("rollout1", n_samples, [0], [0])


class Compiled:
    """A CasADi Function as a shared library, called through ctypes on numpy buffers."""

    def __init__(self, function: ca.Function, folder: Path) -> None:
        generator = ca.CodeGenerator("probe.c", {"with_header": False})
        generator.add(function)
        source = folder / "probe.c"
        source.write_text(inline_min_max(generator.dump()))
        library = folder / "probe.so"
        started = time.perf_counter()
        subprocess.run([shutil.which("cc") or "gcc", *CFLAGS, str(source), "-o", str(library), "-lm"], check=True)
        self.compile_s = time.perf_counter() - started
        self._lib = ctypes.CDLL(str(library))
        name = function.name()
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(self._lib, f"{name}_work")(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (s.value for s in sizes)
        self._fn = getattr(self._lib, name)
        self._iw = (ctypes.c_longlong * max(n_iw, 1))()
        self._w = np.zeros(max(n_w, 1))
        self._n_arg, self._n_res = n_arg, n_res
        self.outputs = [np.zeros((function.size1_out(k), function.size2_out(k)), order="F")
                        for k in range(function.n_out())]

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        buffers = [np.asfortranarray(a, dtype=float) for a in inputs]
        args = (ctypes.c_void_p * self._n_arg)(*[b.ctypes.data for b in buffers])
        res = (ctypes.c_void_p * self._n_res)(*[o.ctypes.data for o in self.outputs])
        if self._fn(args, res, self._iw, self._w.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), 0):
            raise RuntimeError("the compiled rollout reported an error")
        return self.outputs


def _best(fn) -> float:
    times = []
    for _ in range(REPEATS):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return min(times)


def measure(law: str, block: int, folder: Path) -> dict:
    spec = load_spec(None, LAWS[law])
    damping_law, q0 = _law(spec, False)
    structure = loop_structure(spec, damping_law)
    ref = reference(spec)
    n = ref.signals.shape[1]
    roll = _rollout(structure, n, block)
    padded = roll.size2_in(1)
    signals = np.hstack([ref.signals, np.repeat(ref.signals[:, -1:], padded - n, axis=1)])
    z0 = np.concatenate([initial_state(ref, 1)[:, 0], loop_parameters(spec), q0])
    compiled = Compiled(roll, folder)
    y_vm = roll(z0, signals)[1].full()
    y_c = compiled(z0, signals)[1]
    vm = _best(lambda: roll(z0, signals)[1].full())
    vm_call = _best(lambda: roll(z0, signals))
    fast = _best(lambda: compiled(z0, signals))
    return {"law": law, "block": block, "samples": n, "outputs": len(OUTPUT_NAMES),
            "vm_s": vm, "vm_call_s": vm_call, "compiled_s": fast, "compile_s": compiled.compile_s,
            "speedup_vs_vm": vm / fast, "speedup_vs_vm_call": vm_call / fast,
            "ns_per_sample_compiled": fast / n * 1e9, "ns_per_sample_vm": vm / n * 1e9,
            "max_rel_difference": float(np.max(np.abs(y_c - y_vm)) / np.max(np.abs(y_vm)))}


def measure_batches(law: str) -> list[dict]:
    from fuzzimp.design.simulation.simulate import simulate_batch

    rows = []
    for runs in (1, 100, 1000):
        stiffness = np.geomspace(0.5, 100.0, runs)
        times = {}
        for backend in ("vm", "compiled"):
            spec = load_spec(None, [*LAWS[law], f'compute.backend="{backend}"'])
            simulate_batch(spec, stiffness[:1])  # graph built, library compiled or loaded
            repeats = 3 if runs < 1000 or backend == "compiled" else 1
            times[backend] = min(_timed(lambda: simulate_batch(spec, stiffness)) for _ in range(repeats))
        rows.append({"law": law, "runs": runs, "vm_s": times["vm"], "compiled_s": times["compiled"],
                     "speedup": times["vm"] / times["compiled"]})
        print(f"simulate_batch {law:13s} {runs:5d} runs: VM {times['vm']:7.3f} s, compiled {times['compiled']:7.3f} s "
              f"-> {times['vm'] / times['compiled']:.2f}x")
    return rows


def _timed(fn) -> float:
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for law in LAWS:
            for block in (ROLLOUT_BLOCK, 1):
                folder = Path(tmp) / f"{law}-{block}"
                folder.mkdir()
                row = measure(law, block, folder)
                rows.append(row)
                print(f"{law:13s} block {block:2d}: VM {row['vm_s'] * 1e3:7.2f} ms (call alone {row['vm_call_s'] * 1e3:7.2f}),"
                      f" compiled {row['compiled_s'] * 1e3:7.2f} ms -> {row['speedup_vs_vm']:.2f}x"
                      f" (vs the call alone {row['speedup_vs_vm_call']:.2f}x), compile {row['compile_s']:.2f} s,"
                      f" max rel diff {row['max_rel_difference']:.1e}")
    batches = [row for law in LAWS for row in measure_batches(law)]
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"command": "benchmarks/bench_compiled_probe.py", "baseline": "CasADi VM",
                                   "casadi": ca.__version__, "machine": platform.platform(),
                                   "date": time.strftime("%Y-%m-%d"), "rows": rows, "simulate_batch": batches},
                                  indent=1) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
