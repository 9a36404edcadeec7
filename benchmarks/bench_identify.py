"""How well ``fimp identify`` recovers a motor, and whether its standard errors mean what they say.

For each case, ``SEEDS`` logs are simulated independently of the toolkit (tests/log_oracles.py:
exact zero-order-hold integration of a separately derived motor-shaft balance, a fresh PRBS and
fresh noise per seed), and identified from the case's spec:

- ``harmonic_drive``: specs/examples/harmonic_drive.toml's motor behind its 100:1 reduction,
  the truth 4-15 % away from the spec's values, speed and current at 10 kHz, 0.05 % noise,
  ±20 % sampling jitter (the test's log, with many seeds);
- ``harmonic_drive_noisy``: the same at 5 % noise, 1,000 rows and no jitter;
- ``textbook``: the seed's motor (truth 5-20 % from the default spec), position, speed and
  current at 1 kHz, 0.1 % noise: R and L are identified, J, b and K are one weak combination.

Per case: how many logs the model was judged not to fit (it should be none: the logs come from
the model's physics), the largest relative error of each identified parameter over the seeds, the fraction
of (seed, parameter) pairs whose truth lies within 1.96 standard errors (95 % for a calibrated
Gaussian estimate; it is counted, not assumed), how often each parameter was identified, and the
median fit time (for orientation only: this shared machine's times are not results).

Run: ``.venv/bin/python benchmarks/bench_identify.py`` -> ``benchmarks/results/identify.json``
(about a minute).
"""

from __future__ import annotations

import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fuzzimp.design.identify import identify_motor, read_log  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402
from tests.log_oracles import write_free_space_log  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "identify.json"
SEEDS = 20
NAMES = ("motor.inertia", "motor.damping", "motor.torque_constant", "motor.resistance", "motor.inductance")
HD = (1.81e-5 * 1.08, 1.86e-5 * 0.85, 0.0404 * 1.04, 0.573 * 0.93, 0.301e-3 * 1.07)
CASES = {
    "harmonic_drive": ("specs/examples/harmonic_drive.toml", HD,
                       dict(n=0.01, link=(0.05, 0.2), dt=1e-4, rows=2500, amplitude=3.0, hold=40, noise=5e-4,
                            jitter=0.2)),
    "harmonic_drive_noisy": ("specs/examples/harmonic_drive.toml", HD,
                             dict(n=0.01, link=(0.05, 0.2), dt=1e-4, rows=1000, amplitude=3.0, hold=40, noise=5e-2)),
    "textbook": (None, (0.012, 0.085, 0.0105, 1.1, 0.45),
                 dict(rows=2000, signals=("position", "speed", "current"), noise=1e-3)),
}


def _case(name: str, spec_path: str | None, truth, options: dict, folder: Path) -> dict:
    spec = load_spec(str(ROOT / spec_path) if spec_path else None, ["identify.multistart=1"])
    errors = {n: [] for n in NAMES}
    covered, pairs, identified, times, misfits = 0, 0, {n: 0 for n in NAMES}, [], 0
    for seed in range(SEEDS):
        path = write_free_space_log(folder / f"{name}-{seed}.csv", truth, seed=100 + seed, **options)
        log = read_log(path, spec)
        start = time.perf_counter()
        fit = identify_motor(log, spec)
        times.append(time.perf_counter() - start)
        misfits += not fit.model_fits
        for e, true in zip(fit.estimates, truth):
            if e.identified:
                identified[e.name] += 1
                errors[e.name].append(abs(e.value / true - 1))
                covered += abs(e.value - true) <= 1.96 * e.standard_error
                pairs += 1
    return {
        "spec": spec_path or "specs/default.toml", "seeds": SEEDS, "log": {k: list(v) if isinstance(v, tuple) else v
                                                                            for k, v in options.items()},
        "identified_count": identified, "logs_the_model_did_not_fit": misfits,
        "max_relative_error": {n: (max(v) if v else None) for n, v in errors.items()},
        "coverage_1.96_se": covered / pairs if pairs else None, "pairs": pairs,
        "fit_time_median_s": float(np.median(times)),
    }


def main() -> None:
    results = {"machine": platform.node(), "python": platform.python_version(), "cases": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (spec_path, truth, options) in CASES.items():
            results["cases"][name] = _case(name, spec_path, truth, options, Path(tmp))
            print(name, json.dumps(results["cases"][name], indent=1))
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
