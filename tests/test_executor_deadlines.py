"""Clusters with deadlines: every wait on a Dask cluster ends, and SIGINT or SIGTERM ends it at once.

``local:N`` beyond the machine's cap is refused with the spec, before any work; a scheduler that
refuses or never answers fails within ``compute.connect_timeout``; one without workers within
``compute.worker_timeout``; an interrupt while connecting, waiting for workers or gathering a
batch's results exits promptly with 128 + the signal and writes nothing. The addresses are a
closed port (nothing behind it) and a listening socket that accepts and never speaks.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import distributed
import pytest

from fuzzimp import cli
from fuzzimp.errors import ClusterFailure, RunInterrupted, SpecError
from fuzzimp.executor import DaskExecutor, executor_for, local_worker_cap, usable_cores
from fuzzimp.interrupts import installed
from fuzzimp.specs import load_spec

VERIFY = ["verify", "--set", "verify.grid_points=5", "--set", "verify.monte_carlo_samples=16",
          "--set", "verify.search_starts=1", "--set", "scenario.duration=3"]
WATCHDOG = 20.0  # [s] a wait the fix no longer bounds is cut here, so the test fails rather than hangs


def _closed_port() -> int:
    """A port with nothing behind it (bound to find it free, then closed): the connection is refused."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextlib.contextmanager
def _silent_scheduler() -> Iterator[tuple[str, threading.Event]]:
    """An address that accepts connections and never says a word (``distributed`` waits for a
    scheduler's first message with no time limit of its own); the event is set at the first
    connection. Everything is closed after WATCHDOG seconds."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    server.settimeout(0.1)
    connected, stop, held = threading.Event(), threading.Event(), []

    def accept() -> None:
        deadline = time.monotonic() + WATCHDOG
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                held.append(server.accept()[0])  # kept open, never written to
                connected.set()
            except (socket.timeout, OSError):
                continue
        for conn in held:
            conn.close()

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}", connected
    finally:
        stop.set()
        thread.join(5)
        server.close()


def _clients(scheduler) -> set:
    """The scheduler's clients, read from this thread while its event loop may change them."""
    while True:
        try:
            return set(scheduler.clients)
        except RuntimeError:  # changed size during the iteration: read again
            continue


def _own_workers() -> list:
    return [p for p in multiprocessing.active_children() if p.name == "Dask Worker process (from Nanny)"]


def test_local_n_beyond_the_machine_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    cap = local_worker_cap()
    assert cap == 4 * usable_cores()
    # a spec naming more loads (it may be recorded on a bigger machine: --reproduce reads it here) ...
    big = load_spec(None, [f'compute.scheduler="local:{cap + 1}"'])
    assert big.compute.scheduler == f"local:{cap + 1}"
    with pytest.raises(SpecError) as info:  # ... and is refused where it would start workers
        executor_for(big.compute)
    assert info.value.field == "compute.scheduler" and info.value.value == f"local:{cap + 1}"
    assert f"local:1 .. local:{cap}" in str(info.value)

    def no_cluster(*args, **kwargs):  # with the cap gone, the test fails here rather than starting 100000 workers
        raise AssertionError("a local cluster was started")

    monkeypatch.setattr(distributed, "LocalCluster", no_cluster)
    import fuzzimp.verify

    monkeypatch.setattr(fuzzimp.verify, "verify", lambda *a, **k: pytest.fail("verified before the refusal"))
    out = tmp_path / "run"
    code = cli.main([*VERIFY, "--out", str(out), "--scheduler", "local:100000"])
    assert code == 2  # at the claim's edge: the cluster stand-in above was never called
    err = capsys.readouterr().err
    assert f"compute.scheduler = 'local:100000' is invalid: expected local:1 .. local:{cap}" in err
    assert not out.exists()


def test_local_n_beyond_the_machine_from_the_environment_is_refused_too(monkeypatch):
    monkeypatch.setattr(distributed, "LocalCluster", None)  # never reached: a cluster started fails at once
    too_many = f"local:{local_worker_cap() + 1}"
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", too_many)
    with pytest.raises(SpecError) as info:
        executor_for(load_spec(None).compute)
    assert info.value.field == "$DASK_SCHEDULER_ADDRESS" and info.value.value == too_many
    assert f"local:1 .. local:{local_worker_cap()}" in str(info.value)
    with pytest.raises(SpecError, match="compute.scheduler"):
        DaskExecutor(too_many, 600.0)


@pytest.mark.parametrize("name", ["connect_timeout", "worker_timeout"])
@pytest.mark.parametrize("value", ["0", "-1", "inf", "nan"])
def test_the_waits_are_positive_finite_seconds(name, value):
    defaults = load_spec(None).compute
    assert (defaults.connect_timeout, defaults.worker_timeout) == (10.0, 60.0)
    with pytest.raises(SpecError, match=f"compute.{name} = .* is invalid: expected a finite number"):
        load_spec(None, [f"compute.{name}={value}"])


def test_a_scheduler_that_never_answers_fails_within_the_connect_timeout():
    with _silent_scheduler() as (address, connected):
        compute = load_spec(None, [f'compute.scheduler="{address}"', "compute.connect_timeout=0.5",
                                   "compute.task_timeout=600"]).compute
        started = time.monotonic()
        with pytest.raises(ClusterFailure) as info:
            executor_for(compute)
        took = time.monotonic() - started
        assert connected.is_set()  # it was reached, and did not answer
    assert took < 30, took  # (the hang this replaces was 600 s; the margin is for a loaded machine)
    assert f"cannot reach the Dask scheduler at {address} within 0.5 s (compute.connect_timeout)" in str(info.value)


