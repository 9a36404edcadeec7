"""Deterministic procedures run side by side, their costly evaluations batched.

Each procedure (a climb of the worst-case search) is a function of its own evaluations only: given
the same values it takes the same steps. :func:`run_in_lockstep` runs every procedure in a thread
of its own; a procedure's request for the evaluation of a column waits until every procedure still
running is waiting too, and then every pending column is evaluated in one call (a compiled batch
with its lane step and threads), each procedure handed back its column's values. A procedure
therefore takes exactly the steps it takes alone, whatever the others do, as long as the batched
call gives each column the bits it would give it alone (the compiled rollouts do; tested).

Columns are memoised by their exact bytes (``ndarray.tobytes``, with shape and dtype): two
procedures asking for the same column (the search's climbs of different goals from one start)
share one evaluation, and a column that differs in any bit is evaluated afresh.
"""

from __future__ import annotations

import contextvars
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["LockstepStats", "run_in_lockstep"]


@dataclass(frozen=True)
class LockstepStats:
    """What a lockstep run cost: requests made, columns evaluated, calls made, the largest call,
    and the seconds inside the evaluations."""

    requests: int
    evaluations: int
    batches: int
    largest_batch: int
    evaluation_wall_time: float  # [s]

    def to_dict(self) -> dict:
        return {"requests": self.requests, "rollouts": self.evaluations, "batches": self.batches,
                "largest_batch": self.largest_batch, "rollout_wall_time": self.evaluation_wall_time}


def _key(column: np.ndarray) -> bytes:
    column = np.ascontiguousarray(column, dtype=float)
    return repr(column.shape).encode() + column.tobytes()


class _Batcher:
    """The shared queue: requests of the running procedures, evaluated when all of them wait."""

    def __init__(self, evaluate: Callable[[np.ndarray], list], running: int, memo_size: int) -> None:
        self._evaluate = evaluate
        self._running = running
        self._memo_size = memo_size
        self._memo: OrderedDict[bytes, Any] = OrderedDict()
        self._pending: dict[bytes, np.ndarray] = {}
        self._waiting = 0  # procedures blocked on a pending column
        self._served: dict[bytes, Any] = {}  # the last batch's values, until each waiter has taken its own
        self._failure: BaseException | None = None
        self._lock = threading.Condition()
        self.requests = self.evaluations = self.batches = self.largest = 0
        self.seconds = 0.0

    def request(self, column: np.ndarray) -> Any:
        key = _key(column)
        with self._lock:
            self.requests += 1
            if key in self._memo:
                self._memo.move_to_end(key)
                return self._memo[key]
            self._pending.setdefault(key, np.array(column, dtype=float))
            self._waiting += 1
            batch = self.batches
            self._run_if_all_wait()
            while self.batches == batch and self._failure is None:
                self._lock.wait()
            if self._failure is not None:
                raise self._failure
            return self._served[key]

    def finished(self) -> None:
        with self._lock:
            self._running -= 1
            self._run_if_all_wait()

    def fail(self, error: BaseException) -> None:
        with self._lock:
            self._failure = self._failure or error
            self._lock.notify_all()

    def _run_if_all_wait(self) -> None:
        # Under the lock. Every running procedure waits on a pending column: none can add another.
        if not self._pending or self._waiting < self._running or self._failure is not None:
            return
        keys = list(self._pending)
        Z = np.column_stack([self._pending[k] for k in keys])
        self._pending.clear()
        self._waiting = 0
        t0 = time.perf_counter()
        try:
            values = self._evaluate(Z)
        except BaseException as error:  # every waiter hears it, none waits for ever
            self._failure = error
            self._lock.notify_all()
            raise
        self.seconds += time.perf_counter() - t0
        self.batches += 1
        self.evaluations += len(keys)
        self.largest = max(self.largest, len(keys))
        self._served = dict(zip(keys, values))
        for k, v in self._served.items():
            self._memo[k] = v
            while len(self._memo) > self._memo_size:
                self._memo.popitem(last=False)
        self._lock.notify_all()


def run_in_lockstep(procedures: Sequence[Callable[[Callable[[np.ndarray], Any]], Any]],
                    evaluate: Callable[[np.ndarray], list], memo_size: int = 64) -> tuple[list, LockstepStats]:
    """Run every ``procedure(request)`` in a thread, ``request(column)`` batched (module docstring).

    Parameters
    ----------
    procedures : sequence of callables
        Each is called with ``request``, a function of a 1-D column that returns that column's
        value, and returns its result.
    evaluate : callable
        ``evaluate(Z)`` with ``Z`` (rows, n): the n columns' values, a list in column order.
    memo_size : int
        Columns whose values are kept for a later request (the most recently used; a batch's
        own are always handed to its waiters).

    Returns
    -------
    results : list
        Each procedure's result, in order.
    stats : LockstepStats

    Examples
    --------
    >>> calls = []
    >>> def evaluate(Z):
    ...     calls.append(Z.shape[1])
    ...     return list(Z.sum(axis=0))
    >>> def count_up(start):
    ...     return lambda request: [float(request(np.array([start, k]))) for k in range(3)]
    >>> results, stats = run_in_lockstep([count_up(1.0), count_up(1.0), count_up(5.0)], evaluate)
    >>> results
    [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [5.0, 6.0, 7.0]]
    >>> calls, stats.requests, stats.evaluations
    ([2, 2, 2], 9, 6)
    """
    batcher = _Batcher(evaluate, len(procedures), memo_size)
    results: list[Any] = [None] * len(procedures)
    errors: list[BaseException] = []

    def body(k: int) -> None:
        try:
            results[k] = procedures[k](batcher.request)
        except BaseException as error:  # noqa: BLE001 - re-raised in the caller's thread
            errors.append(error)
            batcher.fail(error)
        try:
            batcher.finished()  # may evaluate the batch the others wait on
        except BaseException as error:  # noqa: BLE001 - as above
            errors.append(error)

    # Each thread in a copy of the caller's context: the cost limits (fuzzimp.limits) are context variables
    threads = [threading.Thread(target=contextvars.copy_context().run, args=(body, k), daemon=True,
                                name=f"fimp-lockstep-{k}") for k in range(len(procedures))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if errors:
        raise errors[0]
    return results, LockstepStats(batcher.requests, batcher.evaluations, batcher.batches, batcher.largest,
                                  batcher.seconds)
