"""How the design problem becomes one NLP: the closed-loop graph over every scenario at once.

Decision vector ``x = [u; σ; o; e; γ]``

* ``u`` (n) — design variables scaled to [0, 1] by their bounds (:class:`design.optimisation.space.DesignSpace`);
* ``σ_j`` — epigraph slack of the peak torque of scenario j, in units of the peak limit;
* ``o_j``, ``e_j`` — epigraph slacks of the overshoot and of |steady-state error|, only when
  their objective weight is > 0 (max(0, ·) and |·| are not smooth);
* ``γ`` — epigraph of the worst-case objective, ``γ >= J_j`` for every scenario; minimised.

Rows (``g``), each divided by its limit so that it is O(1):

* peak: ``KS_c(T_k / T_peak) − σ_j <= 0`` for every chunk c of AGGREGATE_CHUNK consecutive
  samples from CONTACT_ALLOWANCE before contact to the start of the settling window (and
  after the press phase), and the goals ``σ_j <= min(T_peak, T_d (1 + OS_max/100)) / T_peak``;
* settling: ``KS_c(±(T_k − T_d) / (0.02 T_d)) <= 1`` over the chunks from (contact +
  settling_time − CONTACT_ALLOWANCE) to the press end. Inside that window
  ``T_k <= 1.02 T_d``, below both peak limits, so the peak rows need not repeat it (they do
  when a limit is tighter than the band);
* steady state: ``−1 <= (T* − T_d) / e_max <= 1`` and ``−1 <= (T* − T_d) / band <= 1``, with
  T* the loop's final value, algebraic in the parameters
  (:func:`design.simulation.tail.equilibrium_torque_function`): the goal over the whole press, not the
  window's last samples (which a slow mode can leave short of T*). A finite press (retract)
  uses its error when it ends;
* IAE: ``h Σ_trapezoid sqrt((T_k − T_d)² + δ²) / IAE_max <= 1`` (δ = IAE_SMOOTHING T_d);
* eq. (22) at every scenario stiffness: ``log(B_low / B_req(M_t, K_t, K_e)) >= log(1 + EQ22_MARGIN)``
  (if ``design.eq22_constraint``; B_req with the conservative smoothing of
  :func:`fuzzimp.design.requirements.eq22_required_damping_smooth`);
* objective: ``J_j − γ <= 0``, ``J_j = Σ_g w_g value_g / limit_g`` (settling through the smooth
  time-outside-the-band surrogate, see :data:`SETTLING_SURROGATE_WIDTH`).

``KS_c`` is the Kreisselmeier-Steinhauser smooth maximum of a chunk; it is never below the
chunk's largest sample and exceeds it by at most log(chunk)/KS_SHARPNESS (0.2 % of a limit),
so every per-sample constraint ``y_k <= slack`` holds whenever its chunk row holds: a
conservative equivalent of one row per sample with 50x fewer rows (docs/design.md measures
both). Every limit is tightened by GOAL_MARGIN. Goals are constraints, never penalty terms: a
start that violates them is fine (IPOPT's filter handles it) and an infeasible request ends
in IPOPT's infeasibility detection.

The sample windows (contact instant, phase end) come from a simulation at the start point and
stay fixed for the solve; the optimiser re-simulates every answer. Derivatives are exact:
CasADi's forward AD of the loop step carried along the rollout
(:func:`design.optimisation.sensitivity.torque_trajectories`, equal to CasADi's AD through the ``mapaccum``
to 1e-12), with an L-BFGS Hessian: one exact Hessian costs about 12 Jacobians
(docs/design.md, measured).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fuzzimp.design.model.damping import fuzzy_damping_law, law_parameters_for
from fuzzimp.design.model.loop import (
    FIXED_DAMPING,
    PARAMETERS,
    PARAMETER_NAMES,
    loop_parameters,
    loop_structure,
)
from fuzzimp.design.simulation.metrics import SETTLING_BAND, STEADY_FRACTION
from fuzzimp.design.optimisation.space import DesignSpace
from fuzzimp.design.requirements import (
    LOWEST_DAMPING_PARAMETER,
    PlantCase,
    eq22_required_damping_smooth,
    law_kind,
    min_integral_gain,
)
from fuzzimp.design.model.reference import reference
from fuzzimp.design.optimisation.sensitivity import WORKER_THREADS, torque_trajectories
from fuzzimp.design.simulation.simulate import ROLLOUT_BLOCK, initial_state, simulate_batch, tail_applicability
from fuzzimp.design.spec import Spec
from fuzzimp.design.simulation.tail import equilibrium_operating_point, equilibrium_torque_function

__all__ = [
    "AGGREGATE_CHUNK",
    "CONTACT_ALLOWANCE",
    "EQ22_MARGIN",
    "GOAL_MARGIN",
    "IAE_SMOOTHING",
    "IPOPT_OPTIONS",
    "KS_SHARPNESS",
    "SETTLING_SURROGATE_WIDTH",
    "CaseWindows",
    "Transcription",
    "chunked_max",
    "horizon_samples",
    "nlp_spec",
    "case_windows",
    "transcribe",
]

CONTACT_ALLOWANCE = 0.05  # [s] the windows tolerate the contact instant moving this much in a round
IAE_SMOOTHING = 1e-4  # δ / T_d of sqrt(e² + δ²) ≈ |e|: adds at most δ · press time to the IAE
SETTLING_SURROGATE_WIDTH = 0.1  # width of the sigmoid counting time outside the band (objective only)
AGGREGATE_CHUNK = 50  # samples per aggregated path row (50 ms at 1 kHz); 0 = one row per sample
JACOBIAN = "sensitivity"  # forward sensitivities (3x cheaper, measured) or "mapaccum" (CasADi AD)
KS_SHARPNESS = 2000.0  # ρ of the smooth max, in units of the scaled row (limit = 1)
EQ22_MARGIN = 0.005  # the NLP asks B_low >= (1 + margin) B_required: IPOPT's acceptable violation stays inside


def chunked_max(y: ca.MX, chunk: int) -> ca.MX:
    """Kreisselmeier-Steinhauser smooth max of each run of ``chunk`` consecutive entries of y.

    ``KS = m + log Σ exp(ρ (y_k − m)) / ρ`` with m the chunk's max (for numerical range; the
    value and derivative do not depend on it): ``max(y) <= KS <= max(y) + log(chunk)/ρ``.
    ``chunk = 0`` returns y itself (one row per sample).
    """
    if chunk <= 0:
        return y
    n = y.numel()
    out = []
    for a in range(0, n, chunk):
        part = y[a:min(n, a + chunk)]
        m = ca.mmax(part)
        out.append(m + ca.log(ca.sum1(ca.exp(KS_SHARPNESS * (part - m)))) / KS_SHARPNESS)
    return ca.vertcat(*out)

GOAL_MARGIN = 0.02  # the NLP aims 2 % inside every limit: IPOPT's acceptable violation and the
# latch-timing jumps (below) move a constraint by up to ~1 % between the NLP and the re-check

# The contact latch closes on a threshold crossing, so the sample it closes at jumps as the
# parameters move: the peak torque is a saw-tooth of ~0.1 % in the gains and the dual
# infeasibility never falls to IPOPT's default tolerance. Convergence is therefore declared
# at that noise level: "acceptable" = constraint violation <= 2e-3 (of a limit),
# complementarity <= 1e-3, objective changing by < 0.5 % for 3 iterations, dual
# infeasibility not required. The re-simulation, not this status, decides the goals.
IPOPT_OPTIONS: dict[str, object] = {
    "hessian_approximation": "limited-memory",
    "limited_memory_max_history": 6,
    "mu_strategy": "adaptive",
    "tol": 1e-4,
    "constr_viol_tol": 1e-4,
    "acceptable_tol": 1e10,
    "acceptable_iter": 3,
    "acceptable_obj_change_tol": 5e-3,
    "acceptable_constr_viol_tol": 2e-3,
    "acceptable_compl_inf_tol": 1e-3,
    "watchdog_shortened_iter_trigger": 0,
    "print_level": 0,
    "sb": "yes",
}


def nlp_spec(spec: Spec) -> Spec:
    """The spec the NLP simulates: the continuous FIS, with prod/sum operators if
    ``design.smooth_operators`` (min/max and the quantized table have no useful gradients)."""
    if not spec.fuzzy.enabled:
        return spec
    operators = "smooth" if spec.design.smooth_operators else spec.fuzzy.operators
    fuzzy = dataclasses.replace(spec.fuzzy, controller="continuous", operators=operators)
    return dataclasses.replace(spec, fuzzy=fuzzy)


@dataclass(frozen=True, slots=True)
class CaseWindows:
    """Sample windows of one scenario, fixed for a round (indices into the NLP horizon)."""

    contact_time: float  # [s] first θ > θ_e in the round's start simulation (nan: none)
    phase_start: int  # first sample of the press phase (metrics' phase start)
    phase_end: int  # one past the last press sample within the horizon
    peak_start: int  # first sample of the peak rows
    settle_start: int  # first sample of the settling rows
    target: float  # T_d at the end of the press [N m]


def horizon_samples(spec: Spec) -> int:
    """Samples the NLP simulates: ``design.horizon`` (0 = the whole scenario), within the scenario."""
    h = spec.controller.sample_time
    full = int(round(spec.scenario.duration / h))
    if spec.design.horizon <= 0:
        return full
    return max(ROLLOUT_BLOCK, min(full, int(round(spec.design.horizon / h))))


def case_windows(spec: Spec, scenarios: Sequence[PlantCase], horizon_samples: int) -> tuple[CaseWindows, ...]:
    """Windows of every scenario from one simulation of ``spec`` (the round's start design)."""
    ref = reference(spec)
    h = spec.controller.sample_time
    P = np.column_stack([s.parameter_column(spec) for s in scenarios])
    batch = simulate_batch(spec, parameters=P, tails=False)  # the windows only
    allowance = int(round(CONTACT_ALLOWANCE / h))
    n_settle = int(round(spec.goals.settling_time / h))
    press_end = min(horizon_samples, int(np.searchsorted(ref.time, ref.press_end, side="left")))
    out = []
    for j in range(len(scenarios)):
        contact = np.flatnonzero(batch.in_contact[j] > 0.5)
        k_contact = int(contact[0]) if contact.size else None
        if ref.start_engaged:
            k_phase = int(np.searchsorted(ref.time, ref.press_start, side="left"))
            peak_start = 0
        else:
            # No contact at the start point: assume it at the reference's arrival on the surface.
            k_phase = k_contact if k_contact is not None else int(np.argmax(ref.signals[0] >= ref.signals[2]))
            peak_start = max(0, k_phase - allowance)
        k_phase = min(k_phase, press_end - 1)
        # A response still outside the band at the last sample never settled (the metric is
        # nan), so when contact + settling_time falls after the press the NLP still asks the
        # last STEADY_FRACTION of the press to be inside the band: settled, not passing through.
        n_phase = press_end - k_phase
        latest = press_end - max(1, int(math.ceil(STEADY_FRACTION * n_phase)))
        settle_start = min(latest, max(k_phase, k_phase + n_settle - allowance))
        target = float(ref.signals[3, press_end - 1])
        out.append(CaseWindows(
            contact_time=float(ref.time[k_contact]) if k_contact is not None else math.nan,
            phase_start=k_phase, phase_end=press_end, peak_start=peak_start,
            settle_start=settle_start, target=target))
    return tuple(out)


@dataclass(frozen=True)
class Transcription:
    """The NLP of one solve: solver, bounds, layout, and the functions tests check.

    Attributes
    ----------
    solver : ca.Function
        ``nlpsol`` (IPOPT).
    nlp : ca.Function
        ``(x) -> (f, g)``: the same expressions, for derivative checks.
    quantities : ca.Function
        ``(u) -> (Q, eq22_margins)``: per scenario (column) the NLP's peak / T_peak, max
        |T − T_d| / band in the settling window, steady-state error [N m], IAE [N m s] and the
        settling surrogate; and the eq. (22) margins.
    layout : dict of str -> slice
        Blocks of ``x``: ``u``, ``peak``, ``overshoot``, ``sse``, ``gamma``.
    row_blocks : tuple of (str, int, int)
        ``(label, scenario or -1, number of rows)`` in ``g`` order.
    """

    solver: ca.Function
    nlp: ca.Function
    quantities: ca.Function
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    layout: dict[str, slice]
    space: DesignSpace
    scenarios: tuple[PlantCase, ...]
    windows: tuple[CaseWindows, ...]
    horizon_samples: int
    row_blocks: tuple[tuple[str, int, int], ...]
    limits: dict[str, float]
    monitor: IterationMonitor | None = None  # kept alive as long as the solver that calls it

    @property
    def n_x(self) -> int:
        return int(self.lbx.size)

    def start_point(self, u: Sequence[float]) -> np.ndarray:
        """A full ``x`` for design point ``u``, each slack at the value it implies."""
        u = np.clip(np.asarray(u, float), 0.0, 1.0)
        Q, _ = (np.asarray(v.full(), float) for v in self.quantities(u))
        peak, _, sse, iae, settle = Q
        lim = self.limits
        x = np.zeros(self.n_x)
        x[self.layout["u"]] = u
        x[self.layout["peak"]] = peak
        overshoot = np.maximum((peak * lim["peak"] / lim["target"] - 1.0) * 100.0 / lim["overshoot"], 0.0)
        if self.layout["overshoot"].stop > self.layout["overshoot"].start:
            x[self.layout["overshoot"]] = overshoot
        if self.layout["sse"].stop > self.layout["sse"].start:
            x[self.layout["sse"]] = np.abs(sse) / lim["sse"]
        J = (lim["w_overshoot"] * overshoot + lim["w_peak"] * peak + lim["w_sse"] * np.abs(sse) / lim["sse"]
             + lim["w_iae"] * iae / lim["iae"] + lim["w_settling"] * settle)
        x[self.layout["gamma"]] = float(np.max(J)) if J.size else 0.0
        return x

    def carry_multipliers(self, other: Transcription, lam_g: np.ndarray) -> np.ndarray:
        """``lam_g`` of ``other`` mapped onto this NLP's rows: blocks with the same label,
        scenario and size keep their multipliers, every other row starts at 0."""
        offsets, k = {}, 0
        for label, scenario, n in other.row_blocks:
            offsets[(label, scenario, n)] = k
            k += n
        out, k = np.zeros(self.lbg.size), 0
        for label, scenario, n in self.row_blocks:
            start = offsets.get((label, scenario, n))
            if start is not None:
                out[k:k + n] = lam_g[start:start + n]
            k += n
        return out

    def design_point(self, x: Sequence[float]) -> np.ndarray:
        """Design values (the variables' own units) of a full ``x``."""
        u = np.clip(np.asarray(x, float)[self.layout["u"]], 0.0, 1.0)
        return np.array(self.space.from_unit(u))


class IterationMonitor(ca.Callback):
    """IPOPT's intermediate callback: ``report(text)`` every ``every`` iterations with the
    iteration, the objective and the constraint violation (max over rows of the distance to
    the row's bounds, in the rows' scaled units: 1e-2 = 1 % of a goal limit)."""

    def __init__(self, n_x: int, lbg: np.ndarray, ubg: np.ndarray, report, every: int, label: str) -> None:
        ca.Callback.__init__(self)
        self._n_x, self._lbg, self._ubg = n_x, np.asarray(lbg), np.asarray(ubg)
        self._report, self._every, self._label = report, max(1, int(every)), label
        self.iteration = 0
        self._names = [ca.nlpsol_out(i) for i in range(ca.nlpsol_n_out())]
        self.construct("iteration_monitor", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._n_x)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._lbg.size)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.iteration % self._every == 0:
            g = np.asarray(arg[self._names.index("g")], float).ravel()
            violation = float(np.max(np.maximum(np.maximum(self._lbg - g, g - self._ubg), 0.0), initial=0.0))
            f = float(np.asarray(arg[self._names.index("f")], float).ravel()[0])
            self._report(f"{self._label}iteration {self.iteration:3d}: objective {f:.5f}, "
                         f"constraint violation {violation:.2e}")
        self.iteration += 1
        return [0]


