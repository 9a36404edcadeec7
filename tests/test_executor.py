"""Batches on a real Dask cluster (``distributed.LocalCluster``, two worker processes).

The verdict computed on the cluster must be the serial one (every check value, every Monte Carlo
draw's metrics, exactly); a worker killed mid-run must not change it (the scheduler reruns its
tasks; the nanny restarts the worker); a cluster with no worker left must end in exit 2 with no
verdict written, never one from a partial batch.
"""

from __future__ import annotations

import ctypes
import os
import signal
import time

import distributed
import numpy as np
import pytest

from fuzzimp import cli
from fuzzimp.design.requirements import GOALS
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
    climbs = len(GOALS)  # one start per goal (verify.search_starts = 1)
    assert any(h.startswith(f"worst-case search: {climbs} of {climbs} climbs on dask scheduler") for h in heard), heard
    assert _values(on_cluster) == _values(serial)
    for name in ("time", "torque", "position", "damping"):  # the sweep's traces, reassembled in grid order
        np.testing.assert_array_equal(on_cluster.traces[name], serial.traces[name])
    a, b = (r.verdict.check("monte_carlo").evidence["values"] for r in (serial, on_cluster))
    for goal in a:
        np.testing.assert_array_equal(b[goal], a[goal])


def test_a_scheduler_with_no_worker_is_exit_2_and_no_verdict(tmp_path, capsys):
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0", silence_logs=40) as empty:
        out = tmp_path / "run"
        code = cli.main(["verify", "--out", str(out), *sum((["--set", o] for o in OVERRIDES), []),
                         "--set", "compute.worker_timeout=0.5", "--scheduler", empty.scheduler_address])
    assert code == 2
    err = capsys.readouterr().err
    assert (f"no worker of the Dask scheduler at {empty.scheduler_address} was running within 0.5 s "
            "(compute.worker_timeout") in err and "nothing was written" in err
    assert not out.exists()


def test_no_worker_left_mid_run_is_a_task_timeout():
    """Workers there at the start and gone before the batch: no task finishes for
    compute.task_timeout seconds, and the batch fails rather than waiting for ever."""
    from fuzzimp.errors import ClusterFailure
    from fuzzimp.executor import DaskExecutor

    with distributed.LocalCluster(n_workers=1, processes=False, dashboard_address=":0", silence_logs=40) as one:
        executor = DaskExecutor(one.scheduler_address, 0.5, connect_timeout=5.0, worker_timeout=5.0)
        try:
            one.scale(0)  # the worker retires
            deadline = time.monotonic() + 10
            while executor.client.nthreads() and time.monotonic() < deadline:
                time.sleep(0.05)
            assert not executor.client.nthreads()
            with pytest.raises(ClusterFailure, match=r"no task of _pid_after finished for 0.5 s .*\(0 of 1 done"):
                executor.map(_pid_after, [(0.0,)])
        finally:
            executor.close()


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
                     "--set", "compute.connect_timeout=0.5", "--scheduler", "tcp://127.0.0.1:9"])
    assert code == 2
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9 within 0.5 s" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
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


def test_a_design_s_starts_and_screening_on_the_cluster_give_the_serial_design(cluster, monkeypatch):
    from importlib import resources

    from fuzzimp.design.optimisation.optimise import optimise

    path = resources.files("fuzzimp.specs") / "quick.toml"
    serial = optimise(load_spec(path, ["design.multistart=3"]))
    tasks = []
    real_map = distributed.Client.submit

    def counting_submit(self, fn, *args, **kwargs):  # which batches went to the cluster
        tasks.append(kwargs["key"].rsplit("-", 1)[0])
        return real_map(self, fn, *args, **kwargs)

    monkeypatch.setattr(distributed.Client, "submit", counting_submit)
    heard = []
    remote = optimise(load_spec(path, ["design.multistart=3", f'compute.scheduler="{cluster.scheduler_address}"']),
                      progress=heard.append)
    assert tasks.count("_start_task") == 3 and tasks.count("_screen_score") == 17, tasks  # 1 + 16 candidates
    assert any("3 of 3 starts solved on dask scheduler" in h for h in heard), heard
    assert dict(remote.parameters) == dict(serial.parameters) and remote.objective == serial.objective
    assert (remote.stats.multistart_runs, remote.stats.iterations, remote.stats.simulations) == (
        serial.stats.multistart_runs, serial.stats.iterations, serial.stats.simulations)


