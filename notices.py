"""Where the library's running commentary goes: the caller's progress callback, else a logger.

The library never prints. A step worth telling (a loop compiled to C on first use, a cached
library rebuilt, rollouts falling back to CasADi's virtual machine) is said through
:func:`progress` or :func:`note`: to the callback the caller handed a command
(``fuzzimp.verify(spec, progress=print)``; the CLI hands its timed stderr line), else to the
``fuzzimp`` :mod:`logging` logger. Progress goes to that logger at INFO (silent unless the
caller configures logging); a note, something that changes how a run goes but not its
results, at WARNING, which Python shows on stderr when nothing is configured, as it shows any
warning.

Examples
--------
>>> from fuzzimp import notices
>>> said = []
>>> with notices.reporting_to(said.append):
...     notices.progress("compiling the loop")
...     notices.note("the cache folder is read-only")
>>> said
['compiling the loop', 'note: the cache folder is read-only']
>>> notices.progress("nobody asked: to the fuzzimp logger at INFO, silent by default")
"""

from __future__ import annotations

import contextlib
import contextvars
import logging
from collections.abc import Callable, Iterator

__all__ = ["Progress", "LOGGER", "progress", "note", "reporting_to", "current"]

Progress = Callable[[str], None]  # receives one line of text, no newline

LOGGER = logging.getLogger("fuzzimp")
_SINK: contextvars.ContextVar[Progress | None] = contextvars.ContextVar("fuzzimp_progress", default=None)


def current() -> Progress | None:
    """The callback a command was given (None outside one, or when it was given none)."""
    return _SINK.get()


def progress(text: str) -> None:
    """One line of progress: to the command's callback, else the ``fuzzimp`` logger at INFO."""
    sink = _SINK.get()
    if sink is None:
        LOGGER.info(text)
    else:
        sink(text)


def note(text: str) -> None:
    """A note on how the run goes (its results unchanged): the callback, else a logged warning."""
    sink = _SINK.get()
    if sink is None:
        LOGGER.warning("note: %s", text)
    else:
        sink(f"note: {text}")


@contextlib.contextmanager
def reporting_to(callback: Progress | None) -> Iterator[None]:
    """Send :func:`progress` and :func:`note` to ``callback`` inside the block (None: keep the
    enclosing command's callback, if any)."""
    if callback is None:
        yield
        return
    token = _SINK.set(callback)
    try:
        yield
    finally:
        _SINK.reset(token)
