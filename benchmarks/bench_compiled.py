"""Issue 15's targets end to end: every user command on CasADi's VM against the compiled loop,
side by side in one run, as the user runs them (``fimp ...`` in a fresh process, imports and
file writing included).

Pairs, each command run alternately with ``--set compute.backend="vm"`` and ``"compiled"``
(up to REPEATS times, the first compiled run of each command excluded because it may compile):

* ``design``: ``fimp design`` on the embedded default spec and on ``specs/fuzzy.toml``;
* ``verify``: ``fimp verify`` of the shipped designs at 200 grid points, fixed damping
  (default) and the fuzzy law in MATLAB mode (``specs/fuzzy.toml``), with and without the
  worst-case search (``verify.search_starts = 0``: issue 15's target predates the search);
* ``signoff``: ``fimp signoff`` on the default (design, verification, HTML and PDF report).

Then the compiled loop's first use: each structure the commands compile (fixed, fuzzy MATLAB
mode, fuzzy smooth, the NLP's sensitivity loops and the worst-case search's) built in a fresh
process into an empty cache, and the same call again in another fresh process (a cache hit),
timed separately. ``--compile-only`` measures just these.

Ratios (median VM time / median compiled time) are the result; absolute times are context
(the machine is shared). The targets of issue 15 are recorded beside each ratio.

Run: ``.venv/bin/python benchmarks/bench_compiled.py`` -> ``benchmarks/results/compiled.json``
(about 25 minutes; ``--quick`` runs each pair once and skips the fuzzy design on the VM;
``--only TEXT`` re-measures the commands whose name contains TEXT into the existing file).
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "compiled.json"
FIMP = [str(Path(sys.executable).parent / "fimp")]
REPEATS = 2  # at most; each command's own count below (the VM fuzzy runs take minutes)

# name: (command arguments, target, repeats)
COMMANDS = {
    "design default": (["design"], {"ratio_at_least": 3.0}, 2),
    "design specs/fuzzy.toml": (["design", "--spec", "specs/fuzzy.toml"], {"compiled_at_most_s": 90.0}, 1),
    "verify default, 200 points (fixed damping)": (
        ["verify", "--design", "specs/default.design.json", "--set", "verify.grid_points=200"], {}, 2),
    "verify default, 200 points, without the worst-case search": (
        ["verify", "--design", "specs/default.design.json", "--set", "verify.grid_points=200",
         "--set", "verify.search_starts=0"], {}, 2),
    "verify specs/fuzzy.toml, 200 points (fuzzy, MATLAB mode)": (
        ["verify", "--spec", "specs/fuzzy.toml", "--design", "specs/fuzzy.design.json",
         "--set", "verify.grid_points=200"], {}, 1),
    "verify specs/fuzzy.toml, 200 points, without the worst-case search": (
        ["verify", "--spec", "specs/fuzzy.toml", "--design", "specs/fuzzy.design.json",
         "--set", "verify.grid_points=200", "--set", "verify.search_starts=0"], {"compiled_at_most_s": 5.0}, 2),
    "signoff default": (["signoff"], {"compiled_at_most_s": 30.0}, 2),
}

_COMPILE = textwrap.dedent("""
    import json, sys, time
    t0 = time.perf_counter()
    from fuzzimp.specs import load_spec
    from fuzzimp.design.model.loop import loop_structure
    from fuzzimp.design.optimisation.sensitivity import native_sensitivity
    from fuzzimp.design.optimisation.space import design_space
    from fuzzimp.design.optimisation.transcription import nlp_spec
    from fuzzimp.design.simulation.native import native_rollout
    from fuzzimp.design.simulation.simulate import _law
    out = {}
    for name, (source, overrides) in json.loads(sys.argv[1]).items():
        spec = load_spec(source, overrides + ['compute.backend="compiled"'])
        kind = name.split(",")[0]
        spec = nlp_spec(spec) if kind == "sensitivity" else spec
        structure = loop_structure(spec, _law(spec, False)[0])
        t = time.perf_counter()
        if kind == "search":
            from fuzzimp.design.optimisation.adversarial import _Loop
            _Loop(spec)  # compiles the loop's sensitivities to the plant parameters
        elif kind == "loop":
            native_rollout(structure, "compiled")
        else:
            space = design_space(spec)
            p = tuple(i if k == "p" else -1 for k, i in space.targets)
            q = tuple(i if k == "q" else -1 for k, i in space.targets)
            native_sensitivity(structure, p, q, "compiled")
        out[name] = time.perf_counter() - t
    print(json.dumps(out))
