"""Robust design optimisation: find parameters meeting the goals at every environment stiffness.

:func:`optimise` solves the multi-model NLP of :mod:`design.optimisation.transcription` with IPOPT, then
judges the answer by simulation only (:mod:`design.optimisation.objective`, target operators, the full
scenario) and runs a worst-case loop in the manner of ``systune`` for the nonlinear loop:

1. **Start.** The initial point (``design.initial``, else the spec's values), with its lowest
   damping raised onto eq. (22) when that is a design variable (eq. 22 is algebraic, so this
   costs nothing), always starts. ``design.multistart − 1`` further starts, and one fallback
   when no start converged to a feasible point, are the best of ``screen_candidates``
   seeded Latin-hypercube draws (``numpy.random.default_rng(design.seed)``) ranked by
   simulated goal violation, then objective; they are simulated only when needed.
2. **Solve.** One NLP per start; the sample windows (contact instant, settling window) come
   from a simulation at that start and are fixed for the solve. ``Infeasible_Problem_Detected``
   is a converged answer (the goals cannot be met from there); any other status that is not
   ``Solve_Succeeded`` / ``Solved_To_Acceptable_Level`` on every start of a round raises
   :class:`~fuzzimp.errors.SolverFailure` carrying the status and :class:`SolverStats`.
3. **Re-check.** The best solution is re-simulated on the sample set and on the worst-case
   search set: a dense log grid of ``verify.grid_points`` stiffness values plus
   ``worst_case_draws`` seeded plant draws from ``[uncertainty]`` and every vertex of the
   tolerance box (the ``-quoted tunables are :class:`~fuzzimp.design.optimisation.settings.SearchSettings`).
4. **Worst case.** If a goal is violated, the worst scenario joins the sample set and the
   NLP is solved again from the current design with the previous multipliers on the rows it
   shares, until nothing is violated or ``design.max_rounds`` rounds have run.

Warm start: a :class:`Design` or its ``design.json`` record restarts its final NLP exactly
(samples, windows, primal-dual point); a plain parameter mapping starts from that point.

A design that still violates a goal (or eq. 22) comes back with ``feasible = False`` and the
goals named in ``violated``: a converged answer to an infeasible request, never a design that
looks valid. design/ is pure: no files, no printing; ``progress`` receives one-line messages.
"""

from __future__ import annotations

import dataclasses
import math
import time
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from fuzzimp.interrupts import reraise_swallowed
from fuzzimp.errors import SolverFailure, SpecError
from fuzzimp.design.simulation.metrics import SETTLING_BAND
from fuzzimp.design.optimisation.objective import (
    CaseResult,
    evaluate_cases,
    violated_goals,
    weighted_objective,
    worst_violation,
)
from fuzzimp.design.optimisation.space import DesignSpace, apply_design, design_space, design_values
from fuzzimp.design.model.linear import first_unstable_stiffness, inner_margins, loop_radii
from fuzzimp.design.optimisation.stability import stiffness_margin_points
from fuzzimp.design.optimisation.adversarial import starts_in_turn, worst_case_search
from fuzzimp.design.requirements import (
    COMPARISONS,
    GOALS,
    PlantCase,
    damping_ends,
    requirement,
    eq22_required_damping,
    lowest_damping,
    plant_draws,
    stiffness_grid,
    tolerance_vertices,
)
from fuzzimp.design.spec import Spec, spec_from_mapping, spec_to_mapping
from fuzzimp.executor import executor_for
from fuzzimp.design.optimisation.settings import DEFAULT_SETTINGS, DesignSettings, StartSettings
from fuzzimp.design.optimisation.starts import Spares, ordered, repair, with_values
from fuzzimp.design.optimisation.transcription import (
    CaseWindows,
    Transcription,
    horizon_samples,
    nlp_spec,
    case_windows,
    transcribe,
)

__all__ = [
    "CONVERGED_STATUSES",
    "INFEASIBLE_STATUSES",
    "Design",
    "PostCheck",
    "RoundRecord",
    "SolverStats",
    "WarmStart",
    "apply_design",
    "linear_postchecks",
    "optimise",
    "draft_design_problem",
]

CONVERGED_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
# IPOPT converged to a point of locally least constraint violation: the goals cannot be met
# from there. Reported as a Design with feasible = False, not as a failure of the solver.
INFEASIBLE_STATUSES = ("Infeasible_Problem_Detected",)
Progress = Callable[[str], None]


