"""Does ``fimp identify``'s misfit check (docs/identify.md, "Does the model fit?") tell a model
that explains a log from one that does not, on logs a real drive writes?

Each case is a free-space log simulated independently of the toolkit (tests/log_oracles.py), fitted
with the case's spec (one IPOPT start), and judged by the check: the residual's correlation with
the command, in standard deviations (``fit_quality.input_correlation``; above 5 the model does not
fit). Three groups:

- **exact**: the log comes from the model's own physics (1 to 20 kHz, PRBS holds of 1 to 500 rows,
  sine and chirp commands, one signal or three, 0 to 5 % noise, ±45 % sampling jitter, a 14-bit
  quantised encoder, a drive's filtered speed estimate, a start in motion): must fit;
- **delay**: the drive applies each command one row after logging it, not said: must not fit;
- **friction**: Coulomb friction at the output the spec does not have: reported as found (the
  docs say where it is and is not caught; it can hide in b_m).

Run: ``.venv/bin/python benchmarks/bench_identify_checks.py`` -> ``benchmarks/results/identify_checks.json``
(about two minutes).
"""

from __future__ import annotations

import json
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.identify import identify_motor, read_log  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402
from tests.log_oracles import simulate_free_space, write_columns, write_free_space_log  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "identify_checks.json"
HD = (1.81e-5 * 1.08, 1.86e-5 * 0.85, 0.0404 * 1.04, 0.573 * 0.93, 0.301e-3 * 1.07)
TB = (0.012, 0.085, 0.0105, 1.1, 0.45)
HARMONIC = str(ROOT / "specs" / "examples" / "harmonic_drive.toml")
JOINT = dict(n=0.01, link=(0.05, 0.2), amplitude=3.0, noise=5e-4)

# name: (group, truth, spec, write_free_space_log options)
CASES = {
    "joint 1 kHz, holds of 40": ("exact", HD, HARMONIC, dict(JOINT, dt=1e-3, rows=2500, hold=40)),
    "joint 10 kHz, holds of 1": ("exact", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=2500, hold=1)),
    "joint 10 kHz, holds of 500": ("exact", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=3000, hold=500)),
    "joint 20 kHz": ("exact", HD, HARMONIC, dict(JOINT, dt=5e-5, rows=4000, hold=40)),
    "joint, position only": ("exact", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=2500, hold=40, signals=("position",))),
    "joint, current only": ("exact", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=2500, hold=40, signals=("current",))),
    "joint, 5 % noise": ("exact", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=2500, hold=40, noise=0.05)),
    "joint, no noise": ("exact", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=2500, hold=40, noise=0.0)),
    "joint, ±45 % jitter": ("exact", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=2500, hold=40, jitter=0.45)),
    "textbook 1 kHz": ("exact", TB, None, dict(dt=1e-3, rows=2000, hold=50, noise=1e-3)),
    "textbook, holds of 1": ("exact", TB, None, dict(dt=1e-3, rows=2000, hold=1, noise=1e-3)),
    "joint 1 kHz, delay": ("delay", HD, HARMONIC, dict(JOINT, dt=1e-3, rows=2500, hold=40, delay=1)),
    "joint 10 kHz holds of 2, delay": ("delay", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=2500, hold=2, delay=1)),
    "joint, ±20 % jitter, delay": ("delay", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=2500, hold=40, jitter=0.2,
                                                               delay=1)),
    "joint 1 kHz, 0.4 N m friction": ("friction", HD, HARMONIC, dict(JOINT, dt=1e-3, rows=2500, hold=40,
                                                                     coulomb=(0.4, 0.01))),
    "joint 10 kHz, 0.4 N m friction": ("friction", HD, HARMONIC, dict(JOINT, dt=1e-4, rows=2500, hold=40,
                                                                      coulomb=(0.4, 0.01))),
    "textbook, 0.02 N m friction": ("friction", TB, None, dict(dt=1e-3, rows=2000, hold=50, noise=1e-3,
                                                               coulomb=(0.02, 0.01))),
}


