r"""Motor parameters from a free-space log: least squares on the toolkit's own plant graph.

The model is the one everything else simulates: :func:`~fuzzimp.design.model.plant.plant_ode`
with the spec's transmission, loads and driver (free space, no contact torque), integrated by
the loop's RK4 (:func:`~fuzzimp.design.model.loop.rk4_plant_step`) over each logged interval
with the logged command held (zero-order hold, as a digital drive applies it; shifted by
``identify.command_delay_samples`` rows where the drive applies it later). The log may be
sampled unevenly: each interval has its own step. A measured signal moving against the spec's
model on the logged command is refused by name before the fit (a sign convention).

Estimation (single shooting, well conditioned: the plant's speed and current are stable modes
and position is their integral, so one rollout over the log stays bounded)
---------------------------------------------------------------------------------------------
The unknowns are the ``identify.parameters`` scaled by the spec's values, x_k = p_k / p_k⁰, and
the initial state (θ₀ where position is measured or cosine gravity makes the motion depend on
it, ω₀ and i₀). The residual of each measured
signal s (position [rad, output side], speed [rad/s, motor side], current [A]) is divided by a
noise level σ_s, and IPOPT minimises

.. math:: \tfrac12 \sum_s \sum_k \big((y_s(t_k; x) - \tilde y_{s,k}) / σ_s\big)^2
          + \tfrac12 \sum_j \big((x_j - 1) / P\big)^2

with the Gauss-Newton Hessian JᵀJ (+ the prior's) as its Hessian (``hess_lag``), from the
spec's values and ``identify.multistart - 1`` draws within ×/÷ 2 of them; the lowest cost wins.
σ_s is first each signal's spread, then (a second solve from the first's answer) each signal's
residual RMS, the maximum-likelihood weights of independent Gaussian noise per signal. The last
term is a weak prior, ±P = ±100 % of the spec's values: it decides only the directions the log
cannot see (below) and moves an identified parameter by a reported fraction of its standard
error (``prior_shift``, far below 1 on any usable log).

Standard errors, correlations, and what the log cannot identify
----------------------------------------------------------------
At the solution, with J the residual Jacobian in relative coordinates (δp/p) and s² the
residual variance per degree of freedom, the data's information about the parameters is the
Schur complement H of JᵀJ onto them (the initial state marginalised). Its eigen-directions v
with λ ≤ 1e-11 λ_max are **structural**: the signals do not change at all to first order when the
parameters move as p_k ∝ s^{v_k} (from command and position or speed alone, for instance, the
motor's five parameters reach the signals only through the three coefficients of ω_n/U_c).
Directions whose one-standard-error spread s/√λ exceeds ``identify.max_relative_error`` are
**practical**: the model could tell them apart, this log does not (the seed's textbook motor's
back-emf term K² is 0.1 % of b R, so J, b and K scaled together barely change its response).
Both are reported as named combinations (exponents per parameter, one basis vector per pivot
parameter), never as numbers. A parameter is identified when it has no component along a
structural direction and its standard error s √((H⁺)_jj) is within ``max_relative_error``; its
standard error and correlations are then those of a linearised, Gaussian least-squares estimate.

All of that assumes the model explains the log. A model that does leaves each signal a residual
of noise, independent of the command; one that does not (a delay left out, friction or dynamics
it lacks) leaves the command's trace in it. :func:`input_correlation` measures that trace (the
residual's cross-correlation with the command, in standard deviations under independence,
allowing both to be coloured); above :data:`MISFIT` the fit is reported as not fitting and
nothing as identified.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fuzzimp.design.identify.box import IdentifiedBox, identified_box, with_box
from fuzzimp.design.identify.log import Log, noise_level, theta0_free
from fuzzimp.design.model.loop import RK4_ACCURACY_LIMIT, rk4_plant_step
from fuzzimp.design.spec_sections import MAX_DELAY_SAMPLES
from fuzzimp.design.model.plant import plant_ode, plant_parameters, state_space
from fuzzimp.design.spec import Spec
from fuzzimp.errors import CostLimitError, SolverFailure, SpecError
from fuzzimp.interrupts import reraise_swallowed
from fuzzimp.limits import charge, charge_array, current

__all__ = ["PARAMETER_INFO", "Estimate", "Direction", "MotorFit", "identify_motor", "unknowns_of", "value_of",
           "applied_command"]

PARAMETER_INFO = {  # name -> (symbol, unit)
    "motor.inertia": ("J_m", "kg m^2"),
    "motor.damping": ("b_m", "N m s/rad"),
    "motor.emf_constant": ("K_em", "V s/rad"),
    "motor.torque_constant": ("K_T", "N m/A"),
    "motor.resistance": ("R", "ohm"),
    "motor.inductance": ("L", "H"),
    "transmission.link_inertia": ("J_link", "kg m^2"),
    "transmission.link_damping": ("b_link", "N m s/rad"),
    "loads.viscous_friction": ("b_v", "N m s/rad"),
    "loads.coulomb_friction": ("T_c", "N m"),
}
PRIOR_SPREAD = 1.0  # P: the spec's values as a ±100 % prior on every parameter
STRUCTURAL = 1e-11  # eigenvalue of the information, relative to the largest, below which a direction is unseen
START_SPREAD = math.log(2.0)  # multistart draws: log-uniform within ×/÷ 2 of the spec's values
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")  # IPOPT's statuses of a converged solve
STATIONARY = 1e-8  # relative gradient norm accepted as a solution when IPOPT stops on a tiny step
REWEIGHTS = 4  # re-weighted solves at most
RESIDUAL_FLOOR = 1e-6  # σ_s never below this fraction of the signal's spread (a noise-free log)
EXPONENT_ZERO = 0.02  # exponents below this (the largest being 1) are left out of a direction's text
BYTES_PER_ROW_SUBSTEP = 7_500  # the fit's peak memory per row and RK4 substep (300,000 rows: 2.0 GiB, measured)
CONVENTION = 0.2  # a signal correlating below minus this with the spec's model on the log is of the other sign
MISFIT = 5.0  # residual-command correlation, in standard deviations, above which the model does not explain a signal
RESOLVED = 1e-4  # a residual below this fraction of its signal's spread is the RK4's own error, not judged
INPUT_LAGS = 100  # rows after a command over which its trace in the residual is looked for


@dataclass(frozen=True)
class Estimate:
    """One parameter: where the fit started, the value identified.toml gets, and whether the log identifies it."""

    name: str
    start: float
    value: float
    identified: bool
    standard_error: float | None  # absolute, same unit as value; None when not identified
    relative_error: float | None  # standard error / value (from the information, also when not identified)
    reason: str = ""  # why not identified

    @property
    def symbol(self) -> str:
        return PARAMETER_INFO[self.name][0]

    @property
    def unit(self) -> str:
        return PARAMETER_INFO[self.name][1]


@dataclass(frozen=True)
class Direction:
    """A combination the log cannot identify: moving p_k ∝ s^{exponent_k} leaves the signals unchanged
    (``structural``) or changes them by less than the noise allows to resolve (``practical``)."""

    kind: str
    exponents: dict[str, float]  # every parameter's, unrounded (the text shows those of at least EXPONENT_ZERO)
    spread: float | None  # one standard error of t along it (p_k ∝ exp(t exponent_k)); None when structural

    def text(self) -> str:
        terms = " · ".join(f"{PARAMETER_INFO[name][0]}^{e:+.2f}" for name, e in self.exponents.items()
                           if abs(e) >= EXPONENT_ZERO)
        if self.kind == "structural":
            return (f"{terms} is not resolved by the measured signals: moving the parameters together this way "
                    "changes them by nothing measurable (structural, or nearly)")
        size = (f"±{100 * math.expm1(self.spread):.2g} %" if self.spread < 0.25
                else f"a factor of {math.exp(self.spread):.2g} either way")
        return f"{terms} changes the signals by less than their noise: one standard error along it is {size}"


@dataclass(frozen=True)
class MotorFit:
    """What :func:`identify_motor` found (written to identify.json by reports/identify.py)."""

    spec: Spec  # the input spec with the fitted motor values
    estimates: tuple[Estimate, ...]
    correlations: np.ndarray  # among the identified estimates, in their order
    directions: tuple[Direction, ...]
    residual_rms: dict[str, float]  # per measured signal, in its unit
    initial_state: dict[str, float]
    time: np.ndarray
    measured: dict[str, np.ndarray]
    simulated: dict[str, np.ndarray]
    starts: tuple[dict, ...]  # per start: its scaled values, IPOPT status, cost
    status: str
    cost: float
    samples: int
    substeps: int
    prior_shift: float  # the prior's largest pull on an identified parameter, in its standard errors
    emf_tied: bool
    misfits: dict[str, float]  # signals the model does not explain: their residual's input_correlation
    noise_levels: dict[str, float]  # each signal's noise level estimated from the log alone (information)
    input_correlations: dict[str, float]  # every signal's input_correlation (standard deviations)
    # Σ of the estimated parameters' log values (the data's information inverted where it sees), and
    # each parameter's component along the directions it does not see at all
    covariance: np.ndarray | None = None
    blind: np.ndarray | None = None
    box: IdentifiedBox | None = None  # the [uncertainty] box the fit supports (fuzzimp.design.identify.box)
    friction_test: dict | None = None  # identify.friction = "auto": the fit with Coulomb friction, and its outcome
    flags: tuple[str, ...] = ()  # implausible answers the log cannot rule out (a damping many times the datasheet's)
    delay_test: dict | None = None  # identify.max_command_delay_samples > 0: the delay's profile and its estimate

    @property
    def model_fits(self) -> bool:
        return not self.misfits

    @property
    def identified(self) -> tuple[Estimate, ...]:
        return tuple(e for e in self.estimates if e.identified)


def unknowns_of(spec: Spec) -> tuple[str, ...]:
    """The parameters a fit estimates (``identify.parameters``), each with a positive start."""
    for k, name in enumerate(spec.identify.parameters):
        value = value_of(spec, name)
        if not value > 0:
            raise SpecError(name, value, "a positive start for identify (the fit is scaled by the spec's value)",
                            f"listed in identify.parameters[{k}]")
    return spec.identify.parameters


def value_of(spec: Spec, name: str) -> float:
    """The spec's value of an ``identify.parameters`` name (``"motor.inertia"``, ``"loads.coulomb_friction"``)."""
    section, field = name.split(".", 1)
    return float(getattr(getattr(spec, section), field))