@dataclass(frozen=True, slots=True)
class RoundRecord:
    """One round of the worst-case loop."""

    round: int
    scenarios: int  # size of the sample set solved
    status: str  # IPOPT status of the kept start
    iterations: int  # IPOPT iterations over all starts of the round
    nlp_objective: float
    worst_case_label: str  # label of the worst scenario of the search
    worst_goal: str
    worst_ratio: float  # value/limit of that goal (> 1 violates)
    added: str  # label of the scenario added for the next round, or ""


@dataclass(frozen=True, slots=True)
class SolverStats:
    """How the design was found (cvxpy-style statistics bundle)."""

    solver: str
    status: str  # IPOPT status of the last round's kept start
    iterations: int  # total IPOPT iterations, all rounds and starts
    wall_time: float  # [s] the whole optimise() call
    solve_time: float  # [s] inside IPOPT (function evaluations included)
    rounds: int
    multistart_runs: int  # IPOPT solves, all rounds
    simulations: int  # closed-loop runs for screening, windows, re-checks and the worst-case search
    nlp_evaluations: int  # IPOPT's constraint + Jacobian evaluations (each rolls out every sample)
    hessian: str
    horizon: float  # [s] simulated by the NLP
    round_log: tuple[RoundRecord, ...] = ()

    def to_dict(self) -> dict[str, object]:
        out = dataclasses.asdict(self)
        out["round_log"] = [dataclasses.asdict(r) for r in self.round_log]
        return out


@dataclass(frozen=True)
class WarmStart:
    """Primal-dual point of the final solve, its sample set and windows: an exact restart.

    Restarting the same NLP from its own solution with its multipliers ends in a few
    iterations at the same design; a primal point alone does not (the problem's flat
    directions let IPOPT drift to a neighbouring design of similar objective).
    """

    samples: tuple[PlantCase, ...]
    windows: tuple[CaseWindows, ...]
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray

    def to_dict(self) -> dict[str, object]:
        return {"samples": [s.to_dict() for s in self.samples],
                "windows": [dataclasses.asdict(w) for w in self.windows],
                "x": self.x.tolist(), "lam_x": self.lam_x.tolist(), "lam_g": self.lam_g.tolist()}

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> WarmStart:
        """Inverse of :meth:`to_dict`; raises SpecError on a malformed record."""
        try:
            samples = tuple(PlantCase(float(s["env_stiffness"]), tuple((str(k), float(v)) for k, v in
                                                                         dict(s["plant_scale"]).items()),
                                     str(s.get("origin", "sample"))) for s in data["samples"])
            windows = tuple(CaseWindows(**{k: (float(v) if k in ("contact_time", "target") else int(v))
                                               for k, v in w.items()}) for w in data["windows"])
            arrays = [np.asarray(data[k], dtype=float).ravel() for k in ("x", "lam_x", "lam_g")]
        except (KeyError, TypeError, ValueError) as exc:
            raise SpecError("warm_start.restart", type(exc).__name__, "the 'restart' record written with a design",
                            "drop it to warm-start from the parameters alone") from None
        return cls(samples, windows, *arrays)


@dataclass(frozen=True, slots=True)
class PostCheck:
    """One of the verification's linear checks, evaluated on a design by the optimiser.

    ``name`` is the verification check of the same name; its comparison and limit are that
    check's (:func:`fuzzimp.design.requirements.requirement`), so the optimiser and the verifier
    cannot disagree on what passes.
    """

    name: str
    value: float
    limit: float
    comparison: str
    where: str

    @property
    def passed(self) -> bool:
        return math.isfinite(self.value) and COMPARISONS[self.comparison](self.value, self.limit)

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name, "value": self.value, "limit": self.limit, "comparison": self.comparison,
                "where": self.where, "passed": self.passed}


def linear_postchecks(design_spec: Spec) -> tuple[PostCheck, ...]:
    """The exact spectral radius over the verification's stiffness grid and the inner-loop margins.

    The NLP constrains the responses and eq. 22, not these: a design meeting every response goal
    by near pole-zero cancellation can still carry a slow mode, and a fast inner loop can have
    too little phase margin. Both are linearisations of the graph
    (:mod:`fuzzimp.design.model.linear`), the same functions the verification calls.
    """
    grid = stiffness_grid(design_spec, design_spec.verify.grid_points)
    radii, _ = loop_radii(design_spec, grid)
    k = int(np.argmax(radii))
    margins = inner_margins(design_spec)
    values = (("exact_spectral_radius", float(radii[k]), f"K_e = {grid[k]:.4g} N m/rad"),
              ("inner_gain_margin", margins.worst_gain[1], margins.worst_gain[0]),
              ("inner_phase_margin", margins.worst_phase[1], margins.worst_phase[0]))
    out = []
    for name, value, where in values:
        r = requirement(name)
        out.append(PostCheck(name, value, r.limit_for(design_spec), r.comparison, where))
    margin = margin_postcheck(design_spec)
    return tuple(out) + (() if margin is None else (margin,))


