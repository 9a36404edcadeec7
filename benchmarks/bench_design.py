"""Design optimisation: fimp's IPOPT design against a derivative-free baseline, and how it scales.

Measures, side by side in one run (the embedded default spec: K_e in [1, 100], the default
goals and tolerance box, six design variables):

* ``fimp``: :func:`design.optimisation.optimise.optimise` end to end (NLP over 5 stiffness samples, full
  10 s horizon, worst-case loop over the 41-point grid, 16 plant draws and the 32 tolerance
  vertices at 5 stiffnesses): wall time, IPOPT
  iterations, closed-loop simulations, objective, feasibility;
* the seed's hand-picked parameters beside the design, per goal, worst over the 41-point grid;
* peer ``scipy-differential_evolution``: the same objective (worst-case weighted goal value /
  limit over the same 5 samples, by the same simulation) with every goal and eq. (22) as
  penalties, seeded, started from the same point; the time and simulations it needs to
  reach fimp's objective with every sample goal met (or that it did not within its budget);
* growth of fimp's design time with the number of stiffness samples and with the horizon
  (one round each, so the rows compare one IPOPT solve);
* the cost per iteration of the derivative choices (forward-sensitivity vs CasADi
  ``mapaccum`` AD Jacobian, exact Hessian) and ablations of the formulation (one row per
  sample instead of smooth-max chunks; IPOPT with the exact Hessian, capped at 30 iterations).

Run: ``.venv/bin/python benchmarks/bench_design.py`` -> ``benchmarks/results/design.json``
(about 18 minutes; ``--quick`` skips the baseline and the ablations; ``--ablations-only``
re-measures just the ablations into the existing file).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import casadi as ca  # noqa: E402
from scipy.optimize import differential_evolution  # noqa: E402

from fuzzimp.errors import SolverFailure, SpecError  # noqa: E402
from fuzzimp.design.optimisation.objective import evaluate_cases, weighted_objective  # noqa: E402
from fuzzimp.design.optimisation.settings import DesignSettings, NlpSettings  # noqa: E402
from fuzzimp.design.requirements import GOALS  # noqa: E402
from fuzzimp.design.optimisation.optimise import optimise  # noqa: E402
from fuzzimp.design.optimisation.space import apply_design, design_space, design_values  # noqa: E402
from fuzzimp.design.requirements import PlantCase, eq22_required_damping, stiffness_grid  # noqa: E402
from fuzzimp.design.spec import Spec  # noqa: E402
from fuzzimp.design.optimisation.transcription import horizon_samples, nlp_spec, case_windows, transcribe  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "design.json"
PENALTY = 10.0  # per unit of summed goal violation (value/limit − 1) in the baseline
UNDEFINED_RATIO = 10.0  # value/limit charged for an undefined metric (never settles) in the baseline
BASELINE_BUDGET_FACTOR = 30.0  # the baseline may run this many times fimp's single-round wall time
BASELINE_BUDGET_CAP = 1200.0  # [s]
GRID_POINTS = 41


def design_spec(**design) -> Spec:
    """The embedded default spec with ``[design]`` fields overridden."""
    spec = Spec()
    return dataclasses.replace(spec, design=dataclasses.replace(spec.design, **design))


def without_ki(spec: Spec) -> Spec:
    """The previous default design space: ``pid.ki`` fixed at the spec's 50."""
    d = spec.design
    keep = [k for k, name in enumerate(d.variables) if name != "pid.ki"]
    return dataclasses.replace(spec, design=dataclasses.replace(
        d, variables=tuple(d.variables[k] for k in keep), lower=tuple(d.lower[k] for k in keep),
        upper=tuple(d.upper[k] for k in keep), initial=()))


def goal_table(spec: Spec, grid: np.ndarray) -> dict[str, object]:
    results = evaluate_cases(spec, [PlantCase(float(k)) for k in grid])
    table = {}
    for goal in GOALS:
        values = np.array([r.goal(goal.name).value for r in results])
        k = int(np.argmax(values))
        table[goal.name] = {"worst": float(values[k]), "at_env_stiffness": float(grid[k]),
                            "limit": goal.limit(spec.goals), "met_everywhere": bool(np.all(values <= goal.limit(spec.goals)))}
    imp = spec.impedance
    required = eq22_required_damping(imp.mass, imp.stiffness, grid)
    table["eq22_ratio_min"] = float(np.min(imp.damping / required))
    return table


def samples_met(design) -> bool:
    """Every goal met on every sample scenario, and eq. 22 (what the baseline is held to)."""
    return all(r.feasible for r in design.goals) and design.eq22_ratio >= 1.0


