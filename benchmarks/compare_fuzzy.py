"""Fixed vs fuzzy damping across the stiffness range, and 1/2/3-stage table controllers.

Run: ``.venv/bin/python benchmarks/compare_fuzzy.py`` -> ``benchmarks/results/fuzzy_comparison.json``
and a Markdown table on stdout (copied into ``docs/fuzzy_loop.md``).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.simulation.metrics import force_metrics  # noqa: E402
from fuzzimp.design.simulation.simulate import simulate_batch  # noqa: E402
from fuzzimp.design.spec import Spec  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "fuzzy_comparison.json"
FIELDS = ("overshoot_pct", "settling_time", "steady_state_error", "impact_peak", "peak_torque", "iae")


def metrics(spec: Spec, grid: np.ndarray, fixed: bool) -> dict[str, list[float]]:
    batch = simulate_batch(spec, grid, fixed_damping=fixed)
    rows = [force_metrics(batch.run(k)) for k in range(grid.size)]
    return {f: [float(getattr(m, f)) for m in rows] for f in FIELDS}, batch


def main() -> dict:
    base = Spec()
    spec = dataclasses.replace(base, fuzzy=dataclasses.replace(base.fuzzy, enabled=True))
    grid = np.array([1.0, 3.0, 10.0, 30.0, 100.0])
    fixed, _ = metrics(spec, grid, fixed=True)
    fuzzy, cont = metrics(spec, grid, fixed=False)
    stages = {}
    for n_stages in (1, 2, 3):
        s = dataclasses.replace(spec, fuzzy=dataclasses.replace(spec.fuzzy, controller="table", stages=n_stages))
        m, batch = metrics(s, grid, fixed=False)
        stages[str(n_stages)] = {
            "metrics": m,
            "max_torque_deviation_from_continuous": float(np.max(np.abs(batch.torque - cont.torque))),
            "max_damping_deviation_from_continuous": float(np.max(np.abs(batch.damping - cont.damping))),
        }
    results = {"grid": grid.tolist(), "fixed": fixed, "fuzzy_continuous": fuzzy, "table_stages": stages,
               "spec": "specs/default.toml with [fuzzy] enabled = true"}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    return results


def markdown(res: dict) -> str:
    lines = ["| K_e [N m/rad] | overshoot fixed → fuzzy [%] | settling fixed → fuzzy [s] | |sse| fixed → fuzzy [N m] "
             "| impact peak fixed → fuzzy [N m] | peak fixed → fuzzy [N m] |", "|---|---|---|---|---|---|"]
    f, z = res["fixed"], res["fuzzy_continuous"]
    for k, ke in enumerate(res["grid"]):
        lines.append(f"| {ke:g} | {f['overshoot_pct'][k]:.1f} → {z['overshoot_pct'][k]:.1f} | "
                     f"{f['settling_time'][k]:.3f} → {z['settling_time'][k]:.3f} | "
                     f"{abs(f['steady_state_error'][k]):.2e} → {abs(z['steady_state_error'][k]):.2e} | "
                     f"{f['impact_peak'][k]:.4f} → {z['impact_peak'][k]:.4f} | "
                     f"{f['peak_torque'][k]:.4f} → {z['peak_torque'][k]:.4f} |")
    lines += ["", "| table stages | max |T_table − T_continuous| [N m] | max |B_table − B_continuous| [N m s/rad] "
              "| worst overshoot [%] |", "|---|---|---|---|"]
    for n, st in res["table_stages"].items():
        lines.append(f"| {n} | {st['max_torque_deviation_from_continuous']:.2e} | "
                     f"{st['max_damping_deviation_from_continuous']:.2e} | {max(st['metrics']['overshoot_pct']):.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown(main()))
    print(f"\nwrote {RESULTS}")
