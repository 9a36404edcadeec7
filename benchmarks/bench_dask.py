"""The Monte Carlo on a Dask cluster: 1 against 2 worker processes, beside the serial run.

The shipped default design verified with 2,048 draws (32 tasks of 64 draws), ``compute.threads =
1`` everywhere so each process is one core, in one process of this script, the three rows
interleaved ``REPEATS`` times (serial, 1 worker, 2 workers, serial, ...) so that the shared
machine's load falls on all of them alike; medians are compared:

* ``serial``: in-process (the baseline; the named baseline of the ratios);
* ``dask-1``, ``dask-2``: a ``distributed.LocalCluster`` of 1 and of 2 worker processes (one
  thread each), warmed with one small verification first (workers import the toolkit and load the
  compiled loop once).

Reported: the Monte Carlo stage's time (the verdict's ``timings_s``), the speed-up of 2 workers
over 1, the overhead of the cluster (from the scheduler's task stream: the fraction of the
1-worker Monte Carlo's wall time its worker was not computing a task, median and range over the
repeats, and per task), how long the tasks computed in the worker against the serial run (the
in-process schedulers of the clusters share this process, so the serial row is if anything slowed,
not helped, by them), and whether every
verdict's check values equal the serial ones. Then the shipped fuzzy design (MATLAB mode, the
default 41 points and 64 draws) verified serially and on the 2-worker cluster: every stage's time
(the sweeps, the Monte Carlo and the worst-case search's 15 climbs are the distributed ones).
Last, the default spec's design for one round from 4 starts (``design.multistart = 4``), serially
and on 2 workers (the 17 screened candidates, the 4 IPOPT solves and the adversarial step's
climbs are the distributed work; the round's re-check runs in the script's process).
The absolute times are context; the machine is shared and has 2 cores.

Run: ``.venv/bin/python benchmarks/bench_dask.py`` -> ``benchmarks/results/dask.json`` (about 5 minutes).
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from distributed import Client, LocalCluster, get_task_stream  # noqa: E402

from fuzzimp.design.optimisation.space import apply_design  # noqa: E402
from fuzzimp.executor import close_all  # noqa: E402
from fuzzimp.specs import load_spec  # noqa: E402
from fuzzimp.verify import verify  # noqa: E402
from fuzzimp.verify.checks import MONTE_CARLO_CHUNK  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "dask.json"
DRAWS = 2048
REPEATS = 3
DESIGN = json.loads((ROOT / "specs" / "default.design.json").read_text())["parameters"]


def _verify(draws: int, scheduler: str = "") -> tuple[float, dict]:
    overrides = [f"verify.monte_carlo_samples={draws}", "compute.threads=1", f'compute.scheduler="{scheduler}"']
    run = verify(apply_design(load_spec(None, overrides), DESIGN))
    return run.verdict.provenance["timings_s"]["Monte Carlo"], {c.name: c.value for c in run.verdict.checks}


def _design_multistart() -> dict:
    """The default spec's design, one round from 4 starts (the initial point and 3 screened ones):
    serially and with its screening and starts on 2 workers; the designs must be equal."""
    from fuzzimp.design.optimisation.optimise import optimise

    overrides = ["design.multistart=4", "design.max_rounds=1", "compute.threads=1"]
    t0 = time.perf_counter()
    serial = optimise(load_spec(None, overrides))
    serial_s = time.perf_counter() - t0
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0",
                      silence_logs=40) as cluster:
        _verify(2 * MONTE_CARLO_CHUNK, cluster.scheduler_address)  # warm the workers
        t0 = time.perf_counter()
        remote = optimise(load_spec(None, [*overrides, f'compute.scheduler="{cluster.scheduler_address}"']))
        remote_s = time.perf_counter() - t0
        close_all()
    return {"serial_s": serial_s, "dask-2_s": remote_s, "speedup_2_workers_over_serial": serial_s / remote_s,
            "solves": serial.stats.multistart_runs,
            "design_equal_serial": dict(serial.parameters) == dict(remote.parameters)}


def main() -> None:
    rows, times, computing = {}, {"serial": [], "dask-1": [], "dask-2": []}, []
    _verify(2 * MONTE_CARLO_CHUNK)  # this process's graphs and compiled loop, warm
    equal = {name: True for name in times}
    with LocalCluster(n_workers=1, processes=True, threads_per_worker=1, dashboard_address=":0",
                      silence_logs=40) as one, LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                                            dashboard_address=":0", silence_logs=40) as two:
        clusters = {"serial": "", "dask-1": one.scheduler_address, "dask-2": two.scheduler_address}
        for address in clusters.values():
            _verify(2 * MONTE_CARLO_CHUNK, address)  # warm the workers
        _, reference = _verify(DRAWS)
        with Client(one.scheduler_address) as observer:
            for _ in range(REPEATS):  # interleaved, so that the machine's load falls on every row alike
                for name, address in clusters.items():
                    with get_task_stream(client=observer) as stream:
                        stage, values = _verify(DRAWS, address)
                    times[name].append(stage)
                    equal[name] = equal[name] and values == reference
                    if name == "dask-1":  # the worker's own compute time for the Monte Carlo's tasks
                        computing.append(sum(part["stop"] - part["start"] for task in stream.data
                                             if task["key"].startswith("_monte_carlo_chunk") for part in task["startstops"]
                                             if part["action"] == "compute") / stage)
        close_all()
    for name in times:
        rows[name] = {"monte_carlo_s": times[name], "median_s": statistics.median(times[name]),
                      "values_equal_serial": equal[name]}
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
    summary = {"repeats": REPEATS,
               "speedup_2_over_1_workers": rows["dask-1"]["median_s"] / rows["dask-2"]["median_s"],
               "speedup_2_workers_over_serial": rows["serial"]["median_s"] / rows["dask-2"]["median_s"],
               # the part of the 1-worker Monte Carlo the worker was not computing a task: scheduling,
               # transfer, (de)serialisation; unlike a difference of two wall times, not machine noise
               "overhead_fraction": 1.0 - statistics.median(computing),
               "overhead_fraction_range": [1.0 - max(computing), 1.0 - min(computing)],
               "overhead_per_task_s": (1.0 - statistics.median(computing)) * rows["dask-1"]["median_s"] / tasks,
               "task_in_worker_over_serial": statistics.median(computing) * rows["dask-1"]["median_s"]
               / rows["serial"]["median_s"],
               "work_per_task_s": rows["serial"]["median_s"] / tasks, "tasks": tasks, "draws": DRAWS}
    summary["fuzzy_verify_stages_s"] = fuzzy_rows
    summary["design_multistart"] = _design_multistart()
    print(json.dumps(rows, indent=1), json.dumps(summary, indent=1))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"command": "benchmarks/bench_dask.py", "baseline": "serial, compute.threads = 1",
                                   "date": time.strftime("%Y-%m-%d"), "machine": platform.platform(),
                                   "rows": rows, **summary}, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
