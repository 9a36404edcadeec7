"""The adversarial worst case: every goal maximised over the stiffness range and the tolerance box.

The sweep judges the goals at the grid's stiffnesses on the nominal plant and the Monte Carlo at
its draws; a design can still violate a goal between grid points or at a plant inside the box
that no draw hit. Here each goal is *searched*: its value is maximised over

    z = (K_e, J, b, K_T (with K_em), R, L) in [K_e,min, K_e,max] x the [uncertainty] box,

K_e log-scaled, each plant factor in [1 - tol, 1 + tol] (a zero tolerance drops its axis), by
bounded L-BFGS (scipy) with exact gradients: the closed loop's forward sensitivities with respect
to the plant parameters (:func:`design.optimisation.sensitivity.native_sensitivity`, compiled; the
VM's sensitivity rollout without a compiler), started from the worst grid points and the worst
Monte Carlo draws of that goal (``verify.search_starts`` starts per goal, seeded by the sweep and
the draw, so the search is deterministic).

The search climbs a surrogate of each goal computed from the simulated window, whose gradient the
sensitivities give exactly (a.e.):

* overshoot and peak torque: the largest torque sample (the gradient at the argmax);
* IAE: the trapezoid of |T - T_d| over the press;
* settling time: the last crossing of the ±2 % band, linearly interpolated between samples (its
  gradient by the implicit-function rule at the crossing);
* steady-state error: |T* - T_d| with T* the loop's final value, algebraic in the parameters
  (:func:`design.simulation.tail.equilibrium_torque_function`; its exact Jacobian from CasADi);
* time out of contact: the window's samples without contact force after first contact, times
  T_s, plus T_s (1 - T_min/T_d) with T_min the force's minimum after the first impact's peak (the
  gradient at the argmin): a press in contact climbs towards the bounce its dip is closest to.

Here (not on a cluster) the climbs run in lockstep (:mod:`~fuzzimp.design.optimisation.lockstep`):
each climb in a thread of its own, a round's rollouts evaluated in one compiled call (the lane
step, split over ``compute.threads``) and memoised by their exact column, so climbs of different
goals from one start share its rollout. A climb's iterates depend on its own values alone and a
batched run's values are its own run's bit for bit, so every climb takes the points it takes
alone (on a cluster, one task each): the answers do not depend on how the rollouts were batched.

Each goal's record (:class:`~fuzzimp.design.requirements.Goal`) names its surrogate, an entry of
``_SURROGATES``; a goal of ``requirements.GOALS`` naming none of them is an import error
(:func:`~fuzzimp.design.requirements.check_goal_table`), and a goal whose surrogate is unknown is a
KeyError, never another goal's surrogate.

Every point the search ends at is then **judged** like any other run: simulated with its
whole-press tail and measured by :func:`design.simulation.metrics.force_metrics`, the metric the
sweep uses, so a surrogate that misleads can make the search miss, never make it pass a violation
it found. What this proves and what it does not: a violation found is a counterexample (the run is
in the evidence and can be re-simulated); a pass means the search, from these starts, found none. It
is a determined search for a counterexample, not a proof over the box: the LMI and exact-stability
checks are the proofs (of stability), and their coverage is stated in docs/verify.md.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fuzzimp.design.model.damping import fuzzy_damping_law
from fuzzimp.design.model.loop import FIXED_DAMPING, OUTPUTS, PARAMETERS, loop_structure
from fuzzimp.design.model.reference import reference
from fuzzimp.design.optimisation.lockstep import run_in_lockstep
from fuzzimp.design.optimisation.sensitivity import native_sensitivity, sensitivity_rollout
from fuzzimp.design.requirements import (
    GOALS,
    LAW_TOLERANCES,
    Goal,
    goal as requirement_goal,
    PlantCase,
    case_columns,
    check_goal_table,
    factor_parameters,
    goal_value,
    tolerance_fields,
)
from fuzzimp.design.simulation.metrics import SETTLING_BAND, first_impact_peak, force_metrics
from fuzzimp.design.simulation.native import batch_threads
from fuzzimp.design.simulation.simulate import (
    ROLLOUT_BLOCK,
    _padded,
    initial_state,
    simulate_batch,
    tail_applicability,
)
from fuzzimp.design.simulation.tail import equilibrium_operating_point, equilibrium_torque_function
from fuzzimp.design.spec import Spec, spec_from_mapping, spec_to_mapping
from fuzzimp.executor import executor_for
from fuzzimp.limits import charge

__all__ = ["SearchBox", "SearchResult", "starts_in_turn", "surrogate_of", "worst_case_search"]


def starts_in_turn(groups: Sequence[Sequence[PlantCase]], n: int) -> list[PlantCase]:
    """The first ``n`` distinct points taking each group's next in turn (each group worst first):
    the search's starts spread over kinds of worst case, as a climb stays in its basin. One
    point found under two origins (a grid point added as a round's worst case) is one start.

    Examples
    --------
    >>> a, b, c = PlantCase(1.0), PlantCase(2.0), PlantCase(3.0)
    >>> [s.env_stiffness for s in starts_in_turn([[a, b], [c], [a]], 3)]
    [1.0, 3.0, 2.0]
    """
    out: list[PlantCase] = []
    seen = set()
    for group in itertools.zip_longest(*groups):
        for case in group:
            point = None if case is None else (case.env_stiffness, case.plant_scale)  # not its origin
            if point is not None and len(out) < n and point not in seen:
                out.append(case)
                seen.add(point)
    return out


# Per start: at most this many L-BFGS iterations and rollouts (a MATLAB-mode fuzzy rollout with its
# sensitivities costs ~0.1 s). Measured on the seed's parameters (5 grid points, 3 starts): up to
# 25 iterations took 449 rollouts, these bounds 180; the same overshoot and peak worst cases, the
# settling time 1.386 s against 1.447 s and the IAE 0.0209 against 0.0211 (grid: 1.316, 0.0184).
MAX_ITERATIONS = 8
MAX_ROLLOUTS = 12
_SEEDED = ("env_stiffness", "motor_inertia", "motor_damping", "torque_constant", "emf_constant", "resistance",
           "inductance")  # the loop parameters the sensitivities are taken with respect to (then the law's free q)
_TORQUE = OUTPUTS["torque"]
# Rollouts the lockstep search keeps for a later request of the same column (its climbs of different
# goals from one start share the first; ~0.6 MB each on the default 10 s scenario)
LOCKSTEP_MEMO = 64


@dataclass(frozen=True)
class SearchBox:
    """The searched region: K_e over the range (log-scaled) and every factor with a tolerance (the
    plant's, and the fuzzy law's quantization ranges where they are free)."""

    k_range: tuple[float, float]
    fields: tuple[str, ...]  # [uncertainty] fields with a non-zero tolerance
    tolerances: tuple[float, ...]

    @classmethod
    def of(cls, spec: Spec) -> "SearchBox":
        fields = tolerance_fields(spec)
        return cls(tuple(spec.environment.stiffness_range), fields,
                   tuple(float(getattr(spec.uncertainty, f)) for f in fields))

    @property
    def law_fields(self) -> tuple[str, ...]:
        """The law's free factors, in the order their q directions follow :data:`_SEEDED`'s."""
        return tuple(f for f in self.fields if f in LAW_TOLERANCES)

    @property
    def size(self) -> int:
        return 1 + len(self.fields)

    def case(self, z: np.ndarray, origin: str) -> PlantCase:
        lo, hi = self.k_range
        k_e = lo * (hi / lo) ** float(z[0]) if hi > lo else lo
        scale = tuple((f, 1.0 - t + 2.0 * t * float(zi)) for f, t, zi in zip(self.fields, self.tolerances, z[1:]))
        return PlantCase(float(k_e), scale, origin)

    def point(self, case: PlantCase) -> np.ndarray:
        lo, hi = self.k_range
        factors = dict(case.plant_scale)
        z = [math.log(case.env_stiffness / lo) / math.log(hi / lo) if hi > lo else 0.0]
        z += [(factors.get(f, 1.0) - (1.0 - t)) / (2.0 * t) for f, t in zip(self.fields, self.tolerances)]
        return np.clip(np.array(z), 0.0, 1.0)

    def chain(self, case: PlantCase, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """∂v/∂z: (len(_SEEDED) + len(law_fields), size), the scaling of the seeded loop
        parameters and then of the law's free q entries."""
        D = np.zeros((len(_SEEDED) + len(self.law_fields), self.size))
        lo, hi = self.k_range
        D[0, 0] = case.env_stiffness * math.log(hi / lo) if hi > lo else 0.0
        scale = dict(case.plant_scale)
        for j, (f, t) in enumerate(zip(self.fields, self.tolerances), start=1):
            # v = nominal x factor, factor = 1 - t + 2 t z
            if f in LAW_TOLERANCES:
                D[len(_SEEDED) + self.law_fields.index(f), j] = 2.0 * t * q[LAW_TOLERANCES[f]] / scale.get(f, 1.0)
            for name in factor_parameters(f):
                D[_SEEDED.index(name), j] = 2.0 * t * p[PARAMETERS[name]] / scale.get(f, 1.0)
        return D


@dataclass(frozen=True)
class SearchResult:
    """One goal's search: the judged worst over the starts and the points found, and the record."""

    goal: str
    worst: PlantCase
    value: float  # judged (force_metrics) value of the goal at ``worst``
    starts: tuple[dict, ...]  # each start, where it ended, the surrogate there, judged values
    evaluations: int  # this goal's climbs' rollouts requested
    cost: dict = dataclasses.field(default_factory=dict)  # the whole search's (every goal's): rollouts, batches, s

    def to_dict(self) -> dict:
        return {"goal": self.goal, "worst": self.worst.to_dict(), "worst_label": self.worst.label,
                "value": self.value, "starts": list(self.starts), "evaluations": self.evaluations,
                "search_cost": dict(self.cost)}


class _Loop:
    """One spec's closed loop with its torque sensitivities to the seeded parameters."""

    def __init__(self, spec: Spec) -> None:
        self.spec = spec
        law = fuzzy_damping_law(spec.fuzzy) if spec.fuzzy.enabled else FIXED_DAMPING
        self.structure = loop_structure(spec, law, max_env_stiffness=spec.environment.stiffness_range[1])
        self.ref = reference(spec)
        self.x0 = initial_state(self.ref, 1, self.structure)[:, 0]
        self.h = self.structure.sample_time
        seeds = tuple(PARAMETERS[name] for name in _SEEDED)
        # Then one direction per free law factor (a q seed, no p seed): none unless the spec frees one
        law_seeds = tuple(LAW_TOLERANCES[f] for f in SearchBox.of(spec).law_fields)
        self.p_seeds = seeds + (-1,) * len(law_seeds)
        self.q_seeds = (-1,) * len(seeds) + law_seeds
        # The law held out of the directions (sensitivity._sample): the MATLAB-mode step 2.3x smaller
        self.native = native_sensitivity(self.structure, self.p_seeds, self.q_seeds, spec.compute.backend, True)
        self.seeds = seeds
        final = equilibrium_torque_function(self.structure)
        P = ca.MX.sym("p", final.size1_in(2))
        r_end = self.ref.signals[:, -1]
        T_final = final(equilibrium_operating_point(r_end, self.x0.size), r_end, P)
        self.final = ca.Function("final_torque", [P], [T_final, ca.jacobian(T_final, P)])  # T* and ∂T*/∂p
        self.whole_press = not tail_applicability(self.ref, self.h)
        self.target = float(self.ref.signals[3, -1])

    def column(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The rollout's initial column: the state, zero sensitivities, ``p`` and ``q``. Two
        requests roll the same run exactly when their columns are equal bit for bit."""
        return np.concatenate([self.x0, np.zeros(self.x0.size * len(self.p_seeds)), p, q])

    def torques(self, Z: np.ndarray, threads: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`torque` of every column of ``Z`` (:meth:`column`), in one compiled call (the lane
        step, split over ``threads``); each run's values are those of its rollout alone."""
        directions = len(self.p_seeds)
        runs = Z.shape[1]
        charge(runs=runs, samples=self.ref.time.size, substeps=self.structure.substeps, outputs=1 + directions)
        if self.native is not None:
            Y, _ = self.native(Z, self.ref.signals, threads)
            return [(Y[0, k], Y[1:, k].T) for k in range(runs)]
        n = self.ref.time.size
        signals = _padded(self.ref.signals)
        blocks = signals.shape[1] // ROLLOUT_BLOCK
        roll = sensitivity_rollout(self.structure, self.p_seeds, self.q_seeds, blocks, True)
        out = []
        for k in range(runs):
            _, T, dT = roll(Z[:, k], signals)
            out.append((np.asarray(T.full()).ravel()[:n], np.asarray(dT.full())[:, :n].T))
        return out

    def torque(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Contact torque (N,) and its derivatives to the seeded parameters, then to the law's free
        q entries (N, len(_SEEDED) + free law factors)."""
        return self.torques(self.column(p, q)[:, None])[0]

    def final_value(self, p: np.ndarray) -> tuple[float, np.ndarray]:
        """T* and its derivatives in :meth:`torque`'s directions (the law does not move T*: at rest
        the damping multiplies a zero rate)."""
        value, jacobian = self.final(p)
        grad = np.asarray(jacobian.full()).ravel()[list(self.seeds)]
        return float(value), np.concatenate([grad, np.zeros(len(self.p_seeds) - len(self.seeds))])


def _phase(loop: _Loop, T: np.ndarray) -> np.ndarray:
    """Sample indices of the press phase: from the press start (engaged) or first contact, to its end."""
    t = loop.ref.time
    if loop.ref.start_engaged:
        start = loop.ref.press_start
    else:
        touching = np.flatnonzero(T > 0.0)
        if touching.size == 0:
            return np.zeros(0, int)
        start = t[touching[0]]
    return np.flatnonzero((t >= start) & (t < loop.ref.press_end))


def _peak_surrogate(loop: _Loop, p, T, dT, phase) -> tuple[float, np.ndarray]:
    k = int(np.argmax(T))
    return float(T[k]), dT[k]


def _overshoot_surrogate(loop: _Loop, p, T, dT, phase) -> tuple[float, np.ndarray]:
    k = phase[int(np.argmax(T[phase]))]
    return 100.0 * (T[k] / loop.target - 1.0), 100.0 * dT[k] / loop.target


def _iae_surrogate(loop: _Loop, p, T, dT, phase) -> tuple[float, np.ndarray]:
    h = loop.h
    e = T[phase] - loop.target
    w = np.full(phase.size, h)
    w[[0, -1]] = 0.5 * h
    return float(np.sum(w * np.abs(e))), (w * np.sign(e)) @ dT[phase]


def _steady_state_surrogate(loop: _Loop, p, T, dT, phase) -> tuple[float, np.ndarray]:
    target = loop.target
    if not loop.whole_press:
        e = T[phase[-1]] - target
        return abs(e), np.sign(e) * dT[phase[-1]]
    value, grad = loop.final_value(p)
    return abs(value - target), np.sign(value - target) * grad


def _settling_surrogate(loop: _Loop, p, T, dT, phase) -> tuple[float, np.ndarray]:
    h = loop.h
    zero = np.zeros(dT.shape[1])
    band = SETTLING_BAND * abs(loop.target)
    e = T[phase] - loop.target
    outside = np.flatnonzero(np.abs(e) > band)
    if outside.size == 0 or outside[-1] == phase.size - 1:
        value = 0.0 if outside.size == 0 else (phase.size - 1) * h
        return value, zero
    k = outside[-1]
    edge = math.copysign(band, e[k])
    a, b = e[k], e[k + 1]
    frac = (edge - a) / (b - a) if b != a else 0.0
    da, db = dT[phase[k]], dT[phase[k + 1]]
    dfrac = (-(da) * (b - a) - (edge - a) * (db - da)) / (b - a) ** 2 if b != a else zero
    return (k + frac) * h, h * dfrac


def _contact_loss_surrogate(loop: _Loop, p, T, dT, phase) -> tuple[float, np.ndarray]:
    """The window's samples without contact force after the first impact, times T_s, plus
    T_s (1 − T_min/T_d) with T_min the force's minimum from the first impact's peak to the press
    end (:func:`~fuzzimp.design.simulation.metrics.first_impact_peak`): where the tool stays in
    contact the count is 0 and the climb descends the dip towards a bounce (gradient at the
    argmin); once it bounces T_min = 0, the surrogate is flat in it and the judge measures the
    bounce. Never below the window's time out of contact."""
    h = loop.h
    hold = phase[phase >= first_impact_peak(T, int(phase[0]))]
    if hold.size == 0:  # still rising at the press end
        hold = phase[-1:]
    lost = float(np.count_nonzero(T[hold] <= 0.0)) * h
    k = hold[int(np.argmin(T[hold]))]
    dip = max(0.0, 1.0 - T[k] / loop.target)
    grad = -h * dT[k] / loop.target if T[k] > 0.0 else np.zeros(dT.shape[1])
    return lost + h * dip, grad


@dataclass(frozen=True)
class _Surrogate:
    """A goal's surrogate ``(loop, p, T, dT, phase) -> (value, gradient)`` and the scale its climb
    divides by when the goal's limit is 0 (``goals.max_contact_loss = 0``): else the limit."""

    value: Callable[..., tuple[float, np.ndarray]]
    zero_limit_scale: Callable[[_Loop], float] | None = None


_SURROGATES = {  # by each goal's Goal.surrogate
    "overshoot": _Surrogate(_overshoot_surrogate),
    "peak": _Surrogate(_peak_surrogate),
    "iae": _Surrogate(_iae_surrogate),
    "steady_state": _Surrogate(_steady_state_surrogate),
    "settling": _Surrogate(_settling_surrogate),
    "contact_loss": _Surrogate(_contact_loss_surrogate, lambda loop: loop.h),  # one sample out of contact
}
# A goal whose record names no surrogate of this table (or an entry no goal names) is an import error:
# a goal the search climbs by another goal's surrogate is not searched
check_goal_table("surrogate", _SURROGATES, "the worst-case search (design.optimisation.adversarial._SURROGATES)")


def surrogate_of(goal: Goal) -> _Surrogate:
    """The search's surrogate of ``goal``, the one its record names; KeyError naming the goal if
    this table has none (a goal built outside :data:`~fuzzimp.design.requirements.GOALS`)."""
    try:
        return _SURROGATES[goal.surrogate]
    except KeyError:
        raise KeyError(f"the worst-case search has no surrogate {goal.surrogate!r} for the goal {goal.name!r} "
                       f"(it has {', '.join(_SURROGATES)})") from None


def _surrogate(goal: Goal, loop: _Loop, p: np.ndarray, T: np.ndarray, dT: np.ndarray) -> tuple[float, np.ndarray]:
    """The goal's smooth-enough value from the window and its gradient to the seeded parameters."""
    surrogate = surrogate_of(goal)
    phase = _phase(loop, T)
    if phase.size < 2:
        return 0.0, np.zeros(dT.shape[1])
    return surrogate.value(loop, p, T, dT, phase)


def _climb_scale(goal: Goal, loop: _Loop) -> float:
    """What a climb divides the goal's value by: its limit, or its surrogate's own scale for a zero limit."""
    limit = goal.limit(loop.spec.goals)
    if limit > 0.0:
        return limit
    zero = surrogate_of(goal).zero_limit_scale
    if zero is None:
        raise ValueError(f"goal {goal.name!r} has limit 0 and its surrogate no scale for it")
    return zero(loop)


def _climb(goal: Goal, loop: _Loop, box: SearchBox, start: np.ndarray, budget: list[int],
           torque: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
           ) -> tuple[np.ndarray, float]:
    """Bounded L-BFGS from ``start`` on the goal's surrogate (maximised); the point and its value.
    ``torque(p, q)`` rolls a point out (default ``loop.torque``; the lockstep search's batcher):
    the climb's iterates depend on its own values alone, so any that gives the same bits gives
    the same climb."""
    from scipy.optimize import minimize

    scale = _climb_scale(goal, loop)
    torque = loop.torque if torque is None else torque

    def negative(z):
        budget[0] += 1
        case = box.case(z, "search")
        p, q = case.parameter_column(loop.spec), case.law_column(loop.spec)
        T, dT = torque(p, q)
        value, grad_v = _surrogate(goal, loop, p, T, dT)
        grad_z = grad_v @ box.chain(case, p, q)
        return -value / scale, -grad_z / scale

    result = minimize(negative, start, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * box.size,
                      options={"maxiter": MAX_ITERATIONS, "maxfun": MAX_ROLLOUTS, "ftol": 1e-6, "gtol": 1e-8})
    return np.clip(result.x, 0.0, 1.0), -float(result.fun) * scale


@functools.lru_cache(maxsize=4)
def _loop_for(spec: Spec) -> _Loop:
    """One spec's loop with its compiled sensitivities, kept for the next climb of the same spec
    (in this process or in a cluster worker, which builds it on its first task)."""
    return _Loop(spec)


def _climb_task(spec_mapping: dict, goal_name: str, start: PlantCase) -> tuple[np.ndarray, float, int]:
    """One climb (here or on a cluster worker): where it ended, its surrogate there, its rollouts."""
    spec = spec_from_mapping(spec_mapping)
    goal = requirement_goal(goal_name)
    box, budget = SearchBox.of(spec), [0]
    z, surrogate = _climb(goal, _loop_for(spec), box, box.point(start), budget)
    return z, surrogate, budget[0]


def _lockstep_climbs(spec: Spec, tasks: list[tuple[str, PlantCase]]) -> tuple[list, dict]:
    """Every climb in a thread of its own, their rollouts evaluated together (one compiled call
    per round, :func:`~fuzzimp.design.optimisation.lockstep.run_in_lockstep`, memoised by the
    exact column): each climb's iterates are those of :func:`_climb_task`, bit for bit."""
    loop, box = _loop_for(spec), SearchBox.of(spec)
    threads = batch_threads(spec.compute.threads)

    def evaluate(Z: np.ndarray) -> list:
        return loop.torques(Z, threads)

    def climb(name: str, start: PlantCase):
        def run(request):
            budget = [0]
            z, surrogate = _climb(requirement_goal(name), loop, box, box.point(start), budget,
                                  lambda p, q: request(loop.column(p, q)))
            return z, surrogate, budget[0]
        return run

    climbs, stats = run_in_lockstep([climb(name, case) for name, case in tasks], evaluate, LOCKSTEP_MEMO)
    return climbs, stats.to_dict()


def _judge_here(spec: Spec, cases: Sequence[PlantCase]) -> list:
    """Each case simulated with its whole-press tail and measured, as the sweep judges a run."""
    P, Q = case_columns(spec, cases)
    batch = simulate_batch(spec, parameters=P, law_parameters=Q)
    return [force_metrics(batch.run(k)) for k in range(len(cases))]


def worst_case_search(spec: Spec, starts: dict[str, Sequence[PlantCase]], progress=None,
                      judge: Callable[[Sequence[PlantCase]], list] | None = None) -> dict[str, SearchResult]:
    """Search every goal from its ``starts`` and judge every start and end point (module docstring).

    Parameters
    ----------
    spec : Spec
    starts : dict of goal name -> sequence of PlantCase
        Where each goal's search begins (the verification passes its worst grid points and draws).
    progress : callable, optional
        Hears "worst-case search: N of M climbs on ..." when the climbs run on a cluster
        (``compute.scheduler``; each climb is one task, the same climb wherever it runs).
    judge : callable, optional
        ``judge(cases)``: each case's :func:`~fuzzimp.design.simulation.metrics.force_metrics`
        with its whole-press tail (default: one simulation batch here). The verification passes
        one that forks the batch over the cores it may use and knows the runs it has measured.

    Here the climbs run in lockstep (:func:`_lockstep_climbs`); on a cluster each is one task.
    Either way every climb takes the same points, so the answers do not depend on where it ran;
    each result's ``cost`` says what the search spent (shared by the goals).
    """
    t0 = time.perf_counter()
    box = SearchBox.of(spec)
    tasks = [(g.name, case) for g in GOALS for case in starts.get(g.name, ())]
    executor = executor_for(spec.compute)

    def done(count: int) -> None:
        if progress is not None and executor.remote:
            progress(f"worst-case search: {count} of {len(tasks)} climbs on {executor.name}")

    if executor.remote:
        mapping = spec_to_mapping(spec)
        climbs = executor.map(_climb_task, [(mapping, name, case) for name, case in tasks], done)
        rollouts = sum(c[2] for c in climbs)  # one task per climb: each request a rollout of its own
        cost = {"climbs_on": executor.name, "requests": rollouts, "rollouts": rollouts, "batches": rollouts}
    else:
        climbs, cost = _lockstep_climbs(spec, tasks) if tasks else ([], {})
        cost["climbs_on"] = "here, in lockstep"
    cost["climbs"] = len(tasks)
    cost["climb_wall_time"] = time.perf_counter() - t0
    found: dict[str, list[tuple[PlantCase, PlantCase, float]]] = {g.name: [] for g in GOALS}
    counts = {g.name: 0 for g in GOALS}
    for (name, case), (z, surrogate, rollouts) in zip(tasks, climbs):
        found[name].append((case, box.case(z, f"search of {name}"), surrogate))
        counts[name] += rollouts
    # Judge every start and end point as the sweep judges a run, each distinct run once.
    cases = [c for entries in found.values() for start, end, _ in entries for c in (start, end)]
    judged = {}
    if cases:
        P, Q = case_columns(spec, cases)
        keys = [P[:, k].tobytes() + Q[:, k].tobytes() for k in range(len(cases))]
        distinct = list({key: case for key, case in zip(keys, cases)}.items())
        metrics = (judge or functools.partial(_judge_here, spec))([case for _, case in distinct])
        by_key = {key: m for (key, _), m in zip(distinct, metrics)}
        judged = {id(c): by_key[key] for c, key in zip(cases, keys)}
        cost["judged_runs"] = len(distinct)
    cost["wall_time"] = time.perf_counter() - t0
    results = {}
    for g in GOALS:
        records, best = [], None
        for start, end, surrogate in found[g.name]:
            v_start, v_end = goal_value(judged[id(start)], g), goal_value(judged[id(end)], g)
            records.append({"start": start.to_dict(), "start_label": start.label, "start_value": v_start,
                            "end": end.to_dict(), "end_label": end.label, "end_value": v_end,
                            "end_surrogate": surrogate})
            for case, value in ((start, v_start), (end, v_end)):
                if best is None or value > best[1]:
                    best = (case, value)
        if best is not None:
            results[g.name] = SearchResult(g.name, best[0], best[1], tuple(records), counts[g.name], dict(cost))
    return results