MARGIN_SCAN = 200  # log-spaced stiffnesses of the design's scan above the range (each damping end)


def margin_postcheck(design_spec: Spec) -> PostCheck | None:
    """The first unstable K_e a scan finds above the range, up to MARGIN_HEADROOM ×
    ``verify.min_stiffness_margin`` × K_max (the verification proves the margin a few per cent short
    of its first instability: :data:`~fuzzimp.design.optimisation.stability.MARGIN_HEADROOM`);
    None without a margin or stability requirement. Sampled: the verification proves it."""
    points = stiffness_margin_points(design_spec) if design_spec.design.stability != "none" else []
    if not points:
        return None
    hi, top = float(design_spec.environment.stiffness_range[1]), points[-1]
    found = first_unstable_stiffness(design_spec, hi, top, list(damping_ends(design_spec)), points=MARGIN_SCAN)
    value = top if found is None else found[1]
    where = (f"no instability in a scan of {MARGIN_SCAN} stiffnesses up to K_e = {top:.6g} N m/rad"
             if found is None else f"unstable at K_e = {found[1]:.6g} N m/rad ({found[1] / hi:.4g} x the range's end)")
    return PostCheck("stiffness_margin", value, top, ">=", where)


def draft_design_problem(spec: Spec) -> Spec:
    """The ``--draft`` design problem: one worst-case round, one start, at most 3 stiffness samples.

    A first look at a new spec in a fraction of the design's time; it is verified like any design
    and signs off only when it meets every goal over the range and the box (the embedded
    default's draft does not: the verification's worst-case search finds overshoot over its
    limit where the one round did not look)."""
    return dataclasses.replace(spec, design=dataclasses.replace(
        spec.design, max_rounds=1, multistart=1, stiffness_samples=min(3, spec.design.stiffness_samples)))