""")

STRUCTURES = {  # name: (spec file or None for the embedded default, overrides)
    "loop, fixed damping": (None, []),
    "loop, fuzzy MATLAB mode": (None, ["fuzzy.enabled=true"]),
    "loop, fuzzy smooth": (None, ["fuzzy.enabled=true", 'fuzzy.operators="smooth"']),
    "sensitivity, default design": (None, []),
    "sensitivity, specs/fuzzy.toml design": ("specs/fuzzy.toml", []),
    "search, fixed damping (7 plant parameters)": (None, []),
    "search, fuzzy MATLAB mode (7 plant parameters)": ("specs/fuzzy.toml", []),
}


def _run(arguments: list[str], backend: str, out: Path, env: dict[str, str]) -> float:
    command = [*FIMP, *arguments, "--set", f'compute.backend="{backend}"', "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode not in (0, 1):  # 1: a check or goal failed, still a complete run
        raise RuntimeError(f"{' '.join(command)} exited {proc.returncode}: {proc.stderr[-2000:]}")
    return elapsed


def measure_compile(env: dict[str, str]) -> dict:
    structures = STRUCTURES
    with tempfile.TemporaryDirectory() as cache:
        run_env = {**env, "FIMP_CACHE_DIR": cache}
        timings = []
        for _ in range(2):  # cold (empty cache), then a fresh process hitting the cache
            proc = subprocess.run([sys.executable, "-c", _COMPILE, json.dumps(structures)], cwd=ROOT, env=run_env,
                                  capture_output=True, text=True, check=True)
            timings.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        files = len(list(Path(cache, "native").glob("*.so")))
    return {name: {"first_use_s": timings[0][name], "cache_hit_s": timings[1][name],
                   "target_first_use_at_most_s": 10.0, "met": timings[0][name] <= 10.0} for name in structures} | {
        "libraries_built": files}


def main() -> None:
    if "--compile-only" in sys.argv:
        data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        data["compile"] = measure_compile({**os.environ})
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(data, indent=2) + "\n")
        print(json.dumps(data["compile"], indent=1))
        return
    quick = "--quick" in sys.argv
    repeats = 1 if quick else REPEATS
    env = {**os.environ}
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        env["FIMP_CACHE_DIR"] = str(Path(tmp) / "cache")
        only = sys.argv[sys.argv.index("--only") + 1] if "--only" in sys.argv else ""
        for name, (arguments, target, count) in COMMANDS.items():
            if only not in name:
                continue
            out = Path(tmp) / "run"
            first = _run(arguments, "compiled", out, env)  # may compile: reported, not in the ratio
            times: dict[str, list[float]] = {"vm": [], "compiled": []}
            for _ in range(min(repeats, count)):
                for backend in ("vm", "compiled"):
                    if backend == "vm" and quick and "fuzzy.toml" in name and arguments[0] == "design":
                        continue
                    shutil.rmtree(out, ignore_errors=True)
                    times[backend].append(_run(arguments, backend, out, env))
                    print(f"{name}: {backend} {times[backend][-1]:.1f} s", flush=True)
            vm = statistics.median(times["vm"]) if times["vm"] else None
            compiled = statistics.median(times["compiled"])
            entry = {"command": "fimp " + " ".join(arguments), "vm_s": times["vm"], "compiled_s": times["compiled"],
                     "first_compiled_run_s": first, "ratio_vm_over_compiled": vm / compiled if vm else None,
                     "target": target}
            if "ratio_at_least" in target and vm:
                entry["met"] = vm / compiled >= target["ratio_at_least"]
            if "compiled_at_most_s" in target:
                entry["met"] = compiled <= target["compiled_at_most_s"]
            results[name] = entry
    if only:  # a partial run updates those commands in the results file
        data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {"commands": {}}
        data["commands"].update(results)
        data.setdefault("partial_runs", []).append({"only": only, "date": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                                         time.gmtime())})
        RESULTS.write_text(json.dumps(data, indent=2) + "\n")
        print(f"updated {RESULTS}")
        return
    compile_times = measure_compile({**os.environ})
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "command": "benchmarks/bench_compiled.py" + (" --quick" if quick else ""),
        "baseline": "the same command with compute.backend = \"vm\" (CasADi's virtual machine)",
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "machine": platform.platform(),
        "cpus": os.cpu_count(), "repeats": repeats, "commands": results, "compile": compile_times,
    }, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
