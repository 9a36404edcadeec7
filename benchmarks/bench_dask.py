"""The Monte Carlo on a Dask cluster: 1 against 2 worker processes, beside the serial run.

The shipped default design verified with 2,048 draws (32 tasks of 64 draws), ``compute.threads =
1`` everywhere so each process is one core, one run each, in one process of this script:

* ``serial``: in-process (the baseline; the named baseline of the ratios);
* ``dask-1``, ``dask-2``: a ``distributed.LocalCluster`` of 1 and of 2 worker processes (one
  thread each), warmed with one small verification first (workers import the toolkit and load the
  compiled loop once).

Reported: the Monte Carlo stage's time (the verdict's ``timings_s``), the speed-up of 2 workers
over 1, the overhead per task of the cluster ((dask-1 - serial) / tasks), and whether every
verdict's check values equal the serial ones. Then the shipped fuzzy design (MATLAB mode, the
default 41 points and 64 draws) verified serially and on the 2-worker cluster: every stage's time
(the sweeps, the Monte Carlo and the worst-case search's 15 climbs are the distributed ones).
The absolute times are context; the machine is shared and has 2 cores.

Run: ``.venv/bin/python benchmarks/bench_dask.py`` -> ``benchmarks/results/dask.json`` (about 2 minutes).
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from distributed import LocalCluster  # noqa: E402

from fuzzimp.design.optimisation.space import apply_design  # noqa: E402
from fuzzimp.executor import close_all  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402
from fuzzimp.verify import verify  # noqa: E402
from fuzzimp.verify.checks import MONTE_CARLO_CHUNK  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "dask.json"
DRAWS = 2048
DESIGN = json.loads((ROOT / "specs" / "default.design.json").read_text())["parameters"]


def _verify(draws: int, scheduler: str = "") -> tuple[float, dict]:
    overrides = [f"verify.monte_carlo_samples={draws}", "compute.threads=1", f'compute.scheduler="{scheduler}"']
    run = verify(apply_design(load_spec(None, overrides), DESIGN))
    return run.verdict.provenance["timings_s"]["Monte Carlo"], {c.name: c.value for c in run.verdict.checks}


def main() -> None:
    rows, reference = {}, None
    stage, values = _verify(DRAWS)
    rows["serial"], reference = {"monte_carlo_s": stage, "values_equal_serial": True}, values
    for workers in (1, 2):
        with LocalCluster(n_workers=workers, processes=True, threads_per_worker=1, dashboard_address=":0",
                          silence_logs=40) as cluster:
            _verify(2 * MONTE_CARLO_CHUNK, cluster.scheduler_address)  # warm the workers
            stage, values = _verify(DRAWS, cluster.scheduler_address)
            close_all()
        rows[f"dask-{workers}"] = {"monte_carlo_s": stage, "values_equal_serial": values == reference}
    fuzzy = json.loads((ROOT / "specs" / "fuzzy.design.json").read_text())["parameters"]

    def fuzzy_verify(scheduler: str = "") -> tuple[dict, dict]:
        spec = apply_design(load_spec(ROOT / "specs" / "fuzzy.toml", ["compute.threads=1",
                                                                      f'compute.scheduler="{scheduler}"']), fuzzy)
        run = verify(spec)
        return run.verdict.provenance["timings_s"], {c.name: c.value for c in run.verdict.checks}

    fuzzy_rows = {}
    fuzzy_rows["serial"], fuzzy_reference = fuzzy_verify()
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0",
                      silence_logs=40) as cluster:
        _verify(2 * MONTE_CARLO_CHUNK, cluster.scheduler_address)  # warm the workers
        fuzzy_rows["dask-2"], values = fuzzy_verify(cluster.scheduler_address)
        close_all()
    fuzzy_rows["values_equal_serial"] = values == fuzzy_reference
    tasks = -(-DRAWS // MONTE_CARLO_CHUNK)
    summary = {"speedup_2_over_1_workers": rows["dask-1"]["monte_carlo_s"] / rows["dask-2"]["monte_carlo_s"],
               "speedup_2_workers_over_serial": rows["serial"]["monte_carlo_s"] / rows["dask-2"]["monte_carlo_s"],
               "overhead_per_task_s": (rows["dask-1"]["monte_carlo_s"] - rows["serial"]["monte_carlo_s"]) / tasks,
               "work_per_task_s": rows["serial"]["monte_carlo_s"] / tasks, "tasks": tasks, "draws": DRAWS}
    summary["fuzzy_verify_stages_s"] = fuzzy_rows
    print(json.dumps(rows, indent=1), json.dumps(summary, indent=1))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"command": "benchmarks/bench_dask.py", "baseline": "serial, compute.threads = 1",
                                   "date": time.strftime("%Y-%m-%d"), "machine": platform.platform(),
                                   "rows": rows, **summary}, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
