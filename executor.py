"""One way to run a batch of independent tasks: in this process, or on a Dask cluster.

Every batch of independent work goes through :func:`executor_for`: the verification's sweeps,
Monte Carlo and worst-case climbs, the design's screening and a round's starts:

* **serial** (the default, nothing to start): the tasks run here, one after the other;
* **forked local processes** (:class:`ForkExecutor`): what a VM-backend batch of the MATLAB-mode
  fuzzy law spreads over the cores (``simulate_batch(workers=N)``), the children inheriting the
  built graphs;
* **Dask** (``--scheduler tcp://host:8786``, ``[compute] scheduler = "tcp://..."`` or the
  ``DASK_SCHEDULER_ADDRESS`` environment variable, in that order): the tasks go to a
  ``dask.distributed`` scheduler and its workers, local or on other machines. Start them with
  the ``dask`` CLI (docs/scale.md), or give ``local:N`` (``local``: one per core) for a cluster
  of N one-thread worker processes on this machine that lives as long as the command.

A task is a module-level function and plain arguments (a spec as its mapping, parameter columns
as arrays): a worker rebuilds the CasADi graph from the spec (CasADi Functions do not pickle)
and keeps it, and the compiled loop, in its own caches for the next task of the same structure.
Results come back in the order of the tasks, so a batch computed serially and on a cluster is
the same batch (tests compare the verdicts).

Faults: a worker that dies mid-task is the scheduler's to handle (it reruns the task on another
worker; ``distributed`` gives up on a task after its ``allowed-failures``); a task that raises,
a task given up on, or no task finishing for ``compute.task_timeout`` seconds (every worker
gone) raises :class:`~fuzzimp.errors.ClusterFailure`: the command exits 2 and writes nothing, never
a verdict from a partial batch. So do a scheduler not reached within ``compute.connect_timeout``
seconds and workers not there within ``compute.worker_timeout``; ``local:N`` beyond
:func:`local_worker_cap` is refused where the spec is used (the CLI, before any work, and
:func:`executor_for`; a recorded spec naming more still loads). Every wait on a cluster honours SIGINT and
SIGTERM within a fraction of a second, and an interrupted command kills the workers it started.
"""

from __future__ import annotations

import os
import signal
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from fuzzimp.errors import ClusterFailure, SpecError
from fuzzimp.interrupts import deferred

__all__ = ["ENVIRONMENT", "Background", "DaskExecutor", "ForkExecutor", "SerialExecutor", "can_fork",
           "check_local_workers", "executor_for", "local_worker_cap", "usable_cores"]

ENVIRONMENT = "DASK_SCHEDULER_ADDRESS"


def usable_cores() -> int:
    """Cores this process may use (its CPU affinity where the platform has one).

    Examples
    --------
    >>> usable_cores() >= 1
    True
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class SerialExecutor:
    """The tasks run in this process, in order."""

    name = "serial"
    remote = False  # tasks run where the caller is (so they may fork, and need no chunking)

    def map(self, fn: Callable, tasks: Sequence[tuple], progress: Callable[[int], None] | None = None) -> list:
        out = []
        for args in tasks:
            out.append(fn(*args))
            if progress is not None:
                progress(len(out))
        return out


_HELD = (signal.SIGINT, signal.SIGTERM)


def _quiet_worker(parent: int) -> None:
    """A forked worker leaves Ctrl-C to its parent (which stops the pool) and dies at once on SIGTERM;
    it takes the signals its parent held back over the fork (:meth:`_ForkPool.submit_all`). It
    also dies with its ``parent`` on Linux (``PR_SET_PDEATHSIG``): a parent killed
    with SIGKILL runs no clean-up, and a worker waiting on its task queue would wait for ever,
    holding the command's output pipes open."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _HELD)
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the pool's own clean-up only
        return
    if os.getppid() != parent:  # the parent died before the request was in place
        os._exit(1)


def can_fork() -> bool:
    """Whether this process may fork workers: the platform forks and this is not itself a daemonic
    worker (of a multiprocessing pool or a Dask nanny), which may not have children.

    Examples
    --------
    >>> isinstance(can_fork(), bool)
    True
    """
    import multiprocessing

    return "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon


