"""Benchmark and measurement tables of the fuzzy engine (not part of the toolkit).

Runs, side by side on the seed's 49-rule damping system:

* throughput (batched) and single-call latency of our NumPy engine (``matlab`` and
  ``exact`` modes), the CasADi Functions (``matlab`` transcription of the same system and
  the ``smooth`` closed form of its smooth-operator variant), scikit-fuzzy
  ``ControlSystemSimulation`` and simpful, with every output checked for agreement;
* the gap between the ``matlab`` and ``exact`` modes;
* the precision table of the quantized table controller (docs/fuzzy.md).

Usage::

    .venv/bin/python benchmarks/bench_fis.py                 # everything
    .venv/bin/python benchmarks/bench_fis.py --only precision
    .venv/bin/python benchmarks/bench_fis.py --only modes

Writes ``benchmarks/results/fis.json`` (git-ignored) and prints tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import json
import os
import platform
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run as a script from a checkout, without installing

import casadi as ca  # noqa: E402

from fuzzimp.design.fuzzy import (  # noqa: E402
    FisEvaluator,
    FuzzySystem,
    QuantizerSpec,
    approximation_error,
    build_table_controller,
    default_fis,
    evaluate,
    fis_function,
    with_smooth_operators,
)

RESULTS = ROOT / "benchmarks" / "results" / "fis.json"
ORACLE_POINTS = 200  # scikit-fuzzy and simpful cost milliseconds per point
ORACLE_UNIVERSE = 101  # their universes sampled like MATLAB's output grid
LATENCY_REPEATS = 300


def _seconds(function: Callable[[], object], repeats: int = 1) -> float:
    """Best-of wall time of ``function`` [s]."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def _latency(function: Callable[[], object], repeats: int = LATENCY_REPEATS) -> float:
    """Median wall time of one call [s]."""
    function()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def _skfuzzy(fis: FuzzySystem, universe_points: int):
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    def variable(cls, var, **kwargs):
        universe = np.linspace(var.range[0], var.range[1], universe_points)
        v = cls(universe, var.name, **kwargs)
        for term in var.terms:
            v[term.name] = fuzz.gaussmf(universe, term.params[1], term.params[0])
        return v

    e, ec = (variable(ctrl.Antecedent, v) for v in fis.inputs)
    out = variable(ctrl.Consequent, fis.outputs[0])
    rules = [
        ctrl.Rule(e[fis.inputs[0].terms[r.antecedent[0] - 1].name] & ec[fis.inputs[1].terms[r.antecedent[1] - 1].name], out[fis.outputs[0].terms[r.consequent[0] - 1].name])
        for r in fis.rules
    ]
    simulation = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules), cache=False)

    def run(points: np.ndarray) -> np.ndarray:
        values = []
        for a, b in points:
            simulation.input[fis.inputs[0].name] = float(a)
            simulation.input[fis.inputs[1].name] = float(b)
            simulation.compute()
            values.append(simulation.output[fis.outputs[0].name])
        return np.array(values)

    return run


def _simpful(fis: FuzzySystem):
    import simpful as sf

    system = sf.FuzzySystem(show_banner=False, verbose=False)
    for var in fis.inputs + fis.outputs:
        sets = [sf.GaussianFuzzySet(mu=t.params[1], sigma=t.params[0], term=t.name) for t in var.terms]
        system.add_linguistic_variable(var.name, sf.LinguisticVariable(sets, universe_of_discourse=list(var.range)))
    a, b, o = fis.inputs[0], fis.inputs[1], fis.outputs[0]
    system.add_rules(
        [f"IF ({a.name} IS {a.terms[r.antecedent[0] - 1].name}) AND ({b.name} IS {b.terms[r.antecedent[1] - 1].name}) THEN ({o.name} IS {o.terms[r.consequent[0] - 1].name})" for r in fis.rules],
        verbose=False,
    )

    def run(points: np.ndarray) -> np.ndarray:
        values = []
        for x, y in points:
            system.set_variable(a.name, float(x), verbose=False)
            system.set_variable(b.name, float(y), verbose=False)
            values.append(system.Mamdani_inference([o.name], subdivisions=101, ignore_warnings=True)[o.name])
        return np.array(values)

    return run


def _casadi_batch(function: ca.Function, points: np.ndarray) -> Callable[[], np.ndarray]:
    mapped = function.map(len(points))
    matrix = ca.DM(points.T)
    return lambda: np.array(mapped(matrix)).T


