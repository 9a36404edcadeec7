"""How much a run may cost: RK4 substeps per sample, rolled-out work, memory of one batch.

A spec can ask for a run of hours or of tens of gigabytes without looking unusual: a small
``motor.inductance`` makes the electrical mode fast and the automatic RK4 substep count huge; a
small ``controller.sample_time`` multiplies the samples of every run. Every rollout is charged
here *before* it starts; a run that would exceed a limit stops with :class:`CostLimitError`
naming the estimate, the limit, the spec keys that drive it, and ``--limit KEY=VALUE`` to raise it.

Every array whose size comes from the user (the reference signal of ``scenario.duration /
controller.sample_time`` samples, a batch's traces, the Monte Carlo draws, a CSV log's parsed
rows, a quantized FIS table's grid) is charged here by :func:`charge_array` *before* it is
allocated, against ``memory_gib``: an input of 10^12 samples stops with the limit's name, not with
numpy's "Unable to allocate" or the kernel's out-of-memory kill.

Limits are options of a run, not of the spec: they change whether a run is allowed, never its
result, so raising one keeps the spec (and its hash) as it was. The CLI applies them per command
(:func:`applied`); library callers get :data:`DEFAULT` and may wrap their calls the same way.
Work is counted in sample-substeps (one RK4 substep of one run); it is charged against the
limit cumulatively inside :func:`applied`, and per rollout batch outside it.
"""

from __future__ import annotations

import contextvars
import dataclasses
import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

from fuzzimp.errors import CostLimitError, SpecError

__all__ = ["DEFAULT", "Limits", "REFERENCE_ARRAYS", "applied", "charge", "charge_array", "count_spent", "current",
           "limits_from_options", "require_samples", "require_substeps", "spent"]


