"""Closed-loop simulation: the :func:`design.model.loop.closed_loop_step` graph rolled over time.

The per-sample step is rolled with ``Function.mapaccum`` (one compact graph, evaluated in a
loop by CasADi's virtual machine); a batch evaluates that rollout once per parameter column.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fuzzimp.limits import charge, require_samples
from fuzzimp.design.model.loop import (
    DampingLaw,
    FIXED_DAMPING,
    LoopStructure,
    OUTPUTS,
    OUTPUT_NAMES,
    PARAMETERS,
    REFERENCE_NAMES,
    STATES,
    STATE_NAMES,
    closed_loop_step,
    loop_parameters,
    loop_structure,
)
from fuzzimp.design.model.damping import fuzzy_damping_law, law_parameters_for
from fuzzimp.design.model.reference import Reference, reference
from fuzzimp.design.simulation.native import batch_threads, native_rollout
from fuzzimp.design.spec import Spec
from fuzzimp.design.simulation.tail import (
    WITNESS_EXTENSION_LIMIT,
    WITNESS_TIME,
    WITNESS_TOLERANCE,
    Tail,
    invalid_tail,
    whole_press_tail,
)

__all__ = ["TimeResponse", "simulate", "simulate_batch", "initial_state", "rollout_function", "run_rollout",
           "rollout_with_state", "tail_applicability",
           "ROLLOUT_BLOCK"]


@dataclass(frozen=True, slots=True, repr=False)
class TimeResponse:
    """Sampled closed-loop signals. Arrays are (N,) for one run or (n_runs, N) for a batch.

    Its repr and notebook table summarise it (runs, samples, sample time, stiffness, damping
    law, tails) without the arrays, and how to get the metrics and the plot.

    Attributes
    ----------
    time : (N,) [s]
    position, speed, current : θ [rad], ω [rad/s], i [A]
    torque : true contact torque T_L [N m]
    measured_torque : force-sensor output [N m]
    command : applied PWM command U_c [command units]
    damping : admittance damping B(k) [N m s/rad]
    correction : admittance output Δθ_f [rad] (or Δθ̇_f [rad/s] for the speed flow)
    commanded : inner-loop set point θ_c [rad] (or ω_c [rad/s])
    force_error : admittance input [N m]
    engaged, in_contact : contact latch and θ > θ_e flags (0/1)
    reference : the scenario's reference signals
    env_stiffness : K_e of each run [N m/rad]
    tails : the future of each run after the window (:class:`design.simulation.tail.Tail`), one per run;
        empty when simulated with ``tails=False``
    """

    time: np.ndarray
    position: np.ndarray
    speed: np.ndarray
    current: np.ndarray
    torque: np.ndarray
    measured_torque: np.ndarray
    command: np.ndarray
    damping: np.ndarray
    correction: np.ndarray
    commanded: np.ndarray
    force_error: np.ndarray
    engaged: np.ndarray
    in_contact: np.ndarray
    reference: Reference
    env_stiffness: np.ndarray
    tails: tuple[Tail, ...] = ()

    def run(self, index: int) -> "TimeResponse":
        """One run of a batch as an unbatched response."""
        fields = {name: getattr(self, name)[index] for name in OUTPUT_NAMES}
        return dataclasses.replace(self, env_stiffness=np.atleast_1d(self.env_stiffness)[index:index + 1],
                                   tails=self.tails[index:index + 1], **fields)

    def summary(self) -> tuple[tuple[str, str], ...]:
        """What the response holds, as (label, text) pairs: no array, nothing computed but ranges.

        Examples
        --------
        >>> from fuzzimp.specs import load_spec
        >>> dict(simulate(load_spec(None, ["scenario.duration=5"])).summary())["samples"]
        '5000 at T_s = 0.001 s, t = 0 to 4.999 s'
        """
        time, stiffness, damping = self.time, np.atleast_1d(self.env_stiffness), np.atleast_2d(self.damping)
        sample_time = f"T_s = {time[1] - time[0]:.6g} s, " if time.size > 1 else ""
        statuses = [tail.status or "invalid" for tail in self.tails]
        counted = (f"{statuses.count(s)} {s}" if len(statuses) > 1 else s for s in dict.fromkeys(statuses))
        tails = ", ".join(counted) or "none (simulated with tails=False)"
        constant = bool(np.all(np.ptp(damping, axis=1) == 0.0)) if damping.size else True
        law = ("fixed B = " if constant else "B(k) varying within ") + _span(damping, "N m s/rad")
        batch = " (of response.run(k))" if self.torque.ndim > 1 else ""
        return (("runs", str(damping.shape[0])),
                ("samples", f"{time.size} at {sample_time}t = {_span(time, 's', ' to ')}"),
                ("K_e", _span(stiffness, "N m/rad")), ("damping law", law), ("whole-press tails", tails),
                ("metrics", "fuzzimp.force_metrics(response)" + batch),
                ("plot", "fuzzimp.plot_response(response)"))

    def __repr__(self) -> str:
        return "TimeResponse(" + "; ".join(f"{label}: {text}" for label, text in self.summary()) + ")"

    def _repr_html_(self) -> str:
        from fuzzimp.design.display import table_html

        # the metrics are fuzzimp.force_metrics's (fuzzimp.simulate's Simulation shows them): the
        # signals do not compute their own judge (metrics.py imports this module, not the reverse)
        return table_html(self.summary(), caption="TimeResponse")


def _span(values: np.ndarray, unit: str, between: str = "–") -> str:
    """``"10 N m/rad"`` for one value, ``"1–100 N m/rad"`` for a range (finite values)."""
    low, high = float(np.nanmin(values)), float(np.nanmax(values))
    return f"{low:.6g} {unit}" if low == high else f"{low:.6g}{between}{high:.6g} {unit}"


def initial_state(ref: Reference, n_runs: int = 1, structure: LoopStructure | None = None) -> np.ndarray:
    """Initial state (rest at the start position, controller memory and delay lines cleared),
    (n_x, n_runs): the states of ``structure`` (:data:`STATE_NAMES` if none is given)."""
    x0 = np.zeros((len(STATE_NAMES if structure is None else structure.state_names), n_runs))
    x0[STATES["position"]] = ref.start_position
    x0[STATES["engaged"]] = 1.0 if ref.start_engaged else 0.0
    return x0


ROLLOUT_BLOCK = 10  # samples inlined per mapaccum iteration (measured ~2x faster than 1)


@functools.lru_cache(maxsize=32)
def rollout_function(structure: LoopStructure, n_blocks: int) -> ca.Function:
    """``rollout(z0, R) -> (z_final, Y)`` over ``n_blocks * ROLLOUT_BLOCK`` samples.

    ``z0 = [x0; p; q]`` carries the constant parameters along with the state, so mapaccum
    neither repeats nor slices them per sample; ROLLOUT_BLOCK samples are inlined into one SX
    block to amortise the per-iteration overhead of the virtual machine. ``R`` is
    (4, n_blocks * ROLLOUT_BLOCK) and ``Y`` is (n_outputs, n_blocks * ROLLOUT_BLOCK).
    """
    step = closed_loop_step(structure)
    nx, nr, n_p, nq = (step.size1_in(k) for k in range(4))
    x = ca.SX.sym("x", nx)
    p = ca.SX.sym("p", n_p)
    q = ca.SX.sym("q", nq)
    R = ca.SX.sym("R", nr, ROLLOUT_BLOCK)
    state, outputs = x, []
    for j in range(ROLLOUT_BLOCK):
        state, y = step(state, R[:, j], p, q)
        outputs.append(y)
    z = ca.vertcat(x, p, q)
    block = ca.Function("block", [z, R], [ca.vertcat(state, p, q), ca.horzcat(*outputs)], ["z", "R"], ["z_next", "Y"])
    return block.mapaccum("rollout", n_blocks, [0], [0])


def _padded(signals: np.ndarray) -> np.ndarray:
    """The reference extended to whole rollout blocks by holding its last column."""
    pad = -signals.shape[1] % ROLLOUT_BLOCK
    return np.hstack([signals, np.repeat(signals[:, -1:], pad, axis=1)]) if pad else signals


def rollout_with_state(structure: LoopStructure, x0: np.ndarray, signals: np.ndarray, p: np.ndarray,
                       q: np.ndarray, *, backend: str = "vm") -> tuple[np.ndarray, np.ndarray]:
    """Evaluate the rollout for one parameter column, padded to whole blocks with the last reference.

    Returns Y as (n_outputs, N + pad) and the state after the last padded sample, (n_x,).
    ``backend`` (``compute.backend``) picks the compiled loop (:mod:`design.simulation.native`)
    or CasADi's VM; both give the same numbers.
    """
    signals = _padded(signals)
    native = native_rollout(structure, backend)
    if native is not None:
        Y, z_end = native(np.concatenate([x0, p, q])[:, None], signals)
        return Y[:, 0, :], z_end[: x0.size, 0]
    n_blocks = signals.shape[1] // ROLLOUT_BLOCK
    roll = rollout_function(structure, n_blocks)
    z, Y = roll(np.concatenate([x0, p, q]), signals)
    return Y.full(), np.asarray(z.full(), float)[: x0.size, -1]  # mapaccum returns z after every block


def run_rollout(structure: LoopStructure, x0: np.ndarray, signals: np.ndarray, p: np.ndarray,
                q: np.ndarray) -> np.ndarray:
    """Evaluate the rollout for one parameter column; returns Y as (n_outputs, N)."""
    return rollout_with_state(structure, x0, signals, p, q)[0][:, : signals.shape[1]]


def _as_response(ref: Reference, Y: np.ndarray, n_runs: int, stiffness: np.ndarray, batched: bool,
                 tails: tuple[Tail, ...] = ()) -> TimeResponse:
    n_steps = ref.time.size
    Y = np.asarray(Y).reshape(len(OUTPUT_NAMES), n_runs, n_steps)
    data = {name: (Y[k] if batched else Y[k, 0]) for k, name in enumerate(OUTPUT_NAMES)}
    return TimeResponse(time=ref.time, reference=ref, env_stiffness=stiffness, tails=tuple(tails), **data)


_TORQUE = OUTPUTS["torque"]


def tail_applicability(ref: Reference, sample_time: float) -> str:
    """"" when the runs of ``ref`` have a whole-press tail to model, else why not.

    The press must run to the end of the window (a retract ends it: the press is finite and is
    judged over the window) and the references must be constant at the end (the loop is then
    time-invariant from there on).
    """
    if ref.press_end < ref.time[-1] + 0.5 * sample_time:
        return f"finite press: it ends at t = {ref.press_end:g} s, inside the window"
    if ref.signals.shape[1] < 2 or not np.array_equal(ref.signals[:, -1], ref.signals[:, -2]):
        moving = [name for name, a, b in zip(REFERENCE_NAMES, ref.signals[:, -1], ref.signals[:, -2]) if a != b]
        return (f"the reference ({', '.join(moving) or 'window too short'}) still moves at the end of the window: "
                "the loop is not time-invariant there, so its future is not modelled")
    return ""


def _run_tails(structure: LoopStructure, Y_all: np.ndarray, x_end: np.ndarray, signals: np.ndarray,
               parameters: np.ndarray, q: np.ndarray, backend: str = "vm") -> list[Tail]:
    """The whole-press tail of every run from its padded rollout (``Y_all`` (n_out, runs, N + pad),
    ``x_end`` (n_x, runs)).

    A linearised future is checked against the nonlinear loop itself, continued with the
    reference held; while they disagree (second-order terms still large) the simulation goes on.
    The runs still being checked are continued together, one compiled call a continuation (their
    lanes step at once; each run's numbers are what it alone would give), or one by one on the VM.
    """
    h = structure.sample_time
    n_steps = signals.shape[1]
    r_end = signals[:, -1]
    start = Y_all.shape[2] * h
    padded = np.arange(n_steps, Y_all.shape[2]) * h
    tails: list[Tail] = []
    for k in range(parameters.shape[1]):
        tail = whole_press_tail(structure, x_end[:, k], r_end, parameters[:, k], q[:, k], start)
        if tail.valid:
            tail = tail.advanced(x_end[:, k], start, padded, Y_all[_TORQUE, k, n_steps:])
        tails.append(tail)
    witness = max(1, int(round(WITNESS_TIME / h)))
    tolerance = WITNESS_TOLERANCE * max(abs(float(r_end[3])), 1e-12)
    chunk = np.repeat(r_end[:, None], witness, axis=1)
    pending = [k for k, tail in enumerate(tails) if tail.valid and tail.status != "exact"]
    states = {k: x_end[:, k] for k in pending}
    time = start
    while pending:
        Yw, x_w = _roll_runs(structure, np.column_stack([states[k] for k in pending]), chunk,
                             parameters[:, pending], q[:, pending], backend)
        times = time + np.arange(Yw.shape[2]) * h
        time += Yw.shape[2] * h
        still = []
        for j, k in enumerate(pending):
            error = float(np.max(np.abs(Yw[_TORQUE, j] - tails[k].predict(Yw.shape[2])[:, 0])))
            tails[k] = tails[k].advanced(x_w[:, j], time, times, Yw[_TORQUE, j], witness_error=error)
            if error <= tolerance:
                continue
            if time - start >= WITNESS_EXTENSION_LIMIT:
                tails[k] = invalid_tail(f"the linearised tail still differs from the nonlinear loop by {error:.3g} "
                                        f"N m (> {tolerance:.3g}) after continuing it {time - start:.3g} s past "
                                        "the window")
                continue
            states[k] = x_w[:, j]
            still.append(k)
        pending = still
    return tails


def _law(spec: Spec, fixed_damping: bool) -> tuple[DampingLaw, np.ndarray]:
    if fixed_damping or not spec.fuzzy.enabled:
        return FIXED_DAMPING, np.zeros(0)
    return fuzzy_damping_law(spec.fuzzy), law_parameters_for(spec)


def _fixed(spec: Spec) -> Spec:
    """The spec with B(k) = B_t. Its [design] section (which may name fuzzy variables, invalid
    with the law off) is irrelevant to a simulation and is reset."""
    return spec.with_fixed_damping()


def simulate(spec: Spec, *, fixed_damping: bool = False, tails: bool = True) -> TimeResponse:
    """Simulate the spec's scenario once at its nominal environment stiffness.

    The damping law is the spec's (``[fuzzy] enabled`` selects the fuzzy B(k));
    ``fixed_damping=True`` runs the same spec with B(k) = B_t for comparison. ``tails`` adds the
    whole-press future of the run (:mod:`design.simulation.tail`), which the metrics need.

    Examples
    --------
    >>> from fuzzimp.specs import load_spec
    >>> response = simulate(load_spec(None, ["scenario.duration=4"]))
    >>> response.time.shape, round(float(response.torque.max()), 4)
    ((4000,), 0.0773)
    """
    return simulate_batch(spec, [spec.environment.stiffness], fixed_damping=fixed_damping, tails=tails).run(0)


PARALLEL_MIN_RUNS = 8  # below this a second process costs more than it saves


def _rollout_chunk(args) -> tuple[np.ndarray, tuple[Tail, ...]]:
    """Worker body: rebuild (or reuse, after fork) the graph, roll a slice of runs, model their tails.

    ``tail_mode`` is None (no tails), a reason (no run has a tail to model) or "" (model them).
    """
    structure, x0, signals, parameters, q, tail_mode, backend, threads = args
    Y_all, x_end = _roll_runs(structure, x0, signals, parameters, q, backend, threads)
    if tail_mode is None:
        tails = []
    elif tail_mode == "":
        tails = _run_tails(structure, Y_all, x_end, signals, parameters, q, backend)
    else:
        tails = [invalid_tail(tail_mode) for _ in range(parameters.shape[1])]
    return Y_all[:, :, : signals.shape[1]], tuple(tails)


def _roll_runs(structure: LoopStructure, x0: np.ndarray, signals: np.ndarray, parameters: np.ndarray,
               q: np.ndarray, backend: str, threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Every run's padded outputs (n_outputs, runs, N + pad) and end state (n_x, runs): one C call
    for all of them when compiled (its runs split over ``threads``), one VM call per run otherwise."""
    native = native_rollout(structure, backend)
    if native is not None:
        Y_all, z_end = native(np.vstack([x0, parameters, q]), _padded(signals), threads)
        return Y_all, z_end[: x0.shape[0]]
    runs = [rollout_with_state(structure, x0[:, k], signals, parameters[:, k], q[:, k])
            for k in range(parameters.shape[1])]
    return np.stack([Y for Y, _ in runs], axis=1), np.column_stack([x for _, x in runs])


def _roll_many(structure: LoopStructure, x0: np.ndarray, signals: np.ndarray, parameters: np.ndarray,
               q: np.ndarray, workers: int, tail_mode: str | None,
               backend: str = "vm", threads: int = 1) -> tuple[np.ndarray, tuple[Tail, ...]]:
    n_runs = parameters.shape[1]
    whole = (structure, x0, signals, parameters, q, tail_mode, backend, threads)
    if workers <= 1 or n_runs < PARALLEL_MIN_RUNS:
        return _rollout_chunk(whole)
    from fuzzimp.executor import ForkExecutor

    bounds = np.linspace(0, n_runs, workers + 1).astype(int)
    chunks = [((structure, x0[:, a:b], signals, parameters[:, a:b], q[:, a:b], tail_mode, backend, 1),)
              for a, b in zip(bounds, bounds[1:])]
    parts = ForkExecutor(workers).map(_rollout_chunk, chunks)
    return np.concatenate([Y for Y, _ in parts], axis=1), tuple(t for _, tails in parts for t in tails)


def simulate_batch(spec: Spec, env_stiffness: Sequence[float] | None = None, *,
                   parameters: np.ndarray | None = None, law_parameters: np.ndarray | None = None,
                   fixed_damping: bool = False, workers: int = 1, tails: bool = True) -> TimeResponse:
    """Simulate many runs of the spec's scenario in one call.

    Parameters
    ----------
    spec : Spec
        Base specification (its damping law is used unless ``fixed_damping``).
    env_stiffness : sequence of float, optional
        K_e [N m/rad] of each run; the other parameters are the spec's.
    parameters : ndarray (n_p, n_runs), optional
        Full parameter columns (:data:`design.model.loop.PARAMETER_NAMES` order), e.g. from a Monte
        Carlo draw; overrides ``env_stiffness``.
    law_parameters : ndarray (n_q, n_runs), optional
        Damping-law parameters per run; default the spec's for every run.
    fixed_damping : bool
        Run with B(k) = B_t instead of the spec's fuzzy law.
    workers : int, optional
        Processes to spread the runs over (batches of at least ``PARALLEL_MIN_RUNS`` runs).
        Results are identical to the serial evaluation. Default 1: with another job on the
        second core, two processes were measured slower (2.1-2.5 s vs 1.8 s for 100 runs).
    tails : bool
        Model each run's whole-press future (:mod:`design.simulation.tail`; needed by
        :func:`design.simulation.metrics.force_metrics`). False for callers that only read the window.

    Examples
    --------
    >>> from fuzzimp.specs import load_spec
    >>> batch = simulate_batch(load_spec(None, ["scenario.duration=4"]), [1.0, 10.0, 100.0])
    >>> batch.torque.shape, [t.status for t in batch.tails]
    ((3, 4000), ['exact', 'exact', 'exact'])
    """
    if fixed_damping:
        spec = _fixed(spec)
    if parameters is None:
        stiffness = np.asarray(env_stiffness if env_stiffness is not None else [spec.environment.stiffness], float)
    else:
        parameters = np.asarray(parameters, dtype=float)
        stiffness = parameters[PARAMETERS["env_stiffness"]].copy()
    n_runs = stiffness.size
    law, q0 = _law(spec, fixed_damping)
    structure = loop_structure(spec, law, max_env_stiffness=float(stiffness.max()))
    # The whole batch is charged from the spec before its first array of runs or samples (the
    # reference's own arrays are charged as they are built, by design.model.reference).
    samples = require_samples(spec.scenario.duration, spec.controller.sample_time)
    charge(runs=n_runs, samples=samples, substeps=structure.substeps, outputs=len(OUTPUT_NAMES))
    if parameters is None:
        parameters = np.repeat(loop_parameters(spec)[:, None], n_runs, axis=1)
        parameters[PARAMETERS["env_stiffness"]] = stiffness
    ref = reference(spec)
    q = np.repeat(q0[:, None], n_runs, axis=1) if law_parameters is None else np.asarray(law_parameters, float)
    # One call per run, runs spread over processes: measured faster here than CasADi's serial or
    # threaded Function.map over runs (benchmarks/bench_simulation.py), whose threads share the GIL-
    # free VM poorly on this machine, and no per-batch-size graph has to be built.
    backend = spec.compute.backend
    if native_rollout(structure, backend) is None:
        run_rollout(structure, initial_state(ref, 1, structure)[:, 0], ref.signals[:, :1], parameters[:, 0], q[:, 0])  # build once
    workers = max(1, int(workers))
    tail_mode = tail_applicability(ref, structure.sample_time) if tails else None
    Y, run_tails = _roll_many(structure, initial_state(ref, n_runs, structure), ref.signals, parameters, q, workers, tail_mode,
                              backend, batch_threads(spec.compute.threads))
    return _as_response(ref, Y, n_runs, stiffness, batched=True, tails=run_tails)
