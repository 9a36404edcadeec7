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

A log with a torque column is a contact log unless the caller says otherwise (``kind``).

What a fit cannot be trusted on is refused here (:class:`~fuzzimp.errors.SpecError`, naming the
file, the line or column and what is allowed): too few rows, time not increasing, a gap in a
free-space log (an interval over :data:`MAX_GAP` x the median), a constant command (nothing
excited), a constant measured signal, a command at or beyond the driver's limit (the linear
driver model of eq. 15 does not hold there), a contact log with too few rows in contact or out
of it (a sensor that never reads zero has a bias), or with negative torque. A cell that is not a
finite number (NaN, empty) is refused by the reader with its line. A signal of the other sign
is refused by the fit (``motor._require_convention``), which has the model to compare it with.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from fuzzimp.design.csv_input import read_columns
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SpecError

__all__ = ["LOG_COLUMNS", "MEASURED_SIGNALS", "KINDS", "Log", "read_log", "command_limit", "free_space_unknowns",
           "theta0_free", "noise_level", "contact_threshold", "MIN_ROWS_PER_UNKNOWN", "MIN_CONTACT_SAMPLES", "MAX_GAP"]

MEASURED_SIGNALS = ("position", "speed", "current")  # what a free-space fit compares
LOG_COLUMNS = ("time", "command", *MEASURED_SIGNALS, "torque", "surface")
MIN_ROWS_PER_UNKNOWN = 20  # a free-space log needs this many rows per estimated quantity
MIN_CONTACT_SAMPLES = 20  # contact samples (torque above controller.contact_threshold) a fit needs
FIELD = "log"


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
        unused = ("command", "current") if self.kind == "contact" else ("torque",)
        return tuple(name for name in unused if name in self.columns)


def _where(path: str, column: str) -> str:
    return f"{FIELD} {path} column {column}"


KINDS = ("auto", "free_space", "contact")  # --kind: auto = contact when the log has a torque column


def _require_columns(path: str, found: tuple[str, ...], kind: str) -> str:
    if "time" not in found:
        raise SpecError(f"{FIELD} {path} header", list(found), "a time column [s]")
    why = " (a contact log because it has a torque column; --kind free-space reads it as free space)" \
        if kind == "auto" else ""
    if kind == "contact" or (kind == "auto" and "torque" in found):
        if "torque" not in found or "position" not in found:
            raise SpecError(f"{FIELD} {path} header", list(found), "torque and position columns" + why)
        return "contact"
    if "surface" in found:
        raise SpecError(f"{FIELD} {path} header", list(found), "surface only in a contact log (with a torque column)")
    if "command" not in found or not any(s in found for s in MEASURED_SIGNALS):
        raise SpecError(f"{FIELD} {path} header", list(found),
                        "a free-space log (command and at least one of position, speed, current) or a contact log "
                        "(torque and position)")
    return "free_space"


MAX_GAP = 10.0  # a free-space log's interval may be at most this many times its median interval


def _require_time(path: str, time: np.ndarray, lines: np.ndarray, kind: str) -> None:
    steps = np.diff(time)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise SpecError(f"{FIELD} {path} line {lines[k]}", float(time[k]),
                        f"a time after the previous row's {float(time[k - 1])!r} s (time must increase strictly)")
    median = float(np.median(steps))
    gaps = np.flatnonzero(steps > MAX_GAP * median)
    if kind == "free_space" and gaps.size:  # one rollout holds the command over every interval
        k = int(gaps[0]) + 1
        raise SpecError(f"{FIELD} {path} line {lines[k]}", float(time[k]),
                        f"a time within {MAX_GAP:g} x the median interval ({median:.3g} s) of the previous row's "
                        f"{float(time[k - 1])!r} s", f"a gap of {steps[k - 1]:.3g} s ({gaps.size} such gaps): the "
                        "command held over it is not what the axis got; split the log at the gap")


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


def free_space_unknowns(spec: Spec, columns) -> int:
    """Quantities a free-space fit estimates: ``identify.parameters`` and the free initial states
    (ω₀, i₀, and θ₀ where position is logged or cosine gravity makes the motion depend on it)."""
    return len(spec.identify.parameters) + 2 + int(theta0_free(spec, columns))


def theta0_free(spec: Spec, columns) -> bool:
    """The initial position is estimated: logged, or seen through a cosine gravity term."""
    return "position" in columns or (spec.loads.gravity_mode == "cosine" and spec.loads.gravity_torque != 0)