@dataclass(frozen=True, slots=True, repr=False)
class Design:
    """Result of :func:`optimise`.

    ``warm`` (not compared, not shown) restarts the final NLP exactly: pass the Design, or its
    ``design.json`` record, as ``optimise(..., warm_start=...)``. Its repr and notebook tables
    show the parameters with their units, feasibility, the post-checks and the solver's
    statistics, not the per-case goal tables (``.goals``, ``.baseline``).

    Attributes
    ----------
    parameters : mapping
        Design variable name -> value, every ``[design]`` variable.
    objective : float
        Worst-case weighted objective re-simulated on the sample set (target operators).
    goals : tuple of CaseResult
        Per sample scenario: every goal's value, limit and margin.
    worst_case : CaseResult
        The worst scenario the search found (grid + plant draws).
    feasible : bool
        Every goal met on every sample and on the whole search set, eq. 22 when required, and
        every post-check passed.
    violated : tuple of str
        Goals (and ``"eq22"``, and failed post-checks by their check names) not met, empty when
        feasible.
    samples : tuple of PlantCase
        The final sample set (log-spaced K_e, then worst-case additions).
    spec : Spec
        The input spec with the design applied.
    stats : SolverStats
    eq22_ratio : float
        min over the sampled K_e of B_low / B_required (>= 1 meets eq. 22).
    postchecks : tuple of PostCheck
        The verification's linear checks the NLP does not constrain, on the design: the exact
        spectral radius over the stiffness grid and the inner-loop gain and phase margins. A
        failing one makes the design infeasible, with its name in ``violated``.
    baseline : tuple of CaseResult
        The spec's own parameters (the start) on the final sample set, for comparison.
    problem : Spec or None
        The spec that was optimised (before the design was applied): design.json's ``spec_hash``.
    """

    parameters: Mapping[str, float]
    objective: float
    goals: tuple[CaseResult, ...]
    worst_case: CaseResult
    feasible: bool
    violated: tuple[str, ...]
    samples: tuple[PlantCase, ...]
    spec: Spec
    stats: SolverStats
    eq22_ratio: float
    postchecks: tuple[PostCheck, ...] = ()
    baseline: tuple[CaseResult, ...] = ()
    warm: WarmStart | None = field(default=None, compare=False, repr=False)
    problem: Spec | None = field(default=None, compare=False, repr=False)

    def _parameter_rows(self) -> list[tuple[str, str, str]]:
        from fuzzimp.design.spec import field_unit

        return [(name, f"{float(value):.6g}", field_unit(name)) for name, value in self.parameters.items()]

    def _postcheck_rows(self) -> list[tuple[str, str, str, str, str]]:
        return [(p.name, "PASS" if p.passed else "FAIL", f"{p.value:.6g} {p.comparison} {p.limit:.6g}", p.where)
                for p in self.postchecks]

    def _solver_text(self) -> str:
        st = self.stats
        return (f"{st.solver} {st.status}, {st.iterations} iterations, {st.rounds} rounds, "
                f"{st.multistart_runs} solves, {st.simulations} simulations, {st.wall_time:.3g} s")

    def _verdict_text(self) -> str:
        return "feasible" if self.feasible else "INFEASIBLE, violated: " + ", ".join(self.violated)

    def __repr__(self) -> str:
        from fuzzimp.design.display import shorten, with_unit

        parameters = shorten(", ".join(f"{n} = {with_unit(v, u)}" for n, v, u in self._parameter_rows()), 800)
        checks = shorten(", ".join(f"{n} {r} ({c})" for n, r, c, _ in self._postcheck_rows()), 400)
        return (f"Design({self._verdict_text()}; objective {self.objective:.6g}; eq. 22 ratio {self.eq22_ratio:.4g};"
                f"\n  parameters: {parameters};\n  post-checks: {checks or 'none'};\n  {len(self.samples)} samples, "
                f"worst case {self.worst_case.case.label};\n  solver: {self._solver_text()})")

    def _repr_html_(self) -> str:
        from fuzzimp.design.display import table_html

        overview = [("result", self._verdict_text()), ("objective", f"{self.objective:.6g}"),
                    ("eq. 22 ratio (>= 1 meets it)", f"{self.eq22_ratio:.4g}"), ("samples", str(len(self.samples))),
                    ("worst case", self.worst_case.case.label), ("solver", self._solver_text())]
        return (table_html(overview, caption="Design")
                + table_html(self._parameter_rows(), header=("parameter", "value", "unit"), caption="parameters")
                + table_html(self._postcheck_rows(), header=("post-check", "result", "value", "where"),
                             caption="post-checks"))


@dataclass
class _Solve:
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    status: str
    iterations: int
    objective: float
    transcription: Transcription | None  # None when solved on a cluster worker until rebuilt
    windows: tuple[CaseWindows, ...] = ()

    @property
    def ok(self) -> bool:
        return self.status in CONVERGED_STATUSES

    @property
    def infeasible(self) -> bool:
        return self.status in INFEASIBLE_STATUSES

    def rank(self) -> tuple:
        return (not (self.ok or self.infeasible), not self.ok, self.objective)


class _Counter:
    def __init__(self) -> None:
        self.simulations = 0
        self.solve_time = 0.0
        self.iterations = 0
        self.solves = 0
        self.evaluations = 0

    def add(self, other: _Counter) -> None:
        """Count what another run counted (a start solved on a cluster worker)."""
        for name, value in vars(other).items():
            setattr(self, name, getattr(self, name) + value)


def _check_values(space: DesignSpace, values: np.ndarray, source: str) -> None:
    for k, name in enumerate(space.names):
        if not math.isfinite(values[k]) or not space.lower[k] <= values[k] <= space.upper[k]:
            raise SpecError(f"{source}[{name}]", float(values[k]),
                            f"within [{space.lower[k]:g}, {space.upper[k]:g}] (design.lower/upper)",
                            "set design.initial or widen the bounds")


def _warm_parameters(warm_start: Design | Mapping[str, object]) -> Mapping[str, object]:
    if isinstance(warm_start, Design):
        return warm_start.parameters
    if isinstance(warm_start, Mapping) and isinstance(warm_start.get("parameters"), Mapping):
        return warm_start["parameters"]  # a whole design.json record
    return warm_start


def _warm_restart(warm_start: Design | Mapping[str, object] | None) -> WarmStart | None:
    if isinstance(warm_start, Design):
        return warm_start.warm
    if isinstance(warm_start, Mapping) and isinstance(warm_start.get("restart"), Mapping):
        return WarmStart.from_dict(warm_start["restart"])
    return None