def run_fimp(spec: Spec) -> tuple[dict[str, object], object]:
    t0 = time.perf_counter()
    design = optimise(spec)
    wall = time.perf_counter() - t0
    st = design.stats
    return {
        "wall_time_s": wall, "ipopt_iterations": st.iterations, "ipopt_time_s": st.solve_time,
        "rounds": st.rounds, "ipopt_solves": st.multistart_runs, "simulations": st.simulations,
        "nlp_evaluations": st.nlp_evaluations,
        "status": st.status, "objective": design.objective, "feasible": design.feasible,
        "violated": list(design.violated), "samples_met": samples_met(design),
        "parameters": dict(design.parameters), "eq22_ratio": design.eq22_ratio,
        "samples": [s.label for s in design.samples], "horizon_s": st.horizon,
        "round_log": [dataclasses.asdict(r) for r in st.round_log],
    }, design


def run_baseline(spec: Spec, targets: dict[str, float], budget: float) -> dict[str, object]:
    """scipy's differential evolution on the same objective, goals and eq. 22 as penalties.

    Records when the best design meeting every sample goal and eq. 22 first reaches each of
    ``targets`` (name -> objective); stops when all are reached or the budget is spent.
    """
    space = design_space(spec)
    samples = [PlantCase(float(k)) for k in stiffness_grid(spec, spec.design.stiffness_samples)]
    high = spec.environment.stiffness_range[1]
    state = {"simulations": 0, "evaluations": 0, "best": math.inf, "best_at": None,
             "reached": {name: None for name in targets}}
    t0 = time.perf_counter()

    def penalised(u: np.ndarray) -> float:
        state["evaluations"] += 1
        try:
            trial = apply_design(spec, dict(zip(space.names, space.from_unit(u))))
        except SpecError:
            return 1e6
        results = evaluate_cases(trial, samples)
        state["simulations"] += len(samples)
        violation = sum(max(0.0, min(g.ratio, UNDEFINED_RATIO) - 1.0) for r in results for g in r.goals)
        imp = trial.impedance
        violation += max(0.0, 1.0 - imp.damping / float(eq22_required_damping(imp.mass, imp.stiffness, high)))
        objective = weighted_objective(spec.goals, results)
        if violation == 0.0 and objective < state["best"]:
            state["best"] = objective
            state["best_at"] = {"time_s": time.perf_counter() - t0, "simulations": state["simulations"]}
            for name, target in targets.items():
                if objective <= target and state["reached"][name] is None:
                    state["reached"][name] = dict(state["best_at"])
        return objective + PENALTY * violation

    start = space.to_unit(design_values(spec, space.names))
    result = differential_evolution(
        penalised, bounds=[(0.0, 1.0)] * space.size, seed=spec.design.seed, popsize=10, maxiter=10_000,
        tol=0.0, atol=0.0, polish=False, x0=start, init="latinhypercube",
        callback=lambda xk, convergence=None: (all(v is not None for v in state["reached"].values())
                                               or time.perf_counter() - t0 > budget))
    wall = time.perf_counter() - t0
    return {
        "wall_time_s": wall, "budget_s": budget, "evaluations": state["evaluations"],
        "simulations": state["simulations"], "best_feasible_objective": state["best"],
        "best_found_at": state["best_at"], "reached": state["reached"], "targets": targets,
        "final_penalised": float(result.fun), "generations": int(result.nit),
    }


def scaling(base: Spec) -> list[dict[str, object]]:
    rows = []
    for samples, horizon in ((2, 0.0), (5, 0.0), (8, 0.0), (5, 5.0), (5, 7.5)):
        spec = design_spec(stiffness_samples=samples, horizon=horizon, max_rounds=1)
        t0 = time.perf_counter()
        design = optimise(spec)
        wall = time.perf_counter() - t0
        st = design.stats
        rows.append({"stiffness_samples": samples, "horizon_s": st.horizon, "wall_time_s": wall,
                     "ipopt_iterations": st.iterations, "ipopt_time_s": st.solve_time,
                     "time_per_iteration_s": st.solve_time / max(1, st.iterations), "status": st.status,
                     "objective": design.objective})
        print(f"  samples {samples} horizon {st.horizon:g} s: {wall:.1f} s, {st.iterations} iterations", flush=True)
    return rows


def derivative_costs(spec: Spec) -> dict[str, object]:
    """One evaluation of each derivative on the default NLP (5 samples, full horizon)."""
    space = design_space(spec)
    samples = [PlantCase(float(k)) for k in stiffness_grid(spec, spec.design.stiffness_samples)]
    windows = case_windows(spec, samples, horizon_samples(spec))
    u0 = space.to_unit(design_values(spec, space.names))
    out = {}
    for jacobian in ("sensitivity", "mapaccum"):
        tr = transcribe(nlp_spec(spec), space, samples, windows, settings=NlpSettings(jacobian=jacobian))
        X = ca.MX.sym("x", tr.n_x)
        _, g = tr.nlp(X)
        x0 = tr.start_point(u0)
        jac = ca.Function("jacobian_g", [X], [ca.jacobian(g, X)])
        jac(x0)
        t0 = time.perf_counter()
        jac(x0)
        out[f"jacobian_{jacobian}_s"] = time.perf_counter() - t0
        if jacobian == "mapaccum":
            lam = ca.MX.sym("lam", g.numel())
            hess = ca.Function("hessian_lagrangian", [X, lam], [ca.hessian(ca.dot(lam, g), X)[0]])
            ones = np.ones(g.numel())
            hess(x0, ones)
            t0 = time.perf_counter()
            hess(x0, ones)
            out["exact_hessian_s"] = time.perf_counter() - t0
        G = ca.Function("g", [X], [g])
        G(x0)
        t0 = time.perf_counter()
        G(x0)
        out["constraints_s"] = time.perf_counter() - t0
        out["rows"] = int(tr.lbg.size)
    return out


