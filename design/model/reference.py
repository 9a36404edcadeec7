"""Reference signals of the scenarios: θ_r(t), ω_r(t), θ_e(t), T_d(t) sampled at t_k = k T_s."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.spec import Spec
from fuzzimp.limits import require_samples

__all__ = ["Reference", "reference"]


@dataclass(frozen=True, slots=True)
class Reference:
    """Sampled reference of a scenario.

    Attributes
    ----------
    time : ndarray (N,)
        Sample instants t_k [s].
    signals : ndarray (4, N)
        Rows ``reference_position`` [rad], ``reference_speed`` [rad/s],
        ``surface_position`` [rad], ``desired_torque`` [N m].
    start_position : float
        θ(0) [rad].
    start_engaged : bool
        Whether the contact latch starts closed (the tool starts on the surface).
    press_start : float
        Instant from which force-tracking metrics are measured (step time, or 0 for
        scenarios whose contact instant is found from the response) [s].
    press_end : float
        Instant after which the press phase is over (retract) [s].
    """

    time: np.ndarray
    signals: np.ndarray
    start_position: float
    start_engaged: bool
    press_start: float
    press_end: float


def _approach(t: np.ndarray, start: float, speed: float, target: float) -> tuple[np.ndarray, np.ndarray]:
    direction = 1.0 if target >= start else -1.0
    travel = abs(target - start)
    moved = np.minimum(speed * t, travel)
    position = start + direction * moved
    velocity = np.where(speed * t < travel, direction * speed, 0.0)
    return position, velocity


def reference(spec: Spec) -> Reference:
    """Sample the scenario of ``spec`` at the controller rate.

    Raises
    ------
    CostLimitError
        The signal's arrays would exceed the run's ``memory_gib`` (:func:`fuzzimp.limits.require_samples`).

    Examples
    --------
    >>> from fuzzimp.design.spec import Spec
    >>> ref = reference(Spec())  # approach at 0.05 rad/s from 0 to θ_e + 0.02 = 0.12 rad
    >>> ref.time.size, round(float(ref.signals[0, 1000]), 6), round(float(ref.signals[0, -1]), 6)
    (10000, 0.05, 0.12)
    """
    sc, env = spec.scenario, spec.environment
    h = spec.controller.sample_time
    n = require_samples(sc.duration, h)  # refused here, before any array of n samples
    t = np.arange(n) * h
    surface = np.full(n, env.position)
    desired = np.full(n, sc.desired_torque)
    press_end = sc.duration
    if sc.kind in ("step", "ramp"):
        position = np.full(n, env.position)
        speed = np.zeros(n)
        if sc.kind == "step":
            desired = np.where(t >= sc.step_time, sc.desired_torque, 0.0)
        else:
            desired = sc.desired_torque * np.clip((t - sc.step_time) / sc.ramp_time, 0.0, 1.0)
        return Reference(t, np.vstack([position, speed, surface, desired]), env.position, True,
                         sc.step_time, press_end)

    target = env.position + sc.press_depth
    position, speed = _approach(t, sc.start_position, sc.approach_speed, target)
    if sc.kind == "retract":
        press_end = sc.retract_time
        after = t >= sc.retract_time
        back, back_speed = _approach(t[after] - sc.retract_time, position[after][0] if after.any() else target,
                                     sc.approach_speed, sc.start_position)
        position = position.copy()
        speed = speed.copy()
        position[after] = back
        speed[after] = back_speed
        desired = np.where(after, 0.0, desired)
    elif sc.kind == "moving_surface":
        surface = env.position + sc.surface_amplitude * np.sin(2.0 * math.pi * sc.surface_frequency * t)
    return Reference(t, np.vstack([position, speed, surface, desired]), sc.start_position, False, 0.0, press_end)
