"""The first compile of a loop structure with its sensitivities, side by side against a baseline commit.

Run: ``.venv/bin/python benchmarks/bench_first_compile.py [--baseline REV] [--repeats N] [--spec PATH --design PATH]``
(default: b106cff, the commit issue 38 started from; 2 repeats; the MATLAB-mode fuzzy spec and
design, the largest step there is) -> ``benchmarks/results/first_compile.json``.

What is timed is what ``fimp verify`` meets on an empty cache: the closed loop
(``native_rollout``) and its sensitivities to the search's 7 parameters with the law held out
(``native_sensitivity(..., hold_law=True)``), each in a child process of its own with an empty
``FIMP_CACHE_DIR``; the baseline is checked out with ``git worktree`` and imported as ``fuzzimp``
through ``PYTHONPATH``. The trees alternate, ``repeats`` times each, so a loaded machine loads
both alike; each row gives the wall time, the CPU the compilers took (their user + system time:
much less sensitive to load than the wall time) and the load average. Then, with this tree's
background build finished (the optimised entry, waited for), a warm child of each tree times a
rollout of the sensitivity step per column for 1 and 8 columns and of the loop for 32, and
hashes the outputs: the hashes must be equal across trees (the same bits).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from baseline_tree import baseline_package, wait_for_background

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "first_compile.json"

_CHILD = textwrap.dedent("""
    import hashlib, json, os, resource, sys, time
    import numpy as np
    from fuzzimp.specs import load_spec
    from fuzzimp.reports.design_file import read_design
    from fuzzimp.design.optimisation.space import apply_design
    import fuzzimp.design.optimisation.adversarial as A
    from fuzzimp.design.simulation import native
    from fuzzimp.design.optimisation import sensitivity as sens

    mode, spec_path, design_path = sys.argv[1:4]
    spec = apply_design(load_spec(spec_path), read_design(design_path)["parameters"])
    law = A.fuzzy_damping_law(spec.fuzzy) if spec.fuzzy.enabled else A.FIXED_DAMPING
    structure = A.loop_structure(spec, law, max_env_stiffness=spec.environment.stiffness_range[1])
    seeds = tuple(A.PARAMETERS[n] for n in A._SEEDED)
    used = lambda: sum(getattr(resource.getrusage(resource.RUSAGE_CHILDREN), f) for f in ("ru_utime", "ru_stime"))
    c0, t0 = used(), time.perf_counter()
    loop = native.native_rollout(structure, "compiled")
    t1 = time.perf_counter()
    sensitivity = sens.native_sensitivity(structure, seeds, (-1,) * len(seeds), "compiled", True)
    row = {"seconds": time.perf_counter() - t0, "loop_s": t1 - t0, "sensitivities_s": time.perf_counter() - t1,
           "compiler_cpu_s": used() - c0, "lanes": [loop.lanes, sensitivity.lanes], "load": os.getloadavg()[0]}
    if mode == "warm":
        ref = A.reference(spec)
        x0 = A.initial_state(ref)[:, 0]
        case = A.PlantCase(float(spec.environment.stiffness))
        p, q = case.parameter_column(spec), case.law_column(spec)
        z_sens = np.concatenate([x0, np.zeros(x0.size * len(seeds)), p, q])
        z_loop = np.concatenate([x0, p, q])
        for name, roll, z0, n in (("sensitivities", sensitivity, z_sens, 1), ("sensitivities", sensitivity, z_sens, 8),
                                  ("loop", loop, z_loop, 32)):
            Z = np.repeat(z0[:, None], n, axis=1) * np.linspace(1.0, 1.01, n)[None, :]
            best = float("inf")
            for _ in range(3):
                t = time.perf_counter()
                Y, _ = roll(Z, ref.signals)
                best = min(best, time.perf_counter() - t)
            row[f"{name}_{n}_ms_per_column"] = 1000 * best / n
            row[f"{name}_{n}_sha256"] = hashlib.sha256(np.ascontiguousarray(Y).tobytes()).hexdigest()
    if mode == "cold" and hasattr(native, "_BACKGROUND_JOBS"):  # this tree: the optimised build, left running
        row["background_jobs"] = len(native._BACKGROUND_JOBS)
    print(json.dumps(row))
""")


def _child(tree: Path | None, mode: str, cache: Path, spec: str, design: str) -> dict:
    env = dict(os.environ, FIMP_CACHE_DIR=str(cache))
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    proc = subprocess.run([sys.executable, "-c", _CHILD, mode, spec, design], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=3600)
    if proc.returncode != 0:
        raise RuntimeError(f"the {mode} child failed: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])



def main(argv: list[str]) -> int:
    baseline = argv[argv.index("--baseline") + 1] if "--baseline" in argv else "b106cff"
    repeats = int(argv[argv.index("--repeats") + 1]) if "--repeats" in argv else 2
    spec = argv[argv.index("--spec") + 1] if "--spec" in argv else "specs/fuzzy.toml"
    design = argv[argv.index("--design") + 1] if "--design" in argv else "specs/fuzzy.design.json"
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    with tempfile.TemporaryDirectory() as scratch, baseline_package(baseline, Path(scratch)) as package_root:
        work = Path(scratch)
        trees = (("baseline", package_root), ("this", None))
        cold = {"baseline": [], "this": []}
        caches = {}
        for k in range(repeats):
            for label, tree in trees if k % 2 == 0 else trees[::-1]:
                caches[label] = work / f"cache-{label}-{k}"
                row = _child(tree, "cold", caches[label], spec, design)
                if label == "this":  # the next cold run starts on a quiet machine, as this one did
                    row["background_s"] = wait_for_background(caches[label])
                cold[label].append(row)
                print(f"cold {label}: {row['seconds']:.1f} s, compilers {row['compiler_cpu_s']:.1f} s CPU, "
                      f"load {row['load']:.1f}", flush=True)
        warm = {label: _child(tree, "warm", caches[label], spec, design) for label, tree in trees}
    median = {label: {key: statistics.median(row[key] for row in rows) for key in ("seconds", "compiler_cpu_s")}
              for label, rows in cold.items()}
    ratios = {f"first compile {key}, baseline / this": median["baseline"][key] / median["this"][key]
              for key in ("seconds", "compiler_cpu_s")}
    speed = {key: warm["baseline"][key] / warm["this"][key] for key in warm["this"] if key.endswith("_ms_per_column")}
    same = {key: warm["baseline"][key] == warm["this"][key] for key in warm["this"] if key.endswith("_sha256")}
    record = {"command": "benchmarks/bench_first_compile.py " + " ".join(argv), "baseline": baseline, "this": head,
              "machine": f"{os.cpu_count()} cores, shared", "spec": spec, "design": design, "repeats": repeats,
              "cold": cold, "median": median, "ratios": ratios, "warm": warm,
              "warm_speedup_baseline_over_this": speed, "same_bits": same}
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    for key, value in {**ratios, **speed}.items():
        print(f"{key}: {value:.2f}")
    print("same bits:", same)
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
