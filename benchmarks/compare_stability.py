"""Does the self-adjusting damping pay? Fixed damping, the fuzzy law with the seed's widths and the
fuzzy law with designed output widths, each designed under eq. 22 and under exact stability.

Six designs on the default axis, goals and tolerance box (``fimp design`` with each spec and
``design.stability``), one after the other in this process; each feasible one is then verified
(``fimp verify``'s checks, every goal re-checked with the target operators over the 41-point
grid, 64 plant draws and the searched worst case over stiffness and the tolerance box).
Reported per design: feasible or what it violated, the worst of every goal over the verdict's
grid, draws and searched worst case (or, for an infeasible design, over the design's own sample
set), B_low and B_max, eq. (22)'s ratio, the inner-loop margins, the LMI certificate, and the
design's wall time (context only: one run each on a shared 2-core machine).

Run: ``.venv/bin/python benchmarks/compare_stability.py`` -> ``benchmarks/results/stability_comparison.json``
and a Markdown table on stdout (copied into ``docs/fuzzy_loop.md``); about 10 minutes.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fuzzimp  # noqa: E402
from fuzzimp.design.requirements import GOALS, lowest_damping  # noqa: E402
from fuzzimp.errors import SolverFailure  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402
from fuzzimp.verify import verify  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "stability_comparison.json"
LAWS = {"fixed damping": None, "fuzzy, seed widths": ROOT / "specs" / "fuzzy.toml",
        "fuzzy, output widths designed": ROOT / "specs" / "fuzzy_widths.toml"}


def _worst_over_verdict(verdict) -> dict[str, float]:
    """Each goal's worst over the sweep grid, the Monte Carlo draws and the searched worst case."""
    out = {}
    for g in GOALS:
        values = [verdict.check(f"sweep_{g.name}").value, verdict.check(f"search_{g.name}").value,
                  max(verdict.check("monte_carlo").evidence["values"][g.name])]
        out[g.name] = float(max(values))
    return out


def one(law: str, path: Path | None, stability: str) -> dict:
    spec = load_spec(path, [f'design.stability="{stability}"'])
    t0 = time.perf_counter()
    try:
        design = fuzzimp.optimise(spec)  # fimp design: with every post-check
    except SolverFailure as exc:
        return {"law": law, "stability": stability, "feasible": False, "violated": [f"solver: {exc.status}"],
                "design_s": time.perf_counter() - t0}
    row = {"law": law, "stability": stability, "feasible": design.feasible, "violated": list(design.violated),
           "design_s": time.perf_counter() - t0, "objective": design.objective, "eq22_ratio": design.eq22_ratio,
           "b_low": lowest_damping(design.spec),
           "b_max": design.spec.fuzzy.damping_max if design.spec.fuzzy.enabled else lowest_damping(design.spec),
           "parameters": dict(design.parameters),
           "postchecks": {c.name: c.value for c in design.postchecks},
           "sample_worst": {r.name: max(c.goal(r.name).value for c in design.goals) for r in GOALS}}
    if design.feasible:
        run = verify(design.spec)
        row["verified"] = run.verdict.passed
        row["failing"] = [c.name for c in run.verdict.checks if not c.passed]
        row["worst"] = _worst_over_verdict(run.verdict)
        row["lmi_decay_rate"] = run.verdict.check("lmi_common_lyapunov").value
    return row


def main() -> None:
    rows = [one(law, path, stability) for law, path in LAWS.items() for stability in ("eq22", "exact")]
    print("| damping law | stability | result | worst overshoot [%] | worst IAE [N m s] | worst settling [s] "
          "| worst \\|sse\\| [N m] | worst peak [N m] | B_low … B_max | eq. 22 ratio | design [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        worst = r.get("worst") or r.get("sample_worst") or {}
        result = ("signed off" if r.get("verified") else f"verification fails {', '.join(r['failing'])}"
                  if r["feasible"] else "infeasible: " + ", ".join(r["violated"]))
        cells = [worst.get(name) for name in ("max_overshoot_pct", "iae", "settling_time", "steady_state_error",
                                              "peak_torque")]
        fmt = ["%.2f", "%.4f", "%.2f", "%.5f", "%.4f"]
        text = [(f % v) if v is not None else "—" for f, v in zip(fmt, cells)]
        damping = f"{r['b_low']:.3g} … {r['b_max']:.3g}" if "b_low" in r else "—"
        ratio = f"{r['eq22_ratio']:.3f}" if "eq22_ratio" in r else "—"
        print(f"| {r['law']} | {r['stability']} | {result} | " + " | ".join(text)
              + f" | {damping} | {ratio} | {r['design_s']:.0f} |")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"command": "benchmarks/compare_stability.py", "date": time.strftime("%Y-%m-%d"),
                                   "machine": platform.platform(), "rows": rows}, indent=2, default=float) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