def _replaced(spec: Spec, names: tuple[str, ...], values) -> dict:
    """The estimated fields as a mapping for :func:`plant_parameters`, K_em following K_T when tied."""
    out = dict(zip(names, values))
    if spec.identify.emf_equals_torque_constant and "motor.torque_constant" in out:
        out["motor.emf_constant"] = out["motor.torque_constant"]
    return out


def _fitted_spec(spec: Spec, names: tuple[str, ...], values: np.ndarray) -> Spec:
    changes: dict[str, dict[str, float]] = {}
    for name, value in _replaced(spec, names, [float(v) for v in values]).items():
        section, field = name.split(".", 1)
        changes.setdefault(section, {})[field] = value
    return dataclasses.replace(spec, **{section: dataclasses.replace(getattr(spec, section), **fields)
                                        for section, fields in changes.items()})


def _substeps(spec: Spec, log: Log) -> int:
    """RK4 substeps per logged interval keeping h|λ| within the loop's accuracy limit (the longest
    interval sets them: one rollout holds them fixed), within the run's substep and memory limits."""
    steps = np.diff(log.time)
    rate = float(np.max(np.abs(np.linalg.eigvals(state_space(spec).A))))
    n, J = spec.transmission.speed_ratio, float(plant_parameters(spec)[0])
    rate = max(rate, n * spec.loads.coulomb_friction / (spec.loads.friction_smoothing * J))
    k = int(np.argmax(steps))
    needed = max(1, math.ceil(rate * float(steps[k]) / RK4_ACCURACY_LIMIT))
    limits = current()
    if needed > limits.substeps:
        raise CostLimitError(
            f"identify: the log's longest interval, {steps[k]:.3g} s (line {log.lines[k + 1]} of {log.path}), needs "
            f"{needed:,} RK4 substeps for the plant's fastest mode |λ| = {rate:.3g} rad/s; the limit is substeps = "
            f"{limits.substeps}. Is time in seconds? Else raise the limit with --limit substeps=N")
    charge_array("identify: the fit's derivatives", (len(log.time), needed), BYTES_PER_ROW_SUBSTEP,
                 sizes=f"{len(log.time):,} rows x {needed} RK4 substeps", item=f"{BYTES_PER_ROW_SUBSTEP:,} bytes per row-substep",
                 advice=("so many substeps: is time in seconds? Else " if needed > 20 else "") + "decimate or shorten the log")
    return needed