def throughput(batch: int) -> dict:
    """Time every engine on the same system; check their outputs agree."""
    fis = default_fis()
    smooth = with_smooth_operators(fis)
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (batch, 2))
    sample = points[:ORACLE_POINTS]
    single = points[:1]
    rows: dict[str, dict] = {}

    def record(name: str, system: str, seconds: float, count: int, latency: float) -> None:
        rows[name] = {"system": system, "points": count, "seconds": seconds, "us_per_point": 1e6 * seconds / count, "single_call_us": 1e6 * latency}

    exact_batch = min(batch, 100_000)
    record("numpy matlab", "default (min/max)", _seconds(lambda: evaluate(fis, points, "matlab"), 3), batch, _latency(lambda: evaluate(fis, single, "matlab")))
    prepared = FisEvaluator(fis, "matlab")  # plan and output grid built once, as a loop would
    record("numpy matlab, prebuilt", "default (min/max)", _seconds(lambda: prepared(points), 3), batch, _latency(lambda: prepared(single)))
    threaded = FisEvaluator(fis, "matlab", workers=os.cpu_count() or 1)
    record(f"numpy matlab, {threaded.workers} threads", "default (min/max)", _seconds(lambda: threaded(points), 3), batch, _latency(lambda: threaded(single)))
    record("numpy exact", "default (min/max)", _seconds(lambda: evaluate(fis, points[:exact_batch], "exact"), 2), exact_batch, _latency(lambda: evaluate(fis, single, "exact")))
    record("numpy exact smooth", "smooth variant", _seconds(lambda: evaluate(smooth, points, "exact"), 3), batch, _latency(lambda: evaluate(smooth, single, "exact")))
    f_matlab, f_smooth = fis_function(fis, method="matlab"), fis_function(smooth)
    casadi_batch = min(batch, 200_000)
    record("casadi matlab", "default (min/max)", _seconds(_casadi_batch(f_matlab, points[:casadi_batch]), 2), casadi_batch, _latency(lambda: f_matlab(single.T)))
    record("casadi smooth", "smooth variant", _seconds(_casadi_batch(f_smooth, points), 3), batch, _latency(lambda: f_smooth(single.T)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # scikit-fuzzy 0.5.0 internals
        skfuzzy = _skfuzzy(fis, ORACLE_UNIVERSE)
        start = time.perf_counter()
        sk_values = skfuzzy(sample)
        record("scikit-fuzzy", "default (min/max)", time.perf_counter() - start, len(sample), _latency(lambda: skfuzzy(single), 30))
    simpful = _simpful(fis)
    start = time.perf_counter()
    sp_values = simpful(sample)
    record("simpful", "default (min/max)", time.perf_counter() - start, len(sample), _latency(lambda: simpful(single), 30))

    ours_matlab = evaluate(fis, sample, "matlab")[:, 0]
    ours_exact = evaluate(fis, sample, "exact")[:, 0]
    agreement = {
        "casadi matlab vs numpy matlab": float(np.abs(_casadi_batch(f_matlab, sample)()[:, 0] - ours_matlab).max()),
        "casadi smooth vs numpy exact (smooth)": float(np.abs(_casadi_batch(f_smooth, sample)()[:, 0] - evaluate(smooth, sample, "exact")[:, 0]).max()),
        "simpful (101 subdivisions) vs numpy matlab": float(np.abs(sp_values - ours_matlab).max()),
        f"scikit-fuzzy ({ORACLE_UNIVERSE}-point universes) vs numpy exact": float(np.abs(sk_values - ours_exact).max()),
        f"scikit-fuzzy ({ORACLE_UNIVERSE}-point universes) vs numpy matlab": float(np.abs(sk_values - ours_matlab).max()),
    }
    # The tolerances the check uses: machine precision for identical semantics; for
    # scikit-fuzzy the linear-interpolation error of its 101-point universes,
    # h^2 / (8 sigma^2) = 0.02^2 / (8 * 0.1416^2) = 2.5e-3 in every grade, times ten
    # for the centroid's sensitivity to the grades.
    tolerance = {k: (2.5e-2 if "scikit" in k else 1e-9) for k in agreement}
    agreed = all(agreement[k] <= tolerance[k] for k in agreement)
    reference = rows["scikit-fuzzy"]["us_per_point"]
    for row in rows.values():
        row["speedup_vs_scikit_fuzzy"] = reference / row["us_per_point"]
    return {"batch": batch, "engines": rows, "agreement_max_abs": agreement, "agreement_tolerance": tolerance, "agreed": agreed}


def mode_gap(points_per_axis: int = 201) -> dict:
    """max and RMS of |matlab - exact| on the default system, per defuzzifier."""
    fis = default_fis()
    axis = np.linspace(-1.0, 1.0, points_per_axis)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    result = {}
    systems = {f"min/max {m}": dataclasses.replace(fis, defuzzification=m) for m in ("centroid", "bisector", "mom", "som", "lom")}
    systems["smooth centroid"] = with_smooth_operators(fis)
    for name, system in systems.items():
        gap = evaluate(system, grid, "matlab")[:, 0] - evaluate(system, grid, "exact")[:, 0]
        result[name] = {"max_abs": float(np.abs(gap).max()), "rms": float(np.sqrt(np.mean(gap**2))), "argmax": grid[np.abs(gap).argmax()].tolist()}
    return {"points": len(grid), "gap": result}


PRECISION_CONFIGS = [(6, s, 0.0) for s in (1, 2, 3)] + [(12, s, 0.0) for s in (1, 2, 3)] + [(6, s, 5.0) for s in (1, 2, 3)]


def precision() -> dict:
    """Approximation error of table controllers against the continuous (matlab-mode) FIS."""
    fis = default_fis()
    rows = []
    for levels, stages, mu in PRECISION_CONFIGS:
        controller = build_table_controller(fis, QuantizerSpec(levels=levels, stages=stages, companding=mu))
        whole = approximation_error(controller)
        small = approximation_error(controller, points_per_axis=101, region=0.25)
        rows.append({"levels": levels, "stages": stages, "companding": mu, "max_abs": whole.max_abs, "rms": whole.rms, "small_max_abs": small.max_abs, "small_rms": small.rms})
    return {"reference": "evaluate(default_fis(), x, 'matlab') on a 201x201 grid (whole) and 101x101 on |x| <= 0.25 T_m (small)", "rows": rows}


def _versions() -> dict:
    names = ("numpy", "scipy", "casadi", "scikit-fuzzy", "simpful")
    versions = {name: importlib.metadata.version(name) for name in names}
    versions.update(python=platform.python_version(), platform=platform.platform(), processor=platform.processor(), cpus=os.cpu_count())
    return versions


def _print_throughput(data: dict) -> None:
    print(f"\nFIS throughput, 49 rules, batch of {data['batch']:,} random points")
    print(f"{'engine':<24}{'system':<20}{'points':>10}{'us/point':>12}{'single call us':>16}{'x scikit-fuzzy':>16}")
    for name, row in data["engines"].items():
        print(f"{name:<24}{row['system']:<20}{row['points']:>10,}{row['us_per_point']:>12.3f}{row['single_call_us']:>16.1f}{row['speedup_vs_scikit_fuzzy']:>16,.0f}")
    print("\nagreement (max |difference|, tolerance)")
    for name, value in data["agreement_max_abs"].items():
        print(f"  {name:<58}{value:>10.2e}  <= {data['agreement_tolerance'][name]:.1e}")
    print("all outputs agree" if data["agreed"] else "OUTPUTS DISAGREE")


def _print_modes(data: dict) -> None:
    print(f"\n|matlab - exact| on the default system, {data['points']:,}-point grid over [-1, 1]^2")
    print("| operators / defuzzifier | max | RMS |")
    print("|---|---|---|")
    for name, row in data["gap"].items():
        print(f"| {name} | {row['max_abs']:.4f} | {row['rms']:.4f} |")


def _print_precision(data: dict) -> None:
    print("\n| levels n | stages | mu | max (whole) | RMS (whole) | max (small) | RMS (small) |")
    print("|---|---|---|---|---|---|---|")
    for r in data["rows"]:
        print(f"| {r['levels']} | {r['stages']} | {r['companding']:.1f} | {r['max_abs']:.4f} | {r['rms']:.4f} | {r['small_max_abs']:.4f} | {r['small_rms']:.4f} |")


def main(argv: list[str] | None = None) -> int:
    """Run the selected measurements, print them and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("all", "throughput", "modes", "precision"), default="all")
    parser.add_argument("--batch", type=int, default=1_000_000, help="points in the batched runs")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    results: dict = {"versions": _versions(), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    if args.only in ("all", "throughput"):
        results["throughput"] = throughput(args.batch)
        _print_throughput(results["throughput"])
    if args.only in ("all", "modes"):
        results["modes"] = mode_gap()
        _print_modes(results["modes"])
    if args.only in ("all", "precision"):
        results["precision"] = precision()
        _print_precision(results["precision"])
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=2), encoding="utf-8")
    print(f"\nwrote {args.output.relative_to(ROOT) if args.output.is_relative_to(ROOT) else args.output}")
    print("versions: " + ", ".join(f"{k} {v}" for k, v in results["versions"].items()))
    return 0 if results.get("throughput", {}).get("agreed", True) else 1


if __name__ == "__main__":
    raise SystemExit(main())
