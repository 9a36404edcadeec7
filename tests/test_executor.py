"""Batches on a real Dask cluster (``distributed.LocalCluster``, two worker processes).

The verdict computed on the cluster must be the serial one (every check value, every Monte Carlo
draw's metrics, exactly); a worker killed mid-run must not change it (the scheduler reruns its
tasks; the nanny restarts the worker); a cluster with no worker left must end in exit 2 with no
verdict written, never one from a partial batch.
"""

from __future__ import annotations

import os
import signal

import distributed
import numpy as np
import pytest

from fuzzimp import cli
from fuzzimp.errors import SpecError
from fuzzimp.executor import SerialExecutor, executor_for, scheduler_address
from fuzzimp.specs import load_spec
from fuzzimp.verify import verify


OVERRIDES = ["verify.grid_points=5", "verify.monte_carlo_samples=16", "verify.search_starts=1",
             "scenario.duration=3"]


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0",
                                  silence_logs=40) as c:
        yield c


def _values(run):
    return {c.name: c.value for c in run.verdict.checks}


def test_a_verdict_on_the_cluster_is_the_serial_one_even_when_a_worker_is_killed(cluster, monkeypatch):
    import fuzzimp.verify.checks as checks

    monkeypatch.setattr(checks, "MONTE_CARLO_CHUNK", 1)  # 16 tasks: the kill lands mid-run
    monkeypatch.setattr(checks, "SWEEP_CHUNK", 2)  # the 5-point sweep in 3 tasks
    serial = verify(load_spec(None, OVERRIDES))
    with distributed.Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
    assert len(pids) == 2
    killed = []

    heard = []

    def progress(text):
        heard.append(text)
        if text.startswith("Monte Carlo: ") and not killed:
            os.kill(pids[0], signal.SIGKILL)  # a worker dies with tasks still queued
            killed.append(text)

    on_cluster = verify(load_spec(None, [*OVERRIDES, f'compute.scheduler="{cluster.scheduler_address}"']),
                        progress=progress)
    assert killed and "on dask scheduler" in killed[0]
    assert any(h.startswith("sweep: 2 of 5 runs on dask scheduler") for h in heard), heard
    assert any(h.startswith("worst-case search: 5 of 5 climbs on dask scheduler") for h in heard), heard
    assert _values(on_cluster) == _values(serial)
    for name in ("time", "torque", "position", "damping"):  # the sweep's traces, reassembled in grid order
        np.testing.assert_array_equal(on_cluster.traces[name], serial.traces[name])
    a, b = (r.verdict.check("monte_carlo").evidence["values"] for r in (serial, on_cluster))
    for goal in a:
        np.testing.assert_array_equal(b[goal], a[goal])


def test_no_worker_left_is_exit_2_and_no_verdict(tmp_path, capsys):
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0", silence_logs=40) as empty:
        out = tmp_path / "run"
        code = cli.main(["verify", "--out", str(out), *sum((["--set", o] for o in OVERRIDES), []),
                         "--set", "compute.task_timeout=2", "--scheduler", empty.scheduler_address])
    assert code == 2
    err = capsys.readouterr().err
    assert "no task of _sweep_chunk finished for 2 s" in err and "nothing was written" in err
    assert not out.exists()


def test_the_scheduler_comes_from_the_command_line_the_spec_or_the_environment(monkeypatch):
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    assert isinstance(executor_for(load_spec(None).compute), SerialExecutor)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://env:1")
    assert scheduler_address("", None) == "tcp://env:1"
    assert scheduler_address("tcp://spec:2", None) == "tcp://spec:2"
    assert scheduler_address("tcp://spec:2", "tcp://cli:3") == "tcp://cli:3"
    with pytest.raises(SpecError, match="compute.scheduler"):
        load_spec(None, ['compute.scheduler="localhost"'])


def test_an_unreachable_scheduler_is_exit_2(tmp_path, capsys):
    code = cli.main(["verify", "--out", str(tmp_path / "run"), *sum((["--set", o] for o in OVERRIDES), []),
                     "--set", "compute.task_timeout=2", "--scheduler", "tcp://127.0.0.1:9"])
    assert code == 2
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_local_workers_are_a_cluster_for_the_command_and_give_the_serial_verdict():
    from fuzzimp.executor import close_all

    serial = verify(load_spec(None, OVERRIDES))
    heard = []
    try:
        local = verify(load_spec(None, [*OVERRIDES, 'compute.scheduler="local:2"']), progress=heard.append)
    finally:
        close_all()  # the command's cluster goes with it
    assert _values(local) == _values(serial)
    assert any("on 2 local dask workers" in h for h in heard), heard
    with pytest.raises(SpecError, match="local:N"):
        load_spec(None, ['compute.scheduler="local:0"'])