def _initial_values(spec: Spec, space: DesignSpace, warm_start: Design | Mapping[str, object] | None) -> np.ndarray:
    if warm_start is not None:
        params = _warm_parameters(warm_start)
        if not isinstance(params, Mapping):
            raise SpecError("warm_start", type(warm_start).__name__, "a Design or a mapping of design parameters")
        missing = [n for n in space.names if n not in params]
        if missing:
            raise SpecError("warm_start", sorted(params), "a value for every design variable", f"missing {missing}")
        try:
            values = np.array([params[n] for n in space.names], dtype=float)
        except (TypeError, ValueError):
            raise SpecError("warm_start", dict(params), "a number for every design variable") from None
        _check_values(space, values, "warm_start")
        return values
    if spec.design.initial:
        return np.array(spec.design.initial, float)
    values = design_values(spec, space.names)
    _check_values(space, values, "spec")
    return values


def _check_goals(spec: Spec) -> None:
    """Reject goals no response can meet: a peak limit below the settling band around T_d."""
    g, target = spec.goals, spec.scenario.desired_torque
    band_top = target * (1.0 - SETTLING_BAND)
    if g.peak_torque < band_top:
        raise SpecError("goals.peak_torque", g.peak_torque, f">= {band_top:g} N m, the bottom of the ±2 % band "
                        f"around scenario.desired_torque = {target:g}", "a response must reach T_d to settle")


@dataclass(frozen=True)
class _Start:
    """Where one IPOPT solve starts: a design point ``u`` and what it carries along.

    ``restart`` (an earlier final NLP: the same samples, windows and multipliers), ``previous``
    (the last round's solve: its multipliers on the rows both NLPs share) or neither, with
    ``warm`` saying whether the point is an earlier answer (a small barrier) or a cold start.
    """

    u: np.ndarray
    warm: bool = False
    restart: WarmStart | None = None
    previous: _Solve | None = None

    def options(self, starts: StartSettings) -> Mapping[str, object]:
        if self.restart is not None:
            return starts.restart
        if self.previous is not None:
            return starts.next_round
        return starts.warm if self.warm else starts.cold