def applied_command(log: Log, spec: Spec) -> np.ndarray:
    """The command the axis got at each row: the logged one ``identify.command_delay_samples``
    rows earlier (the first row's before the log began)."""
    command, d = log.columns["command"], spec.identify.command_delay_samples
    return command if d == 0 else np.r_[np.full(d, command[0]), command[:-d]]


def _measured(states, spec: Spec) -> dict:
    """The measured signals of the rollout's states (rows θ, ω, i in output coordinates): position
    [rad, output], speed [rad/s, motor side] = ω / n, current [A]. numpy arrays or CasADi rows."""
    return {"position": states[0, :], "speed": states[1, :] / spec.transmission.speed_ratio,
            "current": states[2, :]}


@dataclass
class _Problem:
    """The scaled least-squares problem of one log at one substep count."""

    residual: ca.Function  # (w, weights) -> r
    jacobian: ca.Function  # (w, weights) -> dr/dw
    rollout: ca.Function  # w -> (3, N) states
    solver: ca.Function
    names: tuple[str, ...]
    state_guess: np.ndarray
    state_scale: np.ndarray
    state_free: np.ndarray  # which of (θ₀, ω₀, i₀) are unknowns
    cut: np.ndarray | None = None  # (k, p): the solve keeps cut @ x fixed (the unresolved directions)


def _initial_guess(log: Log, spec: Spec):
    n, cols = spec.transmission.speed_ratio, log.columns
    guess = np.array([cols["position"][0] if "position" in cols else spec.scenario.start_position,
                      n * cols["speed"][0] if "speed" in cols else 0.0,
                      cols["current"][0] if "current" in cols else 0.0])
    scale = np.array([float(np.std(cols["position"])) if "position" in cols else 1.0,
                      n * float(np.std(cols["speed"])) if "speed" in cols else 1.0,
                      float(np.std(cols["current"])) if "current" in cols else 1.0])
    free = np.array([theta0_free(spec, cols), True, True])
    return guess, np.where(scale > 0, scale, 1.0), free


def _build(log: Log, spec: Spec, names: tuple[str, ...], substeps: int, max_iterations: int,
           cut: np.ndarray | None = None) -> _Problem:
    p_count = len(names)
    guess, scale, free = _initial_guess(log, spec)
    w = ca.MX.sym("w", p_count + int(free.sum()))
    weights = ca.MX.sym("weights", len(log.signals))
    start = np.array([value_of(spec, name) for name in names])
    p = plant_parameters(spec, _replaced(spec, names, [start[k] * w[k] for k in range(p_count)]))
    x0, j = [], p_count
    for k in range(3):
        if free[k]:
            x0.append(guess[k] + scale[k] * w[j])
            j += 1
        else:
            x0.append(ca.MX(guess[k]))
    x0 = ca.vertcat(*x0)
    step = rk4_plant_step(plant_ode(spec.loads.gravity_mode), substeps)
    time = log.time
    controls = ca.DM(np.vstack([applied_command(log, spec)[:-1], np.diff(time)]))
    states = ca.horzcat(x0, step.mapaccum("identify_rollout", len(time) - 1)(x0, controls, p))
    model = _measured(states, spec)
    r = ca.vertcat(*[weights[k] * (model[s].T - log.columns[s]) for k, s in enumerate(log.signals)])
    jac = ca.jacobian(r, w)
    prior = np.r_[np.full(p_count, 1.0 / PRIOR_SPREAD**2), np.zeros(w.numel() - p_count)]
    objective = 0.5 * ca.sumsqr(r) + 0.5 * ca.sumsqr((w[:p_count] - 1) / PRIOR_SPREAD)
    lam_f = ca.MX.sym("lam_f")
    g = ca.MX(0, 1) if cut is None else ca.mtimes(ca.DM(cut), w[:p_count])  # linear: no Hessian term
    hess = ca.Function("identify_gn_hessian", [w, weights, lam_f, ca.MX.sym("lam_g", g.numel())],
                       [ca.triu(lam_f * (jac.T @ jac + ca.diag(prior)))])
    solver = ca.nlpsol("identify", "ipopt", {"x": w, "p": weights, "f": objective, "g": g}, {
        "hess_lag": hess, "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
        "ipopt.max_iter": max_iterations, "ipopt.tol": 1e-10, "ipopt.acceptable_iter": 0,
        "ipopt.obj_scaling_factor": 1.0 / max(1, len(time) * len(log.signals))})
    return _Problem(residual=ca.Function("identify_residual", [w, weights], [r]),
                    jacobian=ca.Function("identify_jacobian", [w, weights], [jac]),
                    rollout=ca.Function("identify_states", [w], [states]),
                    solver=solver, names=names, state_guess=guess, state_scale=scale, state_free=free, cut=cut)


def _solve(problem: _Problem, start: np.ndarray, weights: np.ndarray, p_count: int):
    """IPOPT from ``start`` (keeping ``problem.cut @ x`` at its start value).

    A solve IPOPT ends otherwise than converged (a step below the iterate's precision, the
    iteration limit reached while circling the optimum of a flat valley) is accepted, and said
    so in the status, only when the answer is stationary: the gradient (projected on the cut)
    at most :data:`STATIONARY` of the largest column-residual product.
    """
    bound = np.zeros(0) if problem.cut is None else problem.cut @ start[:p_count]
    with reraise_swallowed():  # IPOPT turns Ctrl-C into a failed solve: make it an interrupt again
        sol = problem.solver(x0=start, p=weights, lbx=-np.inf, ubx=np.inf, lbg=bound, ubg=bound)
    w, status = np.array(sol["x"]).ravel(), problem.solver.stats()["return_status"]
    converged = status in CONVERGED
    if not converged:
        level = _stationarity(problem, w, weights, p_count)
        converged = level <= STATIONARY
        status = f"{status} (stationary to {level:.1e})" if converged else status
    return w, float(sol["f"]), status, converged