class _ForkPool:
    """Forked worker processes for one batch, with what a command needs of them.

    ``concurrent.futures`` rather than ``multiprocessing.Pool``: a worker that dies (the OOM
    killer, a crash in C) fails its tasks (``BrokenProcessPool``) where a Pool waits for ever.
    SIGINT and SIGTERM are held back while the workers are forked (an interrupt landing inside
    Python's own at-fork hooks is printed and dropped there) and delivered as soon as the fork is
    done. :meth:`close` with ``kill`` stops the workers at once: an interrupted command leaves no
    process behind.
    """

    def __init__(self, workers: int) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                                        initializer=_quiet_worker, initargs=(os.getpid(),))

    def submit_all(self, fn: Callable, tasks: Sequence[tuple]) -> list:
        # Blocking the signals in this thread is not enough: the kernel then hands a process-directed
        # signal to another thread (a BLAS thread), whose C handler has Python's run the handler here
        # at the next bytecode, inside the fork. So the Python handlers only record it meanwhile too.
        with deferred():  # a recorded interrupt is raised on leaving
            held = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
            try:  # the workers are forked by the first submit
                return [self.pool.submit(_guarded, fn, args) for args in tasks]
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)  # a held interrupt is raised here

    def close(self, kill: bool) -> None:
        if kill:
            for process in list((getattr(self.pool, "_processes", None) or {}).values()):
                if process.is_alive():
                    process.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)


def _guarded(fn: Callable, args: tuple) -> tuple[bool, Any]:
    """A forked task's body: ``(True, result)``, or ``(False, None)`` when it raised anything
    (its exception may not survive pickling: the caller computes the task again itself)."""
    try:
        return True, fn(*args)
    except BaseException:
        return False, None