class _Optimiser:
    """One :func:`optimise` call: its problem, settings, counters and round log."""

    def __init__(self, spec: Spec, settings: DesignSettings, report: Progress) -> None:
        self.spec, self.settings, self.report = spec, settings, report
        self.space = design_space(spec)
        self.counter = _Counter()
        self.records: list[RoundRecord] = []
        self.t_start = time.perf_counter()

    def solve(self, samples: Sequence[PlantCase], start: _Start, label: str) -> _Solve:
        spec, space, counter = self.spec, self.space, self.counter
        restart = start.restart if start.restart is not None and start.restart.samples == tuple(samples) else None
        if restart is not None:
            windows = restart.windows
        else:
            start = dataclasses.replace(start, restart=None)
            at_start = nlp_spec(with_values(spec, space, space.from_unit(start.u)))
            windows = case_windows(at_start, samples, horizon_samples(spec), self.settings.nlp)
            counter.simulations += len(samples)
        tr = transcribe(nlp_spec(spec), space, samples, windows, settings=self.settings.nlp,
                        ipopt_options=start.options(self.settings.starts), progress=self.report,
                        progress_label=label)
        args = {"x0": tr.start_point(start.u)}
        if restart is not None and restart.x.size == tr.n_x and restart.lam_g.size == tr.lbg.size:
            args = {"x0": restart.x, "lam_x0": restart.lam_x, "lam_g0": restart.lam_g}
        elif start.previous is not None:
            lam_x = np.zeros(tr.n_x)
            lam_x[tr.layout["u"]] = start.previous.lam_x[start.previous.transcription.layout["u"]]
            args["lam_x0"] = lam_x
            args["lam_g0"] = tr.carry_multipliers(start.previous.transcription, start.previous.lam_g)
        t0 = time.perf_counter()
        with reraise_swallowed():  # IPOPT turns Ctrl-C into a failed start: make it an interrupt again
            sol = tr.solver(lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg, ubg=tr.ubg, **args)
        counter.solve_time += time.perf_counter() - t0
        st = tr.solver.stats()
        iterations = int(st.get("iter_count", 0))
        counter.iterations += iterations
        counter.solves += 1
        counter.evaluations += int(st.get("n_call_nlp_g", 0)) + int(st.get("n_call_nlp_jac_g", 0))

        def vector(key: str) -> np.ndarray:
            return np.asarray(sol[key].full(), float).ravel()

        return _Solve(vector("x"), vector("lam_x"), vector("lam_g"), str(st.get("return_status", "unknown")),
                      iterations, float(sol["f"]), tr, tuple(windows))

    def solve_round(self, samples: Sequence[PlantCase], starts: Sequence[_Start], spares: Spares,
                    rnd: int) -> list[_Solve]:
        """Solve from every start (plus fallbacks while none converged); best first."""
        solves: list[_Solve] = []
        queue = list(starts)
        executor = executor_for(self.spec.compute)
        warm = bool(queue) and queue[-1].warm  # as the last start given

        def fallback() -> None:  # a screened start while none converged (and fallbacks are left)
            if not queue and not any(s.ok for s in solves) and spares.fallbacks > 0:
                spares.fallbacks -= 1
                spare = spares.pop()
                if spare is not None:
                    self.report(f"no start converged to a feasible point ({solves[-1].status}); trying a screened start")
                    queue.append(_Start(spare, warm=warm))

        if executor.remote and len(queue) > 1 and all(s.restart is None and s.previous is None for s in queue):
            solves, queue = self.solve_remote(executor, samples, queue, rnd), []
            fallback()
        while queue:
            start = queue.pop(0)
            self.report(f"round {rnd}/{self.spec.design.max_rounds}, start {len(solves) + 1}: IPOPT on "
                        f"{len(samples)} cases")
            solves.append(self.solve(samples, start, f"round {rnd}, start {len(solves) + 1}, "))
            fallback()
        solves = sorted(solves, key=_Solve.rank)
        if solves[0].transcription is None:  # solved on a worker: its NLP rebuilt here, where it is used
            best = solves[0]
            solves[0] = dataclasses.replace(best, transcription=transcribe(
                nlp_spec(self.spec), self.space, samples, best.windows, settings=self.settings.nlp))
        return solves

    def solve_remote(self, executor, samples: Sequence[PlantCase], starts: Sequence[_Start], rnd: int) -> list[_Solve]:
        """A round's independent starts as one batch on a cluster (each task one IPOPT solve);
        the same solves as one after the other here (IPOPT is deterministic), in start order."""
        spec_mapping = spec_to_mapping(self.spec)

        def done(count: int) -> None:
            self.report(f"round {rnd}/{self.spec.design.max_rounds}: {count} of {len(starts)} starts solved "
                        f"on {executor.name}")

        self.report(f"round {rnd}/{self.spec.design.max_rounds}: {len(starts)} starts, IPOPT on {len(samples)} "
                    f"cases each, on {executor.name}")
        out = executor.map(_start_task, [(spec_mapping, self.settings, tuple(samples), start.u, start.warm)
                                         for start in starts], done)
        for _, counted in out:
            self.counter.add(counted)
        return [solve for solve, _ in out]

    def search_set(self) -> list[PlantCase]:
        """The worst-case search: the verification's grid, seeded plant draws, the box's vertices."""
        spec, search = self.spec, self.settings.search
        grid = stiffness_grid(spec, spec.verify.grid_points)
        rng = np.random.default_rng([spec.design.seed, 1])  # independent of the screening stream
        corners = tolerance_vertices(spec, stiffness_grid(spec, search.corner_stiffness_points), "search corner")
        return [PlantCase(float(k), (), "search grid") for k in grid] + plant_draws(
            spec, rng, search.worst_case_draws, "search draw") + corners

    def adversarial(self, candidate: Spec, results: Sequence[CaseResult]) -> list[CaseResult]:
        """The cases the adversarial search finds violating a goal, each judged by simulation
        (empty when it finds none, or when ``settings.search.adversarial_starts`` is 0, or it is
        None and ``verify.search_starts`` is 0: the design searches as verify will)."""
        n = self.settings.search.adversarial_starts
        n = candidate.verify.search_starts if n is None else n
        if n == 0:
            return []
        starts = {g.name: adversarial_starts(results, g.name, n) for g in GOALS}
        self.report(f"searching every goal's worst case over K_e and the tolerance box ({n} start(s) each)")
        found = worst_case_search(candidate, starts)
        violating = [dataclasses.replace(r.worst, origin="adversarial search")
                     for g in GOALS if (r := found.get(g.name)) is not None and r.value > g.limit(candidate.goals)]
        return list(evaluate_cases(candidate, violating)) if violating else []

    def stats(self, status: str, rounds: int) -> SolverStats:
        c, spec = self.counter, self.spec
        return SolverStats(
            solver="ipopt", status=status, iterations=c.iterations, wall_time=time.perf_counter() - self.t_start,
            solve_time=c.solve_time, rounds=rounds, multistart_runs=c.solves, simulations=c.simulations,
            nlp_evaluations=c.evaluations, hessian=str(self.settings.nlp.ipopt.get("hessian_approximation", "")),
            horizon=horizon_samples(spec) * spec.controller.sample_time, round_log=tuple(self.records),
        )


