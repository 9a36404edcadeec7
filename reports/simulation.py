"""Documents of a simulation run: ``timeseries.csv``, ``metrics.json`` and PNG plots."""

from __future__ import annotations

import json
import math
from pathlib import Path

from fuzzimp.reports.mpl import plt
import numpy as np  # noqa: E402

from fuzzimp.design.simulation.metrics import ForceMetrics  # noqa: E402
from fuzzimp.design.simulation.simulate import TimeResponse  # noqa: E402
from fuzzimp.design.spec import Spec, spec_hash, spec_to_mapping  # noqa: E402
from fuzzimp.reports.rundir import run_transaction  # noqa: E402

__all__ = ["TIMESERIES_COLUMNS", "write_simulation", "write_timeseries", "write_metrics", "plot_response", "json_ready"]

TIMESERIES_COLUMNS = (
    ("time", "s"), ("position", "rad"), ("speed", "rad/s"), ("current", "A"), ("torque", "N m"),
    ("measured_torque", "N m"), ("desired_torque", "N m"), ("reference_position", "rad"),
    ("surface_position", "rad"), ("command", "V"), ("damping", "N m s/rad"),
    ("correction", "rad"), ("commanded", "rad"), ("force_error", "N m"), ("in_contact", "-"),
)


def json_ready(value):
    """Replace non-finite floats by None (JSON has no NaN) recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        return json_ready(value.item())
    return value


def _column(response: TimeResponse, name: str) -> np.ndarray:
    signals = dict(zip(("reference_position", "reference_speed", "surface_position", "desired_torque"),
                       response.reference.signals))
    if name in signals:
        return signals[name]
    return getattr(response, name)


def write_timeseries(path: Path, response: TimeResponse, screw_lead: float = 0.0) -> None:
    """CSV with a header row; adds linear units (m, N) when a screw lead is given."""
    names = [n for n, _ in TIMESERIES_COLUMNS]
    data = [_column(response, n) for n in names]
    if screw_lead > 0:
        names += ["linear_position_m", "linear_force_N"]
        data += [response.position * screw_lead, response.torque / screw_lead]
    table = np.column_stack(data)
    np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt="%.10g")


def write_metrics(path: Path, metrics: ForceMetrics, extra: dict | None = None) -> None:
    """``metrics.json``: the force metrics (nan written as null) plus any extra fields."""
    payload = {"metrics": metrics.to_dict(), **(extra or {})}
    path.write_text(json.dumps(json_ready(payload), indent=2, allow_nan=False) + "\n")


def plot_response(folder: Path, response: TimeResponse) -> list[Path]:
    """The seed's Figures 8 (speed), 9 (position) and 11 (torque) as PNG files."""
    t = response.time
    ref = response.reference.signals
    figures = [
        ("speed.png", "Speed vs time (seed Fig. 8)", "ω [rad/s]", [(response.speed, "ω")]),
        ("position.png", "Position vs time (seed Fig. 9)", "θ [rad]",
         [(response.position, "θ"), (ref[0], "θ_r"), (ref[2], "θ_e (surface)")]),
        ("torque.png", "Contact torque vs time (seed Fig. 11)", "T_L [N m]",
         [(response.torque, "T_L"), (ref[3], "T_d")]),
    ]
    if np.ptp(response.damping) > 0:  # fuzzy damping: B(k) beside the torque, as in Figs. 10-11
        figures.append(("damping.png", "Self-adjusting damping B(k)", "B [N m s/rad]", [(response.damping, "B(k)")]))
    paths = []
    for name, title, ylabel, curves in figures:
        fig, ax = plt.subplots(figsize=(7, 3.5), dpi=110)
        for values, label in curves:
            ax.plot(t, values, label=label, lw=1.2)
        ax.set(title=title, xlabel="t [s]", ylabel=ylabel)
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
        fig.tight_layout()
        fig.savefig(folder / name)
        plt.close(fig)
        paths.append(folder / name)
    return paths


def write_simulation(out, spec: Spec, response: TimeResponse, metrics: ForceMetrics) -> Path:
    """``fimp simulate``'s folder in one step: timeseries.csv, metrics.json and the PNG plots."""
    with run_transaction(out, command="simulate") as stage:
        write_timeseries(stage / "timeseries.csv", response, spec.transmission.screw_lead)
        write_metrics(stage / "metrics.json", metrics, {"spec_hash": spec_hash(spec), "spec": spec_to_mapping(spec)})
        plot_response(stage, response)
    return Path(out)