def _solve_physical(problem: _Problem, start: np.ndarray, weights: np.ndarray, p_count: int):
    """:func:`_solve`, where an answer with a parameter <= 0 (they are free to cross 0, for
    IPOPT's sake) does not count as converged, and says so."""
    w, cost, status, converged = _solve(problem, start, weights, p_count)
    if converged and np.any(w[:p_count] <= 0):
        status, converged = status + " at a non-physical point (a parameter <= 0)", False
    return w, cost, status, converged


def _stationarity(problem: _Problem, w: np.ndarray, weights: np.ndarray, p_count: int) -> float:
    J = np.asarray(problem.jacobian(w, weights))
    r = np.asarray(problem.residual(w, weights)).ravel()
    g = J.T @ r
    g[:p_count] += (w[:p_count] - 1) / PRIOR_SPREAD**2
    if problem.cut is not None:
        C = problem.cut
        g[:p_count] -= C.T @ np.linalg.solve(C @ C.T, C @ g[:p_count])
    scale = float(np.max(np.linalg.norm(J, axis=0)) * np.linalg.norm(r)) or 1.0
    return float(np.linalg.norm(g)) / scale


def _residual_rms(problem: _Problem, w: np.ndarray, log: Log) -> np.ndarray:
    r = np.asarray(problem.residual(w, np.ones(len(log.signals)))).ravel()
    return np.sqrt(np.mean(r.reshape(len(log.signals), -1) ** 2, axis=1))


GRAVITY_ANGLES = 8  # start angles tried, over a turn, when only cosine gravity sees the position


def _start_state(problem: _Problem, log: Log, weights: np.ndarray, p_count: int) -> np.ndarray:
    """The initial-state unknowns' start: the log's first values, and where the position is not
    logged but cosine gravity sees it, the best of :data:`GRAVITY_ANGLES` angles over a turn (a
    fit from one start can settle at the mirror angle, where cos agrees and sin does not)."""
    nuisance = np.zeros(int(problem.state_free.sum()))
    if "position" in log.columns or not problem.state_free[0]:
        return nuisance
    base = np.ones(p_count)

    def cost(angle: float) -> float:
        trial = nuisance.copy()
        trial[0] = angle - problem.state_guess[0]
        r = np.asarray(problem.residual(np.r_[base, trial], weights)).ravel()
        return float(r @ r)

    angles = [-math.pi + 2 * math.pi * k / GRAVITY_ANGLES for k in range(GRAVITY_ANGLES)]
    nuisance[0] = min(angles, key=cost) - problem.state_guess[0]
    return nuisance


def _fit(first: _Problem, rebuild, log: Log, spec: Spec, p_count: int, say):
    """Pass 1 from every start with spread weights, then from the best with residual weights
    (``rebuild(cut)`` makes the problem that keeps ``cut @ x`` fixed)."""
    spread = np.array([max(float(np.std(log.columns[s])), 1e-300) for s in log.signals])
    rng = np.random.default_rng(spec.identify.seed)
    nuisance = _start_state(first, log, 1.0 / spread, p_count)
    starts, best = [], None
    for k in range(spec.identify.multistart):
        x = np.ones(p_count) if k == 0 else np.exp(rng.uniform(-START_SPREAD, START_SPREAD, p_count))
        say(f"start {k + 1} of {spec.identify.multistart}: IPOPT")
        w, cost, status, converged = _solve_physical(first, np.r_[x, nuisance], 1.0 / spread, p_count)
        starts.append({"start": [float(v) for v in x], "status": status, "cost": cost})
        if converged and (best is None or cost < best[1]):
            best = (w, cost)
    if best is not None and "position" not in log.columns and first.state_free[0]:
        # cos θ is even: the mirror start angle fits nearly as well and is a local optimum of its
        # own; the fit from there is kept when better
        mirror = best[0].copy()
        theta = first.state_guess[0] + first.state_scale[0] * mirror[p_count]
        mirror[p_count] = (-theta - first.state_guess[0]) / first.state_scale[0]
        say("the mirror start angle (cos θ is even): IPOPT")
        w, cost, status, converged = _solve_physical(first, mirror, 1.0 / spread, p_count)
        starts.append({"start": "mirror angle of the best", "status": status, "cost": cost})
        if converged and cost < best[1]:
            best = (w, cost)
    if best is None:
        raise SolverFailure(f"identify: IPOPT converged from none of the {len(starts)} starts ("
                            + ", ".join(s["status"] for s in starts) + "); raise identify.max_iterations "
                            "or identify.multistart, or check the spec's values against the log")
    # Along an unresolved direction the cost is flat but for the prior, and curved: Gauss-Newton,
    # whose Hessian leaves out the residuals' curvature, crawls along it once the weights are the
    # noise's (the data then outweigh the prior a million-fold). So the re-weighted solves stay on
    # the plane through the first pass's answer orthogonal (in relative terms) to the unresolved
    # directions found there: the first pass, where the prior still counts, chose the point
    # along them; the plane cuts them transversally, so the rest of the fit is free. The weights
    # (1 / each signal's residual RMS) are updated until they settle within 10 %.
    # A re-weighted solve that does not converge (a log so clean that its residual is the RK4's
    # own error, at the precision limit) leaves the last converged answer and its weights.
    w, cost, status = best[0], best[1], "converged"
    weights, problem = 1.0 / spread, first
    for k in range(REWEIGHTS):
        rms = np.maximum(_residual_rms(first, w, log), RESIDUAL_FLOOR * spread)
        if k and np.all(np.abs(weights * rms - 1) < 0.1):
            break
        if k == 0:
            lam, vec = np.linalg.eigh(_information(first, w, 1.0 / rms, p_count)[0])
            unresolved = vec[:, lam <= STRUCTURAL * max(float(lam[-1]), 1e-300)]
            problem = first if not unresolved.size else rebuild(unresolved.T / w[:p_count])
        w_new, cost_new, status_new, converged = _solve(problem, w, 1.0 / rms, p_count)
        if not converged:
            status = f"{status}; a re-weighted solve ended {status_new}: the previous weights kept"
            break
        w, cost, status, weights = w_new, cost_new, status_new, 1.0 / rms
    else:
        status = f"{status}; weights not settled within 10 % after {REWEIGHTS} re-weighted solves"
    return problem, w, cost, status, weights, tuple(starts)