def adversarial_starts(results: Sequence[CaseResult], goal: str, n: int) -> list[PlantCase]:
    """A goal's ``n`` search starts among judged cases: its worst at the nominal plant (the grid,
    the samples), its worst draw and its worst point of the box (corners, cases added), in turn,
    as verify takes its worst grid point, draw and vertex in turn."""
    kinds: dict[str, list[PlantCase]] = {"nominal": [], "draw": [], "box": []}
    for r in sorted(results, key=lambda r: -r.goal(goal).ratio):
        kinds["nominal" if not r.case.plant_scale else "draw" if "draw" in r.case.origin else "box"].append(r.case)
    return starts_in_turn(list(kinds.values()), n)


def _start_task(spec_mapping: dict, settings: DesignSettings, samples: tuple[PlantCase, ...], u: np.ndarray,
                warm: bool) -> tuple[_Solve, _Counter]:
    """One start's solve, where a cluster worker runs it: the spec rebuilt from its mapping, the
    solve without its NLP (CasADi objects do not pickle; the caller rebuilds the best one's),
    and what it counted."""
    run = _Optimiser(spec_from_mapping(spec_mapping), settings, lambda message: None)
    solve = run.solve(samples, _Start(u, warm=warm), "")
    return dataclasses.replace(solve, transcription=None), run.counter


def _eq22_ratio(design_spec: Spec, samples: Sequence[PlantCase]) -> float:
    imp = design_spec.impedance
    required = eq22_required_damping(imp.mass, imp.stiffness, np.array([s.env_stiffness for s in samples]))
    return float(np.min(lowest_damping(design_spec) / required))


def _first_samples(spec: Spec, warm_start: Design | Mapping[str, object] | None) -> list[PlantCase]:
    """The log-spaced stiffness samples, plus the cases an earlier design had added."""
    samples = [PlantCase(float(k)) for k in stiffness_grid(spec, spec.design.stiffness_samples)]
    restart = _warm_restart(warm_start)
    extra = restart.samples if restart is not None else warm_start.samples if isinstance(warm_start, Design) else ()
    known = {(s.env_stiffness, s.plant_scale) for s in samples}
    return samples + [s for s in extra if (s.env_stiffness, s.plant_scale) not in known]