def noise_level(values: np.ndarray) -> float:
    """A signal's white-noise level from the log alone: the median absolute second difference
    (robust to the clean signal's kinks), scaled so it equals σ for Gaussian noise on a smooth signal.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 20001)
    >>> y = np.sin(2 * np.pi * t) + np.random.default_rng(0).normal(0.0, 1e-3, t.size)
    >>> round(noise_level(y) / 1e-3, 1)
    1.0
    """
    second = np.diff(values, 2)
    return float(1.4826 * np.median(np.abs(second - np.median(second))) / math.sqrt(6.0))


CONTACT_NOISE = 4.0  # contact rows: torque above the threshold and above this many times the torque's noise level


def contact_threshold(spec: Spec, torque: np.ndarray) -> float:
    """Torque above which a row is in contact: ``controller.contact_threshold``, or 4 x the torque's
    noise level where the sensor is noisier than that (else noise alone would make presses)."""
    return max(spec.controller.contact_threshold, CONTACT_NOISE * noise_level(torque))


def _require_contact(path: str, spec: Spec, columns: dict[str, np.ndarray], why: str = "") -> None:
    torque, threshold = columns["torque"], contact_threshold(spec, columns["torque"])
    touching = int(np.sum(torque > threshold))
    named = f"the contact threshold {threshold:g} N m (controller.contact_threshold, or 4 x the torque's noise)"
    if touching < MIN_CONTACT_SAMPLES:
        hint = (f"; {int(np.sum(torque < -threshold))} rows are below -{threshold:g}: pressing must read positive "
                "torque (negate the column if the sensor counts the other way)"
                if np.sum(torque < -threshold) > touching else "")
        raise SpecError(_where(path, "torque"), f"{touching} rows above {named}",
                        f"at least {MIN_CONTACT_SAMPLES} rows in contact" + hint + why)
    free = int(torque.size - touching)
    if free < MIN_CONTACT_SAMPLES:
        raise SpecError(_where(path, "torque"), f"{free} rows at or below {named} (median torque "
                        f"{float(np.median(torque)):.3g})",
                        f"at least {MIN_CONTACT_SAMPLES} rows out of contact, where the sensor reads its zero",
                        "a log that never leaves contact, or a sensor bias above the threshold: remove the bias "
                        "or raise controller.contact_threshold above it")


def read_log(path: str | os.PathLike[str], spec: Spec, kind: str = "auto") -> Log:
    """Read and check a log (module docstring); ``kind`` is ``"auto"`` (contact when the log has a
    torque column), ``"free_space"`` or ``"contact"``.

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
    ...     f"{k * 1e-3},{max(0.0, 50 * (k * 1e-4 - 4e-3))},{k * 1e-4}\\n" for k in range(100)))
    >>> log = read_log(path, Spec())
    >>> log.kind, len(log.time), sorted(log.columns)
    ('contact', 100, ['position', 'time', 'torque'])
    >>> _ = path.write_text("time,command,speed\\n" + "".join(f"{k * 1e-3},1.0,{k}\\n" for k in range(200)))
    >>> read_log(path, Spec())
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: log ... column command = 'constant 1.0' is invalid: expected a command that varies ...
    """
    where = str(path)
    columns, lines = read_columns(path, LOG_COLUMNS, field=FIELD)
    asked, kind = kind, _require_columns(where, tuple(columns), kind)
    rows = len(lines)
    unknowns = free_space_unknowns(spec, columns) if kind == "free_space" else 0
    needed = max(MIN_CONTACT_SAMPLES, MIN_ROWS_PER_UNKNOWN * unknowns) if kind == "free_space" \
        else 2 * MIN_CONTACT_SAMPLES
    if rows < needed:
        raise SpecError(f"{FIELD} {where}", f"{rows} rows", f"at least {needed} rows "
                        + (f"({MIN_ROWS_PER_UNKNOWN} per estimated quantity, {unknowns} estimated)"
                           if kind == "free_space" else "in a contact log (in and out of contact)"))
    _require_time(where, columns["time"], lines, kind)
    if kind == "free_space":
        _require_varies(where, "command", columns["command"], "a constant command excites nothing to fit")
        _require_unsaturated(where, columns["command"], lines, spec)
        for name in MEASURED_SIGNALS:
            if name in columns:
                _require_varies(where, name, columns[name], "the axis must move in the log")
    else:
        _require_varies(where, "position", columns["position"], "the axis must move into the surface")
        _require_contact(where, spec, columns, " (read as a contact log because it has a torque column; --kind "
                         "free-space reads it as free space)" if asked == "auto" else "")
    return Log(path=where, kind=kind, columns=columns, lines=lines)
