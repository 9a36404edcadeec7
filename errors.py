"""Error classes of the toolkit, one module under every layer (design, verify, reports, cli).

Every error subclasses a built-in so callers can catch it the usual way; the message
names what was wrong, the value, what is allowed and what to do next.
"""

from __future__ import annotations

import signal

__all__ = ["SpecError", "FisFormatError", "SolverFailure", "RunFolderError", "CostLimitError", "RunInterrupted"]


VALUE_SHOWN = 200  # characters of a rejected value a message shows


class SpecError(ValueError):
    """A specification value (TOML key, dataclass field, CLI override) is invalid.

    Parameters
    ----------
    field : str
        Dotted name of the offending field, e.g. ``"motor.inertia"``.
    value : object
        The rejected value.
    allowed : str
        What would have been accepted, e.g. ``"a finite number > 0"``.
    hint : str, optional
        What to do next.
    """

    def __init__(self, field: str, value: object, allowed: str, hint: str = "") -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        self.hint = hint
        shown = repr(value)
        if len(shown) > VALUE_SHOWN:  # a whole CSV row, a long text: the message stays one readable line
            shown = f"{shown[:VALUE_SHOWN - 30]}... ({len(shown):,} characters)"
        if len(hint) > 4 * VALUE_SHOWN:
            hint = f"{hint[:4 * VALUE_SHOWN - 30]}... ({len(hint):,} characters)"
        message = f"{field} = {shown} is invalid: expected {allowed}"
        if hint:
            message += f" ({hint})"
        super().__init__(message)


class FisFormatError(ValueError):
    """A MATLAB ``.fis`` file cannot be read.

    Parameters
    ----------
    message : str
        What was expected.
    line : int or None
        1-based line number in the file, when known.
    path : str, optional
        File name for the message.
    """

    def __init__(self, message: str, line: int | None = None, path: str = "") -> None:
        self.line = line
        self.path = path
        where = path or "<fis>"
        if line is not None:
            where += f":{line}"
        super().__init__(f"{where}: {message}")


class SolverFailure(RuntimeError):
    """A numerical solver did not return a trustworthy answer.

    Parameters
    ----------
    message : str
        What failed.
    status : str
        The solver's own status string (e.g. ``"Infeasible_Problem_Detected"``).
    stats : object, optional
        Solver statistics bundle, kept for the report.
    """

    def __init__(self, message: str, status: str = "", stats: object = None) -> None:
        self.status = status
        self.stats = stats
        super().__init__(f"{message} (solver status: {status})" if status else message)


class RunFolderError(ValueError):
    """A run folder lacks a file a command needs, or holds a corrupt one."""


class ClusterFailure(RuntimeError):
    """A batch sent to a Dask cluster could not complete (unreachable, a task failed, no progress)."""


class CostLimitError(ValueError):
    """A run would exceed a limit of work or memory (announced before it starts).

    Parameters
    ----------
    message : str
        The estimate, the limit, the spec key that drives it and how to raise the limit.
    """


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a run (a ``KeyboardInterrupt``, so ``except KeyboardInterrupt`` sees it).

    Parameters
    ----------
    signum : int
        The signal; the CLI exits with ``128 + signum`` (130 for SIGINT, 143 for SIGTERM).
    """

    def __init__(self, signum: int = signal.SIGINT) -> None:
        self.signum = int(signum)
        super().__init__(self.signal_name)

    @property
    def signal_name(self) -> str:
        try:
            return signal.Signals(self.signum).name
        except ValueError:
            return f"signal {self.signum}"

    @property
    def exit_code(self) -> int:
        return 128 + self.signum