def ablations(spec: Spec) -> dict[str, object]:
    """One round of the default design with a formulation choice undone at a time."""
    single = dataclasses.replace(spec, design=dataclasses.replace(spec.design, max_rounds=1))
    capped = dataclasses.replace(single, design=dataclasses.replace(single.design, max_iterations=30))
    shipped = NlpSettings()
    variants = {  # name -> (settings, spec)
        "as_shipped": (shipped, single),
        "one_row_per_sample": (dataclasses.replace(shipped, aggregate_chunk=0), single),
        "exact_hessian_30_iterations": (dataclasses.replace(shipped, jacobian="mapaccum").with_ipopt(
            hessian_approximation="exact"), capped),
    }
    out = {}
    for name, (nlp, problem) in variants.items():
        t0 = time.perf_counter()
        try:
            design = optimise(problem, settings=DesignSettings(nlp=nlp))
            st = design.stats
            out[name] = {"wall_time_s": time.perf_counter() - t0, "ipopt_iterations": st.iterations,
                         "ipopt_solves": st.multistart_runs, "status": st.status, "objective": design.objective}
        except SolverFailure as exc:  # a failure is the measurement
            out[name] = {"wall_time_s": time.perf_counter() - t0, "failed": str(exc)}
        print(f"  {name}: {out[name]}", flush=True)
    return out


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.generic):
        return _finite(value.item())
    return value


def main(argv: list[str]) -> int:
    if "--ablations-only" in argv:  # re-measure the ablations into an existing results file
        report = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        report.pop("ablation_rows", None)  # superseded by "ablations"
        report["ablations"] = ablations(design_spec())
        report.setdefault("machine", {})["load_average_ablations"] = os.getloadavg()
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(_finite(report), indent=1, allow_nan=False) + "\n")
        return 0
    quick = "--quick" in argv
    report = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                          "load_average_start": os.getloadavg()}}
    spec = design_spec()
    grid = np.logspace(0, 2, GRID_POINTS)
    print("fimp design (the embedded default spec) ...", flush=True)
    fimp, design = run_fimp(spec)
    print(f"  {fimp['wall_time_s']:.1f} s, {fimp['ipopt_iterations']} iterations, objective {fimp['objective']:.4f}, "
          f"feasible {fimp['feasible']}", flush=True)
    report["fimp"] = fimp
    report["seed_vs_design"] = {"seed": goal_table(spec, grid), "design": goal_table(design.spec, grid)}
    print("the default with pid.ki fixed at 50 (the earlier design space) ...", flush=True)
    fixed_ki, _ = run_fimp(without_ki(spec))
    print(f"  {fixed_ki['wall_time_s']:.1f} s, feasible {fixed_ki['feasible']}, violated {fixed_ki['violated']}")
    report["ki_fixed"] = fixed_ki
    print("fimp, one round on the 5 samples (the baseline's problem) ...", flush=True)
    single, _ = run_fimp(design_spec(max_rounds=1))
    print(f"  {single['wall_time_s']:.1f} s, objective {single['objective']:.4f}, samples met {single['samples_met']}")
    report["fimp_one_round"] = single
    if not quick:
        budget = min(BASELINE_BUDGET_CAP, BASELINE_BUDGET_FACTOR * single["wall_time_s"])
        print(f"differential evolution baseline (budget {budget:.0f} s) ...", flush=True)
        base = run_baseline(spec, {"one_round": single["objective"], "robust": fimp["objective"]}, budget)
        for name, entry in (("one_round", single), ("robust", fimp)):
            reached = base["reached"][name]
            base[f"speedup_{name}"] = {
                "ratio": (reached["time_s"] if reached else base["wall_time_s"]) / entry["wall_time_s"],
                "lower_bound": reached is None,
                "simulation_ratio": (reached["simulations"] if reached else base["simulations"]) / entry["simulations"]}
        report["baseline"] = base
        print(f"  best feasible {base['best_feasible_objective']:.4f} after {base['simulations']} simulations, "
              f"{base['wall_time_s']:.0f} s; reached: {base['reached']}", flush=True)
    print("scaling ...", flush=True)
    report["scaling"] = scaling(spec)
    print("derivative costs ...", flush=True)
    report["derivative_costs"] = derivative_costs(spec)
    if not quick:
        print("ablations ...", flush=True)
        report["ablations"] = ablations(spec)
    report["machine"]["load_average_end"] = os.getloadavg()
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(_finite(report), indent=1, allow_nan=False) + "\n")
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