def _outcome(future: Any, fn: Callable, args: tuple) -> Any:
    """A forked task's result; one that failed or could not come back is computed here, so the
    answer and any error are the task's own; a worker that died is a :class:`ClusterFailure`."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        ok, value = future.result()
    except BrokenProcessPool:
        raise ClusterFailure(f"a worker process of this command died while computing {fn.__name__} (killed, "
                             "out of memory?); nothing was written") from None
    except Exception:  # the result did not survive pickling
        ok, value = False, None
    return value if ok else fn(*args)


class ForkExecutor:
    """The tasks run in ``workers`` forked processes of this one, which inherit its built graphs
    (a ``ca.Function`` cannot be pickled; the parent's caches make a rebuild free). Where this
    process cannot fork (:func:`can_fork`), the tasks run serially: the same answer."""

    remote = False

    def __init__(self, workers: int) -> None:
        self.workers = max(1, int(workers))
        self.name = f"{self.workers} local processes"

    def map(self, fn: Callable, tasks: Sequence[tuple], progress: Callable[[int], None] | None = None) -> list:
        if not can_fork():
            return SerialExecutor().map(fn, tasks, progress)
        pool, out = _ForkPool(min(self.workers, max(1, len(tasks)))), []
        try:
            futures = pool.submit_all(fn, tasks)
            for future, args in zip(futures, tasks):  # in order, as they finish
                out.append(_outcome(future, fn, args))
                if progress is not None:
                    progress(len(out))
        except BaseException:
            pool.close(kill=True)
            raise
        pool.close(kill=False)
        return out


class Background:
    """One task computed in a forked process while this one goes on; :meth:`result` waits for it.

    For work that needs a core, not this process's state: verification computes its inner-loop
    margins this way during the LMI certificate (one core busy), python-control and
    scipy.signal imported there, not here (about a second of imports). With ``fork=False``
    (one core to use) or where this process cannot fork (:func:`can_fork`), :meth:`result`
    computes it here; a task that fails in the child is computed again here, so the answer and
    any error are the task's own. :meth:`close` (also on leaving a ``with`` block) stops the
    child: an interrupted command leaves no process behind.
    """

    def __init__(self, fn: Callable, *args: Any, fork: bool = True) -> None:
        self.fn, self.args, self._pool, self._future = fn, args, None, None
        if not (fork and can_fork()):  # computed by result(), here
            return
        self._pool = _ForkPool(1)
        try:
            self._future = self._pool.submit_all(fn, [args])[0]
        except BaseException:
            self.close()
            raise

    def result(self, while_waiting: Callable[[], None] | None = None, every: float = 1.0) -> Any:
        """The task's result; ``while_waiting`` is called every ``every`` seconds until the
        forked child has it (not when it is computed here)."""
        try:
            if self._future is not None:
                if while_waiting is not None:
                    from concurrent.futures import wait

                    while not wait([self._future], timeout=every).done:
                        while_waiting()
                return _outcome(self._future, self.fn, self.args)
            return self.fn(*self.args)
        finally:
            self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close(kill=True)
            self._pool = self._future = None

    def __enter__(self) -> "Background":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


LOCAL_WORKERS_PER_CORE = 4
"""``local:N`` is refused above this many worker processes per usable core (:func:`local_worker_cap`)."""

# [s] the longest a wait on a cluster goes without this process running its signal handlers: an
# interrupt that the kernel hands to another thread (the event loop's, a BLAS thread) wakes no
# one, so every wait is cut into slices this long, and SIGINT or SIGTERM is honoured within one
_SLICE = 0.2
# [s] what closing a cluster may take: a normal end, and an interrupted or failed start (then the
# worker processes this command started are killed; a second Ctrl-C is not needed)
_CLOSE_TIMEOUT, _ABORT_TIMEOUT = 5.0, 0.5
_NANNY_CHILD = "Dask Worker process (from Nanny)"  # distributed's name for a nanny's worker process


def local_worker_cap() -> int:
    """The most worker processes ``local:N`` may start: 4 per core this process may use.

    A one-thread worker per core is what computes fastest (the tasks are CPU-bound); up to four
    leave room to try a cluster of two on a one-core machine or to overlap a worker's start and
    its imports. Each local worker is two processes (a nanny and its worker, about 100 MB each),
    so beyond that a command only spends memory and start-up time: ``local:100000`` started
    processes until the machine gave out.

    Examples
    --------
    >>> local_worker_cap() == LOCAL_WORKERS_PER_CORE * usable_cores()
    True
    """
    return LOCAL_WORKERS_PER_CORE * usable_cores()


def check_local_workers(scheduler: str, field: str = "compute.scheduler") -> None:
    """Refuse ``local:N`` beyond :func:`local_worker_cap` (:class:`SpecError` naming ``field``,
    the value and the range allowed); anything else passes.

    Examples
    --------
    >>> check_local_workers("local:1"), check_local_workers("tcp://head:8786")
    (None, None)
    >>> check_local_workers("local:100000")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: compute.scheduler = 'local:100000' is invalid: expected local:1 .. local:...
    """
    import re

    asked = re.fullmatch(r"local:([0-9]+)", scheduler)
    cap = local_worker_cap()
    if asked and int(asked.group(1)) > cap:
        raise SpecError(field, scheduler, f"local:1 .. local:{cap} ({LOCAL_WORKERS_PER_CORE} worker processes per "
                        "core this process may use), local (one per core) or a scheduler address such as "
                        "tcp://host:8786", "each local worker is two processes; more than the cores compute "
                        "nothing faster")


def _sliced(wait: Callable[[float], Any], limit: float, timeout_error: Callable[[], BaseException]) -> Any:
    """``wait(slice)`` again and again until it returns (not raising TimeoutError), for at most
    ``limit`` seconds (then ``timeout_error()`` is raised); between the slices this process runs
    its signal handlers, so an interrupt is raised here within :data:`_SLICE`."""
    import time

    deadline = time.monotonic() + limit
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise timeout_error()
        try:
            return wait(min(_SLICE, left))
        except TimeoutError:
            continue


def _forget_client(client: Any) -> None:
    """A client that failed, or is abandoned, closed at most :data:`_ABORT_TIMEOUT`; then marked
    closed, so its ``__del__`` (run by the garbage collector in any thread, at exit too) does not
    wait twice its connect timeout for a close that cannot finish (what kept an interrupted
    command from exiting)."""
    try:
        client.close(timeout=_ABORT_TIMEOUT)
    except Exception:  # noqa: BLE001 - unreachable, half made, timed out: nothing more to do
        pass
    finally:
        client.status = "closed"


def _connect(address: str, timeout: float) -> Any:
    """A client of the scheduler at ``address``, connected within ``timeout`` seconds, else
    :class:`ClusterFailure` naming both (``compute.connect_timeout``).

    A refused connection is retried within the time (a scheduler just starting). The client is
    made in a thread of its own and waited for here in slices: ``distributed`` waits for the
    scheduler's first message with no time limit (a socket that accepts and never speaks held a
    command for ever), and a wait inside its constructor sees this process's signals late. A
    client given up on is closed as soon as its thread is done with it, if ever.
    """
    import threading

    from distributed import Client

    client = Client.__new__(Client)  # held here: a constructor that fails leaves the half-made client to close
    outcome: dict[str, Any] = {}
    done, lock = threading.Event(), threading.Lock()

    def construct() -> None:
        try:
            client.__init__(address, timeout=timeout, set_as_default=False)
        except BaseException as exc:  # noqa: BLE001 - reported by the waiting thread
            outcome["error"] = f"{type(exc).__name__}: {exc}"
        with lock:
            done.set()
            abandoned = outcome.get("abandoned", False)
        if abandoned:
            _forget_client(client)

    def not_reached() -> ClusterFailure:
        detail = f": {outcome['error']}" if "error" in outcome else " (no answer)"
        return ClusterFailure(f"cannot reach the Dask scheduler at {address} within {timeout:g} s "
                              f"(compute.connect_timeout){detail}; nothing was written")

    def connected(limit: float) -> None:
        if not done.wait(limit):
            raise TimeoutError

    threading.Thread(target=construct, name=f"fuzzimp: connecting to {address}", daemon=True).start()
    try:
        _sliced(connected, timeout, not_reached)
        if "error" in outcome:
            raise not_reached()
    except BaseException:  # timed out, failed or interrupted: out at once, the client closed now or when made
        with lock:
            outcome["abandoned"] = True
            finished = done.is_set()
        if finished:
            _forget_client(client)
        raise
    return client


def _wait_for_workers(client: Any, count: int, timeout: float, address: str, asked: str) -> None:
    """Until ``count`` workers are running on the scheduler, for at most ``timeout`` seconds
    (``compute.worker_timeout``), else :class:`ClusterFailure` naming the address and the time.
    Each question to the scheduler has its own deadline (a scheduler that stopped answering is a
    timeout too, not a wait for ever)."""
    import time

    running = 0

    def arrived(limit: float) -> None:
        nonlocal running
        started = time.monotonic()
        try:
            running = len(client.sync(client.scheduler.ncores_running, callback_timeout=max(limit, 0.5)))
        except (OSError, TimeoutError):  # unanswered: asked again while the time lasts
            pass
        if running < count:
            time.sleep(max(0.0, limit - (time.monotonic() - started)))
            raise TimeoutError

    def failure() -> ClusterFailure:
        what = f"the {count} local workers of {asked} (scheduler {address}) were not" if asked != address else \
            f"no worker of the Dask scheduler at {address} was"
        return ClusterFailure(f"{what} running within {timeout:g} s (compute.worker_timeout; {running} of {count}); "
                              "nothing was written")

    _sliced(arrived, timeout, failure)


class DaskExecutor:
    """The tasks run on a ``dask.distributed`` scheduler's workers.

    Every wait has a deadline and honours SIGINT and SIGTERM within :data:`_SLICE`: reaching
    the scheduler (``connect_timeout``), its workers arriving (``worker_timeout``: all N of
    ``local:N``, one of an address's) and the batch's results (``timeout``, per task). A start
    that fails or is interrupted closes what it made (:meth:`abort`) before raising.
    """

    remote = True  # in worker processes (daemonic: they cannot fork a pool of their own)

    def __init__(self, address: str, timeout: float, connect_timeout: float = 10.0,
                 worker_timeout: float = 60.0) -> None:
        try:
            import distributed  # noqa: F401
        except ModuleNotFoundError:  # a declared dependency; say what to do if it went missing
            raise SpecError("compute.scheduler", address, "a scheduler address with dask.distributed installed",
                            "pip install distributed") from None
        import multiprocessing

        check_local_workers(address)  # (the CLI has; a library caller may not have)
        self.cluster: Any = None
        self.client: Any = None
        self._closing: Any = None  # the thread closing the local cluster after an abort
        self.timeout, self.asked, self.address = timeout, address, address
        self._children_before = {p.pid for p in multiprocessing.active_children()}
        workers = local_workers(address)
        try:
            if workers:  # "local:N": N one-thread worker processes on this machine, for this command
                from distributed import LocalCluster

                # the scheduler alone (quick); the workers are started by scale, waited for below
                self.cluster = LocalCluster(n_workers=0, threads_per_worker=1, processes=True,
                                            dashboard_address=":0", silence_logs=40)
                self.cluster.scale(workers)
                self.address = self.cluster.scheduler_address
            self.client = _connect(self.address, connect_timeout)
            _wait_for_workers(self.client, workers or 1, worker_timeout, self.address, address)
        except BaseException:
            self.abort()
            raise
        self.name = f"dask scheduler {self.address}" if not workers else f"{workers} local dask workers"

    def map(self, fn: Callable, tasks: Sequence[tuple], progress: Callable[[int], None] | None = None) -> list:
        from distributed import wait

        # keyed by the task's function (the dashboard and task stream name it, not the wrapper)
        futures = [self.client.submit(_on_worker, fn, *args, key=f"{fn.__name__}-{uuid.uuid4().hex}")
                   for args in tasks]
        index = {f.key: k for k, f in enumerate(futures)}
        out: list[Any] = [None] * len(futures)
        pending, done = set(futures), 0

        def no_progress() -> ClusterFailure:
            return ClusterFailure(
                f"no task of {fn.__name__} finished for {self.timeout:g} s on the cluster at {self.address} "
                f"({done} of {len(futures)} done; are its workers alive?); nothing was written "
                "(compute.task_timeout sets the wait)")

        def next_finished(limit: float) -> tuple[set, set]:
            with self.client.as_current():
                return wait(pending, timeout=limit, return_when="FIRST_COMPLETED")

        try:
            while pending:  # the wait is for the next task, not for the batch: a long batch is fine
                finished, pending = _sliced(next_finished, self.timeout, no_progress)
                for future in finished:
                    try:  # finished: the result is the worker's to send (a deadline all the same)
                        out[index[future.key]] = future.result(timeout=self.timeout)
                    except Exception as exc:  # noqa: BLE001 - a task that raised, or one the scheduler gave up on
                        raise ClusterFailure(f"a task of {fn.__name__} failed on the cluster at {self.address}: "
                                             f"{type(exc).__name__}: {exc}; nothing was written") from None
                    done += 1
                    if progress is not None:
                        progress(done)
        except KeyboardInterrupt:  # SIGINT or SIGTERM: this command's workers stop now, not after the batch
            self.abort()
            raise
        except BaseException:
            try:  # the batch's error is the one to raise, not a failure to cancel its rest
                self.client.cancel(list(pending))
            except Exception:  # noqa: BLE001
                pass
            raise
        return out

    def close(self) -> None:
        """Close the client and this command's cluster, each within a few seconds; then kill any
        worker process of this command still alive."""
        try:
            if self.client is not None:
                try:
                    self.client.close(timeout=_CLOSE_TIMEOUT)
                except Exception:  # noqa: BLE001 - timed out, the scheduler gone: given up on
                    _forget_client(self.client)
            if self.cluster is not None:
                self._close_cluster(_CLOSE_TIMEOUT)
        finally:
            self._kill_own_workers()

    def abort(self) -> None:
        """Stop at once (an interrupt, a start that failed): the client given up on within
        :data:`_ABORT_TIMEOUT`, this command's worker processes killed; the cluster is closed in
        a thread of its own (a worker still being started is killed when it is done), which a
        command that exits does not wait for."""
        import threading

        try:
            if self.client is not None:
                _forget_client(self.client)
            if self.cluster is not None and self._closing is None:
                self._forget_cluster()  # not again at exit
                self._closing = threading.Thread(target=self._close_cluster, args=(_CLOSE_TIMEOUT,), daemon=True,
                                                 name="fuzzimp: closing the local Dask cluster")
                self._closing.start()
        finally:
            self._kill_own_workers()

    def _close_cluster(self, timeout: float) -> None:
        try:
            self.cluster.close(timeout=timeout)
        except Exception:  # noqa: BLE001 - timed out, or a worker still starting (an assertion of distributed's)
            pass
        finally:
            self._forget_cluster()
            self._kill_own_workers()

    def _forget_cluster(self) -> None:
        """Off distributed's list of clusters to close at exit (its atexit hook waits 10 s for
        each one, and prints a traceback for one closed half started)."""
        from distributed.deploy.spec import SpecCluster

        SpecCluster._instances.discard(self.cluster)

    def _kill_own_workers(self) -> None:
        """The worker processes this executor's ``local:N`` cluster started, killed if still alive."""
        if self.cluster is None:
            return
        import multiprocessing

        for child in multiprocessing.active_children():
            if child.name == _NANNY_CHILD and child.pid not in self._children_before:
                child.kill()
                child.join(1.0)