def test_nothing_behind_the_address_is_exit_2_within_the_connect_timeout(tmp_path, capsys):
    address = f"tcp://127.0.0.1:{_closed_port()}"
    out = tmp_path / "run"
    started = time.monotonic()
    with pytest.raises(ClusterFailure, match=f"cannot reach the Dask scheduler at {address} within 0.5 s"):
        DaskExecutor(address, 600.0, connect_timeout=0.5)
    assert time.monotonic() - started < 30  # (was 600 s)
    code = cli.main([*VERIFY, "--out", str(out), "--set", "compute.connect_timeout=0.5", "--scheduler", address])
    assert code == 2 and not out.exists()
    assert f"error: run could not complete: cannot reach the Dask scheduler at {address} within 0.5 s" in \
        capsys.readouterr().err


def test_local_workers_not_up_within_the_worker_timeout_are_killed():
    """local:N whose workers are not all running in time: exit 2 naming the time, and none of its
    worker processes left (the ones still starting are killed as they come up)."""
    before = {p.pid for p in _own_workers()}
    started = time.monotonic()
    with pytest.raises(ClusterFailure, match=r"the 2 local workers of local:2 \(scheduler tcp://.*\) were not "
                                             r"running within 0.3 s \(compute.worker_timeout"):
        DaskExecutor("local:2", 600.0, connect_timeout=5.0, worker_timeout=0.3)
    assert time.monotonic() - started < 30  # (a loaded machine's margin; no deadline at all before)
    deadline = time.monotonic() + 30
    while {p.pid for p in _own_workers()} - before and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not {p.pid for p in _own_workers()} - before


_RELEASE = threading.Event()


def _interrupt_then_wait(pid: int) -> int:
    os.kill(pid, signal.SIGINT)  # as Ctrl-C would, while the batch waits for this task
    _RELEASE.wait(WATCHDOG)
    return 0


def test_an_interrupt_while_gathering_stops_the_batch_at_once():
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1, dashboard_address=":0",
                                  silence_logs=40) as cluster:
        executor = DaskExecutor(cluster.scheduler_address, 600.0, connect_timeout=5.0, worker_timeout=5.0)
        try:
            started = time.monotonic()
            with installed(), pytest.raises(RunInterrupted):
                executor.map(_interrupt_then_wait, [(os.getpid(),)])
            took = time.monotonic() - started
            assert executor.client.status == "closed"  # given up on now, not after the batch
        finally:
            _RELEASE.set()
            executor.close()
    assert took < 10.0, took  # (a batch of 120 s before; the margin is for a loaded machine)


def _interrupted_cli(tmp_path, address: str, ready: threading.Event, signum: int,
                     check: Callable[[], None] = lambda: None) -> tuple[int, float, str]:
    """``fimp verify`` against ``address`` in a process of its own, ``signum`` sent as soon as
    ``ready`` is set (and ``check`` has passed): its exit code, the seconds it took to exit after
    the signal, its stderr."""
    out = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-m", "fuzzimp.cli", *VERIFY, "--out", str(out), "--set",
                                "compute.connect_timeout=60", "--set", "compute.worker_timeout=60",
                                "--scheduler", address], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True, start_new_session=True)  # its group: to see that nothing outlives it
    try:
        assert ready.wait(WATCHDOG), "the command never reached the scheduler"
        time.sleep(0.3)  # well inside the wait
        check()
        sent = time.monotonic()
        process.send_signal(signum)
        try:
            process.wait(WATCHDOG)
        except subprocess.TimeoutExpired:
            pass
        took = time.monotonic() - sent
        gone = time.monotonic() + 5
        while time.monotonic() < gone:
            try:
                os.killpg(process.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            raise AssertionError("a process of the command's group outlived it")
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert not out.exists()  # nothing half written
    return process.returncode, took, process.stderr.read()


def test_sigint_while_connecting_exits_at_once(tmp_path):
    """The issue's hang: SIGINT printed 'interrupted' and the process then waited in a futex for
    the half-made client to close (twice the connect timeout)."""
    with _silent_scheduler() as (address, connected):
        code, took, err = _interrupted_cli(tmp_path, address, connected, signal.SIGINT)
    assert code == 130 and took < 10.0, (code, took, err)  # as tests/test_interrupts.py: EXIT_SECONDS
    assert "interrupted (SIGINT)" in err and "Traceback" not in err, err


def test_sigterm_while_waiting_for_workers_exits_at_once(tmp_path):
    with distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp", dashboard_address=":0",
                                  silence_logs=40) as empty:
        clients = _clients(empty.scheduler)
        arrived = threading.Event()

        def watch() -> None:
            deadline = time.monotonic() + WATCHDOG
            while time.monotonic() < deadline and not _clients(empty.scheduler) - clients:
                time.sleep(0.05)
            arrived.set()

        def waiting_for_workers() -> None:
            """Connected, and for a while nothing submitted to a scheduler with no worker (without
            the wait, the sweep's first task reached it 0.8 s after the client did)."""
            assert _clients(empty.scheduler) - clients
            quiet = time.monotonic() + 1.2
            while time.monotonic() < quiet:
                assert not empty.scheduler.tasks
                time.sleep(0.05)

        threading.Thread(target=watch, daemon=True).start()
        code, took, err = _interrupted_cli(tmp_path, empty.scheduler_address, arrived, signal.SIGTERM,
                                           waiting_for_workers)
    assert code == 143 and took < 10.0, (code, took, err)  # as tests/test_interrupts.py: EXIT_SECONDS
    assert "interrupted (SIGTERM)" in err and "Traceback" not in err, err
