"""Interrupts (SIGINT, SIGTERM) that stop a run cleanly, even inside a C solver.

The one piece of process state in the toolkit. IPOPT, called through CasADi, catches the
``KeyboardInterrupt`` that Ctrl-C raises inside its iterations and returns the status
``NonIpopt_Exception_Thrown`` as if the start had merely failed, so an optimiser would carry on
with its next start. :func:`reraise_swallowed` records the signals that arrive around such a
call and raises :class:`~fuzzimp.errors.RunInterrupted` once the call has returned.
:func:`installed` (the CLI's) makes SIGTERM behave as SIGINT does, with its own exit code;
:func:`deferred` holds both back over a few lines that must not be cut in half (the swap of a
run folder).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

from fuzzimp.errors import RunInterrupted

__all__ = ["installed", "reraise_swallowed", "deferred", "interrupt_of", "SIGNALS"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_received: list[int] = []  # every interrupt signal seen by a handler of this module
# the interrupts installed()'s handler has raised inside the current block (emptied when the block
# ends): a C extension may replace one by an error of its own, and interrupt_of still finds it here
_raised: list[RunInterrupted] = []


def interrupt_of(exc: BaseException) -> KeyboardInterrupt | None:
    """The interrupt behind ``exc``: itself, or the one a C extension turned into another error.

    A signal handler that raises while CasADi's C code runs (``DM.__array__``) makes that call
    return "a result with an exception set": Python raises ``SystemError`` from the interrupt.
    SWIG's overload dispatch (``Function.__call__``) goes further: an interrupt raised while it
    converts an argument is dropped and the call fails with ``NotImplementedError("Wrong number
    or type of arguments ...")``, whose chain holds no interrupt. So, inside :func:`installed`
    (the CLI's block), any error raised after one of its handlers has raised is that interrupt's
    doing: the interrupt the handler raised is returned (the same object each time, so the notes
    added to it on the way out reach the CLI's message).

    Examples
    --------
    >>> try:
    ...     raise SystemError("returned a result with an exception set") from RunInterrupted(15)
    ... except SystemError as exc:
    ...     interrupt_of(exc).exit_code
    143
    >>> interrupt_of(ValueError("no")) is None
    True
    """
    seen, first = 0, exc
    while exc is not None and seen < 16:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        exc, seen = exc.__cause__ or exc.__context__, seen + 1
    return _raised[-1] if _raised and isinstance(first, Exception) else None


def _raise(signum: int, _frame) -> None:
    """:func:`installed`'s handler."""
    _received.append(signum)
    interrupt = RunInterrupted(signum)
    _raised.append(interrupt)
    raise interrupt


def _raise_unrecorded(signum: int, _frame) -> None:
    """:func:`reraise_swallowed`'s SIGINT handler outside :func:`installed` (a library user's run)."""
    _received.append(signum)
    raise RunInterrupted(signum)


@contextlib.contextmanager
def installed() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM raise :class:`RunInterrupted` (a ``KeyboardInterrupt``).

    The handlers before the block are restored after it (the CLI runs in-process in tests).
    Outside the main thread, where signal handlers cannot be set, nothing changes.

    Examples
    --------
    >>> import signal
    >>> before = signal.getsignal(signal.SIGTERM)
    >>> with installed():
    ...     try:
    ...         signal.raise_signal(signal.SIGTERM)
    ...     except RunInterrupted as exc:
    ...         print(exc.signal_name, exc.exit_code)
    SIGTERM 143
    >>> signal.getsignal(signal.SIGTERM) is before
    True
    """
    if not _in_main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, _raise) for signum in SIGNALS}
    try:
        yield
    finally:
        _restore(previous)
        _raised.clear()  # (an interrupt of this run is not the next in-process run's)


def _restore(previous: dict) -> None:
    """Put back the handlers ``signal.signal`` returned (None: one not set from Python -> default)."""
    for signum, handler in previous.items():
        signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def reraise_swallowed() -> Iterator[None]:
    """Around a call that swallows Python exceptions: raise the interrupt that came during it.

    SIGINT is recorded even when :func:`installed` was not used (a library user's default
    handler); SIGTERM only within :func:`installed` (otherwise it ends the process).

    Examples
    --------
    Python's own SIGINT handler (a process started in the background of a shell inherits SIGINT
    ignored, and then nothing is raised, as it should not be):

    >>> import signal
    >>> inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    >>> try:
    ...     with reraise_swallowed():
    ...         try:  # what CasADi does with the KeyboardInterrupt raised inside IPOPT
    ...             signal.raise_signal(signal.SIGINT)
    ...         except KeyboardInterrupt:
    ...             pass
    ... except RunInterrupted as exc:
    ...     print("raised after the call:", exc.signal_name)
    raised after the call: SIGINT
    >>> _ = signal.signal(signal.SIGINT, inherited)
    """
    before = len(_received)
    installed = False
    if _in_main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _raise_unrecorded)
        installed = True
    try:
        yield
    finally:
        if installed:
            signal.signal(signal.SIGINT, signal.default_int_handler)
    if len(_received) > before:
        raise RunInterrupted(_received[-1])


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back until the block has run, then deliver them as they would have been.

    Examples
    --------
    With Python's own SIGINT handler (one inherited as ignored stays ignored):

    >>> import signal
    >>> inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    >>> done = []
    >>> try:
    ...     with deferred():
    ...         signal.raise_signal(signal.SIGINT)
    ...         done.append("the block ran to its end")
    ... except KeyboardInterrupt:
    ...     done.append("then the interrupt")
    >>> done
    ['the block ran to its end', 'then the interrupt']
    >>> _ = signal.signal(signal.SIGINT, inherited)
    """
    if not _in_main_thread():  # signals reach Python code in the main thread only
        yield
        return
    pending: list[int] = []
    previous = {}
    for signum in SIGNALS:
        previous[signum] = signal.signal(signum, lambda s, _f: pending.append(s))
    try:
        yield
    finally:
        _restore(previous)
        for signum in dict.fromkeys(pending):
            signal.raise_signal(signum)  # the disposition the signal had before the block
