"""The example axes of specs/examples/ through the whole sign-off, and what eq. 22 means on them.

For each ``specs/examples/*.toml``:

1. ``fimp signoff --spec FILE`` in a fresh process (design, then verify with every check, then
   the report): exit code, the design's parameters, every check's result and value, stage times;
   when the design cannot complete (exit 2), the spec's own parameters verified instead;
2. eq. 22 on this axis: the signed-off parameters verified again (no search, no Monte Carlo)
   with the impedance damping B_t lowered to a quarter and to a tenth of the design's, where
   eq. 22 no longer holds: the exact loop's stiffness margin against the stiffness up to which
   eq. 22 still holds at that B_t (eq. 22's requirement grows with the stiffness), and the grid
   points the verdict lists as ``eq22_optimistic`` (eq. 22 says stable, the sampled loop is not)
   or ``eq22_conservative``;
3. the seed's eq. (6) on this axis: the same parameters with ``transmission.convention = "seed"``
   (link terms dropped, as eq. (6) has none), the checks that change.

Run: ``.venv/bin/python benchmarks/bench_examples.py`` -> ``benchmarks/results/examples.json``
(about 4 minutes per example).
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.requirements import eq22_required_damping  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "examples.json"
FIMP = [sys.executable, "-m", "fuzzimp.cli"]


def _fimp(*arguments: str, allowed=(0, 1)) -> tuple[int, float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run([*FIMP, *arguments], cwd=ROOT, capture_output=True, text=True)
    if proc.returncode not in allowed:
        raise RuntimeError(f"fimp {' '.join(arguments)} exited {proc.returncode}: {proc.stderr[-2000:]}")
    return proc.returncode, time.perf_counter() - t0, proc.stderr.strip().splitlines()[-1] if proc.stderr else ""


def _checks(folder: Path) -> dict:
    verdict = json.loads((folder / "verdict.json").read_text())
    return {c["name"]: {"passed": c["passed"], "value": c["value"], "worst_case": c["worst_case"]}
            for c in verdict["checks"]}, verdict


def _eq22_limit(spec_mass: float, spec_stiffness: float, damping: float, k_range: tuple[float, float]) -> float:
    """The largest K_e in the range (log grid of 2,000) at which eq. 22 still holds for ``damping``."""
    import numpy as np

    grid = np.geomspace(*k_range, 2000)
    ok = eq22_required_damping(spec_mass, spec_stiffness, grid) <= damping
    return float(grid[ok].max()) if ok.any() else 0.0


def main() -> None:
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for path in sorted((ROOT / "specs" / "examples").glob("*.toml")):
            name = path.stem
            out = Path(tmp) / name
            code, wall, message = _fimp("signoff", "--spec", str(path), "--out", str(out), allowed=(0, 1, 2))
            quick = ["--set", "verify.search_starts=0", "--set", "verify.monte_carlo_samples=0"]
            if code == 2:  # the design could not complete: the spec's own parameters are what there is
                out = Path(tmp) / f"{name}-own"
                _fimp("verify", "--spec", str(path), "--out", str(out))
            checks, verdict = _checks(out)
            spec = verdict["provenance"]["spec"]
            design = (json.loads((out / "design.json").read_text()) if code != 2 else
                      {"parameters": {}, "feasible": False})
            row = {"signoff_exit": code, "signoff_wall_s": wall, "signoff_message": message,
                   "design": design["parameters"], "design_feasible": design["feasible"],
                   "checks_of": "the signed-off design" if code != 2 else "the spec's own parameters (no design)",
                   "checks": checks, "timings_s": verdict["provenance"]["timings_s"]}
            given = [item for k, v in design["parameters"].items() for item in ("--set", f"{k}={v!r}")]
            b_design = design["parameters"].get("impedance.damping", spec["impedance"]["damping"])
            probes = {}
            for fraction in (0.25, 0.1):
                probe = Path(tmp) / f"{name}-b{fraction}"
                _fimp("verify", "--spec", str(path), *given, "--set", f"impedance.damping={b_design * fraction!r}",
                      *quick, "--out", str(probe))
                probe_checks, probe_verdict = _checks(probe)
                exact = next(c for c in probe_verdict["checks"] if c["name"] == "exact_spectral_radius")["evidence"]
                probes[str(fraction)] = {
                    "impedance.damping": b_design * fraction,
                    "exact_stiffness_margin": probe_checks["stiffness_margin"]["value"],
                    "eq22_holds_up_to": _eq22_limit(design["parameters"].get("impedance.mass", spec["impedance"]["mass"]),
                                                    design["parameters"].get("impedance.stiffness",
                                                                             spec["impedance"]["stiffness"]),
                                                    b_design * fraction, tuple(spec["environment"]["stiffness_range"])),
                    "eq22_optimistic_points": len(exact.get("eq22_optimistic", [])),
                    "eq22_conservative_points": len(exact.get("eq22_conservative", [])),
                }
            row["eq22_probes"] = probes
            seed = Path(tmp) / f"{name}-seed"
            _fimp("verify", "--spec", str(path), *given, "--set", 'transmission.convention="seed"', "--set",
                  "transmission.link_inertia=0", "--set", "transmission.link_damping=0", *quick, "--out", str(seed))
            seed_checks, _ = _checks(seed)
            quick_run = ("search_", "monte_carlo", "design_feasible")  # not computed by the quick verify
            row["seed_convention_changes"] = {k: {"physical": checks[k], "seed": v} for k, v in seed_checks.items()
                                              if k in checks and not k.startswith(quick_run)
                                              and (v["passed"] != checks[k]["passed"] or v["value"] != checks[k]["value"])}
            rows[name] = row
            print(name, json.dumps({k: row[k] for k in ("signoff_exit", "design", "eq22_probes")}, indent=1))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"command": "benchmarks/bench_examples.py", "date": time.strftime("%Y-%m-%d"),
                                   "machine": platform.platform(), "examples": rows}, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
