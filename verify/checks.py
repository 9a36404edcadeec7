"""The verification checks. Each returns :class:`verify.verdict.Check` objects with evidence.

All checks read the controller from the same CasADi graph the simulator uses
(:mod:`design.model.loop`): the eq. (22) bound is the only one computed from a formula.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.model.loop import PARAMETERS
from fuzzimp.design.requirements import (
    GOALS,
    RANGE_CHECK,
    LAW_TOLERANCES,
    PlantCase,
    case_columns,
    free_law_fields,
    damping_extremes,
    eq22_required,
    eq22_required_damping,
    goal_value,
    lmi_dampings,
    lowest_damping,
    plant_draws,
    stiffness_grid,
    tolerance_vertices,
)
from fuzzimp.design.simulation.metrics import SETTLING_BAND, force_metrics
from fuzzimp.design.simulation.lanes import MAX_LANES
from fuzzimp.design.simulation.native import batch_threads, compiles, group_ranges
from fuzzimp.design.simulation.simulate import simulate_batch
from fuzzimp.errors import SolverFailure, SpecError
from fuzzimp.design.spec import Spec, spec_from_mapping, spec_to_mapping
from fuzzimp.executor import ForkExecutor, can_fork, executor_for, usable_cores
from fuzzimp.limits import charge_array, count_spent, spent
from fuzzimp.design.model.linear import (
    LINEAR_STATES,
    MARGIN_SCAN_POINTS,
    STIFFNESS_SEARCH_LIMIT,
    first_unstable_stiffness,
    inner_margins,
    loop_radii,
    minimal_coordinates,
    transition_matrices,
)
from fuzzimp.verify.lmi import common_lyapunov
from fuzzimp.verify.range_certificate import certify_range
from fuzzimp.design.optimisation.adversarial import SearchBox, starts_in_turn, worst_case_search
from fuzzimp.design.requirements import requirement
from fuzzimp.verify.verdict import Check, goal_check

__all__ = [
    "charge_draws",
    "check_worst_case_search",
    "check_design_record",
    "check_eq22",
    "check_exact_stability",
    "check_stiffness_margin",
    "check_response_sweep",
    "check_lmi",
    "check_range_certificate",
    "check_monte_carlo",
    "check_inner_margins",
    "search_corners",
    "corner_stiffnesses",
]

SWEEP_METRICS = ("overshoot_pct", "settling_time", "steady_state_error", "peak_torque", "iae", "impact_peak",
                 "rise_time", "contact_time", "final_torque", "window_error", "certified_time", "contact_loss_time")


def _workers(spec: Spec, fixed_damping: bool = False) -> int:
    """Processes for a sweep. On CasADi's VM: every core for the fuzzy law in MATLAB mode, whose
    101-point centroid makes one 10 s run ~0.16 s there (benchmarks/bench_verify.py), else one (a
    fixed-damping run takes ~17 ms, less than the process start-up it would share). A compiled
    loop runs a MATLAB-mode run in ~13 ms and splits its runs over threads itself: one process."""
    heavy = spec.fuzzy.enabled and not fixed_damping and spec.fuzzy.operators == "matlab" \
        and spec.fuzzy.controller == "continuous"
    if not heavy or compiles(spec.compute.backend):
        return 1
    return min(usable_cores(), 4)


LOCAL_SPLIT_MIN_RUNS = 32  # runs per process below which a fork costs more than its share saves (the suite, two
# workers already on two cores, ran 30 s longer with 16: a default 41-point verify split in two)


def _local_processes(spec: Spec, runs: int) -> int:
    """Processes a local batch of ``runs`` compiled runs is split over, each rolling its share
    with one thread and then modelling and measuring it: the whole-press tails and the metrics
    are Python, one core per process, so on one process they left the second core idle (on the
    200-point fuzzy sweep 1.5 s of its 4.6 s). ``compute.threads`` caps them (the cores the
    command may use); 1 on the VM, whose heavy law forks inside ``simulate_batch`` instead."""
    if not compiles(spec.compute.backend) or not can_fork():  # no fork: one process, its threads
        return 1
    return max(1, min(batch_threads(spec.compute.threads), runs // LOCAL_SPLIT_MIN_RUNS))


def _one_thread(spec: Spec) -> dict:
    """The spec's mapping for a forked task: its compiled batch on one thread (the processes
    are the parallelism)."""
    return spec_to_mapping(dataclasses.replace(spec, compute=dataclasses.replace(spec.compute, threads=1)))


def _counted(fn, *args):
    """A forked task's body: ``fn(*args)``, the rollout work it spent (the child's budget is a
    copy) and where it ran (a task computed here again has charged this budget itself)."""
    before = spent()
    return fn(*args), spent() - before, os.getpid()


def _forked_map(processes: int, fn, tasks: list[tuple], progress=None) -> list:
    """``fn`` over ``tasks`` in ``processes`` forked processes, in order, their work counted here."""
    parts = ForkExecutor(processes).map(_counted, [(fn, *args) for args in tasks], progress)
    count_spent(sum(work for _, work, pid in parts if pid != os.getpid()))
    return [out for out, _, _ in parts]


def _decide(spec: Spec, name: str, title: str, value: float, worst_case: str = "", **kwargs) -> Check:
    """A check decided against its requirement (design.requirements: comparison, limit, unit)."""
    r = requirement(name)
    return Check.decide(name, title, value, r.limit_for(spec), r.comparison, r.unit, worst_case,
                        marginal=goal_check(name), **kwargs)


def _worst(grid: np.ndarray, values: np.ndarray, largest: bool) -> tuple[float, str]:
    finite = np.where(np.isfinite(values), values, np.inf if largest else -np.inf)
    k = int(np.argmax(finite) if largest else np.argmin(finite))
    return float(finite[k]), f"K_e = {grid[k]:.4g} N m/rad"


def check_eq22(spec: Spec, grid: np.ndarray) -> Check:
    """Eq. (22) at every grid point; value = min B/B_required (>= 1 passes)."""
    imp = spec.impedance
    damping = lowest_damping(spec)
    required = eq22_required_damping(imp.mass, imp.stiffness, grid)
    ratio = damping / required
    value, where = _worst(grid, ratio, largest=False)
    xi = damping / (2 * math.sqrt(imp.stiffness * imp.mass)) if imp.stiffness > 0 else math.inf
    xi_min = 0.5 * (np.sqrt(1 + 2 * grid / imp.stiffness) - 1) if imp.stiffness > 0 else np.full(grid.size, math.inf)
    return _decide(
        spec, "eq22_stability_bound", "Eq. (22) damping bound ξ ≥ ½(√(1+2k) − 1) over the stiffness range",
        value, where,
        evidence={"env_stiffness": grid, "damping": damping, "required_damping": required, "ratio": ratio,
                  "xi": xi, "xi_min": xi_min, "stable_by_eq22": ratio >= 1.0},
    )


def check_exact_stability(spec: Spec, grid: np.ndarray, eq22: Check) -> list[Check]:
    """ρ(A) of the exact sampled loop at every grid point, and the stiffness margin k_e,max."""
    dampings = list(damping_extremes(spec))
    radii, matrices = loop_radii(spec, grid)
    # Closed-loop poles (z-plane) at the ends and middle of the range, for the report's pole map.
    pole_points = sorted({0, grid.size // 2, grid.size - 1})
    poles = {f"{grid[i]:.4g}": np.linalg.eigvals(matrices[0][i]) for i in pole_points}
    value, where = _worst(grid, radii, largest=True)
    exact_ok = radii < 1.0
    eq22_ok = np.asarray(eq22.evidence["stable_by_eq22"], bool)
    evidence = {
        "env_stiffness": grid, "spectral_radius": radii, "dampings": dampings,
        "decay_rate": -np.log(np.maximum(radii, 1e-300)) / spec.controller.sample_time,
        "eq22_optimistic": grid[eq22_ok & ~exact_ok],  # eq. 22 says stable, exact loop is not
        "eq22_conservative": grid[~eq22_ok & exact_ok],  # eq. 22 says unstable, exact loop is stable
        # eq. 22 itself: a check of the verdict, or only this information (design.stability = "exact",
        # where a design may rely on eq. 22 being conservative: the eq22_conservative points)
        "eq22_required": eq22_required(spec), "eq22_ratio": eq22.evidence["ratio"], "eq22_min_ratio": eq22.value,
        "eq22_worst_case": eq22.worst_case,
        "poles": {k: {"real": v.real, "imag": v.imag} for k, v in poles.items()},
    }
    spectral = _decide(
        spec, "exact_spectral_radius", "Spectral radius of the linearised sampled closed loop (plant, PID, "
        "admittance, ZOH, delay, filter)", value, where, evidence=evidence,
    )
    return [spectral, check_stiffness_margin(spec)]


MARGIN_PROOF_FACTOR = 4.0  # the stiffness margin is proved up to this multiple of K_max (at least the required one)
# the proof aims this fraction below the first unstable K_e the scan found: its cells shrink as ρ -> 1
# there (measured on the direct-drive window of tests/verify/test_checks.py: 1 % short took 651 cells
# and the whole 1,200-solve budget, 17 s; 5 % short a fraction of that)
MARGIN_GAP = 0.05
MARGIN_DECAY_RATE = 1e-12  # [1/s] the margin's certificate proves stability alone (ρ < 1 - 1e-6 per sample)
MARGIN_TITLE = ("Stiffness margin: stability proved for every K_e from the range's end up to k_e,max and every B(k) "
                "in [B_min, B_max] (range certificate, nominal plant)")


def _margin_spec(spec: Spec, top: float) -> Spec:
    """The spec whose range certificate is the margin's proof: the stiffness range's end up to
    ``top``, the nominal plant (the box is the range check's)."""
    hi = float(spec.environment.stiffness_range[1])
    return dataclasses.replace(
        spec, environment=dataclasses.replace(spec.environment, stiffness_range=(hi, top),
                                              stiffness=min(max(spec.environment.stiffness, hi), top)),
        verify=dataclasses.replace(spec.verify, box_certificate=False, min_decay_rate=MARGIN_DECAY_RATE))


def _proved_from(cells: list[dict], start: float) -> float:
    """The end of the certified cells' union that runs without a gap from ``start``."""
    reach = start
    for lo, hi in sorted(tuple(c["stiffness"]) for c in cells):
        if lo > reach * (1.0 + 1e-12):
            break
        reach = max(reach, hi)
    return reach


def check_stiffness_margin(spec: Spec) -> Check:
    """How far above the range the loop is proved stable, and the first instability found above it.

    The range certificate (:func:`~fuzzimp.verify.range_certificate.certify_range`) on
    ``[K_max, f K_max]`` (f = max(:data:`MARGIN_PROOF_FACTOR`, ``verify.min_stiffness_margin``),
    nominal plant, every B(k) of the law's range switching) proves stability on the cells it
    certifies (up to :data:`MARGIN_GAP` below the first instability the scan found, if it is
    nearer); the value is the end of those cells' gapless union from K_max, a lower bound on
    the true margin, and passes when it reaches ``verify.min_stiffness_margin × K_max``. Beyond
    the proof, a scan of :data:`~fuzzimp.design.model.linear.MARGIN_SCAN_POINTS` log-spaced stiffnesses up to
    ``STIFFNESS_SEARCH_LIMIT × K_max`` reports the first unstable K_e it finds (sampled); an
    unstable window between the proof's end and that limit is named in ``worst_case``.
    """
    hi = float(spec.environment.stiffness_range[1])
    factor = max(MARGIN_PROOF_FACTOR, spec.verify.min_stiffness_margin)
    scan_top = hi * max(STIFFNESS_SEARCH_LIMIT, factor)
    found = first_unstable_stiffness(spec, hi, scan_top, sorted(set(damping_extremes(spec))))
    first = None if found is None else found[1]
    # the proof stops short of a found instability (its cells would only end at the witness)
    top = factor * hi if first is None else min(factor * hi, first / (1.0 + MARGIN_GAP))
    cert = certify_range(_margin_spec(spec, top)) if top > hi * (1.0 + 1e-9) else None
    proved = hi if cert is None else _proved_from(cert.cells, hi)
    ce = None if cert is None else cert.counterexample
    unstable_ce = ce is not None and ce.get("spectral_radius", 0.0) >= 1.0
    if unstable_ce and (first is None or ce["env_stiffness"] < first):
        first = float(ce["env_stiffness"])  # the certificate's own counterexample (any damping of the range)
    if first is not None and first < proved:  # a proof and a witness cannot both hold: a bug, never a verdict
        raise RuntimeError(f"the stiffness margin's proof covers K_e = {first:.6g} N m/rad where A is unstable")
    if first is not None:
        where = (f"proved stable up to K_e = {proved:.6g} N m/rad ({proved / hi:.4g} x the range's end); "
                 f"unstable at K_e = {first:.6g} N m/rad ({first / hi:.4g} x)")
    else:
        where = (f"proved stable up to K_e = {proved:.6g} N m/rad ({proved / hi:.4g} x the range's end); no "
                 f"instability found by a scan of {MARGIN_SCAN_POINTS} stiffnesses up to {scan_top:.6g} N m/rad")
    reason = ""
    required = spec.verify.min_stiffness_margin * hi
    if proved < required and cert is not None and (first is None or first >= required) and cert.reason:
        reason = f"not proved above K_e = {proved:.6g} N m/rad: {cert.reason}"
    proof = {"target": top, "cells": 0, "failed_cells": 0, "solves": 0, "reason": "not run: the first unstable "
             "stiffness is within MARGIN_GAP of the range's end"} if cert is None else {
        "target": top, "cells": len(cert.cells), "failed_cells": len(cert.failed), "solves": cert.solves,
        "degree": cert.degree, "substeps": cert.substeps, "lifted": cert.lifted, "dampings": list(cert.dampings),
        "reason": cert.reason, "counterexample": ce}
    return _decide(
        spec, "stiffness_margin", MARGIN_TITLE, proved, where, lower_bound=True, reason=reason,
        evidence={"k_e_max_proved": proved, "range_max": hi, "ratio": proved / hi,
                  "required_ratio": spec.verify.min_stiffness_margin, "proof": proof,
                  "first_unstable": first, "first_unstable_ratio": None if first is None else first / hi,
                  "scan": {"points": MARGIN_SCAN_POINTS, "up_to": scan_top, "dampings": "each end, fixed"},
                  "proves": "stability (a quadratic Lyapunov function per cell) for every K_e in [K_max, "
                            "k_e_max_proved] and every B(k) in [B_min, B_max], nominal plant; the scan above it "
                            "is sampled (a witness if it finds one, no proof if it does not)"},
    )


SWEEP_CHUNK = 16  # grid points per task when the sweep runs on a cluster (in this process: one batch)


@dataclass(frozen=True)
class _Sweep:
    """What the checks keep of a sweep's batch: the signals traces.npz records."""

    time: np.ndarray
    torque: np.ndarray
    position: np.ndarray
    damping: np.ndarray


def _sweep_chunk(spec_mapping: dict, stiffness: np.ndarray, fixed_damping: bool, workers: int):
    """One task of a sweep (here or on a cluster worker): the runs at ``stiffness``, measured."""
    spec = spec_from_mapping(spec_mapping)
    batch = simulate_batch(spec, stiffness, fixed_damping=fixed_damping, workers=workers)
    metrics = [force_metrics(batch.run(k)) for k in range(stiffness.size)]
    return metrics, _Sweep(batch.time, batch.torque, batch.position, batch.damping)


def lane_chunks(grid: np.ndarray, count: int) -> list[np.ndarray]:
    """``grid`` in at most ``count`` contiguous chunks of whole lane groups (the last one holds
    the remainder), so no chunk leaves a short group to the scalar step that a split made.

    Examples
    --------
    >>> [c.size for c in lane_chunks(np.arange(200), 8)], [c.size for c in lane_chunks(np.arange(41), 4)]
    ([24, 24, 24, 24, 24, 24, 24, 32], [8, 16, 8, 9])
    """
    return [grid[a:b] for a, b in group_ranges(grid.size, count, MAX_LANES) if b > a]


SPLIT_CHUNKS = 4  # chunks per process of a forked sweep, handed out as processes free up (runs differ in cost)
SWEEP_PROGRESS_RUNS = 1000  # a forked sweep of this many runs or more reports its progress


def _sweep_tables(spec: Spec, grid: np.ndarray, variants: Sequence[bool], progress=None) -> list[tuple]:
    """The sweep over ``grid`` of each variant (``fixed_damping`` flags), in order.

    Compiled and local, every variant's runs go to one pool of forked processes in chunks (the
    fuzzy law's first, the heaviest), so a cheap variant fills the cores the heavy one leaves;
    on a cluster each variant is chunked over the workers; otherwise each is one batch here.
    """
    executor, mapping = executor_for(spec.compute), spec_to_mapping(spec)
    processes = 1 if executor.remote else _local_processes(spec, grid.size)
    if processes > 1:
        # stiffest first: those runs cost the most (longer tails; measured up to 3x a soft chunk's
        # time), so the cheap soft chunks are the ones left to even out the processes' ends
        chunks = lane_chunks(grid, SPLIT_CHUNKS * processes)[::-1]
        single = _one_thread(spec)
        tasks = [(single, c, fixed, 1) for fixed in variants for c in chunks]
        sizes, total, reported = [c.size for _, c, _, _ in tasks], len(variants) * grid.size, [0.0]

        def done(count: int) -> None:  # a long sweep says how far it is, every tenth
            runs = sum(sizes[:count])
            if progress is not None and total >= SWEEP_PROGRESS_RUNS and (runs / total - reported[0] >= 0.1
                                                                       or runs == total):
                reported[0] = runs / total
                progress(f"sweep: {runs:,} of {total:,} runs on {processes} local processes")

        parts = _forked_map(processes, _sweep_chunk, tasks, done)
        return [_assembled(parts[k * len(chunks):(k + 1) * len(chunks)][::-1]) for k in range(len(variants))]
    if not executor.remote:
        return [_assembled(executor.map(_sweep_chunk, [(mapping, grid, fixed, _workers(spec, fixed))]))
                for fixed in variants]
    tables = []
    for fixed in variants:  # a worker runs one process (a daemonic worker cannot fork a pool)
        tasks = [(mapping, grid[a:a + SWEEP_CHUNK], fixed, 1) for a in range(0, grid.size, SWEEP_CHUNK)]

        def done(count: int, fixed=fixed, tasks=tasks) -> None:
            if progress is not None and len(tasks) > 1:
                runs = min(grid.size, count * SWEEP_CHUNK) if count < len(tasks) else grid.size
                progress(f"{'fixed-damping ' if fixed else ''}sweep: {runs:,} of {grid.size:,} runs "
                         f"on {executor.name}")

        tables.append(_assembled(executor.map(_sweep_chunk, tasks, done)))
    return tables


def _assembled(parts: list) -> tuple:
    """One sweep from its chunks' (metrics, _Sweep), in grid order."""
    metrics = [m for part, _ in parts for m in part]
    batch = _Sweep(parts[0][1].time, *(np.concatenate([getattr(s, name) for _, s in parts])
                                       for name in ("torque", "position", "damping")))
    table = {name: np.array([getattr(m, name) for m in metrics]) for name in SWEEP_METRICS}
    return batch, metrics, table, _horizon(metrics)


def _horizon(metrics) -> dict:
    """How far each run's goals reach: its future's status, the reasons where it is undefined."""
    statuses = [m.tail_status for m in metrics]
    reasons = {}
    for k, m in enumerate(metrics):
        if m.tail_reason:
            reasons.setdefault(m.tail_reason, []).append(k)
    return {"tail_status": statuses, "undefined": [{"reason": r, "runs": ks} for r, ks in reasons.items()],
            "meaning": "overshoot, peak, settling and steady state over the whole press: the simulated window "
                       "and the run's future in closed form (design.simulation.tail); IAE over the simulated press"}


def _undefined_reason(title: str, where: str, horizon: dict, index: int | None) -> str:
    for entry in horizon["undefined"]:
        if index is None or index in entry["runs"]:
            return f"{title} undefined at {where}: {entry['reason']}"
    return f"{title} undefined (no contact or never settles) at {where}"


def _goal_values(metrics, g) -> np.ndarray:
    """Each run's value of a goal (inf where undefined), by the requirements' rule."""
    return np.array([goal_value(m, g) for m in metrics])


def check_response_sweep(spec: Spec, grid: np.ndarray, progress=None) -> tuple[list[Check], dict]:
    """Nonlinear simulation of the scenario at every grid point, one check per goal.

    The checks judge the controller the spec describes (fuzzy B(k) when enabled); with fuzzy
    damping the fixed-damping loop (B = B_t) is simulated too and shown beside it as evidence.
    """
    tables = _sweep_tables(spec, grid, (False, True) if spec.fuzzy.enabled else (False,), progress)
    batch, metrics, table, horizon = tables[0]
    fixed_batch, fixed_metrics, _, _ = tables[1] if spec.fuzzy.enabled else (None, None, None, None)
    checks = []
    for g in GOALS:
        goal, title = g.name, g.title
        values = _goal_values(metrics, g)
        value, where = _worst(grid, values, largest=True)
        reason = ""
        if not math.isfinite(value):
            k = int(np.argmax(~np.isfinite(values)))
            reason = _undefined_reason(title, where, horizon, k)
            if goal == "settling_time" and math.isfinite(table["final_torque"][k]):
                error = table["final_torque"][k] - spec.scenario.desired_torque
                reason = (f"{title} undefined at {where}: the force never settles, its final value is "
                          f"{error:+.4g} N m from T_d, outside the ±{SETTLING_BAND:.0%} band")
        evidence = {"env_stiffness": grid, "values": values, "goal": goal,
                    "damping": "fuzzy" if spec.fuzzy.enabled else "fixed"}
        if g.whole_press:  # judged on the run's whole-press future (design.simulation.tail)
            evidence["horizon"] = horizon
            evidence["certified_time"] = table["certified_time"]
        if goal == "steady_state_error":
            evidence["final_torque"] = table["final_torque"]
            evidence["window_end_error"] = table["window_error"]
        if fixed_metrics is not None:
            evidence["fixed_damping_values"] = _goal_values(fixed_metrics, g)
        checks.append(_decide(
            spec, f"sweep_{goal}", f"Worst {title} over the stiffness grid (nonlinear simulation)",
            value, where, reason=reason, evidence=evidence,
        ))
    traces = {"time": batch.time, "torque": batch.torque, "position": batch.position, "damping": batch.damping,
              "metrics": table}
    if fixed_batch is not None:
        traces["torque_fixed"] = fixed_batch.torque
    return checks, traces


LMI_TITLE = ("Quadratic Lyapunov certificate for arbitrary B(k) in [B_min, B_max], at every stiffness of the "
             "LMI grid")


def _certify(spec: Spec, stiffness: np.ndarray, damping: np.ndarray):
    """CQLF over the given (K_e, B) points, in minimal balanced coordinates."""
    full = transition_matrices(spec, stiffness, damping)
    vertices, kept, scaling = minimal_coordinates(full)
    try:
        return common_lyapunov(list(vertices)), vertices, kept, scaling
    except SolverFailure as exc:  # an SDP that cannot be solved certifies nothing: a failure
        return exc, vertices, kept, scaling


def check_lmi(spec: Spec) -> Check:
    """Common quadratic Lyapunov functions over the damping range, one per stiffness (Clarabel; verify.lmi.common_lyapunov).

    The fuzzy law may move B(k) anywhere in [B_min, B_max] from one sample to the next; at each
    stiffness K_e of the LMI grid a single P must satisfy A(K_e, B)ᵀ P A(K_e, B) < ρ² P at every
    damping vertex. A(K_e, B) is not affine in B (B enters through the Tustin inverse), so the
    damping range is gridded (``verify.lmi_damping_points``) rather than represented by its two
    ends. The joint polytope, stiffness also switching arbitrarily, is attempted as well and
    reported in the evidence (``joint``): it is a stronger property that a contact task does not
    need (the surface does not change its stiffness every millisecond) and it is infeasible for
    wide ranges on the seed's axis.
    """
    v = spec.verify
    k_points = stiffness_grid(spec, v.lmi_stiffness_points)
    b_points = lmi_dampings(spec)
    start = time.perf_counter()
    points, worst = [], None
    for k in k_points:
        cert, vertices, kept, scaling = _certify(spec, np.full(b_points.size, k), b_points)
        ok = not isinstance(cert, SolverFailure) and cert.feasible
        rate = cert.decay_rate if ok else math.inf
        reason = "" if ok else (f"the SDP solver failed: {cert}" if isinstance(cert, SolverFailure) else cert.reason)
        entry = {"env_stiffness": float(k), "feasible": ok, "decay_rate": rate, "reason": reason,
                 "vertex_damping": b_points, "vertex_matrices": vertices,
                 "states": [LINEAR_STATES[i] for i in kept], "state_scaling": scaling}
        if ok:  # everything needed to re-verify this point with numpy from verdict.json alone
            entry.update({"P": cert.P, "margin": cert.margin})
        points.append(entry)
        if worst is None or rate > worst[0]["decay_rate"] or (not ok and worst[0]["feasible"]):
            worst = (entry, cert, vertices, kept, scaling)
    entry, cert, vertices, kept, scaling = worst
    K, Bm = np.meshgrid(k_points, b_points, indexing="ij")
    joint, _, _, _ = _certify(spec, K.ravel(), Bm.ravel())
    joint_ok = not isinstance(joint, SolverFailure) and joint.feasible
    evidence = cert.to_dict() if not isinstance(cert, SolverFailure) else {}
    evidence.update({
        "points": points, "worst_stiffness": entry["env_stiffness"], "vertex_damping": b_points,
        "vertex_matrices": vertices, "states": [LINEAR_STATES[i] for i in kept], "state_scaling": scaling,
        "coordinates": "x' = T^-1 x with T = diag(state_scaling); P is for x'",
        "joint": {"feasible": joint_ok, "decay_rate": joint.decay_rate if joint_ok else math.inf,
                  "reason": "" if joint_ok else (str(joint) if isinstance(joint, SolverFailure) else joint.reason)},
        "wall_time": time.perf_counter() - start,
    })
    failing = [p for p in points if not p["feasible"]]
    reason = ""
    if failing:
        reason = (f"no certificate at {len(failing)} of {len(points)} stiffness points, first at "
                  f"K_e = {failing[0]['env_stiffness']:.4g} N m/rad: {failing[0]['reason']}")
    return _decide(
        spec, "lmi_common_lyapunov", LMI_TITLE, entry["decay_rate"],
        f"K_e = {entry['env_stiffness']:.4g} N m/rad", evidence=evidence, require=not failing, reason=reason,
    )


RANGE_TITLE = ("Stability proved for every K_e in the range, every plant in the tolerance box and arbitrary B(k) "
               "in [B_min, B_max], and the required decay rate where the evidence's decay_share says: one "
               "quadratic Lyapunov function per cell of the box")
RANGE_TITLE_NOMINAL = ("Stability proved for every K_e in the range and arbitrary B(k) in [B_min, B_max], and the "
                       "required decay rate where the evidence's decay_share says: one quadratic Lyapunov function "
                       "per stiffness cell (nominal plant: verify.box_certificate = false or no tolerance box)")


def check_range_certificate(spec: Spec, progress=None) -> Check:
    """The LMI over the whole stiffness range and tolerance box, cell by cell
    (:mod:`fuzzimp.verify.range_certificate`).

    Each cell proves ρ(A) < exp(-verify.min_decay_rate T_s) (the decay requirement of
    ``exact_spectral_radius``, there judged at the grid's points; 1 - 1e-6 where it is looser) or,
    where no certificate at that rate exists and no matrix decays slower, stability alone
    (``decay_share`` is the share proved at the rate). The value is the share of the box (log K_e
    × the plant factors) no certified cell covers: 0 passes. A counterexample (a matrix of the loop
    with spectral radius at or above the required rate, or a damping cycle that grows as fast) is
    named in ``worst_case`` with its plant and fails the check. ``progress``: see
    :func:`~fuzzimp.verify.range_certificate.certify_range`.
    """
    cert = certify_range(spec, progress)
    ce = cert.counterexample
    if ce is not None:
        where = f"K_e = {ce['env_stiffness']:.6g} N m/rad" + (
            f", B = {ce['damping']:.6g}" if ce.get("damping") is not None else "") + "".join(
            f", {name} x {factor:.6g}" for name, factor in (ce.get("plant_scale") or {}).items())
    elif cert.failed:
        first = cert.failed[0]["stiffness"]
        where = f"K_e in [{first[0]:.6g}, {first[1]:.6g}] N m/rad"
    else:
        where = f"{len(cert.cells)} cells, degrees {cert.degree} in K_e" + "".join(
            f", {name}" for name, _, _ in cert.plant_box) + (
            f", through the sample's stages ({cert.substeps} RK4 substeps)" if cert.lifted else "") + (
            f"; the decay rate proved on {cert.decay_share:.4g} of it")
    title = RANGE_TITLE if cert.plant_box else RANGE_TITLE_NOMINAL
    return _decide(spec, RANGE_CHECK, title, cert.uncertified_share, where, evidence=cert.evidence(),
                   reason=cert.reason)


MONTE_CARLO_CHUNK = 64  # draws simulated at once: their traces are dropped once measured (10,000+ draws fit)
# What one draw holds for the whole check (tracemalloc, 20,000 draws: 1.4 kB while drawn, its
# PlantCase and parameter columns, 0.9 kB of kept metrics), rounded up
MONTE_CARLO_BYTES_PER_DRAW = 4096


def charge_draws(n: int) -> None:
    """``n`` Monte Carlo draws are within the run's ``memory_gib``; before any is drawn.

    Examples
    --------
    >>> charge_draws(64)
    >>> charge_draws(10**7)
    Traceback (most recent call last):
    ...
    fuzzimp.errors.CostLimitError: the Monte Carlo draws would hold 38.1 GiB (10,000,000 draws ...
    """
    charge_array("the Monte Carlo draws", (n,), MONTE_CARLO_BYTES_PER_DRAW,
                 sizes=f"{n:,} draws (verify.monte_carlo_samples)", item=f"{MONTE_CARLO_BYTES_PER_DRAW:,} bytes a draw",
                 advice="draw fewer (verify.monte_carlo_samples)")


def _monte_carlo_chunk(spec_mapping: dict, parameters: np.ndarray, law_parameters: np.ndarray, workers: int) -> list:
    """One task of the Monte Carlo (here or on a cluster worker): the spec rebuilt from its mapping
    (graphs come from the worker's own caches), the draws simulated with their tails, measured."""
    spec = spec_from_mapping(spec_mapping)
    batch = simulate_batch(spec, parameters=parameters, law_parameters=law_parameters, workers=workers)
    return [force_metrics(batch.run(k)) for k in range(parameters.shape[1])]


PROGRESS_STEP = 0.05  # a progress line each time another 5 % of the draws is done


def check_monte_carlo(spec: Spec, progress=None) -> Check:
    """Pass rate of every goal over random plant draws (seeded) and log-uniform K_e.

    The draws are simulated ``MONTE_CARLO_CHUNK`` at a time and only their metrics kept, so the
    memory does not grow with ``verify.monte_carlo_samples``; each run is computed exactly as in
    one batch (tested). ``progress(text)`` hears "N of M draws" as the chunks complete.
    """
    v = spec.verify
    n = v.monte_carlo_samples
    if n == 0:
        return _decide(spec, "monte_carlo", "Monte Carlo over plant uncertainty", math.nan,
                       require=False, reason="monte_carlo_samples = 0: not run")
    # The one distribution of plant draws (design.requirements.plant_draws), as the design's search.
    charge_draws(n)
    draws = plant_draws(spec, np.random.default_rng(v.seed), n)
    P, Q = case_columns(spec, draws)
    executor = executor_for(spec.compute)
    processes = 1 if executor.remote else _local_processes(spec, n)
    chunk = min(MONTE_CARLO_CHUNK, -(-n // processes))  # every process busy on a small Monte Carlo too
    starts = range(0, n, chunk)
    sizes = [min(chunk, n - a) for a in starts]
    reported, started = [0.0], time.perf_counter()

    def chunk_done(tasks: int) -> None:
        done = sum(sizes[:tasks]) if tasks < len(sizes) else n  # draws, counting finished chunks as the first ones
        if progress is not None and n > MONTE_CARLO_CHUNK and (done / n - reported[0] >= PROGRESS_STEP or done == n):
            reported[0] = done / n
            left = (time.perf_counter() - started) * (n - done) / done
            where = f" on {executor.name}" if executor.remote else ""
            progress(f"Monte Carlo: {done:,} of {n:,} draws{where}" + (f", about {left:.0f} s left" if left >= 1 else ""))

    if processes > 1:  # compiled, here: the chunks over forked processes, one thread each
        single = _one_thread(spec)
        chunks = _forked_map(processes, _monte_carlo_chunk,
                             [(single, P[:, a:a + chunk], Q[:, a:a + chunk], 1) for a in starts], chunk_done)
    else:
        workers = 1 if executor.remote else _workers(spec)  # a daemonic worker cannot fork a pool
        mapping = spec_to_mapping(spec)
        chunks = executor.map(_monte_carlo_chunk,
                              [(mapping, P[:, a:a + chunk], Q[:, a:a + chunk], workers) for a in starts], chunk_done)
    metrics = [m for chunk in chunks for m in chunk]
    horizon = _horizon(metrics)
    rates, values = {}, {}
    for g in GOALS:
        vals = _goal_values(metrics, g)
        rates[g.name] = float(np.mean(vals <= g.limit(spec.goals)))
        values[g.name] = vals
    worst_goal = min(rates, key=rates.get)
    worst = (f"goal {worst_goal}: {round((1 - rates[worst_goal]) * n)} of {n} draws fail" if rates[worst_goal] < 1.0
             else f"every goal met on all {n} draws")
    return _decide(
        spec, "monte_carlo", f"Lowest goal pass rate over {n} plant/stiffness draws (seed {v.seed})",
        rates[worst_goal], worst,
        evidence={"pass_rates": rates, "values": values, "seed": v.seed, "samples": n, "horizon": horizon,
                  "parameters": {name: P[PARAMETERS[name]] for name in
                                 ("motor_inertia", "motor_damping", "torque_constant", "resistance",
                                  "inductance", "env_stiffness")}
                  | {field: Q[LAW_TOLERANCES[field]] for field in free_law_fields(spec)}},
    )


# log-spaced stiffnesses (both ends included) whose box vertices seed the search: with 9 the search
# meets every corner at 10 other stiffnesses on the seed's spec (tests/verify/test_search.py), with
# the ends alone it missed one by 12 % (settling 1.540 s against 1.718 s); each is 2^5 runs per verify
SEARCH_CORNER_STIFFNESSES = 9


def corner_stiffnesses(spec: Spec) -> list[float]:
    """The stiffnesses at which every vertex of the tolerance box is ranked as a search start:
    :data:`SEARCH_CORNER_STIFFNESSES` log-spaced over the range, its ends included."""
    lo, hi = (float(v) for v in spec.environment.stiffness_range)
    return [lo] if hi <= lo else [float(k) for k in np.geomspace(lo, hi, SEARCH_CORNER_STIFFNESSES)]


def search_corners(spec: Spec) -> list[PlantCase]:
    """Every vertex of the tolerance box at each of :func:`corner_stiffnesses` (empty without
    tolerances). The worst plant of these axes usually sits at a vertex, but not always at a range
    end: a design's goal tightened to just above its searched worst was missed at a vertex at an
    interior stiffness while the starts were the ends' vertices (issue 35). The design judges the
    ends' vertices (measured: a front point's design held a 10.3 % overshoot at K_e = 100 on a
    corner, which a search started from the grid and the draws alone ended at 7.5 %)."""
    return tolerance_vertices(spec, corner_stiffnesses(spec), "corner")


def _vertex_ranking(spec: Spec, corners: list[PlantCase]) -> dict[str, list[PlantCase]]:
    """Each goal's ``corners`` (:func:`search_corners`), worst first (one simulation batch)."""
    from fuzzimp.design.optimisation.objective import evaluate_cases

    results = evaluate_cases(spec, corners)
    return {g.name: [r.case for r in sorted(results, key=lambda r: -r.goal(g.name).value)] for g in GOALS}


def _search_starts(spec: Spec, g, sweep: Check, monte: Check, by_vertex: Sequence[PlantCase] = ()) -> list[PlantCase]:
    """A goal's search starts: its worst grid points, worst Monte Carlo draws and worst vertices
    at :func:`corner_stiffnesses`, in turn, distinct."""
    n = spec.verify.search_starts
    grid = np.asarray(sweep.evidence["env_stiffness"], float)
    values = np.asarray(sweep.evidence["values"], float)
    by_grid = [PlantCase(float(grid[k]), (), "grid") for k in np.argsort(-values, kind="stable")]
    by_draw: list[PlantCase] = []
    draw_values = (monte.evidence or {}).get("values", {}).get(g.name)
    if draw_values is not None and spec.verify.monte_carlo_samples:
        draws = plant_draws(spec, np.random.default_rng(spec.verify.seed), spec.verify.monte_carlo_samples)
        by_draw = [draws[k] for k in np.argsort(-np.asarray(draw_values, float), kind="stable")]
    return starts_in_turn([by_grid, by_draw, list(by_vertex)], n)


SEARCH_TITLE = "Worst {title} found by gradient search over the stiffness range and the plant tolerance box"


def check_worst_case_search(spec: Spec, sweep: Sequence[Check], monte: Check, progress=None) -> list[Check]:
    """Each goal maximised over K_e and the tolerance box from its worst grid points, draws and
    vertices at log-spaced stiffnesses across the range (:mod:`fuzzimp.design.optimisation.adversarial`); every point
    found judged by simulation with its whole-press tail."""
    if spec.verify.search_starts == 0:
        return [_decide(spec, f"search_{g.name}", SEARCH_TITLE.format(title=g.title), math.nan, require=False,
                        reason="verify.search_starts = 0: not run") for g in GOALS]
    by_name = {c.name: c for c in sweep}
    corners = search_corners(spec)
    vertices = _vertex_ranking(spec, corners)
    starts = {g.name: _search_starts(spec, g, by_name[f"sweep_{g.name}"], monte, vertices[g.name]) for g in GOALS}
    t0 = time.perf_counter()
    results = worst_case_search(spec, starts, progress)
    elapsed = time.perf_counter() - t0
    box = SearchBox.of(spec)
    checks = []
    for g in GOALS:
        r = results[g.name]
        grid_worst = float(by_name[f"sweep_{g.name}"].value)
        ratio = r.value / grid_worst if grid_worst != 0.0 and math.isfinite(grid_worst) else math.nan
        evidence = {**r.to_dict(), "grid_worst": grid_worst, "ratio_to_grid_worst": ratio,
                    "starts_by_kind": dict(Counter(case.origin for case in starts[g.name])),
                    "corners_ranked": {"stiffnesses": corner_stiffnesses(spec), "vertices": len(corners)},
                    "box": {"env_stiffness": list(box.k_range),
                            **{f: [1.0 - t, 1.0 + t] for f, t in zip(box.fields, box.tolerances)}},
                    "wall_time": elapsed,
                    "proves": "nothing over the box: a violation found is a counterexample; a pass means none "
                              "was found from these starts (docs/verify.md)"}
        reason = ""
        if not math.isfinite(r.value):
            reason = f"{g.title} undefined at {r.worst.label} (no contact or never settles there)"
        checks.append(_decide(spec, f"search_{g.name}", SEARCH_TITLE.format(title=g.title), r.value,
                              r.worst.label, reason=reason, evidence=evidence))
    return checks


def check_inner_margins(spec: Spec) -> tuple[list[Check], dict]:
    """Gain and phase margins of the inner position loop, free and in contact.

    The loop is the graph's own linearisation (:func:`fuzzimp.design.model.linear.inner_loop`:
    the RK4 plant step and the controller step the simulation and the generated C run).
    """
    margins = inner_margins(spec)
    g_case, gm = margins.worst_gain
    p_case, pm = margins.worst_phase
    checks = [
        _decide(spec, "inner_gain_margin", "Inner-loop gain margin (discrete PID × sampled plant, from the graph)",
                gm, g_case, evidence={"gain_margin_db": margins.gain_margin_db, "bode": margins.bode,
                                      "contact": margins.contact}),
        _decide(spec, "inner_phase_margin", "Inner-loop phase margin (discrete PID × sampled plant, from the graph)",
                pm, p_case, evidence={"phase_margin_deg": margins.phase_margin_deg, "contact": margins.contact}),
    ]
    return checks, {"gain_margin_db": margins.gain_margin_db, "phase_margin_deg": margins.phase_margin_deg}


# A design verified with other values of these is still the same design: they say over which
# ranges it is verified (stiffness, tolerance box) and how the tools search (verify, design).
DESIGN_ALLOWED_DIFFERENCES = ("environment.stiffness_range", "uncertainty.", "verify.", "design.", "compute.")


def _law(spec: Spec) -> str:
    f = spec.fuzzy
    if not f.enabled:
        return "fixed damping"
    text = f"fuzzy damping ({f.controller}, {f.operators} operators"
    if f.controller == "table":
        text += f", {f.levels} levels, {f.stages} stage(s), companding {f.companding:g}"
    return text + ")"


def _goal_difference_allowed(key: str, design_spec: Spec, spec: Spec) -> bool:
    """A ``[goals]`` difference that leaves the design the verified spec's: an objective weight
    (it only steers the optimiser), or a limit the design was found under that is no looser than
    the verified one (a point of a trade-off front, ``fimp design --pareto``, met a tighter ε)."""
    section, _, name = key.partition(".")
    if section != "goals":
        return False
    if name in {g.weight for g in GOALS}:
        return True
    return name in {g.name for g in GOALS} and getattr(design_spec.goals, name) <= getattr(spec.goals, name)


def _spec_differences(mine: dict, theirs: dict) -> list[str]:
    out = []
    for section in sorted(set(mine) | set(theirs)):
        a, b = mine.get(section, {}), theirs.get(section, {})
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                out.append(f"{section}.{key}")
    return out


def check_design_record(spec: Spec, record: dict) -> Check:
    """The design being verified is one the optimiser declared feasible, and it is this spec's.

    Fails for a ``design.infeasible.json`` (the optimiser could not meet a goal: the verdict
    must not sign such a design off even if the sampled checks here happen to pass); when a
    design parameter differs from the verified spec's value (the verdict would be about other
    numbers); when the design's damping law (fixed or fuzzy, its operators and controller)
    is not the verified spec's; and when the spec the design was found for differs from the
    verified one in anything but :data:`DESIGN_ALLOWED_DIFFERENCES` (the stiffness range and
    tolerance box it is verified over, and the verification's and optimiser's settings), the
    goals' objective weights, and goal limits no looser than the verified ones (a point of a
    trade-off front was designed under a tighter ε). The
    value counts the problems; the reason names each.
    """
    from fuzzimp.design.optimisation.space import design_values
    from fuzzimp.design.spec import spec_from_mapping, spec_hash, spec_to_mapping

    params = dict(record.get("parameters") or {})
    mismatched = {}
    for name, value in params.items():
        try:
            mine = float(design_values(spec, [name])[0])
        except (AttributeError, IndexError, ValueError):  # a name this spec does not carry
            mine = math.nan
        if not math.isclose(float(value), mine, rel_tol=1e-12, abs_tol=0.0):
            mismatched[name] = {"design": float(value), "spec": mine}
    violated = list(record.get("violated") or [])
    feasible = bool(record.get("feasible"))
    problems = []
    if mismatched:
        problems.append("design parameters differ from the verified spec: " + ", ".join(sorted(mismatched)))
    if not feasible:
        problems.append("the optimiser reported the design infeasible: " + (", ".join(violated) or "no goal named"))
    differences, law = [], ""
    try:
        design_spec = spec_from_mapping(record.get("spec"))
    except (SpecError, TypeError, ValueError, AttributeError) as exc:
        problems.append(f"the design record's spec cannot be read ({exc}); re-run `fimp design`")
    else:
        law = _law(design_spec)
        if law != _law(spec):
            problems.append(f"the design is for {law}, the verified spec has {_law(spec)}")
        differences = _spec_differences(spec_to_mapping(design_spec), spec_to_mapping(spec))
        forbidden = [d for d in differences if not d.startswith(DESIGN_ALLOWED_DIFFERENCES)
                     and not _goal_difference_allowed(d, design_spec, spec)]
        if forbidden:
            problems.append("the verified spec differs from the design's in " + ", ".join(forbidden))
        if eq22_required(design_spec) and not eq22_required(spec):  # never a verify-time switch
            problems.append(f"the design was made with design.stability = \"{design_spec.design.stability}\"; "
                            "verifying it with \"exact\" would drop eq. 22 from its checks (design it with "
                            "\"exact\", which also certifies it)")
    solver = record.get("solver") or {}
    evidence = {"feasible": feasible, "violated": violated, "objective": record.get("objective"),
                "solver_status": solver.get("status"), "rounds": solver.get("rounds"),
                "design_spec_hash": record.get("design_spec_hash"), "verified_spec_hash": spec_hash(spec),
                "design_spec_hash_matches": record.get("design_spec_hash") == spec_hash(spec),
                "design_law": law, "verified_law": _law(spec), "spec_differences": differences,
                "allowed_differences": list(DESIGN_ALLOWED_DIFFERENCES),
                "parameters": params, "mismatched": mismatched, "problems": problems}
    return _decide(spec, "design_feasible", "Design met its goals in the optimiser and is the verified one",
                   float(len(problems)), worst_case="; ".join(problems), evidence=evidence,
                   reason="; ".join(problems))