def _blocks(sizes: Mapping[str, int]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


def _trapezoid(values: ca.MX, h: float) -> ca.MX:
    n = values.numel()
    if n < 2:
        return ca.MX(0.0)
    return h * (ca.sum1(values) - 0.5 * (values[0] + values[n - 1]))


def transcribe(spec: Spec, space: DesignSpace, scenarios: Sequence[PlantCase],
               windows: Sequence[CaseWindows], *, ipopt_options: Mapping[str, object] | None = None,
               jacobian: str | None = None, chunk: int | None = None,
               threads: int = WORKER_THREADS, progress=None, progress_every: int = 10,
               progress_label: str = "") -> Transcription:
    """Build the NLP for ``scenarios`` with windows fixed from a start simulation.

    Parameters
    ----------
    spec : Spec
        The NLP spec (:func:`nlp_spec`); its current values are the constants of everything
        that is not a design variable.
    space : DesignSpace
    scenarios : sequence of PlantCase
    windows : sequence of CaseWindows
        From :func:`case_windows`, one per scenario.
    ipopt_options : mapping, optional
        Overrides of :data:`IPOPT_OPTIONS`.
    jacobian : {"sensitivity", "mapaccum"}, optional
        How the trajectory Jacobian is computed (see :func:`design.optimisation.sensitivity.torque_trajectories`);
        default JACOBIAN.
    chunk : int, optional
        Samples per aggregated path row; 0 = one row per sample; default AGGREGATE_CHUNK.
    threads : int
        Threads for the scenario rollouts.
    progress : callable, optional
        ``progress(text)`` every ``progress_every`` IPOPT iterations (:class:`IterationMonitor`),
        each line prefixed with ``progress_label``.
    """
    goals, h = spec.goals, spec.controller.sample_time
    chunk = AGGREGATE_CHUNK if chunk is None else chunk
    jacobian = JACOBIAN if jacobian is None else jacobian
    n_s = len(scenarios)
    N = horizon_samples(spec)
    law = fuzzy_damping_law(spec.fuzzy) if spec.fuzzy.enabled else FIXED_DAMPING
    stiffness = [s.env_stiffness for s in scenarios]
    structure = loop_structure(spec, law, max_env_stiffness=max(stiffness))
    ref = reference(spec)
    signals = ref.signals[:, :N]
    x0 = initial_state(ref)[:, 0]
    q0 = law_parameters_for(spec) if spec.fuzzy.enabled else np.zeros(0)

    w = {name: float(getattr(goals, field)) for name, field in (
        ("w_overshoot", "overshoot_weight"), ("w_settling", "settling_weight"), ("w_sse", "steady_state_weight"),
        ("w_peak", "peak_weight"), ("w_iae", "iae_weight"))}
    sizes = {"u": space.size, "peak": n_s, "overshoot": n_s if w["w_overshoot"] > 0 else 0,
             "sse": n_s if w["w_sse"] > 0 else 0, "gamma": 1}
    layout = _blocks(sizes)
    X = ca.MX.sym("x", sum(sizes.values()))
    u = X[layout["u"]]
    sigma, gamma = X[layout["peak"]], X[layout["gamma"]]
    values = space.from_unit(ca.vertsplit(u), exp=ca.exp)

    columns = [scenario.parameter_column(spec) for scenario in scenarios]
    trajectories = torque_trajectories(structure, space, x0, columns, q0, signals, jacobian, threads)
    T_all = trajectories(u)
    torques = [T_all[j * N:(j + 1) * N] for j in range(n_s)]
    design_p = {idx: v for (kind, idx), v in zip(space.targets, values) if kind == "p"}
    parameter_columns = [ca.vertcat(*[design_p.get(k, column[k]) for k in range(column.size)]) for column in columns]
    # Whole press: the steady-state rows use the loop's final value (see the module docstring).
    whole_press = not tail_applicability(ref, h)
    final_torque = equilibrium_torque_function(structure)
    r_end = ref.signals[:, -1]
    x_operating = equilibrium_operating_point(r_end, x0.size)

    def constant_or_design(name: str) -> ca.MX:
        k = PARAMETERS[name]
        return design_p.get(k, ca.MX(loop_parameters(spec)[k]))

    tight = 1.0 - GOAL_MARGIN
    peak_limit = goals.peak_torque * tight
    os_limit = goals.max_overshoot_pct * tight
    sse_limit = goals.steady_state_error * tight
    iae_limit = goals.iae * tight
    rows: list[ca.MX] = []
    lbg: list[np.ndarray] = []
    ubg: list[np.ndarray] = []
    row_blocks: list[tuple[str, int, int]] = []

    def add(label: str, scenario: int, expr: ca.MX, lo: float, hi: float) -> None:
        row_blocks.append((label, scenario, expr.numel()))
        rows.append(expr)
        lbg.append(np.full(expr.numel(), lo))
        ubg.append(np.full(expr.numel(), hi))

    per_scenario = []
    for j, win in enumerate(windows):
        T = torques[j]
        band = SETTLING_BAND * abs(win.target) * tight
        peak_idx = list(range(win.peak_start, win.settle_start)) + list(range(win.phase_end, N))
        overshoot_cap = win.target * (1 + os_limit / 100.0)
        if win.target + band > min(peak_limit, overshoot_cap):  # the band does not imply the peak goals
            peak_idx += list(range(win.settle_start, win.phase_end))
        peak_idx = sorted(set(peak_idx))
        if peak_idx:
            add("peak_samples", j, chunked_max(T[peak_idx] / peak_limit, chunk) - sigma[j], -ca.inf, 0.0)
        # The goal as one row on the slack (as a bound on σ it would be projected onto at the
        # start, moving the violation into every peak row: measured to stall IPOPT).
        add("peak_goals", j, sigma[j], -ca.inf, min(peak_limit, overshoot_cap) / peak_limit)
        overshoot = (sigma[j] * peak_limit / win.target - 1.0) * 100.0 / os_limit
        if sizes["overshoot"]:
            add("overshoot_epigraph", j, overshoot - X[layout["overshoot"]][j], -ca.inf, 0.0)
        if win.phase_end > win.settle_start:
            ratio = (T[win.settle_start:win.phase_end] - win.target) / band
            if chunk:
                add("settling_band", j, ca.vertcat(chunked_max(ratio, chunk), chunked_max(-ratio, chunk)), -ca.inf, 1.0)
            else:
                add("settling_band", j, ratio, -1.0, 1.0)
            band_ratio = ca.mmax(ca.fabs(ratio))
        else:
            band_ratio = ca.MX(0.0)
        phase = T[win.phase_start:win.phase_end] - win.target
        if whole_press:
            # The true steady state: the final value T* − T_d of the loop with these parameters
            # (algebraic, design.simulation.tail.equilibrium_torque_function), not the window's last samples;
            # the force must also settle inside the band, so T* must lie in it.
            sse = final_torque(x_operating, r_end, parameter_columns[j]) - win.target
            add("steady_state_error", j, sse / sse_limit, -1.0, 1.0)
            add("final_value_in_band", j, sse / band, -1.0, 1.0)
        else:  # a finite press (retract): the error when it ends
            sse = phase[phase.numel() - 1]
            add("steady_state_error", j, sse / sse_limit, -1.0, 1.0)
        if sizes["sse"]:
            e = X[layout["sse"]][j]
            add("sse_epigraph", j, ca.vertcat(sse / sse_limit - e, -sse / sse_limit - e), -ca.inf, 0.0)
        delta = IAE_SMOOTHING * abs(win.target)
        iae = _trapezoid(ca.sqrt(phase**2 + delta**2), h)
        add("iae", j, iae / iae_limit, -ca.inf, 1.0)
        outside = 1.0 / (1.0 + ca.exp(-((phase / band) ** 2 - 1.0) / SETTLING_SURROGATE_WIDTH))
        settle_surrogate = h * ca.sum1(outside) / goals.settling_time
        J = w["w_peak"] * sigma[j] + w["w_iae"] * iae / iae_limit + w["w_settling"] * settle_surrogate
        if sizes["overshoot"]:
            J = J + w["w_overshoot"] * X[layout["overshoot"]][j]
        if sizes["sse"]:
            J = J + w["w_sse"] * X[layout["sse"]][j]
        add("objective_epigraph", j, J - gamma, -ca.inf, 0.0)
        peak_value = ca.mmax(T[peak_idx]) / peak_limit if peak_idx else ca.MX(0.0)
        per_scenario.append(ca.vertcat(peak_value, band_ratio, sse, iae, settle_surrogate))

    # Eq. (22) at every scenario stiffness, on the lowest damping the law can reach.
    mass = constant_or_design("impedance_mass")
    k_t = constant_or_design("impedance_stiffness")
    b_low = constant_or_design(LOWEST_DAMPING_PARAMETER[law_kind(spec)])
    margins = []
    if spec.design.eq22_constraint:
        for k_e in sorted(set(stiffness)):
            # log(B_low / B_req): linear in log-scaled B_t and M_t, so well conditioned for IPOPT
            # fmax: IPOPT relaxes bounds by 1e-8, so a K_t bounded at 0 can be evaluated at −1e-8
            required = eq22_required_damping_smooth(mass, ca.fmax(k_t, 0.0), k_e, sqrt=ca.sqrt)
            margin = ca.log(b_low) - ca.log(required)
            margins.append(margin)
            add(f"eq22 K_e={k_e:.12g}", -1, margin, math.log1p(EQ22_MARGIN), ca.inf)
    # The PID's slow zero no slower than the decay rate the verification requires (see
    # design.optimisation.space.min_integral_gain), when the NLP can move it.
    rate = spec.verify.min_decay_rate
    if rate > 0 and {"kp", "ki"} & {PARAMETER_NAMES[i] for i in design_p}:
        kp, ki = constant_or_design("kp"), constant_or_design("ki")
        # linear in K_i and K_p, scaled by the row's size at the start point
        scale = rate * max(abs(float(loop_parameters(spec)[PARAMETERS["kp"]])), 1.0)
        add("integral_zero", -1, (ki - min_integral_gain(kp, rate)) / scale, 0.0, ca.inf)
    if spec.fuzzy.enabled and ({"damping_min", "damping_max"} & {PARAMETER_NAMES[i] for i in design_p}):
        add("damping_order", -1, constant_or_design("damping_max") - constant_or_design("damping_min"), 0.0, ca.inf)

    g = ca.vertcat(*rows)
    nlp = {"x": X, "f": gamma, "g": g}
    options = dict(IPOPT_OPTIONS)
    options["max_iter"] = spec.design.max_iterations
    options.update(ipopt_options or {})
    lbg_all, ubg_all = np.concatenate(lbg), np.concatenate(ubg)
    solver_options = {"ipopt": options, "print_time": False, "error_on_fail": False}
    monitor = None
    if progress is not None:
        monitor = IterationMonitor(X.numel(), lbg_all, ubg_all, progress, progress_every, progress_label)
        solver_options["iteration_callback"] = monitor
    solver = ca.nlpsol("solver", "ipopt", nlp, solver_options)

    lbx = np.zeros(X.numel())
    ubx = np.full(X.numel(), np.inf)
    ubx[layout["u"]] = np.where(space.upper <= space.lower, 0.0, 1.0)  # a fixed variable sits at u = 0
    U = ca.MX.sym("u", space.size)
    Xu = ca.vertcat(U, ca.MX.zeros(X.numel() - space.size))
    Q = ca.horzcat(*per_scenario)
    M = ca.vertcat(*margins) if margins else ca.MX(0, 1)
    quantities = ca.Function("quantities", [X], [Q, M], ["x"], ["Q", "eq22_margins"])
    quantities_u = ca.Function("quantities_u", [U], quantities(Xu), ["u"], ["Q", "eq22_margins"])
    limits = {"peak": peak_limit, "overshoot": os_limit, "sse": sse_limit, "iae": iae_limit,
              "target": windows[0].target, **w}
    return Transcription(
        solver=solver, nlp=ca.Function("nlp", [X], [gamma, g], ["x"], ["f", "g"]), quantities=quantities_u,
        lbx=lbx, ubx=ubx, lbg=lbg_all, ubg=ubg_all, layout=layout, space=space,
        scenarios=tuple(scenarios), windows=tuple(windows), horizon_samples=N, row_blocks=tuple(row_blocks),
        limits=limits, monitor=monitor,
    )