def _pivot_basis(vectors: np.ndarray) -> np.ndarray:
    """Rows spanning the same space, each 1 on its own pivot parameter and 0 on the others'
    pivots (largest |entry| first), scaled to a largest |entry| of 1."""
    basis = vectors.copy()
    pivots = []
    for row in range(basis.shape[0]):
        candidates = np.abs(basis[row]).copy()
        candidates[pivots] = 0.0
        col = int(np.argmax(candidates))
        basis[row] /= basis[row, col]
        for other in range(basis.shape[0]):
            if other != row:
                basis[other] -= basis[other, col] * basis[row]
        pivots.append(col)
    return basis / np.max(np.abs(basis), axis=1, keepdims=True)


def _information(problem: _Problem, w: np.ndarray, weights: np.ndarray, p_count: int):
    """(H, s²): the data's information on the relative parameters, initial state marginalised."""
    J = np.asarray(problem.jacobian(w, weights))
    r = np.asarray(problem.residual(w, weights)).ravel()
    J[:, :p_count] *= w[:p_count]  # d r / d log p
    H = J.T @ J
    hpp, hpz, hzz = H[:p_count, :p_count], H[:p_count, p_count:], H[p_count:, p_count:]
    info = hpp - hpz @ np.linalg.pinv(hzz) @ hpz.T if hzz.size else hpp
    dof = max(1, r.size - len(w))
    return 0.5 * (info + info.T), float(r @ r) / dof


def _analyse(info: np.ndarray, s2: float, names: tuple[str, ...], limit: float):
    """Structural and practical directions; per parameter its relative error and whether identified."""
    lam, vec = np.linalg.eigh(info)
    top = max(float(lam[-1]), 1e-300)
    structural = lam <= STRUCTURAL * top
    spread = np.sqrt(s2 / np.maximum(lam, 1e-300))
    practical = ~structural & (spread > limit)
    seen = ~structural
    cov = s2 * (vec[:, seen] / lam[seen]) @ vec[:, seen].T
    relative = np.sqrt(np.maximum(np.diag(cov), 0.0))
    blind = np.linalg.norm(vec[:, structural], axis=1) if structural.any() else np.zeros(len(names))
    identified = (blind < 1e-6) & (relative <= limit)
    directions = []
    for kind, mask in (("structural", structural), ("practical", practical)):
        if mask.any():
            for row in _pivot_basis(vec[:, mask].T):
                # one standard error of t in p_k ∝ exp(t u_k), u the row as shown
                along = float(np.sqrt(max(row @ cov @ row, 0.0)) / (row @ row))
                directions.append(Direction(kind=kind, spread=None if kind == "structural" else along,
                                            exponents={names[j]: float(e) for j, e in enumerate(row)}))
    return cov, relative, blind, identified, tuple(directions)


def _reason(blind: float, relative: float, limit: float, misfits: dict[str, float]) -> str:
    if misfits:
        return ("the model does not explain the log (" + ", ".join(f"{s}: the residual carries the command, "
                                                                  f"{r:.3g} standard deviations"
                                                                  for s, r in misfits.items())
                + "), so its standard errors do not hold")
    if blind >= 1e-6:
        return "not resolved by the measured signals: it moves along an unresolved combination"
    return f"standard error {100 * relative:.3g} % of the estimate, above identify.max_relative_error = {100 * limit:g} %"


def identify_motor(log: Log, spec: Spec, progress=None) -> MotorFit:
    """Estimate ``identify.parameters`` from a free-space log (module docstring); ``progress``
    (a callable taking a line of text) hears what is being solved.

    Raises
    ------
    SpecError
        A parameter to estimate whose spec value is not positive.
    SolverFailure
        IPOPT converged from none of the starts, or only to non-physical (non-positive) values.
    CostLimitError
        The log would need more RK4 substeps, or more rolled-out work, than the run's limits.

    Examples
    --------
    The seed's motor driven by a square wave, its speed and current logged without noise at
    1 kHz (an exact zero-order-hold simulation, not the toolkit's integrator): R and L come
    back, while J, b and K are one combination the weak back-emf hides (docstring above).

    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from scipy.linalg import expm
    >>> from fuzzimp.design.identify.log import read_log
    >>> from fuzzimp.design.spec import Spec
    >>> A = np.array([[-10.0, 1.0, 0.0], [-0.02, -2.0, 2.0], [0.0, 0.0, 0.0]])  # (ω, i, u), J = 0.01 ...
    >>> M = expm(A * 1e-3)
    >>> x, lines = np.zeros(2), ["time,command,speed,current"]
    >>> for k in range(400):
    ...     u = 5.0 if (k // 50) % 2 else -5.0
    ...     lines.append(f"{k * 1e-3},{u},{x[0]},{x[1]}")
    ...     x = M[:2, :2] @ x + M[:2, 2] * u
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "free.csv"
    >>> _ = path.write_text("\\n".join(lines) + "\\n")
    >>> fit = identify_motor(read_log(path, Spec()), Spec())
    >>> {e.symbol: (round(e.value, 4), e.identified) for e in fit.estimates if e.symbol in ("R", "L")}
    {'R': (1.0, True), 'L': (0.5, True)}
    """
    names, say = unknowns_of(spec), progress or (lambda text: None)
    if spec.identify.max_command_delay_samples > 0:
        return _with_delay(log, spec, say)
    if not _friction_suspect(spec, names):
        return _flagged(_identify(log, spec, names, say), spec)
    say("the fit without Coulomb friction")
    base = _identify(log, spec, names, say)
    start = _friction_start(log, spec)
    trial_spec = dataclasses.replace(spec, loads=dataclasses.replace(spec.loads, coulomb_friction=start))
    say(f"the fit with Coulomb friction (identify.friction = \"auto\": a joint with a reduction), from "
        f"{start:.3g} N m at the output")
    record = {"tested": True, "start": start, "estimate": None, "standard_error": None, "detected": False}
    try:
        trial = _identify(log, trial_spec, (*names, FRICTION), say)
    except SolverFailure as exc:
        record["reason"] = ("not detected: the fit with it needs T_c <= 0 (no friction the log can see); the fit "
                            "without it is kept" if FRICTION in str(exc) else
                            f"the fit with friction found no answer ({exc}); the fit without it is kept")
        return _flagged(dataclasses.replace(base, friction_test=record), spec)
    friction = next(e for e in trial.estimates if e.name == FRICTION)
    sigma = spec.identify.confidence_sigma
    record["estimate"] = friction.value
    record["standard_error"] = (None if friction.relative_error is None
                                else float(friction.relative_error * friction.value))
    record["detected"] = bool(trial.model_fits and friction.relative_error is not None
                              and friction.relative_error * sigma < 1.0)
    record["reason"] = (f"T_c = {friction.value:.4g} N m at the output, {_in_errors(friction)} standard errors from 0 "
                        f"(detected: more than identify.confidence_sigma = {sigma:g})" if record["detected"] else
                        f"not detected: T_c = {friction.value:.4g} N m, {_in_errors(friction)} standard errors from 0 "
                        f"(at most identify.confidence_sigma = {sigma:g}, or the model with it does not fit); "
                        "the fit without it is kept")
    chosen = trial if record["detected"] else base
    return _flagged(dataclasses.replace(chosen, friction_test=record), spec)