@dataclass(frozen=True, slots=True)
class Limits:
    """Ceilings of one run.

    Attributes
    ----------
    substeps : int
        RK4 substeps per controller sample (the closed-loop graph grows with them).
    work : float
        Sample-substeps one command may roll out (the default verify spends ~1e6; 2e9 is about
        half an hour of the CasADi VM on this project's benchmark machine).
    memory_gib : float
        Any one allocation sized by the user's input, in GiB: the traces of one rollout batch
        (outputs x runs x samples x 8 bytes), the reference signal, a log's parsed rows
        (:func:`charge_array`).
    """

    substeps: int = 1000
    work: float = 2e9
    memory_gib: float = 4.0

    def __post_init__(self) -> None:
        for key in ("substeps", "work", "memory_gib"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise SpecError(f"limits {key}", value, "a finite number > 0")
        if self.substeps != int(self.substeps):
            raise SpecError("limits substeps", self.substeps, "a whole number of substeps")


DEFAULT = Limits()


@dataclass
class _Budget:
    limits: Limits
    spent: float = 0.0
    cumulative: bool = False


_ACTIVE: contextvars.ContextVar[_Budget | None] = contextvars.ContextVar("fimp_limits", default=None)


def current() -> Limits:
    """The limits in force (:data:`DEFAULT` outside :func:`applied`).

    Examples
    --------
    >>> current().substeps
    1000
    >>> with applied(Limits(substeps=50)):
    ...     current().substeps
    50
    """
    budget = _ACTIVE.get()
    return DEFAULT if budget is None else budget.limits


def spent() -> float:
    """Sample-substeps rolled out so far inside :func:`applied` (0 outside it).

    Examples
    --------
    >>> with applied():
    ...     charge(runs=2, samples=1000, substeps=3, outputs=8)
    ...     spent()
    6000.0
    >>> spent()
    0.0
    """
    budget = _ACTIVE.get()
    return budget.spent if budget is not None and budget.cumulative else 0.0


def count_spent(work: float) -> None:
    """Count ``work`` sample-substeps rolled out by this command's forked processes (their own
    charges, against their copies of the budget, checked each batch but are not seen here).

    Examples
    --------
    >>> with applied():
    ...     count_spent(5000.0)
    ...     spent()
    5000.0
    """
    budget = _ACTIVE.get()
    if budget is not None and budget.cumulative:
        budget.spent += float(work)
        if budget.spent > budget.limits.work:  # each child checked its share only
            raise CostLimitError(
                f"this run rolled out {budget.spent:.3g} sample-substeps, more than the limit work = "
                f"{budget.limits.work:.3g}: run fewer or shorter simulations, or raise the limit with --limit work=N")


@contextmanager
def applied(limits: Limits = DEFAULT) -> Iterator[Limits]:
    """Apply ``limits`` to every rollout inside the block, work counted cumulatively.

    Examples
    --------
    >>> with applied(Limits(work=1.05e5)):
    ...     charge(runs=10, samples=10_000, substeps=1, outputs=8)
    ...     charge(runs=1, samples=10_000, substeps=1, outputs=8)
    Traceback (most recent call last):
    ...
    fuzzimp.errors.CostLimitError: this run would roll out 1.1e+05 sample-substeps after 1e+05 already rolled out ...
    """
    token = _ACTIVE.set(_Budget(limits, cumulative=True))
    try:
        yield limits
    finally:
        _ACTIVE.reset(token)


def limits_from_options(options: Mapping[str, str] | list[str]) -> Limits:
    """Limits from ``KEY=VALUE`` strings (the CLI's ``--limit``), the rest at their defaults.

    Raises
    ------
    SpecError
        An unknown key, a value that is not a positive finite number, or text without ``=``.

    Examples
    --------
    >>> limits_from_options(["work=1e10", "memory_gib=8"])
    Limits(substeps=1000, work=10000000000.0, memory_gib=8.0)
    >>> limits_from_options(["speed=3"])
    Traceback (most recent call last):
    ...
    fuzzimp.errors.SpecError: limits = 'speed=3' is invalid: expected one of substeps, work, memory_gib
    """
    items = list(options.items()) if isinstance(options, Mapping) else [_split(text) for text in options]
    fields = {f.name: f.type for f in dataclasses.fields(Limits)}
    values: dict[str, float] = {}
    for key, text in items:
        if key not in fields:
            raise SpecError("limits", f"{key}={text}", f"one of {', '.join(fields)}")
        try:
            number = float(text)
        except ValueError:
            raise SpecError(f"limits {key}", text, "a number") from None
        values[key] = int(number) if key == "substeps" and number.is_integer() else number
    return Limits(**values)


def _split(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep:
        raise SpecError("limits", text, "KEY=VALUE with KEY one of substeps, work, memory_gib")
    return key.strip(), value.strip()


def require_substeps(needed: int | float, rate: float, driver: str, sample_time: float) -> None:
    """``needed`` RK4 substeps per sample are within the limit (``driver`` names the fast mode's keys).

    Examples
    --------
    >>> require_substeps(4000, 1e6, "electrical R/L: motor.resistance = 1, motor.inductance = 1e-06", 1e-3)
    Traceback (most recent call last):
    ...
    fuzzimp.errors.CostLimitError: the fastest mode of the loop, |λ| = 1e+06 rad/s (electrical R/L: ...
    """
    limit = current().substeps
    if math.isfinite(needed) and needed <= limit:
        return
    count = (f"{int(needed):,}" if needed < 1e15 else f"{needed:.3g}") if math.isfinite(needed) else "more than can be counted"
    raise CostLimitError(
        f"the fastest mode of the loop, |λ| = {rate:.3g} rad/s ({driver}), needs {count} RK4 substeps per "
        f"sample at controller.sample_time = {sample_time:g} s; the limit is substeps = {limit}. Check those "
        f"values (a mode this fast is usually a unit slip), lower controller.sample_time, or raise the limit "
        f"with --limit substeps=N")


def charge(*, runs: int, samples: int, substeps: int, outputs: int, spend: bool = True,
           total_runs: int | None = None) -> None:
    """Charge one rollout batch against the limits in force, before it runs.

    ``spend=False`` only forecasts: a command announces its whole plan before its first stage
    (verify: its largest batch as ``runs``, every sweep and Monte Carlo run as ``total_runs``),
    so an over-limit run stops at once, not after minutes.

    Raises
    ------
    CostLimitError
        The batch's traces exceed ``memory_gib``, or its work (added to what this command has
        already rolled out, inside :func:`applied`) exceeds ``work``.

    Examples
    --------
    >>> charge(runs=64, samples=1_000_000, substeps=1, outputs=10)
    Traceback (most recent call last):
    ...
    fuzzimp.errors.CostLimitError: one rollout batch would hold 4.77 GiB of traces ...
    """
    budget = _ACTIVE.get() or _Budget(DEFAULT)
    limits = budget.limits
    total_runs = runs if total_runs is None else total_runs
    shape = (f"{total_runs} runs x {samples} samples (scenario.duration / controller.sample_time) x {substeps} "
             "substeps (controller.substeps, automatic when 0)")
    charge_array("one rollout batch", (outputs, runs, samples), holding="of traces",
                 sizes=f"{outputs} outputs x {runs} runs x {samples} samples",
                 advice="shorten scenario.duration, raise controller.sample_time, run fewer points "
                        "(verify.grid_points, verify.monte_carlo_samples)")
    work = float(total_runs) * samples * substeps
    total = budget.spent + work if budget.cumulative else work
    if total > limits.work:
        before = f" after {budget.spent:.3g} already rolled out" if budget.cumulative and budget.spent else ""
        raise CostLimitError(
            f"this run would roll out {total:.3g} sample-substeps{before} ({shape}), more than the limit "
            f"work = {limits.work:.3g}: run fewer or shorter simulations, or raise the limit with --limit work=N")
    if spend:
        budget.spent = total


# float64 arrays of one value per sample that design.model.reference holds at once while it builds
# a scenario (tracemalloc, 10^5 samples: 9 for step, ramp and moving_surface, 11 for retract)
REFERENCE_ARRAYS = 11


def _count(value: float) -> str:
    """A size for a message: whole with separators while exact, else 3 significant digits."""
    if not math.isfinite(value):
        return "more than can be counted"
    return f"{int(value):,}" if value < 1e15 and float(value).is_integer() else f"{value:.3g}"


def charge_array(what: str, shape: Sequence[float], itemsize: float = 8, *, sizes: str = "", advice: str = "",
                 holding: str = "", item: str = "") -> float:
    """Refuse an allocation of ``prod(shape)`` items of ``itemsize`` bytes over ``memory_gib``, before it is made.

    The one estimator of this module: every array sized by the user's input is charged here
    first. ``what`` names the allocation, ``sizes`` says what each dimension is (the spec keys
    behind it; default the shape), ``item`` what one item is (default ``itemsize`` bytes),
    ``holding`` what it holds ("of traces"), ``advice`` how to make it smaller; the message adds the
    estimate, the limit and ``--limit memory_gib=N``. The product is taken in floating point, so a
    shape of 10^12 x 10^12 is refused, not overflowed. Returns the estimate in GiB.

    Raises
    ------
    CostLimitError
        The allocation would exceed the limit ``memory_gib`` in force (:func:`current`).

    Examples
    --------
    >>> charge_array("the reference signal", (11, 1e12), sizes="11 arrays x 1e12 samples")
    Traceback (most recent call last):
    ...
    fuzzimp.errors.CostLimitError: the reference signal would hold 8.2e+04 GiB (11 arrays x 1e12 samples x 8 bytes), more than the limit memory_gib = 4: ...
    >>> round(charge_array("a small table", (13, 13, 1)) * 2**30)
    1352
    """
    items = math.prod(float(n) for n in shape)
    gib = items * float(itemsize) / 2**30
    limit = current().memory_gib
    if gib <= limit:  # False for NaN as well
        return gib
    size = f"{gib:.3g} GiB" if math.isfinite(gib) else "more memory than can be counted"
    dims = sizes or " x ".join(_count(float(n)) for n in shape)
    item = item or (f"{itemsize:g} bytes" if itemsize != 1 else "1 byte")
    raise CostLimitError(
        f"{what} would hold {size}{' ' + holding if holding else ''} ({dims} x {item}), more than the limit "
        f"memory_gib = {limit:g}: {advice + ', or ' if advice else ''}raise the limit with --limit memory_gib=N")


def require_samples(duration: float, sample_time: float, *, arrays: int = REFERENCE_ARRAYS,
                    what: str = "the reference signal") -> int:
    """The samples of a window, ``round(duration / sample_time)``, once ``arrays`` float64 arrays of
    that many samples are within ``memory_gib`` (:func:`charge_array`); call before allocating them.

    Raises
    ------
    CostLimitError
        Too many samples for the memory limit.

    Examples
    --------
    >>> require_samples(10.0, 1e-3)
    10000
    >>> require_samples(1e9, 1e-3)
    Traceback (most recent call last):
    ...
    fuzzimp.errors.CostLimitError: the reference signal would hold 8.2e+04 GiB (11 arrays x 1,000,000,000,000 samples (scenario.duration = 1e+09 s / controller.sample_time = 0.001 s) x 8 bytes), ...
    """
    count = float(duration) / float(sample_time)
    samples = float(round(count)) if math.isfinite(count) else count
    charge_array(what, (arrays, samples),
                 sizes=(f"{arrays} arrays x {_count(samples)} samples (scenario.duration = {duration:g} s / "
                        f"controller.sample_time = {sample_time:g} s)"),
                 advice="shorten scenario.duration or raise controller.sample_time")
    return int(samples)
