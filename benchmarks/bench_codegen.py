"""Generated-C controller step latency, by damping law, against the Python (CasADi VM) step.

Run: ``.venv/bin/python benchmarks/bench_codegen.py`` -> ``benchmarks/results/codegen.json``.
Target (issue 7): <= 1 µs per step; the 1 kHz budget is 1000 µs.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.codegen import generate_controller, initial_controller_state, specialised_controller  # noqa: E402
from fuzzimp.design.spec import Spec  # noqa: E402

HARNESS = ROOT / "tests" / "design" / "data" / "harness.c"
RESULTS = ROOT / "benchmarks" / "results" / "codegen.json"


def cases() -> dict[str, Spec]:
    s = Spec()
    fz = s.fuzzy
    return {
        "fixed damping": s,
        "fuzzy continuous, MATLAB operators": dataclasses.replace(s, fuzzy=dataclasses.replace(fz, enabled=True)),
        "fuzzy continuous, smooth operators": dataclasses.replace(
            s, fuzzy=dataclasses.replace(fz, enabled=True, operators="smooth")),
        "fuzzy table, 1 stage": dataclasses.replace(s, fuzzy=dataclasses.replace(fz, enabled=True, controller="table")),
        "fuzzy table, 2 stages": dataclasses.replace(
            s, fuzzy=dataclasses.replace(fz, enabled=True, controller="table", stages=2)),
    }


def c_latency(spec: Spec, folder: Path) -> float:
    gen = generate_controller(spec)
    for name, text in gen.files.items():
        (folder / name).write_text(text)
    exe = folder / "harness"
    cc = shutil.which("gcc") or "cc"
    subprocess.run([cc, "-std=c99", "-O2", "-I", str(folder), str(HARNESS),
                    *(str(folder / n) for n in gen.files if n.endswith(".c")), "-lm", "-o", str(exe)], check=True)
    return min(float(subprocess.run([str(exe), "bench", "2000000"], capture_output=True, text=True,
                                    check=True).stdout) for _ in range(3))


def python_latency(spec: Spec, steps: int = 2000) -> float:
    f = specialised_controller(spec)
    c = initial_controller_state()
    m, r = np.array([0.1, 0.01, 0.05]), np.array([0.12, 0.0, 0.05])
    t0 = time.perf_counter()
    for _ in range(steps):
        c = f(c, m, r)[0]
    return (time.perf_counter() - t0) / steps * 1e9


def main() -> dict:
    out = {}
    for name, spec in cases().items():
        with tempfile.TemporaryDirectory() as tmp:
            c_ns = c_latency(spec, Path(tmp))
        py_ns = python_latency(spec)
        out[name] = {"c_ns_per_step": c_ns, "python_casadi_ns_per_step": py_ns, "ratio_python_over_c": py_ns / c_ns}
        print(f"{name:38s} C {c_ns:9.1f} ns   Python/CasADi {py_ns:10.1f} ns   ratio {py_ns / c_ns:7.1f}")
    cc = shutil.which("gcc") or "cc"
    result = {"cases": out, "compiler": subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
              .splitlines()[0], "flags": "-std=c99 -O2", "target_ns": 1000.0}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
    print(f"wrote {RESULTS}")
