"""The lockstep (lane) step against the scalar step it sits beside, side by side in one process.

One compiled library per law holds both (design/simulation/native.py): ``loop(z0, R)`` rolls
whole groups of runs on the lane step (design/simulation/lanes.py) and ``loop(z0, R,
lanes=False)`` every run on CasADi's scalar C, so the two differ only in how the runs are
stepped. For each law (fixed damping; fuzzy MATLAB mode; fuzzy smooth), the default 10.5 s
window at 1 kHz, 1 / 8 / 64 / 200 runs at stiffnesses over [0.5, 100], one thread, alternately,
best of REPEATS; the results are checked equal bit for bit. Then the first-use build of each
law into an empty cache, with lanes and scalar alone (``FIMP_CACHE_DIR`` set to a new folder;
scalar alone as on a compiler without ``-march=native``).

Ratios (scalar / lanes) are the result; absolute times are context (the machine is shared).

Run: ``.venv/bin/python benchmarks/bench_lanes.py`` -> ``benchmarks/results/lanes.json`` (about
2 minutes).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.model.loop import PARAMETERS, loop_parameters, loop_structure  # noqa: E402
from fuzzimp.design.model.reference import reference  # noqa: E402
from fuzzimp.design.simulation import native  # noqa: E402
from fuzzimp.design.simulation.simulate import _law, initial_state  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "lanes.json"
LAWS = {"fixed": [], "fuzzy_matlab": ["fuzzy.enabled=true"],
        "fuzzy_smooth": ["fuzzy.enabled=true", "fuzzy.operators=smooth"]}
RUNS = (1, 8, 64, 200)
REPEATS = 3


def _problem(law: str, runs: int):
    spec = load_spec(None, LAWS[law])
    damping_law, q = _law(spec, False)
    structure = loop_structure(spec, damping_law)
    ref = reference(spec)
    p = loop_parameters(spec)
    columns = []
    for stiffness in np.geomspace(0.5, 100.0, runs):
        p_k = p.copy()
        p_k[PARAMETERS["env_stiffness"]] = stiffness
        columns.append(np.concatenate([initial_state(ref, 1)[:, 0], p_k, q]))
    return structure, np.stack(columns, axis=1), ref.signals


def _best(fn) -> float:
    return min(timeit.repeat(fn, number=1, repeat=REPEATS))


def _cold_build(law: str, lanes: bool) -> float:
    """Seconds to build the law's loop into an empty cache (``lanes=False``: as on a compiler
    that does not take ``-march=native``, the scalar unit alone)."""
    structure, _, _ = _problem(law, 1)
    saved = os.environ.get("FIMP_CACHE_DIR"), native._target_identity
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["FIMP_CACHE_DIR"] = tmp
        native.native_rollout.cache_clear()
        if not lanes:
            native._target_identity = lambda compiler: None
        try:
            started = time.perf_counter()
            loop = native.native_rollout(structure, "compiled")
            elapsed = time.perf_counter() - started
            assert lanes or loop.lanes == 0, "the lane unit was built"
        finally:
            native.native_rollout.cache_clear()
            native._target_identity = saved[1]
            if saved[0] is None:
                os.environ.pop("FIMP_CACHE_DIR", None)
            else:
                os.environ["FIMP_CACHE_DIR"] = saved[0]
    return elapsed


def main() -> None:
    rows, builds = [], []
    for law in LAWS:
        for runs in RUNS:
            structure, z0, R = _problem(law, runs)
            loop = native.native_rollout(structure, "compiled")
            lane_Y, lane_end = loop(z0, R)
            scalar_Y, scalar_end = loop(z0, R, lanes=False)
            same = bool(np.array_equal(lane_Y, scalar_Y, equal_nan=True) and np.array_equal(lane_end, scalar_end))
            scalar_s = lanes_s = None
            for _ in range(2):  # alternately
                s = _best(lambda: loop(z0, R, lanes=False))
                v = _best(lambda: loop(z0, R))
                scalar_s = s if scalar_s is None else min(scalar_s, s)
                lanes_s = v if lanes_s is None else min(lanes_s, v)
            row = {"law": law, "runs": runs, "lanes": loop.lanes, "samples": R.shape[1], "scalar_s": scalar_s,
                   "lanes_s": lanes_s, "ratio_scalar_over_lanes": scalar_s / lanes_s, "same_bits": same,
                   "ns_per_run_sample_scalar": scalar_s / runs / R.shape[1] * 1e9,
                   "ns_per_run_sample_lanes": lanes_s / runs / R.shape[1] * 1e9}
            rows.append(row)
            print(f"{law:13s} {runs:4d} runs ({loop.lanes} lanes): scalar {scalar_s * 1e3:8.1f} ms, "
                  f"lanes {lanes_s * 1e3:8.1f} ms -> {row['ratio_scalar_over_lanes']:.2f}x, same bits {same}",
                  flush=True)
        for lanes in (True, False):
            seconds = _cold_build(law, lanes)
            builds.append({"law": law, "with_lanes": lanes, "first_build_s": seconds})
            print(f"{law:13s} first build {'with lanes' if lanes else 'scalar alone'}: {seconds:.2f} s", flush=True)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"command": "benchmarks/bench_lanes.py", "baseline": "the scalar step (lanes=False)",
                                   "machine": platform.platform(), "cpus": os.cpu_count(),
                                   "date": time.strftime("%Y-%m-%d"), "rows": rows, "first_builds": builds},
                                  indent=1) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
