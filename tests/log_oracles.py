"""Independent logs for ``fimp identify``: a motor and a surface simulated without the toolkit.

The free-space log is the motor-shaft balance written from issue 18's formula, not from
``design/model/plant.py``: states (θ_n, ω_n, i) on the motor side,

    J_eq ω̇_n = K_T i − b_eq ω_n,   L i̇ = C_PWM U_c − R i − K_em ω_n,   θ = n θ_n,
    J_eq = J_m + n² J_link,   b_eq = b_m + n² b_link,

integrated exactly over each held-command interval by the matrix exponential of the augmented
system (scipy.linalg.expm), on a PRBS command, with Gaussian noise on each logged signal. The
toolkit integrates with RK4 on its own graph: a different integrator on a different derivation.

The contact log presses a spring-damper T = K_e (θ − θ_e) + D_e ω (never pulling) along an
analytic position trajectory (its speed differentiated by hand), one press per surface spot.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

__all__ = ["simulate_free_space", "write_free_space_log", "write_contact_log", "speed_tf_coefficients",
           "read_columns", "write_columns"]


def read_columns(path: Path) -> dict[str, np.ndarray]:
    """A log written here (or any CSV of numbers with a header) as its columns by name."""
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, k] for k, name in enumerate(header)}


def write_columns(path: Path, columns: dict[str, np.ndarray], digits: int | None = None) -> Path:
    """A CSV with a header, the columns in the mapping's order; full precision unless ``digits``."""
    names = list(columns)
    rows = np.column_stack([columns[n] for n in names])
    cell = repr if digits is None else (lambda v: f"{v:.{digits}g}")
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(cell(float(v)) for v in row) for row in rows) + "\n")
    return path


def simulate_free_space(truth: Sequence[float], time: np.ndarray, command: np.ndarray, *, n: float = 1.0,
                        pwm_gain: float = 1.0, link: tuple[float, float] = (0.0, 0.0),
                        coulomb: tuple[float, float] = (0.0, 0.01), gravity: float = 0.0,
                        start_position: float = 0.0, initial: Sequence[float] | None = None) -> dict[str, np.ndarray]:
    """The clean position [rad, output], speed [rad/s, motor] and current [A] at ``time``, each
    command held until the next row, of the motor ``truth`` = (J_m, b_m, K_T = K_em, R, L).

    Linear: exact over each interval by the matrix exponential. With ``coulomb`` = (T_c, ω_s)
    (output-side friction T_c tanh(ω/ω_s), n T_c tanh(n ω_n / ω_s) at the motor) or ``gravity``
    (T_g cos θ at the output, n T_g cos θ at the motor, the axis starting at ``start_position``),
    each interval is integrated by scipy's DOP853 (rtol 1e-11) instead. ``initial`` = (θ [output],
    ω_n [motor], i) starts it elsewhere than at rest at ``start_position``.
    """
    J_m, b_m, K, R, L = truth
    J_eq, b_eq = J_m + n * n * link[0], b_m + n * n * link[1]
    A = np.array([[0.0, 1.0, 0.0], [0.0, -b_eq / J_eq, K / J_eq], [0.0, -K / L, -R / L]])
    B = np.array([0.0, 0.0, pwm_gain / L])
    augmented = np.zeros((4, 4))
    augmented[:3, :3], augmented[:3, 3] = A, B
    friction, smoothing = coulomb
    rows, steps = len(time), np.diff(time)
    x = np.array([start_position / n, 0.0, 0.0]) if initial is None else np.array(
        [initial[0] / n, initial[1], initial[2]], dtype=float)
    states = np.empty((rows, 3))
    exact: dict[float, np.ndarray] = {}

    def rhs(_, state, u):
        load = friction * np.tanh(n * state[1] / smoothing) + gravity * np.cos(n * state[0])
        return A @ state + B * u - np.array([0.0, n * load / J_eq, 0.0])

    for k in range(rows):
        states[k] = x
        if k < rows - 1 and (friction or gravity):
            x = solve_ivp(rhs, (0.0, steps[k]), x, method="DOP853", rtol=1e-11, atol=1e-14,
                          args=(command[k],)).y[:, -1]
        elif k < rows - 1:
            M = exact.get(steps[k])
            if M is None:  # one matrix exponential per distinct interval
                M = exact[steps[k]] = expm(augmented * steps[k])
            x = M[:3, :3] @ x + M[:3, 3] * command[k]
    return {"position": n * states[:, 0], "speed": states[:, 1], "current": states[:, 2]}


