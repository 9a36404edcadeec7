"""The verification checks that simulate the loop or certify it point by point, and the one
place every check is imported from. Each returns :class:`verify.verdict.Check` objects with evidence.

Here: the nonlinear response sweep (:func:`check_response_sweep`), the Monte Carlo
(:func:`check_monte_carlo`), the worst-case search (:func:`check_worst_case_search`), the LMI at
the grid's stiffnesses (:func:`check_lmi`), and how their runs are split over processes and a
cluster. Beside it, each re-exported here: :mod:`fuzzimp.verify.stability_checks` (eq. (22), the
exact spectral radius, the stiffness margin, the range certificate, the inner-loop margins),
:mod:`fuzzimp.verify.design_record` (the design record is the verified spec's) and
:mod:`fuzzimp.verify.decision` (a check decided against its requirement).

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

from fuzzimp.design.model.linear import minimal_coordinates, transition_matrices
from fuzzimp.design.model.loop import PARAMETERS, spec_state_names
from fuzzimp.design.optimisation.adversarial import SearchBox, starts_in_turn, worst_case_search
from fuzzimp.design.requirements import (
    GOALS,
    LAW_TOLERANCES,
    PlantCase,
    case_columns,
    free_law_fields,
    goal_value,
    lmi_dampings,
    plant_draws,
    stiffness_grid,
    tolerance_vertices,
)
from fuzzimp.design.simulation.lanes import MAX_LANES
from fuzzimp.design.simulation.metrics import SETTLING_BAND, force_metrics
from fuzzimp.design.simulation.native import batch_threads, compiles, group_ranges
from fuzzimp.design.simulation.simulate import simulate_batch
from fuzzimp.design.spec import Spec, spec_from_mapping, spec_to_mapping
from fuzzimp.errors import SolverFailure
from fuzzimp.executor import ForkExecutor, can_fork, executor_for, usable_cores
from fuzzimp.limits import charge_array, count_spent, spent
from fuzzimp.verify.decision import decide, worst_on_grid
from fuzzimp.verify.design_record import check_design_record
from fuzzimp.verify.lmi import common_lyapunov
from fuzzimp.verify.stability_checks import (
    check_eq22,
    check_exact_stability,
    check_inner_margins,
    check_range_certificate,
    check_stiffness_margin,
)
from fuzzimp.verify.verdict import Check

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
        value, where = worst_on_grid(grid, values, largest=True)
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
        checks.append(decide(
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
    names = [name for name in spec_state_names(spec) if name != "engaged"]
    for k in k_points:
        cert, vertices, kept, scaling = _certify(spec, np.full(b_points.size, k), b_points)
        ok = not isinstance(cert, SolverFailure) and cert.feasible
        rate = cert.decay_rate if ok else math.inf
        reason = "" if ok else (f"the SDP solver failed: {cert}" if isinstance(cert, SolverFailure) else cert.reason)
        entry = {"env_stiffness": float(k), "feasible": ok, "decay_rate": rate, "reason": reason,
                 "vertex_damping": b_points, "vertex_matrices": vertices,
                 "states": [names[i] for i in kept], "state_scaling": scaling}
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
        "vertex_matrices": vertices, "states": [names[i] for i in kept], "state_scaling": scaling,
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
    return decide(
        spec, "lmi_common_lyapunov", LMI_TITLE, entry["decay_rate"],
        f"K_e = {entry['env_stiffness']:.4g} N m/rad", evidence=evidence, require=not failing, reason=reason,
    )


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
        return decide(spec, "monte_carlo", "Monte Carlo over plant uncertainty", math.nan,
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
    return decide(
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


class _Judged:
    """Runs measured for the search, by their exact parameter columns: the box's vertices ranked,
    then the search's start and end points (a corner start is not simulated twice). Each batch
    simulated as the Monte Carlo's, over the processes the spec allows (:func:`_local_processes`)."""

    def __init__(self, spec: Spec) -> None:
        self.spec = spec
        self.known: dict[bytes, object] = {}
        self.simulated = 0
        self.wall_time = 0.0

    def __call__(self, cases: Sequence[PlantCase]) -> list:
        if not cases:  # no tolerances: no vertices
            return []
        t0 = time.perf_counter()
        P, Q = case_columns(self.spec, cases)
        keys = [P[:, k].tobytes() + Q[:, k].tobytes() for k in range(len(cases))]
        fresh = [k for k, key in enumerate(keys) if key not in self.known]
        if fresh:
            for key, metrics in zip([keys[k] for k in fresh], _measure(self.spec, P[:, fresh], Q[:, fresh])):
                self.known[key] = metrics
            self.simulated += len(fresh)
        self.wall_time += time.perf_counter() - t0
        return [self.known[key] for key in keys]