def _with_delay(log: Log, spec: Spec, say) -> MotorFit:
    """:func:`identify_motor` with the command delay estimated: the fit (one start, no friction test)
    at every delay d of ``identify.command_delay_samples`` … ``identify.max_command_delay_samples``
    rows, each scored by its profile
    log-likelihood under independent Gaussian noise per signal with the maximum-likelihood levels,
    ℓ(d) = -Σ_s (N/2) ln(RSS_s(d)/N); the best d is fitted in full (every start, the friction test)
    and recorded with the profile. The delay is *identified* when every other delay's likelihood
    ratio 2(ℓ(best) - ℓ(d)) exceeds ``identify.confidence_sigma``² (a profile-likelihood confidence
    set of one delay); else the set of delays within it is named."""
    low, top = spec.identify.command_delay_samples, spec.identify.max_command_delay_samples
    one = dataclasses.replace(spec, identify=dataclasses.replace(spec.identify, multistart=1, friction="fixed",
                                                                   max_command_delay_samples=0))
    profile = []
    rows = len(log.time)
    for d in range(low, top + 1):
        say(f"the command delay: the fit with {d} row(s) of delay ({d - low + 1} of {top - low + 1})")
        trial = dataclasses.replace(one, identify=dataclasses.replace(one.identify, command_delay_samples=d))
        try:
            fit = _identify(log, trial, unknowns_of(trial), say)
        except SolverFailure as exc:
            profile.append({"delay": d, "log_likelihood": None, "residual_rms": None, "model_fits": False,
                            "reason": str(exc)})
            continue
        rss = [max(v, 1e-300) ** 2 for v in fit.residual_rms.values()]
        profile.append({"delay": d, "log_likelihood": float(-0.5 * rows * sum(math.log(v) for v in rss)),
                        "residual_rms": dict(fit.residual_rms), "model_fits": fit.model_fits, "reason": ""})
    scored = [p for p in profile if p["log_likelihood"] is not None]
    if not scored:
        raise SolverFailure(f"identify: no fit converged at any command delay of {low} … {top} rows "
                            f"(identify.command_delay_samples … max_command_delay_samples); the first: "
                            f"{profile[0]['reason']}")
    best = max(scored, key=lambda p: p["log_likelihood"])
    sigma = spec.identify.confidence_sigma
    within = [p["delay"] for p in scored if 2.0 * (best["log_likelihood"] - p["log_likelihood"]) <= sigma ** 2]
    at_edge = best["delay"] == top or (best["delay"] == low and low > 0)
    failed = [p["delay"] for p in profile if p["log_likelihood"] is None]
    record = {"tested": True, "searched_rows": [low, top], "no_fit_rows": failed, "estimate_rows": best["delay"], "confidence_set_rows": within,
              "identified": within == [best["delay"]] and not at_edge and best["model_fits"],
              "profile": profile, "sample_interval": float(np.median(np.diff(log.time)))}
    record["estimate_seconds"] = best["delay"] * record["sample_interval"]
    if at_edge:
        record["reason"] = (f"the best delay is the search's end, {best['delay']} rows: the delay may lie beyond it; "
                            "widen identify.command_delay_samples … max_command_delay_samples")
    elif not best["model_fits"]:
        record["reason"] = f"the model does not fit the log at its best delay, {best['delay']} rows"
    elif len(within) > 1:
        record["reason"] = (f"not resolved: delays {within} rows are within identify.confidence_sigma = {sigma:g} "
                            "of the best in likelihood (a log whose command changes more often resolves it)")
    else:
        record["reason"] = (f"{best['delay']} rows ({record['estimate_seconds'] * 1e3:.4g} ms): every other delay of "
                            f"{low} … {top} rows is less likely by a likelihood ratio above identify.confidence_sigma² "
                            f"= {sigma ** 2:g}" + (f" or has no physical fit ({failed})" if failed else ""))
    chosen = dataclasses.replace(spec, identify=dataclasses.replace(
        spec.identify, max_command_delay_samples=0, command_delay_samples=best["delay"]))
    say(f"the command delay: {record['reason']}; the full fit at it")
    fit = identify_motor(log, chosen, say)
    fitted = fit.spec  # its identify.command_delay_samples the estimate (and no search: the spec reproduces the fit)
    samples, note = _control_delay(record, spec)
    record["controller_delay_samples"], record["controller_note"] = samples, note
    if samples is not None:
        fitted = dataclasses.replace(fitted, controller=dataclasses.replace(fitted.controller, delay_samples=samples))
    return dataclasses.replace(fit, spec=fitted, delay_test=record)


