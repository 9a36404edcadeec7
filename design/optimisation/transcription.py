"""How the design problem becomes one NLP: the closed-loop graph over every scenario at once.

Decision vector ``x = [u; σ; o; e; γ]``

* ``u`` (n) — design variables scaled to [0, 1] by their bounds (:class:`design.optimisation.space.DesignSpace`);
* ``σ_j`` — epigraph slack of the peak torque of scenario j, in units of the peak limit;
* ``o_j``, ``e_j`` — epigraph slacks of the overshoot and of |steady-state error|, only when
  their objective weight is > 0 (max(0, ·) and |·| are not smooth);
* ``γ`` — epigraph of the worst-case objective, ``γ >= J_j`` for every scenario; minimised.

Rows (``g``), each divided by its limit so that it is O(1):

* peak: ``KS_c(T_k / T_peak) − σ_j <= 0`` for every chunk c of ``aggregate_chunk`` consecutive
  samples from ``contact_allowance`` before contact to the start of the settling window (and
  after the press phase), and the goals ``σ_j <= min(T_peak, T_d (1 + OS_max/100)) / T_peak``;
* settling: ``KS_c(±(T_k − T_d) / (0.02 T_d)) <= 1`` over the chunks from (contact +
  settling_time − ``contact_allowance``) to the press end. Inside that window
  ``T_k <= 1.02 T_d``, below both peak limits, so the peak rows need not repeat it (they do
  when a limit is tighter than the band);
* steady state: ``−1 <= (T* − T_d) / e_max <= 1`` and ``−1 <= (T* − T_d) / band <= 1``, with
  T* the loop's final value, algebraic in the parameters
  (:func:`design.simulation.tail.equilibrium_torque_function`): the goal over the whole press, not the
  window's last samples (which a slow mode can leave short of T*). A finite press (retract)
  uses its error when it ends;
* IAE: ``h Σ_trapezoid sqrt((T_k − T_d)² + δ²) / IAE_max <= 1`` (δ = ``iae_smoothing`` T_d);
* contact held (``goals.max_contact_loss = 0``): ``KS_c(−T_k / T_d) <= −contact_floor`` over the
  chunks from the first impact's peak (:func:`design.simulation.metrics.first_impact_peak` of the
  start simulation) to the press end: the force's soft minimum after the impact stays above a
  floor, so no sample loses contact (before the peak the force is rising). Only for a case whose
  force at the round's start dips below ``contact_watch`` T_d after the impact; a positive limit
  is judged by the re-check only (a time out of contact is a count of samples, no gradient);
* eq. (22) at every scenario stiffness: ``log(B_low / B_req(M_t, K_t, K_e)) >= log(1 + ``eq22_margin``)``
  (if ``design.stability = "eq22"``; B_req with the conservative smoothing of
  :func:`fuzzimp.design.requirements.eq22_required_damping_smooth`);
* exact stability (if ``design.stability = "exact"``, instead of eq. 22): the soft minimum of the
  sampled loop's decay rates ``>= (1 + decay_margin) · verify.min_decay_rate`` on the
  verification's stiffness grid (nominal plant) and at every case, at each damping the law can
  reach (:mod:`fuzzimp.design.optimisation.stability`);
* objective: ``J_j − γ <= 0``, ``J_j = Σ_g w_g value_g / limit_g`` (settling through the smooth
  time-outside-the-band surrogate, see ``settling_surrogate_width``).

``KS_c`` is the Kreisselmeier-Steinhauser smooth maximum of a chunk; it is never below the
chunk's largest sample and exceeds it by at most log(chunk)/``ks_sharpness`` (0.2 % of a limit),
so every per-sample constraint ``y_k <= slack`` holds whenever its chunk row holds: a
conservative equivalent of one row per sample with 50x fewer rows (docs/design.md measures
both). Every limit is tightened by ``goal_margin``. (The ``-quoted names are fields of
:class:`~fuzzimp.design.optimisation.settings.NlpSettings`.) Goals are constraints, never penalty terms: a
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
from collections.abc import Callable, Mapping, Sequence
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
from fuzzimp.design.simulation.metrics import SETTLING_BAND, STEADY_FRACTION, first_impact_peak
from fuzzimp.design.simulation.native import batch_threads
from fuzzimp.design.optimisation.space import DesignSpace
from fuzzimp.design.requirements import (
    LOWEST_DAMPING_PARAMETER,
    PlantCase,
    case_columns,
    check_goal_table,
    eq22_required_damping_smooth,
    law_kind,
    min_integral_gain,
    scaled_law,
)
from fuzzimp.design.model.reference import reference
from fuzzimp.design.optimisation.sensitivity import torque_trajectories
from fuzzimp.design.optimisation.settings import NlpSettings
from fuzzimp.design.optimisation.stability import decay_margins, stiffness_margin_decay
from fuzzimp.design.simulation.simulate import ROLLOUT_BLOCK, initial_state, simulate_batch, tail_applicability
from fuzzimp.design.spec import Spec
from fuzzimp.design.simulation.tail import equilibrium_operating_point, equilibrium_torque_function

__all__ = [
    "CaseWindows",
    "Transcription",
    "chunked_max",
    "horizon_samples",
    "nlp_spec",
    "case_windows",
    "transcribe",
]


def chunked_max(y: ca.MX, chunk: int, sharpness: float) -> ca.MX:
    """Kreisselmeier-Steinhauser smooth max of each run of ``chunk`` consecutive entries of y.

    ``KS = m + log Σ exp(ρ (y_k − m)) / ρ`` with m the chunk's max (for numerical range; the
    value and derivative do not depend on it) and ρ = ``sharpness``:
    ``max(y) <= KS <= max(y) + log(chunk)/ρ``. ``chunk = 0`` returns y itself (one row per sample).
    """
    if chunk <= 0:
        return y
    n = y.numel()
    out = []
    for a in range(0, n, chunk):
        part = y[a:min(n, a + chunk)]
        m = ca.mmax(part)
        out.append(m + ca.log(ca.sum1(ca.exp(sharpness * (part - m)))) / sharpness)
    return ca.vertcat(*out)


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
    hold_start: int = -1  # first sample of the contact rows: the first impact's peak (-1: none)


def horizon_samples(spec: Spec) -> int:
    """Samples the NLP simulates: ``design.horizon`` (0 = the whole scenario), within the scenario."""
    h = spec.controller.sample_time
    full = int(round(spec.scenario.duration / h))
    if spec.design.horizon <= 0:
        return full
    return max(ROLLOUT_BLOCK, min(full, int(round(spec.design.horizon / h))))


def case_windows(spec: Spec, scenarios: Sequence[PlantCase], horizon_samples: int,
                 settings: NlpSettings = NlpSettings()) -> tuple[CaseWindows, ...]:
    """Windows of every case from one simulation of ``spec`` (the round's start design)."""
    ref = reference(spec)
    h = spec.controller.sample_time
    P, Q = case_columns(spec, scenarios)
    batch = simulate_batch(spec, parameters=P, law_parameters=Q, tails=False)  # the windows only
    allowance = int(round(settings.contact_allowance / h))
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
        # No contact at the start point: no impact to hold from (the other rows bring it about);
        # a force that stays well above the floor gets no rows this round (settings.contact_watch)
        hold_start = -1
        if k_contact is not None:
            peak = first_impact_peak(batch.torque[j], k_phase)
            dip = float(np.min(batch.torque[j][peak:press_end], initial=math.inf))
            if dip < settings.contact_watch * abs(target):
                hold_start = peak
        out.append(CaseWindows(
            contact_time=float(ref.time[k_contact]) if k_contact is not None else math.nan,
            phase_start=k_phase, phase_end=press_end, peak_start=peak_start,
            settle_start=settle_start, target=target, hold_start=hold_start))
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
    trajectories: ca.Function | None = None  # the same (a compiled-loop Callback must outlive the solver)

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


@dataclass(frozen=True)
class _Limits:
    """The goal limits the NLP aims at (each tightened by the goal margin), the weights, h."""

    peak: float
    overshoot: float
    sse: float
    iae: float
    settling_time: float
    tight: float
    h: float
    weights: dict[str, float]
    contact_loss: float = 0.0  # [s] goals.max_contact_loss (0: the contact rows hold the force up)

    @classmethod
    def of(cls, spec: Spec, settings: NlpSettings) -> _Limits:
        g, tight = spec.goals, 1.0 - settings.goal_margin
        weights = {name: float(getattr(g, field)) for name, field in (
            ("w_overshoot", "overshoot_weight"), ("w_settling", "settling_weight"), ("w_sse", "steady_state_weight"),
            ("w_peak", "peak_weight"), ("w_iae", "iae_weight"))}
        return cls(g.peak_torque * tight, g.max_overshoot_pct * tight, g.steady_state_error * tight, g.iae * tight,
                   g.settling_time, tight, spec.controller.sample_time, weights, g.max_contact_loss)


class _Rows:
    """The NLP's constraint rows with their bounds, and the block labels in ``g`` order."""

    def __init__(self) -> None:
        self.rows: list[ca.MX] = []
        self.lbg: list[np.ndarray] = []
        self.ubg: list[np.ndarray] = []
        self.blocks: list[tuple[str, int, int]] = []

    def add(self, label: str, case: int, expr: ca.MX, lo: float, hi: float) -> None:
        self.blocks.append((label, case, expr.numel()))
        self.rows.append(expr)
        self.lbg.append(np.full(expr.numel(), lo))
        self.ubg.append(np.full(expr.numel(), hi))


@dataclass(frozen=True)
class _SteadyState:
    """How the steady-state rows reach the loop's final value (whole press) or the press's end."""

    whole_press: bool
    final_torque: ca.Function
    operating_point: np.ndarray
    reference_end: np.ndarray


@dataclass(frozen=True)
class _Case:
    """One case as its goals' row builders read it: the rows they add to, its index ``j``, its torque
    (N samples), windows, press-phase error T − T_d, peak slack σ_j and parameter column, the band,
    the limits and settings; ``slacks``: the objective's epigraph slack of a weighted overshoot
    (``"overshoot"``) or steady-state error (``"sse"``), present only when weighted."""

    rows: _Rows
    j: int
    T: ca.MX
    win: CaseWindows
    phase: ca.MX
    sigma: ca.MX
    parameters: ca.MX
    band: float
    N: int
    lim: _Limits
    settings: NlpSettings
    steady: _SteadyState
    slacks: Mapping[str, ca.MX]


def _peak_rows(case: _Case) -> dict[str, object]:
    """Peak-torque epigraph rows, the peak/overshoot goal row on the slack and a weighted
    overshoot's epigraph; returns the samples (``peak_idx``)."""
    rows, j, T, win, sigma, lim, band, settings = (case.rows, case.j, case.T, case.win, case.sigma, case.lim,
                                                   case.band, case.settings)
    peak_idx = list(range(win.peak_start, win.settle_start)) + list(range(win.phase_end, case.N))
    overshoot_cap = win.target * (1 + lim.overshoot / 100.0)
    if win.target + band > min(lim.peak, overshoot_cap):  # the band does not imply the peak goals
        peak_idx += list(range(win.settle_start, win.phase_end))
    peak_idx = sorted(set(peak_idx))
    if peak_idx:
        rows.add("peak_samples", j, chunked_max(T[peak_idx] / lim.peak, settings.aggregate_chunk,
                                                settings.ks_sharpness) - sigma, -ca.inf, 0.0)
    # The goal as one row on the slack (as a bound on σ it would be projected onto at the
    # start, moving the violation into every peak row: measured to stall IPOPT).
    rows.add("peak_goals", j, sigma, -ca.inf, min(lim.peak, overshoot_cap) / lim.peak)
    if "overshoot" in case.slacks:
        overshoot = (sigma * lim.peak / win.target - 1.0) * 100.0 / lim.overshoot
        rows.add("overshoot_epigraph", j, overshoot - case.slacks["overshoot"], -ca.inf, 0.0)
    return {"peak_idx": peak_idx}


def _settling_rows(case: _Case) -> dict[str, object]:
    """The force inside the band from contact + settling time to the press end; returns max |ratio|
    (``band_ratio``)."""
    win = case.win
    if win.phase_end <= win.settle_start:
        return {"band_ratio": ca.MX(0.0)}
    ratio = (case.T[win.settle_start:win.phase_end] - win.target) / case.band
    chunk, rho = case.settings.aggregate_chunk, case.settings.ks_sharpness
    if chunk:
        case.rows.add("settling_band", case.j, ca.vertcat(chunked_max(ratio, chunk, rho),
                                                          chunked_max(-ratio, chunk, rho)), -ca.inf, 1.0)
    else:
        case.rows.add("settling_band", case.j, ratio, -1.0, 1.0)
    return {"band_ratio": ca.mmax(ca.fabs(ratio))}


def _steady_state_rows(case: _Case) -> dict[str, object]:
    """The steady-state goal on the true steady state and a weighted error's epigraph; returns
    T* − T_d (or the press-end error) as ``sse``."""
    rows, j, lim, steady = case.rows, case.j, case.lim, case.steady
    if steady.whole_press:
        # The final value T* − T_d of the loop with these parameters (algebraic,
        # design.simulation.tail.equilibrium_torque_function), not the window's last samples;
        # the force must also settle inside the band, so T* must lie in it.
        sse = steady.final_torque(steady.operating_point, steady.reference_end, case.parameters) - case.win.target
        rows.add("steady_state_error", j, sse / lim.sse, -1.0, 1.0)
        rows.add("final_value_in_band", j, sse / case.band, -1.0, 1.0)
    else:  # a finite press (retract): the error when it ends
        sse = case.phase[case.phase.numel() - 1]
        rows.add("steady_state_error", j, sse / lim.sse, -1.0, 1.0)
    if "sse" in case.slacks:
        e = case.slacks["sse"]
        rows.add("sse_epigraph", j, ca.vertcat(sse / lim.sse - e, -sse / lim.sse - e), -ca.inf, 0.0)
    return {"sse": sse}


def _iae_row(case: _Case) -> dict[str, object]:
    """The IAE goal on the smoothed trapezoid of |T − T_d| over the press; returns it (``iae``)."""
    delta = case.settings.iae_smoothing * abs(case.win.target)
    iae = _trapezoid(ca.sqrt(case.phase**2 + delta**2), case.lim.h)
    case.rows.add("iae", case.j, iae / case.lim.iae, -ca.inf, 1.0)
    return {"iae": iae}


def _contact_rows(case: _Case) -> dict[str, object]:
    """Contact held after the first impact (``goals.max_contact_loss = 0``): the soft minimum of
    T_k / T_d per chunk, from the first impact's peak to the press end, at least ``contact_floor``."""
    win, settings = case.win, case.settings
    if case.lim.contact_loss > 0.0 or not 0 <= win.hold_start < win.phase_end:
        return {}
    force = case.T[win.hold_start:win.phase_end] / abs(win.target)
    chunk, rho = settings.aggregate_chunk, settings.ks_sharpness
    if chunk:
        case.rows.add("contact_hold", case.j, chunked_max(-force, chunk, rho), -ca.inf, -settings.contact_floor)
    else:
        case.rows.add("contact_hold", case.j, force, settings.contact_floor, ca.inf)
    return {}


# Each goal's rows, by its record's Goal.nlp_rows, in the order they enter g (the order the goals
# are listed in does not move a row). A goal naming none of these, or one no goal names, is an
# import error: a goal without rows would be met by the NLP only by chance.
_GOAL_ROWS: dict[str, Callable[[_Case], dict[str, object]]] = {
    "peak": _peak_rows,
    "settling": _settling_rows,
    "steady_state": _steady_state_rows,
    "iae": _iae_row,
    "contact": _contact_rows,
}
check_goal_table("nlp_rows", _GOAL_ROWS, "the design NLP (design.optimisation.transcription._GOAL_ROWS)")


def _eq22_rows(rows: _Rows, spec: Spec, stiffness: Sequence[float], parameter: Callable[[str], ca.MX],
               settings: NlpSettings) -> list[ca.MX]:
    """Eq. (22) at every case stiffness on the lowest damping the law can reach; returns the margins."""
    if spec.design.stability != "eq22":
        return []
    mass, k_t = parameter("impedance_mass"), parameter("impedance_stiffness")
    b_low = parameter(LOWEST_DAMPING_PARAMETER[law_kind(spec)])
    margins = []
    for k_e in sorted(set(stiffness)):
        # log(B_low / B_req): linear in log-scaled B_t and M_t, so well conditioned for IPOPT
        # fmax: IPOPT relaxes bounds by 1e-8, so a K_t bounded at 0 can be evaluated at −1e-8
        required = eq22_required_damping_smooth(mass, ca.fmax(k_t, 0.0), k_e, sqrt=ca.sqrt)
        margin = ca.log(b_low) - ca.log(required)
        margins.append(margin)
        rows.add(f"eq22 K_e={k_e:.12g}", -1, margin, math.log1p(settings.eq22_margin), ca.inf)
    return margins


def _exact_stability_rows(rows: _Rows, spec: Spec, cases: Sequence[PlantCase], design_p: Mapping[int, ca.MX],
                          settings: NlpSettings) -> None:
    """``design.stability = "exact"``: every mode of the sampled loop decays at
    ``verify.min_decay_rate`` (:func:`fuzzimp.design.optimisation.stability.decay_margins`); with
    ``"eq22"`` or ``"exact"`` and ``settings.stiffness_margin_rows``, also above the range up to
    ``verify.min_stiffness_margin`` × K_max
    (:func:`~fuzzimp.design.optimisation.stability.stiffness_margin_decay`), where the verification
    proves stability."""
    if spec.design.stability != "none" and settings.stiffness_margin_rows:
        # the verification proves stability up to verify.min_stiffness_margin x K_max: kept here
        for label, margin in stiffness_margin_decay(spec, design_p):
            rows.add(label, -1, margin, 1.0 + settings.decay_margin, ca.inf)
    if spec.design.stability != "exact":
        return
    for label, margin in decay_margins(spec, cases, design_p):
        rows.add(label, -1, margin, 1.0 + settings.decay_margin, ca.inf)


def _parameter_rows(rows: _Rows, spec: Spec, designed: set[str], parameter: Callable[[str], ca.MX]) -> None:
    """The PID's slow zero no slower than the verification's decay rate
    (:func:`fuzzimp.design.requirements.min_integral_gain`), and B_min <= B_max, when the NLP moves them."""
    rate = spec.verify.min_decay_rate
    if rate > 0 and {"kp", "ki"} & designed:
        kp, ki = parameter("kp"), parameter("ki")
        # linear in K_i and K_p, scaled by the row's size at the start point
        scale = rate * max(abs(float(loop_parameters(spec)[PARAMETERS["kp"]])), 1.0)
        rows.add("integral_zero", -1, (ki - min_integral_gain(kp, rate)) / scale, 0.0, ca.inf)
    if spec.fuzzy.enabled and {"damping_min", "damping_max"} & designed:
        rows.add("damping_order", -1, parameter("damping_max") - parameter("damping_min"), 0.0, ca.inf)


def transcribe(spec: Spec, space: DesignSpace, cases: Sequence[PlantCase], windows: Sequence[CaseWindows], *,
               settings: NlpSettings = NlpSettings(), ipopt_options: Mapping[str, object] | None = None,
               progress=None, progress_every: int = 10, progress_label: str = "") -> Transcription:
    """Build the NLP for ``cases`` with windows fixed from a start simulation.

    The rows per case come from the row builders the goals' records name (``Goal.nlp_rows``, an
    entry of ``_GOAL_ROWS``: :func:`_peak_rows`, :func:`_settling_rows`,
    :func:`_steady_state_rows`, :func:`_iae_row`, :func:`_contact_rows`) and the objective's
    epigraph; then eq. (22) and the parameter rows; the module docstring lists them all.

    Parameters
    ----------
    spec : Spec
        The NLP spec (:func:`nlp_spec`); its current values are the constants of everything
        that is not a design variable.
    space : DesignSpace
    cases : sequence of PlantCase
    windows : sequence of CaseWindows
        From :func:`case_windows`, one per case.
    settings : NlpSettings
        How the NLP is built (:mod:`fuzzimp.design.optimisation.settings`).
    ipopt_options : mapping, optional
        Options added to ``settings.ipopt`` for this solve (warm starts).
    progress : callable, optional
        ``progress(text)`` every ``progress_every`` IPOPT iterations (:class:`IterationMonitor`),
        each line prefixed with ``progress_label``.
    """
    n_s, N = len(cases), horizon_samples(spec)
    lim = _Limits.of(spec, settings)
    law = fuzzy_damping_law(spec.fuzzy) if spec.fuzzy.enabled else FIXED_DAMPING
    stiffness = [case.env_stiffness for case in cases]
    structure = loop_structure(spec, law, max_env_stiffness=max(stiffness))
    ref = reference(spec)
    x0 = initial_state(ref, 1, structure)[:, 0]
    q0 = law_parameters_for(spec) if spec.fuzzy.enabled else np.zeros(0)
    w = lim.weights
    sizes = {"u": space.size, "peak": n_s, "overshoot": n_s if w["w_overshoot"] > 0 else 0,
             "sse": n_s if w["w_sse"] > 0 else 0, "gamma": 1}
    layout = _blocks(sizes)
    X = ca.MX.sym("x", sum(sizes.values()))
    u, sigma, gamma = X[layout["u"]], X[layout["peak"]], X[layout["gamma"]]
    values = space.from_unit(ca.vertsplit(u), exp=ca.exp)
    columns = [case.parameter_column(spec) for case in cases]
    # settings.threads sizes the VM's thread map; a compiled loop uses compute.threads (one per core).
    threads = settings.threads if spec.compute.backend == "vm" else batch_threads(spec.compute.threads)
    law_scale = np.column_stack([scaled_law(np.ones(q0.size), case.plant_scale) for case in cases])
    trajectories = torque_trajectories(structure, space, x0, columns, q0, ref.signals[:, :N], settings.jacobian,
                                       threads, spec.compute.backend, law_scale)
    T_all = trajectories(u)
    design_p = {idx: v for (kind, idx), v in zip(space.targets, values) if kind == "p"}
    columns_u = [ca.vertcat(*[design_p.get(k, column[k]) for k in range(column.size)]) for column in columns]
    steady = _SteadyState(not tail_applicability(ref, lim.h), equilibrium_torque_function(structure),
                          equilibrium_operating_point(ref.signals[:, -1], x0.size), ref.signals[:, -1])

    def parameter(name: str) -> ca.MX:
        k = PARAMETERS[name]
        return design_p.get(k, ca.MX(loop_parameters(spec)[k]))

    rows, per_case = _Rows(), []
    for j, win in enumerate(windows):
        T = T_all[j * N:(j + 1) * N]
        band = SETTLING_BAND * abs(win.target) * lim.tight
        phase = T[win.phase_start:win.phase_end] - win.target
        slacks = {name: X[layout[name]][j] for name in ("overshoot", "sse") if sizes[name]}
        case = _Case(rows, j, T, win, phase, sigma[j], columns_u[j], band, N, lim, settings, steady, slacks)
        built: dict[str, object] = {}
        for build in _GOAL_ROWS.values():
            built.update(build(case))
        peak_idx, band_ratio, sse, iae = (built[name] for name in ("peak_idx", "band_ratio", "sse", "iae"))
        outside = 1.0 / (1.0 + ca.exp(-((phase / band) ** 2 - 1.0) / settings.settling_surrogate_width))
        settle_surrogate = lim.h * ca.sum1(outside) / lim.settling_time
        J = w["w_peak"] * sigma[j] + w["w_iae"] * iae / lim.iae + w["w_settling"] * settle_surrogate
        if sizes["overshoot"]:
            J = J + w["w_overshoot"] * slacks["overshoot"]
        if sizes["sse"]:
            J = J + w["w_sse"] * slacks["sse"]
        rows.add("objective_epigraph", j, J - gamma, -ca.inf, 0.0)
        peak_value = ca.mmax(T[peak_idx]) / lim.peak if peak_idx else ca.MX(0.0)
        per_case.append(ca.vertcat(peak_value, band_ratio, sse, iae, settle_surrogate))
    margins = _eq22_rows(rows, spec, stiffness, parameter, settings)
    _exact_stability_rows(rows, spec, cases, design_p, settings)
    _parameter_rows(rows, spec, {PARAMETER_NAMES[i] for i in design_p}, parameter)
    return _assemble(spec, space, cases, windows, settings, ipopt_options, X, layout, gamma, rows, per_case,
                     margins, lim, N, (progress, progress_every, progress_label), trajectories)


def _assemble(spec, space, cases, windows, settings, ipopt_options, X, layout, gamma, rows: _Rows, per_case,
              margins, lim: _Limits, N: int, monitoring, trajectories: ca.Function) -> Transcription:
    """The solver, its bounds and the diagnostic functions of the rows :func:`transcribe` built."""
    g = ca.vertcat(*rows.rows)
    options = {**settings.ipopt, "max_iter": spec.design.max_iterations, **(ipopt_options or {})}
    lbg_all, ubg_all = np.concatenate(rows.lbg), np.concatenate(rows.ubg)
    solver_options = {"ipopt": options, "print_time": False, "error_on_fail": False}
    progress, every, label = monitoring
    monitor = None
    if progress is not None:
        monitor = IterationMonitor(X.numel(), lbg_all, ubg_all, progress, every, label)
        solver_options["iteration_callback"] = monitor
    solver = ca.nlpsol("solver", "ipopt", {"x": X, "f": gamma, "g": g}, solver_options)
    lbx = np.zeros(X.numel())
    ubx = np.full(X.numel(), np.inf)
    ubx[layout["u"]] = np.where(space.upper <= space.lower, 0.0, 1.0)  # a fixed variable sits at u = 0
    U = ca.MX.sym("u", space.size)
    Xu = ca.vertcat(U, ca.MX.zeros(X.numel() - space.size))
    M = ca.vertcat(*margins) if margins else ca.MX(0, 1)
    quantities = ca.Function("quantities", [X], [ca.horzcat(*per_case), M], ["x"], ["Q", "eq22_margins"])
    quantities_u = ca.Function("quantities_u", [U], quantities(Xu), ["u"], ["Q", "eq22_margins"])
    limits = {"peak": lim.peak, "overshoot": lim.overshoot, "sse": lim.sse, "iae": lim.iae,
              "target": windows[0].target, **lim.weights}
    return Transcription(
        solver=solver, nlp=ca.Function("nlp", [X], [gamma, g], ["x"], ["f", "g"]), quantities=quantities_u,
        lbx=lbx, ubx=ubx, lbg=lbg_all, ubg=ubg_all, layout=layout, space=space,
        scenarios=tuple(cases), windows=tuple(windows), horizon_samples=N, row_blocks=tuple(rows.blocks),
        limits=limits, monitor=monitor, trajectories=trajectories,
    )
