"""The range certificate (``lmi_range_certificate``) on the shipped designs, the seed and the examples.

For each case: what it proves (cells, degree in K_e, SDP solves, pass or the counterexample), its
cost as a ratio to the point LMI check (``lmi_common_lyapunov``, 5 stiffnesses) timed side by side
in the same process (each timed ``REPEATS`` times alternately, medians compared), and a sampled
witness that cannot prove anything but can contradict the proof: the largest spectral radius of
the loop's own matrices at 2,000 log-spaced stiffnesses of the range, at the damping ends and 3
dampings between them.

Run: ``.venv/bin/python benchmarks/bench_range_certificate.py`` (about 3 minutes)
-> ``benchmarks/results/range_certificate.json``.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.model.linear import spectral_radii, transition_matrices  # noqa: E402
from fuzzimp.design.model.loop import FIXED_DAMPING, loop_structure  # noqa: E402
from fuzzimp.design.optimisation.space import apply_design  # noqa: E402
from fuzzimp.design.requirements import damping_extremes  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402
from fuzzimp.verify.checks import check_lmi, check_range_certificate  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "range_certificate.json"
REPEATS = 3
WITNESS_POINTS = 2000
SPECS = ROOT / "specs"


def _designed(toml: str, design: str):
    spec = load_spec(SPECS / toml, [])
    return apply_design(spec, json.loads((SPECS / design).read_text())["parameters"])


CASES = {
    "default design (fixed damping)": lambda: _designed("default.toml", "default.design.json"),
    "fuzzy design": lambda: _designed("fuzzy.toml", "fuzzy.design.json"),
    "fuzzy design, designed widths": lambda: _designed("fuzzy_widths.toml", "fuzzy_widths.design.json"),
    "seed parameters (fixed)": lambda: load_spec(None, []),
    "seed parameters, fuzzy law": lambda: load_spec(SPECS / "fuzzy.toml", []),
    "seed, range [1, 3000]": lambda: load_spec(None, ["environment.stiffness_range=[1, 3000]"]),
    "harmonic-drive example": lambda: load_spec(SPECS / "examples" / "harmonic_drive.toml", []),
    "direct-drive example": lambda: load_spec(SPECS / "examples" / "direct_drive.toml", []),
    "direct-drive, kd = 0.7 (unstable window)": lambda: load_spec(SPECS / "examples" / "direct_drive.toml",
                                                                  ["pid.kd=0.7"]),
}


def _witness(spec) -> float:
    lo, hi = spec.environment.stiffness_range
    ends = damping_extremes(spec)
    dampings = np.linspace(min(ends), max(ends), 5) if len(ends) == 2 else np.array(ends)
    k = np.geomspace(lo, hi, WITNESS_POINTS)
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    return max(float(np.max(spectral_radii(transition_matrices(spec, k, np.full(k.size, b), structure=structure))))
               for b in dampings)


def main() -> dict:
    results = {"repeats": REPEATS, "witness_points": WITNESS_POINTS, "cases": {}}
    for name, build in CASES.items():
        spec = build()
        point_times, range_times, check = [], [], None
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            check_lmi(spec)
            point_times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            check = check_range_certificate(spec)
            range_times.append(time.perf_counter() - t0)
        ev = check.evidence
        witness = _witness(spec)
        row = {
            "passed": check.passed, "uncertified_share": check.value, "cells": len(ev["cells"]),
            "failed_cells": len(ev["failed_cells"]), "degree": ev["degree"], "solves": ev["solves"],
            "counterexample": ev["counterexample"], "reason": check.reason,
            "range_time_s": statistics.median(range_times), "point_lmi_time_s": statistics.median(point_times),
            "cost_ratio_to_point_lmi": statistics.median(range_times) / statistics.median(point_times),
            "witness_max_spectral_radius": witness,
            "witness_agrees": (witness < 1.0) if check.passed else None,
        }
        results["cases"][name] = row
        print(f"{name:42s} {'PROVED' if check.passed else 'not proved':10s} cells {row['cells']:4d} "
              f"degree {row['degree']} solves {row['solves']:4d}  x{row['cost_ratio_to_point_lmi']:.2f} of the "
              f"point LMI  witness max rho {witness:.9f}", flush=True)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    return results


if __name__ == "__main__":
    main()
    print(f"wrote {RESULTS}")