def _control_delay(record: dict, spec: Spec) -> tuple[int | None, str]:
    """The identified delay in control samples (``controller.delay_samples``): the log's delay over
    ``controller.sample_time``, rounded up when it is not within 10 % of a whole number of samples (a
    longer delay is the cautious side); None, with the reason, when it was not identified or is
    longer than the loop's delay line."""
    if not record["identified"]:
        return None, f"controller.delay_samples kept at the spec's {spec.controller.delay_samples}: the delay was not identified"
    ratio = record["estimate_seconds"] / spec.controller.sample_time
    samples = round(ratio) if abs(ratio - round(ratio)) <= 0.1 else math.ceil(ratio)
    if samples > MAX_DELAY_SAMPLES:
        return None, (f"controller.delay_samples kept at the spec's {spec.controller.delay_samples}: the identified "
                      f"{ratio:.3g} samples is more than the loop's longest line, {MAX_DELAY_SAMPLES}")
    return samples, (f"controller.delay_samples = {samples}: {record['estimate_seconds'] * 1e3:.4g} ms over "
                     f"controller.sample_time = {spec.controller.sample_time * 1e3:g} ms = {ratio:.3g} samples"
                     + ("" if abs(ratio - round(ratio)) <= 0.1 else ", rounded up"))


FRICTION = "loads.coulomb_friction"
FRICTION_START = 0.02  # the friction test's start: this fraction of the logged peak motor torque, at the output


def _friction_suspect(spec: Spec, names: tuple[str, ...]) -> bool:
    """identify.friction = "auto" tests Coulomb friction on a joint with a reduction (not listed already)."""
    t = spec.transmission
    joint = t.speed_ratio != 1.0 or t.link_inertia > 0 or t.link_damping > 0
    return spec.identify.friction == "auto" and joint and FRICTION not in names


def _friction_start(log: Log, spec: Spec) -> float:
    """A positive start for T_c (the fit is scaled by it): the spec's, else :data:`FRICTION_START` of
    the peak motor torque the log shows (its current, else the command's stall current), at the output."""
    if spec.loads.coulomb_friction > 0:
        return float(spec.loads.coulomb_friction)
    m, cols = spec.motor, log.columns
    current = (float(np.max(np.abs(cols["current"]))) if "current" in cols
               else spec.transmission.pwm_gain * float(np.max(np.abs(cols["command"]))) / m.resistance)
    return FRICTION_START * m.torque_constant * current / spec.transmission.speed_ratio


def _in_errors(estimate: Estimate) -> str:
    return "an unbounded number of" if not estimate.relative_error else f"{1.0 / estimate.relative_error:.3g}"


def _flagged(fit: MotorFit, spec: Spec) -> MotorFit:
    """The fit with its implausible answers flagged: a viscous damping many times the datasheet's is
    what unmodelled Coulomb friction fits as (docs/identify.md)."""
    flags = []
    for e in fit.estimates:
        if e.name == "motor.damping" and e.value > spec.identify.max_damping_ratio * e.start:
            friction = fit.friction_test
            flags.append(f"motor.damping = {e.value:.4g} N m s/rad is {e.value / e.start:.3g} times the spec's "
                         f"{e.start:.4g} (above identify.max_damping_ratio = {spec.identify.max_damping_ratio:g}): "
                         "implausible for the motor; unmodelled Coulomb friction or a load the spec lacks fits as "
                         "viscous damping" + ("" if friction is None else
                                              f" (the friction test: {friction.get('reason', '')})"))
    return dataclasses.replace(fit, flags=tuple(flags)) if flags else fit


def _identify(log: Log, spec: Spec, names: tuple[str, ...], say) -> MotorFit:
    """:func:`identify_motor` of the parameters ``names`` (their starts the spec's)."""
    p_count = len(names)
    start = np.array([value_of(spec, n) for n in names])
    substeps = _substeps(spec, log)
    for attempt in range(3):  # rebuild while the estimate's fastest mode needs more substeps than the spec's
        charge(runs=(spec.identify.multistart + 1) * 10, samples=len(log.time), substeps=substeps,
               outputs=3, spend=False)
        say(f"{len(log.time)} rows, {p_count} parameters, {substeps} RK4 substep(s) per interval: "
            f"{spec.identify.multistart} start(s), then re-weighted solves")
        first = _build(log, spec, names, substeps, spec.identify.max_iterations)
        if attempt == 0:
            _require_convention(first, log, spec)
        problem, w, cost, status, weights, starts = _fit(
            first, lambda cut: _build(log, spec, names, substeps, spec.identify.max_iterations, cut),
            log, spec, p_count, say)
        values = start * w[:p_count]
        if np.any(values <= 0):
            k = int(np.argmin(values))
            raise SolverFailure(f"identify: the best fit needs {names[k]} = {values[k]:.4g}, not a physical value; "
                                "the log does not fit the model with positive parameters (check the columns' units "
                                "and signs, identify.command_delay_samples and the spec's transmission and loads)")
        fitted = _fitted_spec(spec, names, values)
        needed = _substeps(fitted, log)
        if needed <= substeps:
            return _summarise(problem, log, spec, fitted, w, cost, status, weights, starts, substeps)
        substeps = needed
    raise SolverFailure(f"identify: the estimate's fastest mode kept needing more RK4 substeps ({substeps} after "
                        f"{attempt + 1} rebuilds); check the spec's values against the log")


def _require_convention(problem: _Problem, log: Log, spec: Spec) -> None:
    """Each measured signal moves with the spec's model on the log's command, not against it: a
    column of the opposite sign (a drive counting the other way, or wiring) is refused with its
    name before a fit finds negative parameters for it. The measured signal is regressed on the
    model's response and on its free responses to the unknown initial state (a log may start in
    motion); the model's coefficient must not be negative. Position is compared through increments."""
    p_count, free = len(problem.names), int(problem.state_free.sum())
    base = np.r_[np.ones(p_count), np.zeros(free)]
    states = np.asarray(problem.rollout(base))
    kicks = [np.asarray(problem.rollout(base + np.eye(p_count + free)[p_count + j])) - states for j in range(free)]
    model, free_responses = _measured(states, spec), [_measured(k, spec) for k in kicks]
    for name in log.signals:
        series = [model[name]] + [k[name] for k in free_responses] + [np.ones(states.shape[1])]
        target = log.columns[name]
        if name == "position":
            series, target = [np.diff(x) for x in series[:-1]] + [np.ones(target.size - 1)], np.diff(target)
        X = np.column_stack(series)
        coef, *_ = np.linalg.lstsq(X, target, rcond=None)
        forced, rest = X[:, 0], target - X[:, 1:] @ coef[1:]
        forced, rest = forced - np.mean(forced), rest - np.mean(rest)
        scale = float(np.linalg.norm(forced) * np.linalg.norm(rest))
        value = float(forced @ rest) / scale if scale else 0.0
        if coef[0] < 0 and value < -CONVENTION:
            raise SpecError(f"log {log.path} column {name}", "moves against the model",
                            f"a {name} that moves as the spec's model does on the logged command (positive "
                            "command, positive speed and current)", f"correlation {value:.2f} with the model's "
                            "response, its start state fitted; negate the column if the drive counts the other way")