# glibc's mallopt parameters (malloc.h) and the values its dynamic threshold tops out at on 64 bits
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD, _TRIM_THRESHOLD = 32 << 20, 64 << 20
_ALLOCATOR_TUNED = [False]


def restore_allocator() -> bool:
    """Undo a fixed ``MALLOC_TRIM_THRESHOLD_`` in this process (glibc only); True if it did.

    A Dask nanny starts its worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (to hand freed memory
    back to the system). Setting it fixes glibc's mmap threshold at 128 KiB as a side effect, so
    every array of a rollout or a tail over 128 KiB becomes a fresh ``mmap`` whose pages fault in
    again: a Monte Carlo task ran about 40 % slower in a worker than in the command's process
    (benchmarks/bench_dask.py). The thresholds are set back to where glibc's own adaptive rule
    ends (mmap 32 MiB, trim 64 MiB): a worker keeps at most that much freed memory.
    """
    if _ALLOCATOR_TUNED[0] or not os.environ.get("MALLOC_TRIM_THRESHOLD_"):
        return False
    _ALLOCATOR_TUNED[0] = True
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc: nothing to undo
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))


def _on_worker(fn: Callable, *args: Any) -> Any:
    """A task as a worker runs it: the allocator restored once per process, then the task."""
    restore_allocator()
    return fn(*args)