def write_free_space_log(path: Path, truth: Sequence[float], *, n: float = 1.0, pwm_gain: float = 1.0,
                         link: tuple[float, float] = (0.0, 0.0), dt: float = 1e-3, rows: int = 2000,
                         amplitude: float = 5.0, hold: int = 50, signals: Sequence[str] = ("speed", "current"),
                         noise: float = 1e-3, jitter: float = 0.0, seed: int = 1, digits: int | None = None,
                         coulomb: tuple[float, float] = (0.0, 0.01), gravity: float = 0.0,
                         start_position: float = 0.0, delay: int = 0) -> Path:
    """A PRBS free-space log of the motor ``truth`` (:func:`simulate_free_space`).

    ``noise`` is each signal's noise standard deviation as a fraction of its own spread;
    ``jitter`` spreads the sample intervals uniformly by ±that fraction of ``dt``; ``delay``
    logs each command ``delay`` rows before the axis receives it (a drive's delay).
    """
    rng = np.random.default_rng(seed)
    command = np.repeat(rng.choice([-amplitude, amplitude], rows // hold + 1), hold)[:rows]
    steps = dt * (1.0 + jitter * rng.uniform(-1.0, 1.0, rows - 1))
    time = np.r_[0.0, np.cumsum(steps)]
    applied = np.r_[np.full(delay, command[0]), command[:rows - delay]] if delay else command
    clean = simulate_free_space(truth, time, applied, n=n, pwm_gain=pwm_gain, link=link, coulomb=coulomb,
                                gravity=gravity, start_position=start_position)
    columns = {"time": time, "command": command}
    for name in signals:
        columns[name] = clean[name] + rng.normal(0.0, noise * np.std(clean[name]), rows)
    return write_columns(path, columns, digits)


def speed_tf_coefficients(truth: Sequence[float], *, n: float = 1.0, pwm_gain: float = 1.0,
                          link: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """ω_n/U_c = K_T C / ((J_eq s + b_eq)(L s + R) + K_T K_em), normalised to a monic denominator."""
    J_m, b_m, K, R, L = truth
    J_eq, b_eq = J_m + n * n * link[0], b_m + n * n * link[1]
    den = np.array([J_eq * L, J_eq * R + b_eq * L, b_eq * R + K * K])
    return np.array([K * pwm_gain]) / den[0], den / den[0]


def write_contact_log(path: Path, stiffness: Sequence[float], damping: float, surfaces: Sequence[float], *,
                      dt: float = 1e-3, noise: float = 1e-3, surface_column: bool = False, seed: int = 3,
                      digits: int | None = None) -> Path:
    """One 2 s press per surface spot: into the surface 10 mrad deep and out, with a small wiggle."""
    rng = np.random.default_rng(seed)
    parts: dict[str, list[np.ndarray]] = {"time": [], "torque": [], "position": [], "surface": []}
    t = np.arange(0.0, 2.0, dt)
    for k, (theta_e, k_e) in enumerate(zip(surfaces, stiffness)):
        theta = theta_e - 0.01 + 0.02 * np.sin(np.pi * t / 2) ** 2 + 0.001 * np.sin(6 * np.pi * t)
        omega = 0.01 * np.pi * np.sin(np.pi * t) + 0.006 * np.pi * np.cos(6 * np.pi * t)
        torque = np.where(theta > theta_e, np.maximum(0.0, k_e * (theta - theta_e) + damping * omega), 0.0)
        parts["time"].append(t + k * (2.0 + dt))
        parts["torque"].append(torque + rng.normal(0.0, noise, t.size))
        parts["position"].append(theta)
        parts["surface"].append(np.full(t.size, theta_e))
    columns = {name: np.concatenate(values) for name, values in parts.items()}
    if not surface_column:
        del columns["surface"]
    return write_columns(path, columns, digits)


# The example logs of docs/identify.md and the README (``python -m tests.log_oracles`` rewrites them):
# the harmonic-drive joint's motor 4-15 % away from specs/examples/harmonic_drive.toml, and a tool
# pressing two spots of a mould (45 and 60 N m/rad, surfaces 0.1 and 0.104 rad, not logged).
EXAMPLE_MOTOR = (1.81e-5 * 1.08, 1.86e-5 * 0.85, 0.0404 * 1.04, 0.573 * 0.93, 0.301e-3 * 1.07)


def write_example_logs(folder: Path) -> tuple[Path, Path]:
    motor = write_free_space_log(folder / "harmonic_drive_log.csv", EXAMPLE_MOTOR, n=0.01, link=(0.05, 0.2),
                                 dt=1e-4, rows=1500, amplitude=3.0, hold=40, noise=5e-4, seed=7, digits=9)
    contact = write_contact_log(folder / "contact_log.csv", [45.0, 60.0], 0.2, [0.1, 0.104], dt=2e-3, seed=8,
                                digits=9)
    return motor, contact


# fimp commission's worked example (docs/identify.md, "Commissioning"): the same motor's free-space log, and
# the polishing tool pressing two spots of a mould within the harmonic-drive axis's own stiffness regime
# (1,500 and 3,000 N m/rad through the tool, surfaces 0.1 and 0.1004 rad, not logged).
COMMISSION_STIFFNESS = (1500.0, 3000.0)


def write_commission_logs(folder: Path) -> tuple[Path, Path]:
    contact = write_contact_log(folder / "hd_contact_log.csv", list(COMMISSION_STIFFNESS), 0.5, [0.1, 0.1004],
                                dt=1e-3, noise=0.01, seed=9, digits=9)
    return folder / "harmonic_drive_log.csv", contact


if __name__ == "__main__":
    folder = Path(__file__).resolve().parents[1] / "docs" / "examples"
    write_commission_logs(folder)
    for written in (*write_example_logs(folder), folder / "hd_contact_log.csv"):
        print(f"wrote {written}")
