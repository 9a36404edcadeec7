"""The range certificate (``lmi_range_certificate``) on the shipped designs, the seed and the examples.

For each case: what it proves (cells, the plant box it covers, degrees, SDP solves, pass or the
counterexample), its cost as a ratio to the point LMI check (``lmi_common_lyapunov``, 5
stiffnesses) timed side by side in the same process (each timed ``REPEATS`` times alternately,
medians compared; the cases over the whole tolerance box once, marked), from scratch (an empty
hint cache each time) and then once more with the hints that run left (its ratio to scratch), and a sampled witness that
cannot prove anything but can contradict the proof: the largest spectral radius of the loop's own
matrices at 2,000 log-spaced stiffnesses of the range, at the damping ends and 3 dampings between
them, for the nominal plant and, where the box is certified, at 32 random plants of the box too.
First (``strategy``), today's cell strategy against the named baseline :data:`BASELINE`, the one
before it (every cell's SDP on all its corners), timed alternately on three boxes; then
(``methods``) two boxes proved both ways, by A's polynomial and through the sample's stages
(the way a box with several substeps is proved, :mod:`fuzzimp.verify.lifted`), once each.

Run: ``.venv/bin/python benchmarks/bench_range_certificate.py`` (about 9 minutes)
-> ``benchmarks/results/range_certificate.json``.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.model.linear import spectral_radii, transition_matrices  # noqa: E402
from fuzzimp.design.model.loop import FIXED_DAMPING, loop_structure  # noqa: E402
from fuzzimp.design.optimisation.space import apply_design  # noqa: E402
from fuzzimp.design.requirements import PlantCase, damping_extremes  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402
from fuzzimp.verify.checks import check_lmi, check_range_certificate  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "range_certificate.json"
REPEATS = 3
WITNESS_POINTS = 2000
SPECS = ROOT / "specs"


def _designed(toml: str, design: str, overrides=()):
    spec = load_spec(SPECS / toml, list(overrides))
    return apply_design(spec, json.loads((SPECS / design).read_text())["parameters"])


BOX = ["verify.box_certificate=true"]
CASES = {  # name: (spec builder, timed repeats)
    "default design (fixed damping), tolerance box": (lambda: _designed("default.toml", "default.design.json"), 1),
    "default design, nominal plant": (lambda: _designed("default.toml", "default.design.json",
                                                       ["verify.box_certificate=false"]), REPEATS),
    "fuzzy design, nominal plant (as shipped)": (lambda: _designed("fuzzy.toml", "fuzzy.design.json"), REPEATS),
    "fuzzy design, tolerance box": (lambda: _designed("fuzzy.toml", "fuzzy.design.json", BOX), 1),
    "fuzzy design, designed widths (nominal plant)": (lambda: _designed("fuzzy_widths.toml",
                                                                        "fuzzy_widths.design.json"), REPEATS),
    "seed parameters (fixed), tolerance box": (lambda: load_spec(None, []), 1),
    "seed parameters, fuzzy law, tolerance box": (lambda: load_spec(SPECS / "fuzzy.toml", BOX), 1),
    "seed, range [1, 3000] (3 substeps), nominal plant": (lambda: load_spec(None, [
        "environment.stiffness_range=[1, 3000]", "verify.box_certificate=false"]), REPEATS),
    "harmonic-drive example (nominal plant)": (lambda: load_spec(SPECS / "examples" / "harmonic_drive.toml", [
        "verify.box_certificate=false"]), REPEATS),
    "harmonic-drive example, tolerance box (8 substeps: through the stages)": (
        lambda: load_spec(SPECS / "examples" / "harmonic_drive.toml", BOX), 1),
    "direct-drive example (nominal plant)": (lambda: load_spec(SPECS / "examples" / "direct_drive.toml", []), 1),
    "direct-drive example, tolerance box (6 substeps)": (
        lambda: load_spec(SPECS / "examples" / "direct_drive.toml", BOX), 1),
    "direct-drive, kd = 0.7 (unstable window)": (lambda: load_spec(SPECS / "examples" / "direct_drive.toml",
                                                                   ["pid.kd=0.7"]), 1),
}


# the same small box proved both ways: A's polynomial (as taken up to MAX_MONOMIALS) and through the
# sample's stages (what a box beyond it gets), for the cost and strength of the second
METHOD_CASES = {  # name: spec builder
    "harmonic-drive, K_e in [200, 2000], J and L +-5 %": lambda: load_spec(
        SPECS / "examples" / "harmonic_drive.toml",
        BOX + ["environment.stiffness_range=[200, 2000]", "uncertainty.damping=0", "uncertainty.torque_constant=0",
               "uncertainty.resistance=0"]),
    "default design, whole tolerance box (1 substep)": lambda: _designed("default.toml", "default.design.json", BOX),
}


def _methods() -> dict:
    from fuzzimp.verify import range_certificate

    out = {}
    for name, build in METHOD_CASES.items():
        spec = build()
        row = {}
        for label, limit in (("polynomial", range_certificate.MAX_MONOMIALS), ("stages", 0)):
            saved = range_certificate.MAX_MONOMIALS
            range_certificate.MAX_MONOMIALS = limit
            try:
                os.environ["FIMP_CACHE_DIR"] = tempfile.mkdtemp(prefix="range-bench-")
                t0 = time.perf_counter()
                check = check_range_certificate(spec)
                elapsed = time.perf_counter() - t0
            finally:
                range_certificate.MAX_MONOMIALS = saved
            ev = check.evidence
            row[label] = {"passed": check.passed, "lifted": ev["lifted"], "cells": len(ev["cells"]),
                          "solves": ev["solves"], "decay_share": ev["decay_share"], "time_s": elapsed}
        row["stages_time_ratio"] = row["stages"]["time_s"] / row["polynomial"]["time_s"]
        out[name] = row
        print(f"{name:50s} " + "  ".join(f"{k}: {'PROVED' if v['passed'] else 'not proved'} {v['cells']} cells "
                                          f"{v['solves']} solves {v['time_s']:.1f} s" for k, v in row.items()
                                          if isinstance(v, dict)), flush=True)
    return out


def _witness(spec, plants: int = 0) -> float:
    lo, hi = spec.environment.stiffness_range
    ends = damping_extremes(spec)
    dampings = np.linspace(min(ends), max(ends), 5) if len(ends) == 2 else np.array(ends)
    k = np.geomspace(lo, hi, WITNESS_POINTS)
    structure = loop_structure(spec, FIXED_DAMPING, max_env_stiffness=hi)
    worst = max(float(np.max(spectral_radii(transition_matrices(spec, k, np.full(k.size, b), structure=structure))))
                for b in dampings)
    rng = np.random.default_rng(7)
    u = spec.uncertainty
    fields = [f for f in ("inertia", "damping", "torque_constant", "resistance", "inductance") if getattr(u, f) > 0]
    for _ in range(plants if fields else 0):
        scale = tuple((f, 1.0 + getattr(u, f) * rng.uniform(-1.0, 1.0)) for f in fields)
        columns = np.array([PlantCase(float(kk), scale).parameter_column(spec) for kk in k[::10]]).T
        for b in (min(ends), max(ends)):
            worst = max(worst, float(np.max(spectral_radii(transition_matrices(
                spec, k[::10], np.full(columns.shape[1], b), structure=structure, parameters=columns)))))
    return worst


# The cell strategy before stop 29 (named baseline): each cell's SDP on all of its corners, 64
# violators added per round for up to 6 rounds, no P or points carried from cell to cell.
BASELINE = {"FIRST_POINTS": 10**9, "CARRIED_POINTS": 0, "RECENT_PS": 0, "MAX_ROUNDS": 6, "ADDED_PER_ROUND": 64}
STRATEGY_CASES = ("default design (fixed damping), tolerance box", "seed parameters (fixed), tolerance box",
                  "fuzzy design, tolerance box, K_e in [90, 100]")


def _strategy(builds) -> dict:
    """Today's cell strategy against :data:`BASELINE`, timed alternately in this process from an
    empty hint cache: cells, solves, time and the ratio baseline / today."""
    import fuzzimp.verify.range_certificate as rc

    today = {name: getattr(rc, name) for name in BASELINE}
    rows = {}
    for name in STRATEGY_CASES:
        spec, row = builds[name](), {}
        for label, constants in (("today", today), ("baseline", BASELINE), ("today", today), ("baseline", BASELINE)):
            for key, value in constants.items():
                setattr(rc, key, value)
            os.environ["FIMP_CACHE_DIR"] = tempfile.mkdtemp(prefix="range-bench-")
            t0 = time.perf_counter()
            check = check_range_certificate(spec)
            entry = row.setdefault(label, {"times_s": []})
            entry["times_s"].append(time.perf_counter() - t0)
            entry.update(passed=check.passed, cells=len(check.evidence["cells"]), solves=check.evidence["solves"])
        for key, value in today.items():
            setattr(rc, key, value)
        row["speedup"] = statistics.median(row["baseline"]["times_s"]) / statistics.median(row["today"]["times_s"])
        rows[name] = row
        print(f"strategy: {name:50s} today {row['today']['cells']} cells / {row['today']['solves']} solves, baseline "
              f"{row['baseline']['cells']} / {row['baseline']['solves']}: baseline / today x{row['speedup']:.2f}",
              flush=True)
    return rows


def main() -> dict:
    results = {"repeats": REPEATS, "witness_points": WITNESS_POINTS, "cases": {}}
    warm = CASES["default design, nominal plant"][0]()  # one untimed run: the first one pays one-time costs
    check_range_certificate(warm)
    check_lmi(warm)
    builds = {name: build for name, (build, _) in CASES.items()}
    builds[STRATEGY_CASES[2]] = lambda: _designed("fuzzy.toml", "fuzzy.design.json", [
        "verify.box_certificate=true", "environment.stiffness_range=[90.0, 100.0]"])
    results["strategy"] = _strategy(builds)
    results["methods"] = _methods()
    for name, (build, repeats) in CASES.items():
        spec = build()
        point_times, range_times, check = [], [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            check_lmi(spec)
            point_times.append(time.perf_counter() - t0)
            os.environ["FIMP_CACHE_DIR"] = tempfile.mkdtemp(prefix="range-bench-")  # from scratch: no hints
            t0 = time.perf_counter()
            check = check_range_certificate(spec)
            range_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        hinted = check_range_certificate(spec)  # again, with the hints the run before left
        hinted_time = time.perf_counter() - t0
        ev = check.evidence
        boxed = bool(ev["plant_box"])
        witness = _witness(spec, 32 if boxed else 0)
        row = {
            "passed": check.passed, "uncertified_share": check.value, "cells": len(ev["cells"]),
            "failed_cells": len(ev["failed_cells"]), "plant_box": ev["plant_box"], "degree": ev["degree"],
            "pieces": len(ev["pieces"]), "solves": ev["solves"], "counterexample": ev["counterexample"],
            "rate": ev["rate"], "decay_share": ev["decay_share"],
            "reason": check.reason, "repeats": repeats, "range_time_s": statistics.median(range_times),
            "point_lmi_time_s": statistics.median(point_times),
            "cost_ratio_to_point_lmi": statistics.median(range_times) / statistics.median(point_times),
            "evidence_json_bytes": len(json.dumps(ev, default=lambda o: o.tolist())),
            "with_hints_time_s": hinted_time, "hinted_record_is_the_fresh_one": hinted.evidence["cells"] == ev["cells"],
            "with_hints_ratio_to_scratch": hinted_time / statistics.median(range_times),
            "witness_max_spectral_radius": witness,
            "witness_agrees": (witness < 1.0) if check.passed else None,
        }
        results["cases"][name] = row
        print(f"{name:50s} {'PROVED' if check.passed else 'not proved':10s} cells {row['cells']:4d} "
              f"solves {row['solves']:4d} decay on {row['decay_share']:.3g} {'box' if boxed else 'nominal'}  "
              f"x{row['cost_ratio_to_point_lmi']:.1f} of "
              f"the point LMI, hints x{row['with_hints_ratio_to_scratch']:.2f}  witness max rho {witness:.9f}  "
              f"{check.reason[:90]}", flush=True)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    return results


if __name__ == "__main__":
    main()
    print(f"wrote {RESULTS}")
