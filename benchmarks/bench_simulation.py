"""Closed-loop simulation speed: the CasADi rollout against a plain Python/SciPy loop.

Measures, side by side in one run on the default spec (10 s at 1 kHz, approach and press):
* ``fimp``: :func:`design.simulation.simulate.simulate` (CasADi ``mapaccum`` of the one step graph), single
  run, first call (graph build) and warm; :func:`design.simulation.simulate.simulate_batch` over 100
  stiffness values; growth with batch size and horizon;
* peer ``python-rk4``: the same controller and RK4 plant written as a NumPy-scalar Python loop;
* peer ``scipy-solve_ivp``: the same controller with the plant integrated by
  ``scipy.integrate.solve_ivp`` (RK45) between samples, as a user would write it — timed on
  1 s of simulated time and scaled, because 10 s takes minutes.
Agreement of the peers with fimp's torque trajectory is recorded.

Run: ``.venv/bin/python benchmarks/bench_simulation.py`` -> ``benchmarks/results/simulation.json``.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.simulation.simulate import simulate, simulate_batch  # noqa: E402
from fuzzimp.design.spec import Spec  # noqa: E402
from tests.oracles import oracle_torque  # noqa: E402  (the one independent simulator)

RESULTS = ROOT / "benchmarks" / "results" / "simulation.json"


def best_of(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def python_loop(spec: Spec, duration: float | None = None, integrator: str = "rk4") -> np.ndarray:
    """Peer implementation: the same loop in plain Python (tests/oracles.py: RK4 with one step per
    sample, or solve_ivp's RK45 to rtol 1e-8 between samples, as a user would write it)."""
    if integrator == "rk4":
        return oracle_torque(spec, integrator="rk4", substeps=1, duration=duration)
    return oracle_torque(spec, integrator="solve_ivp", rtol=1e-8, method="RK45", duration=duration)


def main() -> dict:
    spec = Spec()
    results: dict = {"python": platform.python_version(), "machine": platform.machine()}
    import casadi
    import scipy

    results["versions"] = {"casadi": casadi.__version__, "numpy": np.__version__, "scipy": scipy.__version__}

    t0 = time.perf_counter()
    first = simulate(spec)
    results["fimp_single_first_call_s"] = time.perf_counter() - t0
    results["fimp_single_10s_s"] = best_of(lambda: simulate(spec))
    stiffness = np.logspace(0, 2, 100)
    t0 = time.perf_counter()
    simulate_batch(spec, stiffness)
    results["fimp_batch100_first_call_s"] = time.perf_counter() - t0
    results["fimp_batch100_10s_s"] = best_of(lambda: simulate_batch(spec, stiffness), repeats=3)

    growth = {}
    for n_runs in (10, 25, 50, 100):
        ks = np.logspace(0, 2, n_runs)
        simulate_batch(spec, ks)
        growth[str(n_runs)] = best_of(lambda: simulate_batch(spec, ks), repeats=2)
    results["fimp_batch_growth_s"] = growth
    horizon = {}
    for duration in (2.5, 5.0, 10.0, 20.0):
        s = dataclasses.replace(spec, scenario=dataclasses.replace(spec.scenario, duration=duration))
        simulate(s)
        horizon[str(duration)] = best_of(lambda: simulate(s), repeats=3)
    results["fimp_horizon_growth_s"] = horizon

    peer_rk4 = python_loop(spec)
    results["peer_python_rk4_10s_s"] = best_of(lambda: python_loop(spec), repeats=2)
    results["peer_python_rk4_max_torque_diff"] = float(np.max(np.abs(peer_rk4 - first.torque)))
    t0 = time.perf_counter()
    python_loop(spec, duration=1.0, integrator="solve_ivp")
    results["peer_solve_ivp_1s_s"] = time.perf_counter() - t0
    results["peer_solve_ivp_10s_estimated_s"] = 10 * results["peer_solve_ivp_1s_s"]
    results["ratio_python_rk4_over_fimp"] = results["peer_python_rk4_10s_s"] / results["fimp_single_10s_s"]
    results["ratio_solve_ivp_over_fimp"] = results["peer_solve_ivp_10s_estimated_s"] / results["fimp_single_10s_s"]
    results["targets"] = {"single_10s_s": 0.1, "batch100_s": 2.0}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    return results


if __name__ == "__main__":
    res = main()
    for key, value in res.items():
        print(f"{key:40s} {value}")
    print(f"wrote {RESULTS}")