ALLOCATIONS = '''
import ctypes, sys
from fuzzimp.executor import restore_allocator

class Info(ctypes.Structure):  # glibc's struct mallinfo2
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = Info
restored = [restore_allocator(), restore_allocator()]
first = ctypes.create_string_buffer(1 << 20)  # mmapped (128 KiB is where glibc starts) ...
del first  # ... and freed: glibc's adaptive rule now raises its threshold, unless it was fixed
before = libc.mallinfo2().hblks
blocks = [ctypes.create_string_buffer(1 << 20) for _ in range(8)]
print(restored, libc.mallinfo2().hblks - before)
'''


@pytest.mark.skipif(not hasattr(ctypes.CDLL(None), "mallinfo2"), reason="glibc >= 2.33 counts its mmapped blocks")
def test_a_worker_started_with_a_fixed_trim_threshold_gets_its_allocator_back():
    """A Dask nanny's MALLOC_TRIM_THRESHOLD_ fixes glibc's mmap threshold at 128 KiB: after a MiB
    block is freed, glibc's adaptive rule would serve the next ones from the heap, but with the
    variable every one is a fresh mmap (the witness: glibc's own count of mmapped blocks). Once
    restored they come from the heap; restoring happens once, and not at all without the variable."""
    import subprocess
    import sys

    def run(code, trim):
        env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
        if trim:
            env["MALLOC_TRIM_THRESHOLD_"] = "65536"
        return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                              check=True).stdout.strip()

    not_restored = ALLOCATIONS.replace("restore_allocator(), restore_allocator()", "False, False")
    assert run(not_restored, trim=False) == "[False, False] 0"  # glibc's own rule: from the heap
    assert run(not_restored, trim=True) == "[False, False] 8"  # as a nanny starts a worker: all mmapped
    assert run(ALLOCATIONS, trim=True) == "[True, False] 0"  # restored once: from the heap again
    assert run(ALLOCATIONS, trim=False) == "[False, False] 0"  # nothing to undo


def _pid_after(seconds: float, pid_file: str | None = None) -> int:
    if pid_file:
        with open(pid_file, "w") as handle:
            handle.write(str(os.getpid()))
    import time

    time.sleep(seconds)
    return os.getpid()


def _refuse(value: float) -> None:
    raise SpecError("verify.grid_points", value, "an integer >= 2")


def test_a_background_task_runs_in_another_process_and_its_errors_are_its_own(tmp_path):
    from fuzzimp.executor import Background

    assert Background(_pid_after, 0.0).result() != os.getpid()  # forked
    assert Background(_pid_after, 0.0, fork=False).result() == os.getpid()  # one core: computed here
    with pytest.raises(SpecError, match="verify.grid_points = 1.5 is invalid: expected an integer >= 2"):
        Background(_refuse, 1.5).result()  # the child failed; the error is raised here, whole


def test_a_background_task_is_waited_for_with_a_call_every_so_often(tmp_path):
    """What verification does while its second process proves the range certificate: says its progress."""
    from fuzzimp.executor import Background

    calls = []
    assert Background(_pid_after, 0.6).result(lambda: calls.append(1), 0.1) != os.getpid()
    assert 3 <= len(calls) <= 7  # every 0.1 s of the child's 0.6 s (and not after it is done)
    calls.clear()
    assert Background(_pid_after, 0.3, fork=False).result(lambda: calls.append(1), 0.1) == os.getpid()
    assert calls == []  # computed here: nothing to wait for


def test_closing_a_background_task_leaves_no_process(tmp_path):
    """What an interrupted verification does with its margins' process on leaving the block."""
    import time

    from fuzzimp.executor import Background

    pid_file = tmp_path / "pid"
    with Background(_pid_after, 60.0, str(pid_file)):
        deadline = time.monotonic() + 20
        while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
            time.sleep(0.05)
        child = int(pid_file.read_text())
        os.kill(child, 0)  # alive
    with pytest.raises(ProcessLookupError):
        os.kill(child, 0)


def _die_in_a_child(parent: int) -> int:
    if os.getpid() != parent:
        os.kill(os.getpid(), signal.SIGKILL)  # what the OOM killer does
    return 0


def test_a_forked_worker_that_dies_is_an_error_not_a_wait_for_ever():
    """A pool whose worker is killed fails its batch with ClusterFailure (exit 2 in the CLI); a
    task raising an error whose exception does not pickle (SpecError's arguments) raises it here."""
    from fuzzimp.errors import ClusterFailure
    from fuzzimp.executor import Background, ForkExecutor

    with pytest.raises(ClusterFailure, match="worker process of this command died while computing _die_in_a_child"):
        ForkExecutor(2).map(_die_in_a_child, [(os.getpid(),)] * 3)
    with pytest.raises(ClusterFailure, match="died"):
        Background(_die_in_a_child, os.getpid()).result()
    with pytest.raises(SpecError, match="verify.grid_points = 1.5 is invalid"):
        ForkExecutor(2).map(_refuse, [(1.5,), (1.5,)])