def _custom(path: Path, truth, time, command, *, signals=("speed", "current"), noise=5e-4, change=None,
            seed=0, **options) -> Path:
    """A log of any command (and start state), each signal optionally transformed after the noise."""
    rng = np.random.default_rng(seed)
    clean = simulate_free_space(truth, time, command, **options)
    columns = {"time": time, "command": command}
    for name in signals:
        columns[name] = clean[name] + rng.normal(0.0, noise * np.std(clean[name]), time.size)
        if change:
            columns[name] = change(name, columns[name], clean[name], rng)
    return write_columns(path, columns)


def _custom_cases(folder: Path) -> dict[str, tuple[str, tuple, str | None, Path]]:
    from scipy.signal import lfilter

    t = np.arange(3000) * 1e-4
    prbs = np.repeat(np.random.default_rng(5).choice([-3.0, 3.0], 3000 // 40 + 1), 40)[:3000]
    joint = dict(n=0.01, link=(0.05, 0.2))
    count = 2 * np.pi / 2**14
    filtered = (lambda s, noisy, clean, rng: clean + lfilter([0.1], [1.0, -0.9], rng.normal(0, 0.01 * np.std(clean),
                                                                                          clean.size))
                if s == "speed" else noisy)
    return {
        "joint, chirp 5-500 Hz": ("exact", HD, HARMONIC, _custom(
            folder / "chirp.csv", HD, t, 3.0 * np.sin(2 * np.pi * (5 * t + 0.5 * 495 / t[-1] * t**2)), **joint)),
        "joint, 20 Hz sine": ("exact", HD, HARMONIC, _custom(folder / "sine.csv", HD, t,
                                                             3.0 * np.sin(2 * np.pi * 20 * t), **joint)),
        "joint, 14-bit encoder only": ("exact", HD, HARMONIC, _custom(
            folder / "quant.csv", HD, t, prbs, signals=("position",), noise=0.0,
            change=lambda s, noisy, clean, rng: np.round(clean / count) * count, **joint)),
        "joint, filtered speed estimate": ("exact", HD, HARMONIC, _custom(folder / "filt.csv", HD, t, prbs,
                                                                          change=filtered, **joint)),
        "joint, starting in motion": ("exact", HD, HARMONIC, _custom(folder / "moving.csv", HD, t, prbs,
                                                                     initial=(0.3, -50.0, -0.5), **joint)),
    }


def main() -> None:
    results = {"machine": platform.node(), "python": platform.python_version(), "misfit_limit": 5.0, "cases": {}}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        logs = {name: (group, truth, spec, write_free_space_log(folder / f"{k}.csv", truth, seed=20 + k, **opts))
                for k, (name, (group, truth, spec, opts)) in enumerate(CASES.items())}
        logs.update(_custom_cases(folder))
        for name, (group, truth, spec_path, path) in logs.items():
            spec = load_spec(spec_path, ["identify.multistart=1"])
            fit = identify_motor(read_log(path, spec), spec)
            errors = {e.name: e.value / t - 1 for e, t in zip(fit.estimates, truth)}
            results["cases"][name] = {
                "group": group, "model_fits": fit.model_fits,
                "input_correlation": {s: round(v, 2) for s, v in fit.input_correlations.items()},
                "identified": [e.name for e in fit.identified],
                "largest_error_of_the_identified": max((abs(errors[e.name]) for e in fit.identified), default=None),
            }
            print(f"{name:36s} {group:8s} fits={fit.model_fits!s:5s} {results['cases'][name]['input_correlation']}")
    exact = [c for c in results["cases"].values() if c["group"] == "exact"]
    delay = [c for c in results["cases"].values() if c["group"] == "delay"]
    results["summary"] = {"exact_logs_that_fit": f"{sum(c['model_fits'] for c in exact)} of {len(exact)}",
                          "delays_caught": f"{sum(not c['model_fits'] for c in delay)} of {len(delay)}"}
    print(results["summary"])
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
