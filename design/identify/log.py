"""Measured logs for ``fimp identify``: read by column name, checked before anything is fitted.

A log is a CSV whose header names its columns, in any order (read as ``fimp fis eval`` reads its
input, :func:`fuzzimp.design.csv_input.read_columns`):

- ``time`` [s], strictly increasing (the sampling may be uneven);
- a **free-space** log: ``command`` [U_c units] and at least one of ``position`` [rad, output
  side], ``speed`` [rad/s, motor side] and ``current`` [A];
- a **contact** log: ``torque`` [N m, the force sensor at the output] and ``position``;
  optionally ``surface`` [rad, the surface position θ_e where it is known] and ``speed`` [rad/s,
  motor side; else the speed is differentiated from position]. ``command`` and ``current`` may
  be present and are not used.

What a fit cannot be trusted on is refused here (:class:`~fuzzimp.errors.SpecError`, naming the
file, the line or column and what is allowed): too few rows, time not increasing, a constant
command (nothing excited), a constant measured signal, a command at or beyond the driver's limit
(the linear driver model of eq. 15 does not hold there), a contact log with too few samples in
contact. A cell that is not a finite number (NaN, empty) is refused by the reader with its line.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.csv_input import read_columns
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SpecError

__all__ = ["LOG_COLUMNS", "MEASURED_SIGNALS", "Log", "read_log", "command_limit", "MIN_ROWS_PER_UNKNOWN",
           "MIN_CONTACT_SAMPLES"]

MEASURED_SIGNALS = ("position", "speed", "current")  # what a free-space fit compares
LOG_COLUMNS = ("time", "command", *MEASURED_SIGNALS, "torque", "surface")
MIN_ROWS_PER_UNKNOWN = 20  # a free-space log needs this many rows per estimated quantity
MIN_CONTACT_SAMPLES = 20  # contact samples (torque above controller.contact_threshold) a fit needs
FIELD = "--data"


@dataclass(frozen=True)
class Log:
    """One checked log: its kind, its columns (time included) and each row's line in the file."""

    path: str
    kind: str  # "free_space" | "contact"
    columns: dict[str, np.ndarray]
    lines: np.ndarray

    @property
    def time(self) -> np.ndarray:
        return self.columns["time"]

    @property
    def signals(self) -> tuple[str, ...]:
        """The measured free-space signals present, in :data:`MEASURED_SIGNALS` order."""
        return tuple(name for name in MEASURED_SIGNALS if name in self.columns)

    @property
    def ignored(self) -> tuple[str, ...]:
        """Columns present that this kind of log does not use."""
        return tuple(name for name in ("command", "current") if self.kind == "contact" and name in self.columns)


def _where(path: str, column: str) -> str:
    return f"{FIELD} {path} column {column}"


def _require_columns(path: str, found: tuple[str, ...]) -> str:
    if "time" not in found:
        raise SpecError(f"{FIELD} {path} header", list(found), "a time column [s]")
    if "torque" in found:
        if "position" not in found:
            raise SpecError(f"{FIELD} {path} header", list(found), "a position column beside torque (a contact log)")
        return "contact"
    if "surface" in found:
        raise SpecError(f"{FIELD} {path} header", list(found), "surface only in a contact log (with a torque column)")
    if "command" not in found or not any(s in found for s in MEASURED_SIGNALS):
        raise SpecError(f"{FIELD} {path} header", list(found),
                        "a free-space log (command and at least one of position, speed, current) or a contact log "
                        "(torque and position)")
    return "free_space"


def _require_time(path: str, time: np.ndarray, lines: np.ndarray) -> None:
    steps = np.diff(time)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise SpecError(f"{FIELD} {path} line {lines[k]}", float(time[k]),
                        f"a time after the previous row's {time[k - 1]!r} s (time must increase strictly)")


def _require_varies(path: str, name: str, values: np.ndarray, why: str) -> None:
    spread = float(np.ptp(values)) if values.size else 0.0
    if not spread > 1e-12 * max(1.0, float(np.max(np.abs(values))) if values.size else 1.0):
        raise SpecError(_where(path, name), f"constant {float(values[0]) if values.size else 0.0!r}",
                        f"a {name} that varies ({why})")


def command_limit(spec: Spec) -> float:
    """|command| at which the driver saturates: ``identify.command_limit``, else ``pid.output_limit``."""
    return spec.identify.command_limit or spec.pid.output_limit


def _require_unsaturated(path: str, command: np.ndarray, lines: np.ndarray, spec: Spec) -> None:
    limit = command_limit(spec)
    hit = np.flatnonzero(np.abs(command) >= limit * (1 - 1e-12))
    if hit.size:
        k = int(hit[0])
        source = "identify.command_limit" if spec.identify.command_limit else "pid.output_limit"
        raise SpecError(f"{FIELD} {path} line {lines[k]} column command", float(command[k]),
                        f"|command| < {limit:g} ({source}): the linear driver model does not hold in saturation",
                        f"{hit.size} of {command.size} rows at or beyond the limit; drop them or set "
                        "identify.command_limit to the driver's real limit")


def read_log(path: str | os.PathLike[str], spec: Spec, unknowns: int = 0) -> Log:
    """Read and check a log (module docstring); ``unknowns`` sets a free-space log's minimum rows.

    Raises
    ------
    SpecError
        Everything the module docstring lists, naming the file and the line or column.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from fuzzimp.design.spec import Spec
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "press.csv"
    >>> _ = path.write_text("time,torque,position\\n" + "".join(
    ...     f"{k * 1e-3},{max(0.0, 50 * (k * 1e-4 - 1e-3))},{k * 1e-4}\\n" for k in range(60)))
    >>> log = read_log(path, Spec())
    >>> log.kind, len(log.time), sorted(log.columns)
    ('contact', 60, ['position', 'time', 'torque'])
    >>> _ = path.write_text("time,command,speed\\n" + "".join(f"{k * 1e-3},1.0,{k}\\n" for k in range(200)))
    >>> read_log(path, Spec())
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: --data ... column command = 'constant 1.0' is invalid: expected a command that varies ...
    """
    where = str(path)
    columns, lines = read_columns(path, LOG_COLUMNS, field=FIELD)
    kind = _require_columns(where, tuple(columns))
    rows = len(lines)
    needed = max(MIN_CONTACT_SAMPLES, MIN_ROWS_PER_UNKNOWN * unknowns) if kind == "free_space" else MIN_CONTACT_SAMPLES
    if rows < needed:
        raise SpecError(f"{FIELD} {where}", f"{rows} rows", f"at least {needed} rows "
                        + (f"({MIN_ROWS_PER_UNKNOWN} per estimated quantity, {unknowns} estimated)"
                           if kind == "free_space" else "in a contact log"))
    _require_time(where, columns["time"], lines)
    if kind == "free_space":
        _require_varies(where, "command", columns["command"], "a constant command excites nothing to fit")
        _require_unsaturated(where, columns["command"], lines, spec)
        for name in MEASURED_SIGNALS:
            if name in columns:
                _require_varies(where, name, columns[name], "the axis must move in the log")
    else:
        _require_varies(where, "position", columns["position"], "the axis must move into the surface")
        touching = columns["torque"] > spec.controller.contact_threshold
        if int(touching.sum()) < MIN_CONTACT_SAMPLES:
            raise SpecError(_where(where, "torque"), f"{int(touching.sum())} rows above "
                            f"controller.contact_threshold = {spec.controller.contact_threshold:g} N m",
                            f"at least {MIN_CONTACT_SAMPLES} rows in contact")
    return Log(path=where, kind=kind, columns=columns, lines=lines)