def local_workers(scheduler: str) -> int:
    """N of ``"local:N"`` (``"local"``: one per core this process may use), else 0.

    Examples
    --------
    >>> local_workers("local:3"), local_workers("tcp://head:8786")
    (3, 0)
    """
    if scheduler == "local":
        return usable_cores()
    if scheduler.startswith("local:") and scheduler[6:].isdigit() and int(scheduler[6:]) > 0:
        return int(scheduler[6:])
    return 0


def scheduler_address(configured: str, given: str | None = None) -> str:
    """The scheduler to use: the command line's, else the spec's, else ``$DASK_SCHEDULER_ADDRESS``, else none."""
    for value in (given, configured, os.environ.get(ENVIRONMENT, "")):
        if value:
            return value
    return ""


_OPEN: dict[tuple[str, float, float, float], DaskExecutor] = {}


def executor_for(compute: Any) -> SerialExecutor | DaskExecutor:
    """The executor a ``[compute]`` section asks for (its ``scheduler``, else the environment).

    One client per scheduler address is kept for the process (a verification maps several
    batches); :func:`close_all` closes them.
    """
    address = scheduler_address(compute.scheduler)
    if not address:
        return SerialExecutor()
    if not compute.scheduler:  # the spec checked its own; the environment's is checked here
        check_local_workers(address, f"${ENVIRONMENT}")
    timeouts = (float(compute.task_timeout), float(getattr(compute, "connect_timeout", 10.0)),
                float(getattr(compute, "worker_timeout", 60.0)))
    key = (address, *timeouts)
    if key not in _OPEN:
        _OPEN[key] = DaskExecutor(address, timeouts[0], connect_timeout=timeouts[1], worker_timeout=timeouts[2])
    return _OPEN[key]


def close_all() -> None:
    """Close every client :func:`executor_for` opened; at once when called while an interrupt
    unwinds (the CLI's ``finally``): the workers are killed rather than waited for."""
    import sys

    interrupted = isinstance(sys.exc_info()[1], KeyboardInterrupt)
    while _OPEN:
        executor = _OPEN.popitem()[1]
        executor.abort() if interrupted else executor.close()