def _autocorrelation(x: np.ndarray, lags: int) -> np.ndarray:
    spectrum = np.fft.rfft(x, 2 * x.size)
    full = np.fft.irfft(spectrum * np.conj(spectrum))[:lags + 1]
    return full / full[0] if full[0] > 0 else np.zeros(lags + 1)


def input_correlation(residual: np.ndarray, command: np.ndarray, lags: int = INPUT_LAGS) -> float:
    """How far the residual is from independent of the command: the largest |cross-correlation|
    of residual and command over lags 0..``lags`` (the residual after the command), in units of
    its standard deviation under independence (Bartlett's formula, which allows both to be
    coloured: a drive's filtered speed estimate, a PRBS with long holds).

    A model that explains the log leaves a residual of noise, independent of the command: about
    2-3 standard deviations at most over the lags. A delay left out, friction or dynamics the
    model does not have leave the command's trace in the residual (Ljung's residual analysis).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> u = np.repeat(rng.choice([-1.0, 1.0], 100), 40)
    >>> noise = np.convolve(rng.normal(size=u.size), np.ones(10) / 10, "same")  # coloured, independent
    >>> round(input_correlation(noise, u), 1), round(input_correlation(noise + 0.2 * np.roll(u, 3), u), 1)
    (1.1, 7.9)
    """
    e, u = residual - np.mean(residual), command - np.mean(command)
    n = e.size
    lags = min(lags, n // 4)
    scale = float(np.linalg.norm(e) * np.linalg.norm(u))
    if scale == 0.0:
        return 0.0
    cross = np.array([float(e[k:] @ u[:n - k]) for k in range(lags + 1)]) / scale
    window = min(n // 4, 4 * lags)
    ree, ruu = _autocorrelation(e, window), _autocorrelation(u, window)
    variance = (1.0 + 2.0 * float(ree[1:] @ ruu[1:])) / n
    return float(np.max(np.abs(cross)) / math.sqrt(max(variance, 1.0 / n)))


def _misfits(log: Log, spec: Spec, simulated: dict[str, np.ndarray]) -> tuple[dict[str, float], dict[str, float]]:
    """:func:`input_correlation` per signal, and the signals whose residual still carries the
    command (above :data:`MISFIT`; a residual at the integrator's own accuracy, a noise-free log,
    is not judged)."""
    command = applied_command(log, spec)
    stats, out = {}, {}
    for s in log.signals:
        residual = log.columns[s] - simulated[s]
        stats[s] = input_correlation(residual, command)
        if stats[s] > MISFIT and float(np.std(residual)) > RESOLVED * float(np.std(log.columns[s])):
            out[s] = stats[s]
    return stats, out


def _summarise(problem, log, spec, fitted, w, cost, status, weights, starts, substeps) -> MotorFit:
    names, p_count = problem.names, len(problem.names)
    limit = spec.identify.max_relative_error
    info, s2 = _information(problem, w, weights, p_count)
    cov, relative, blind, identified, directions = _analyse(info, s2, names, limit)
    simulated = _measured(np.asarray(problem.rollout(w)), spec)
    n = spec.transmission.speed_ratio
    correlations, misfits = _misfits(log, spec, simulated)
    if misfits:  # standard errors assume the model explains the log; here it does not
        identified = np.zeros(p_count, dtype=bool)
    values = np.array([value_of(fitted, n) for n in names])
    starts_values = np.array([value_of(spec, n) for n in names])
    estimates = tuple(Estimate(name=n, start=float(starts_values[k]), value=float(values[k]),
                               identified=bool(identified[k]),
                               standard_error=float(relative[k] * values[k]) if identified[k] else None,
                               relative_error=None if blind[k] >= 1e-6 else float(relative[k]),
                               reason="" if identified[k] else _reason(blind[k], relative[k], limit, misfits))
                      for k, n in enumerate(names))
    # The prior's pull: its gradient at the answer, mapped through the data's information.
    prior_gradient = (w[:p_count] - 1) / PRIOR_SPREAD**2 * w[:p_count]
    shift = np.abs(cov @ prior_gradient / s2) if identified.any() else np.zeros(p_count)
    prior_shift = float(np.max(shift[identified] / np.maximum(relative[identified], 1e-300))) if identified.any() else 0.0
    sel = np.flatnonzero(identified)
    sub = cov[np.ix_(sel, sel)]
    d = np.sqrt(np.diag(sub)) if sel.size else np.zeros(0)
    x0 = problem.state_guess.copy()
    x0[problem.state_free] += problem.state_scale[problem.state_free] * w[p_count:]
    rms = {s: float(np.sqrt(np.mean((simulated[s] - log.columns[s]) ** 2))) for s in log.signals}
    box = identified_box(names, values, cov, blind, spec, tuple(log.signals), not misfits)
    return MotorFit(spec=with_box(fitted, box), estimates=estimates, correlations=sub / np.outer(d, d) if sel.size else sub,
                    directions=directions, residual_rms=rms,
                    initial_state={"position": float(x0[0] if "position" in log.columns
                                                     else math.remainder(x0[0], 2 * math.pi)),
                                   "speed": float(x0[1] / n), "current": float(x0[2])},
                    time=log.time, measured={s: log.columns[s] for s in log.signals},
                    simulated={s: simulated[s] for s in log.signals}, starts=starts, status=status, cost=cost,
                    samples=len(log.time), substeps=substeps, prior_shift=prior_shift, misfits=misfits,
                    input_correlations=correlations,
                    noise_levels={s: noise_level(log.columns[s]) for s in log.signals},
                    emf_tied=spec.identify.emf_equals_torque_constant and "motor.torque_constant" in names,
                    covariance=cov, blind=blind, box=box)
