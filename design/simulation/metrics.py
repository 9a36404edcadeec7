"""Performance metrics computed from simulated signals.

:func:`step_info` is the generic step-response analysis of a sampled signal (same definitions
as ``control.step_info``: rise 10-90 %, settling into a 2 % band, overshoot relative to the
target). :func:`force_metrics` measures the contact torque of a closed-loop run over the whole
press, not only the simulated window: where the press runs to the end of the window, the
window's samples are joined by the run's future in closed form (:mod:`design.simulation.tail`), so

* the steady-state error is the final value T* − T_d (the limit, not a window mean);
* settling is the last instant the force is outside the band over the infinite future (nan if
  T* itself is outside: it never settles);
* the peak torque and the overshoot include the future's largest torque;
* the time out of contact after first contact (no contact force: θ <= θ_e, or T_L = 0 with a
  damped surface the tool retreats from faster than it recovers) adds the future's, which the
  tail gives exactly: its predicted samples are proved in contact for ever, or it is invalid
  (then the whole-press time out of contact is undefined too). It is counted at the
  controller's samples (T_s): a separation that begins and ends between two samples in contact
  is not seen (the design NLP keeps the force above a floor, docs/design.md);
* rise time, impact peak and IAE are transient measures of the simulated window (over an
  infinite press with a static error the IAE would diverge).

A run whose future cannot be established (out of contact or saturated at the end of the
window, a reference still moving, an unstable loop, a linearised tail its nonlinear witness
contradicts) has these whole-press metrics undefined (nan), with the reason in
``ForceMetrics.tail_reason``: a goal that needs them fails rather than passing on an unsettled
window. A retract scenario ends its press inside the window; its press is judged over the
window, its steady-state error is the error when the press ends.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from fuzzimp.design.display import DIGITS, fields_html, fields_repr, quantity
from fuzzimp.design.simulation.simulate import TimeResponse
from fuzzimp.design.simulation.tail import invalid_tail

__all__ = ["StepInfo", "ForceMetrics", "step_info", "force_metrics", "window_contact_loss", "first_impact_peak",
           "SETTLING_BAND", "IMPACT_WINDOW", "FINITE_PRESS"]

SETTLING_BAND = 0.02  # ±2 % of the target
RISE_LIMITS = (0.1, 0.9)
IMPACT_WINDOW = 0.2  # [s] after first contact in which the impact peak is sought
STEADY_FRACTION = 0.1  # step_info's steady-state error: mean over the last 10 % of the signal
FINITE_PRESS = "finite press"  # ForceMetrics.tail_status of a press that ends inside the window


@dataclass(frozen=True, slots=True)
class StepInfo:
    """Step-response characteristics; times are measured from the step instant [s]."""

    overshoot_pct: float
    peak: float
    peak_time: float
    rise_time: float
    settling_time: float
    steady_state_error: float  # signed mean(signal − target) over the final STEADY_FRACTION
    iae: float  # ∫|signal − target| dt
    ise: float  # ∫(signal − target)² dt


def _integrate(values: np.ndarray, time: np.ndarray) -> float:
    if values.size < 2:
        return 0.0
    return float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(time)))


def step_info(time: np.ndarray, signal: np.ndarray, target: float, *, start_value: float = 0.0,
              settling_band: float = SETTLING_BAND) -> StepInfo:
    """Characterise a step from ``start_value`` towards ``target`` sampled at ``time``.

    ``time`` starts at the step instant. Settling time is the last instant the signal is outside
    ``target ± settling_band·|target − start_value|`` (0 if never outside, nan if still outside
    at the end); rise time is between the first crossings of 10 % and 90 % of the change.

    Examples
    --------
    A first-order step 1 − e^(−t/τ) settles into ±2 % at τ ln 50 and its IAE is τ:

    >>> import math
    >>> import numpy as np
    >>> t = np.linspace(0, 5, 500_001)
    >>> info = step_info(t, 1 - np.exp(-t / 0.5), 1.0)
    >>> round(info.settling_time, 4), round(0.5 * math.log(50), 4), round(info.iae, 4), info.overshoot_pct
    (1.956, 1.956, 0.5, 0.0)
    """
    time = np.asarray(time, float) - float(time[0])
    signal = np.asarray(signal, float)
    span = target - start_value
    if span == 0 or signal.size == 0:
        raise ValueError("step_info needs a non-zero step and at least one sample")
    sign = 1.0 if span > 0 else -1.0
    normalised = (signal - start_value) / span
    k_peak = int(np.argmax(sign * signal))
    overshoot = max(0.0, (normalised[k_peak] - 1.0) * 100.0)

    def first_crossing(level: float) -> float:
        idx = np.flatnonzero(normalised >= level)
        return float(time[idx[0]]) if idx.size else math.nan

    rise = first_crossing(RISE_LIMITS[1]) - first_crossing(RISE_LIMITS[0])
    outside = np.flatnonzero(np.abs(signal - target) > settling_band * abs(span))
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == signal.size - 1:
        settling = math.nan
    else:
        settling = float(time[outside[-1] + 1])
    tail = max(1, int(math.ceil(STEADY_FRACTION * signal.size)))
    error = signal - target
    return StepInfo(
        overshoot_pct=overshoot, peak=float(signal[k_peak]), peak_time=float(time[k_peak]),
        rise_time=rise, settling_time=settling, steady_state_error=float(np.mean(error[-tail:])),
        iae=_integrate(np.abs(error), time), ise=_integrate(error**2, time),
    )


@dataclass(frozen=True, slots=True, repr=False)
class ForceMetrics:
    """Force-tracking metrics of one closed-loop run over the whole press, each field with its unit.

    The repr and the notebook's table show each metric with its unit (6 significant digits; the
    fields hold every digit).

    Examples
    --------
    >>> from fuzzimp.design.simulation.simulate import simulate
    >>> from fuzzimp.specs import load_spec
    >>> repr(force_metrics(simulate(load_spec(None))))[:72]
    'ForceMetrics(env_stiffness=10 N m/rad, target_torque=0.05 N m, contact_t'
    """

    env_stiffness: float = quantity(unit="N m/rad")  # K_e of the run
    target_torque: float = quantity(unit="N m")  # T_d
    contact_time: float = quantity(unit="s")  # first instant with θ > θ_e (nan: never touched)
    overshoot_pct: float = quantity(unit="%")  # largest torque above T_d over the whole press, % of T_d
    peak_torque: float = quantity(unit="N m")  # largest torque of the run and of its future
    impact_peak: float = quantity(unit="N m")  # largest torque within IMPACT_WINDOW of first contact
    rise_time: float = quantity(unit="s")  # between the first crossings of 10 % and 90 % of T_d
    settling_time: float = quantity(unit="s")  # from the press start to the last instant outside ±2 % (future included)
    steady_state_error: float = quantity(unit="N m")  # T* − T_d: the final value (finite press: the error when it ends)
    iae: float = quantity(unit="N m s")  # ∫|T_L − T_d| dt over the simulated press
    ise: float = quantity(unit="N² m² s")  # ∫(T_L − T_d)² dt over the simulated press
    # without contact force after first contact, whole press (nan: future unknown)
    contact_loss_time: float = quantity(unit="s")
    release_time: float = quantity(unit="s")  # from the end of the press phase to loss of contact (retract), else nan
    final_torque: float = quantity(math.nan, "N m")  # T*, the limit of the contact torque
    window_error: float = quantity(math.nan, "N m")  # T − T_d at the last simulated press sample
    certified_time: float = quantity(math.nan, "s")  # from which the Lyapunov bound covers the future
    tail_status: str = ""  # "exact", "linearised", FINITE_PRESS, or "" when undefined
    tail_reason: str = ""  # why the whole-press metrics are undefined, else ""

    def __repr__(self) -> str:
        return fields_repr(self, DIGITS)

    def _repr_html_(self) -> str:
        return fields_html(self, f"ForceMetrics of a run at K_e = {self.env_stiffness:.4g} N m/rad")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def _settling(phase_time: np.ndarray, torque: np.ndarray, target: float, band: float, after: float,
              phase_start: float, h: float) -> float:
    """From the press start to the first sample after the last one outside the band.

    ``after`` is the time of the last outside sample after the window (nan: none there).
    """
    outside = np.flatnonzero(np.abs(torque - target) > band)
    if math.isfinite(after):
        return after + h - phase_start
    if outside.size == 0:
        return 0.0
    return float(phase_time[outside[-1]]) + h - phase_start


def first_impact_peak(torque: np.ndarray, contact_index: int) -> int:
    """Index of the first impact's peak: the first sample from ``contact_index`` on after which the
    contact torque stops rising (the last sample if it never does).

    Before it the force is rising from first contact, so contact can only be lost after it: the
    time out of contact is 0 exactly when the force stays above 0 from there to the press end.
    The worst-case search's surrogate of the contact-loss goal and the design NLP's contact rows
    measure the force's minimum from here.

    Examples
    --------
    >>> first_impact_peak(np.array([0.0, 0.0, 0.01, 0.04, 0.05, 0.03, 0.0, 0.02]), 2)
    4
    """
    T = np.asarray(torque, float)
    falling = np.flatnonzero(np.diff(T[contact_index:]) < 0.0)
    return contact_index + int(falling[0]) if falling.size else T.size - 1


def window_contact_loss(time: np.ndarray, in_contact: np.ndarray, torque: np.ndarray, in_phase: np.ndarray,
                        contact_time: float) -> float:
    """Time [s] of the press phase's samples from first contact on without contact force
    (θ <= θ_e or T_L <= 0), each sample counting until the next; nan if it never touched.

    Examples
    --------
    Contact from 0.1 s, lost at 0.3 s and regained at 0.35 s (1 ms samples): 50 ms out of contact.

    >>> t = np.arange(1000) * 1e-3
    >>> touching = ((t >= 0.1) & ~((t >= 0.3) & (t < 0.35))).astype(float)
    >>> round(window_contact_loss(t, touching, 0.05 * touching, t >= 0.0, 0.1), 12)
    0.05
    """
    if not math.isfinite(contact_time):
        return math.nan
    h = float(time[1] - time[0]) if time.size > 1 else 0.0
    dt = np.diff(time, append=time[-1] + h)
    off = (in_contact < 0.5) | (torque <= 0.0)
    return float(np.sum(dt[in_phase & (time >= contact_time) & off]))


def force_metrics(response: TimeResponse) -> ForceMetrics:
    """Metrics of the contact torque of one (unbatched) run, over the whole press (module docstring).

    Examples
    --------
    The seed's axis with target stiffness K_t = 0.5 pressing on K_e = 10: the force settles at
    T_d / (1 + K_t/K_e) whatever the simulated window (here 2 s, far shorter than its settling).

    >>> from fuzzimp.design.simulation.simulate import simulate
    >>> from fuzzimp.specs import load_spec
    >>> spec = load_spec(None, ["impedance.stiffness=0.5", "impedance.damping=0.5", "scenario.kind='step'",
    ...                         "scenario.duration=2.0"])
    >>> m = force_metrics(simulate(spec))
    >>> round(m.final_torque, 12) == round(0.05 / (1 + 0.5 / 10), 12), m.tail_status
    (True, 'exact')
    """
    ref = response.reference
    t = response.time
    torque = response.torque
    h = float(t[1] - t[0]) if t.size > 1 else 0.0
    stiffness = float(np.atleast_1d(response.env_stiffness)[0])
    contact = np.flatnonzero(response.in_contact > 0.5)
    contact_time = float(t[contact[0]]) if contact.size else math.nan
    phase_start = ref.press_start if ref.start_engaged else contact_time
    in_phase = (t >= phase_start) & (t < ref.press_end) if math.isfinite(phase_start) else np.zeros(t.size, bool)
    desired = ref.signals[3]
    target = float(desired[in_phase][-1]) if in_phase.any() else float(desired[-1])
    nan = math.nan
    if not in_phase.any() or target == 0.0:
        return ForceMetrics(stiffness, target, contact_time, nan, float(torque.max()), nan, nan, nan,
                            nan, nan, nan, nan, nan, tail_reason="no press phase with a non-zero target")
    phase_t, phase_T = t[in_phase], torque[in_phase]
    info = step_info(phase_t, phase_T, target)
    band = SETTLING_BAND * abs(target)
    window_error = float(phase_T[-1] - target)
    finite_press = ref.press_end < t[-1] + 0.5 * h
    if finite_press:
        settling, sse, peak, phase_peak = info.settling_time, window_error, float(torque.max()), info.peak
        final, certified, status, why = float(phase_T[-1]), nan, FINITE_PRESS, ""
        future_loss = 0.0  # the press ends inside the window
    else:
        tail = response.tails[0] if response.tails else invalid_tail("simulated without its whole-press tail")
        future = tail.analyse(target, band)
        if future.valid:
            final, certified, status, why = future.final_torque, future.certified_time, future.status, ""
            sse = final - target
            settling = (_settling(phase_t, phase_T, target, band, future.last_outside, phase_start, h)
                        if future.settles else nan)
            peak = max(float(torque.max()), future.peak)
            phase_peak = max(info.peak, future.peak)
            future_loss = future.contact_loss
        else:
            final = certified = sse = settling = peak = phase_peak = future_loss = nan
            status, why = future.status, future.reason
    overshoot = max(0.0, (phase_peak / target - 1.0) * 100.0) if math.isfinite(phase_peak) else nan
    if math.isfinite(contact_time):
        window = (t >= contact_time) & (t <= contact_time + IMPACT_WINDOW)
        impact = float(torque[window].max())
    else:
        impact = nan
    loss = window_contact_loss(t, response.in_contact, torque, in_phase, contact_time) + future_loss
    release = nan
    if ref.press_end < t[-1]:
        after = np.flatnonzero((t >= ref.press_end) & (response.in_contact < 0.5))
        release = float(t[after[0]] - ref.press_end) if after.size else nan
    return ForceMetrics(
        env_stiffness=stiffness, target_torque=target, contact_time=contact_time,
        overshoot_pct=overshoot, peak_torque=peak, impact_peak=impact,
        rise_time=info.rise_time, settling_time=settling,
        steady_state_error=sse, iae=info.iae, ise=info.ise,
        contact_loss_time=loss, release_time=release, final_torque=final, window_error=window_error,
        certified_time=certified, tail_status=status, tail_reason=why,
    )