def _measure(spec: Spec, P: np.ndarray, Q: np.ndarray) -> list:
    """Each column simulated with its whole-press tail and measured: in forked processes when the
    spec allows several cores here (the tails and metrics are Python, a core each), else one batch."""
    n = P.shape[1]
    processes = 1 if executor_for(spec.compute).remote else _local_processes(spec, n)
    if processes == 1:
        return _monte_carlo_chunk(spec_to_mapping(spec), P, Q, 1)
    chunk = -(-n // processes)
    single = _one_thread(spec)
    parts = _forked_map(processes, _monte_carlo_chunk,
                        [(single, P[:, a:a + chunk], Q[:, a:a + chunk], 1) for a in range(0, n, chunk)])
    return [m for part in parts for m in part]


def _vertex_ranking(spec: Spec, corners: list[PlantCase], judged: _Judged | None = None) -> dict[str, list[PlantCase]]:
    """Each goal's ``corners`` (:func:`search_corners`), worst first (stable: ties in their order)."""
    metrics = (judged or _Judged(spec))(corners)
    return {g.name: [corners[k] for k in sorted(range(len(corners)), key=lambda k: -goal_value(metrics[k], g))]
            for g in GOALS}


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
        return [decide(spec, f"search_{g.name}", SEARCH_TITLE.format(title=g.title), math.nan, require=False,
                       reason="verify.search_starts = 0: not run") for g in GOALS]
    by_name = {c.name: c for c in sweep}
    t0 = time.perf_counter()
    corners = search_corners(spec)
    judged = _Judged(spec)
    vertices = _vertex_ranking(spec, corners, judged)
    ranking = {"runs": judged.simulated, "wall_time": judged.wall_time}
    starts = {g.name: _search_starts(spec, g, by_name[f"sweep_{g.name}"], monte, vertices[g.name]) for g in GOALS}
    t1 = time.perf_counter()
    results = worst_case_search(spec, starts, progress, judge=judged)
    elapsed = time.perf_counter() - t1
    total = time.perf_counter() - t0
    box = SearchBox.of(spec)
    checks = []
    for g in GOALS:
        r = results[g.name]
        grid_worst = float(by_name[f"sweep_{g.name}"].value)
        ratio = r.value / grid_worst if grid_worst != 0.0 and math.isfinite(grid_worst) else math.nan
        evidence = {**r.to_dict(), "grid_worst": grid_worst, "ratio_to_grid_worst": ratio,
                    "starts_by_kind": dict(Counter(case.origin for case in starts[g.name])),
                    "corners_ranked": {"stiffnesses": corner_stiffnesses(spec), "vertices": len(corners),
                                       "simulated": ranking["runs"], "wall_time": ranking["wall_time"]},
                    "search_cost": r.cost | {"judged_runs_simulated": judged.simulated - ranking["runs"],
                                             "ranking_and_search_wall_time": total},
                    "box": {"env_stiffness": list(box.k_range),
                            **{f: [1.0 - t, 1.0 + t] for f, t in zip(box.fields, box.tolerances)}},
                    "wall_time": elapsed,
                    "proves": "nothing over the box: a violation found is a counterexample; a pass means none "
                              "was found from these starts (docs/verify.md)"}
        reason = ""
        if not math.isfinite(r.value):
            reason = f"{g.title} undefined at {r.worst.label} (no contact or never settles there)"
        checks.append(decide(spec, f"search_{g.name}", SEARCH_TITLE.format(title=g.title), r.value,
                             r.worst.label, reason=reason, evidence=evidence))
    return checks