def optimise(spec: Spec, *, progress: Progress | None = None,
             warm_start: Design | Mapping[str, object] | None = None,
             settings: DesignSettings = DEFAULT_SETTINGS) -> Design:
    """Find design parameters meeting every goal over the stiffness range and plant tolerances.

    Parameters
    ----------
    spec : Spec
        Plant, controller, goals and the ``[design]`` problem (variables, bounds, sampling).
    progress : callable, optional
        Receives a one-line message per stage (screening, each solve, each round).
    warm_start : Design or mapping, optional
        An earlier :class:`Design`, or a ``design.json`` record (``read_design(path)``): the
        final NLP restarts exactly (its samples, windows and multipliers) and ends in a few
        iterations at the same design. A plain mapping of design parameters starts there
        (primal point only). Screening is skipped either way.
    settings : DesignSettings
        How the NLP is built and solved (:mod:`fuzzimp.design.optimisation.settings`).

    Returns
    -------
    Design
        ``feasible`` is False when a goal, eq. 22 or a post-check is still violated after the
        last round.

    Raises
    ------
    SpecError
        Bad variables (e.g. widths with the table controller), a start outside the bounds,
        a warm start missing variables.
    SolverFailure
        IPOPT did not converge (status not in :data:`CONVERGED_STATUSES`) from any start.

    Examples
    --------
    A force step on a surface of 5-20 N m/rad, two stiffness samples, one round, nominal plant:

    >>> from fuzzimp.specs import load_spec
    >>> from importlib import resources
    >>> spec = load_spec(resources.files("fuzzimp.specs") / "quick.toml")  # a 1 s design problem
    >>> design = optimise(spec)
    >>> design.feasible, design.stats.solver, sorted(design.parameters)[:2]
    (True, 'ipopt', ['impedance.damping', 'impedance.mass'])
    """
    run = _Optimiser(spec, settings, progress or (lambda message: None))
    space, counter, d, search_settings = run.space, run.counter, spec.design, settings.search
    _check_goals(spec)
    samples = _first_samples(spec, warm_start)
    restart = _warm_restart(warm_start)
    u_init = space.to_unit(_initial_values(spec, space, warm_start))
    first = u_init if warm_start is not None else repair(spec, space, u_init, search_settings)

    def screened(simulations: int) -> None:
        counter.simulations += simulations
        run.report(f"screened {search_settings.screen_candidates} seeded start points by simulation")

    spares = Spares(spec, space, samples, u_init, first, screened, enabled=warm_start is None,
                    settings=search_settings)
    # The initial point (raised onto eq. 22) always starts; further starts come from screening.
    warm = warm_start is not None
    starts = [_Start(first, warm=warm, restart=restart)] + [
        _Start(u) for u in (spares.pop() for _ in range(d.multistart - 1) if not warm) if u is not None]
    spares.fallbacks = search_settings.fallback_starts if not warm else 0
    search = run.search_set()
    best: _Solve | None = None
    for rnd in range(1, d.max_rounds + 1):
        solves = run.solve_round(samples, starts, spares, rnd)
        spares.fallbacks = 0  # later rounds start from the current design
        best = solves[0]
        if not (best.ok or best.infeasible):
            advice = (f": raise design.max_iterations (now {d.max_iterations}; a loop with a long delay line can "
                      "need several times more)" if best.status == "Maximum_Iterations_Exceeded" else "")
            raise SolverFailure(f"IPOPT did not converge in round {rnd} from any of {len(solves)} start(s){advice}",
                                best.status, run.stats(best.status, rnd))
        values = ordered(spec, space, best.transcription.design_point(best.x))
        candidate = with_values(spec, space, values)
        sample_results = evaluate_cases(candidate, samples)
        everything = sample_results + evaluate_cases(candidate, search)
        counter.simulations += len(samples) + len(search)
        if all(r.feasible for r in everything) and not best.infeasible:
            # Met everywhere it was sampled: search between the samples, as verify will.
            found = run.adversarial(candidate, everything)
            everything = (*everything, *found)
            counter.simulations += len(found)
        index, goal, ratio = worst_violation(everything)
        worst = everything[index]
        violated = not all(r.feasible for r in everything)
        margin = None if run.settings.nlp.stiffness_margin_rows else margin_postcheck(candidate)
        if margin is not None and not margin.passed and best.ok and rnd < d.max_rounds:
            # unstable above the range, where the verification proves the margin: the next rounds
            # keep the loop decaying there (rows that only perturb IPOPT's path while not needed)
            run.settings = dataclasses.replace(run.settings, nlp=dataclasses.replace(run.settings.nlp,
                                                                                     stiffness_margin_rows=True))
            run.report(f"round {rnd}: {margin.where}, below {margin.limit:.6g}: the next rounds keep the loop "
                       "decaying up to there")
            violated = True
        added = None
        if violated and best.ok and rnd < d.max_rounds and index >= len(samples):
            added = dataclasses.replace(worst.case, origin=f"worst case, round {rnd}")
        run.records.append(RoundRecord(rnd, len(samples), best.status, sum(s.iterations for s in solves),
                                       best.objective, worst.case.label, goal, ratio, added.label if added else ""))
        run.report(f"round {rnd}: {best.status} after {run.records[-1].iterations} iterations; worst {goal} "
                   f"{ratio:.3g} x limit at {worst.case.label}" + ("; adding it" if added else ""))
        if not violated or best.infeasible:
            break
        if added:
            samples.append(added)
        # re-solve warm from the current design, windows refreshed there
        starts = [_Start(space.to_unit(values), warm=True, previous=best)]
    bad = list(violated_goals(everything))
    eq22 = _eq22_ratio(candidate, samples)
    if d.stability == "eq22" and eq22 < 1.0 - search_settings.eq22_tolerance:
        bad.append("eq22")
    postchecks = linear_postchecks(candidate)
    bad += [c.name for c in postchecks if not c.passed]
    baseline = evaluate_cases(spec, samples)
    counter.simulations += len(samples)
    return Design(
        parameters=types.MappingProxyType(dict(zip(space.names, (float(v) for v in values)))),
        objective=weighted_objective(spec.goals, sample_results), goals=tuple(sample_results),
        worst_case=worst, feasible=not bad, violated=tuple(bad), samples=tuple(samples), spec=candidate,
        stats=run.stats(best.status, len(run.records)), eq22_ratio=eq22, postchecks=postchecks, baseline=baseline,
        warm=WarmStart(tuple(samples), best.transcription.windows, best.x, best.lam_x, best.lam_g), problem=spec,
    )
