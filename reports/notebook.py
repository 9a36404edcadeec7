"""Figures of the result objects for a notebook: each draws on a matplotlib Axes and returns it.

The report's figures (:mod:`fuzzimp.reports.plots`) are drawn from a run folder's files; these
are drawn from the objects a notebook holds: a :class:`~fuzzimp.design.simulation.simulate.TimeResponse`,
a :class:`~fuzzimp.verify.run.VerificationRun` or its :class:`~fuzzimp.verify.verdict.Verdict`.
Each takes ``ax`` to draw into (a new figure when None) and plots the object's own arrays and
numbers, nothing recomputed. matplotlib comes from :mod:`fuzzimp.reports.mpl` (Agg, text drawn
literally), so importing :mod:`fuzzimp` or simulating never imports it.

Examples
--------
>>> from fuzzimp.design.simulation.simulate import simulate
>>> from fuzzimp.specs import load_spec
>>> from fuzzimp.reports.notebook import plot_response
>>> response = simulate(load_spec(None, ["scenario.duration=2"]))
>>> ax = plot_response(response)
>>> [line.get_label() for line in ax.get_lines()]
['T_L (K_e = 10 N m/rad)', 'T_d']
"""

from __future__ import annotations

import numpy as np

from fuzzimp.design.requirements import GOALS
from fuzzimp.design.simulation.simulate import TimeResponse
from fuzzimp.reports.formatting import format_quantity, format_stiffness
from fuzzimp.reports.mpl import plt
from fuzzimp.reports.plots import (
    FAIL_COLOUR,
    LIMIT_COLOUR,
    PASS_COLOUR,
    STIFFNESS_CMAP,
    WIDE,
    _limit_line,
    stiffness_norm,
)
from fuzzimp.verify.run import VerificationRun
from fuzzimp.verify.verdict import Check, Verdict

__all__ = ["plot_response", "plot_sweep", "plot_worst_cases", "goal_worst_cases"]

HEIGHT = 4.0  # [in] of a new figure (WIDE wide, as the report's)
POSITION_COLOUR = "#7a7a7a"
_DESIRED = 3  # row of T_d in Reference.signals (design.model.loop.REFERENCE_NAMES)


def _axes(ax: plt.Axes | None) -> plt.Axes:
    if ax is not None:
        return ax
    _, new = plt.subplots(figsize=(WIDE, HEIGHT))
    return new


def _stiffness_label(value: float) -> str:
    return f"K_e = {format_stiffness(value)} N m/rad"


def plot_response(response: TimeResponse, ax: plt.Axes | None = None) -> plt.Axes:
    """Contact torque T_L against the desired torque T_d, and position θ on a second y axis.

    Parameters
    ----------
    response : TimeResponse
        One run or a batch (one torque line per run, labelled with its K_e).
    ax : matplotlib Axes, optional
        Drawn into; a new figure when None.

    Returns
    -------
    matplotlib Axes
        The torque axes: its lines are each run's T_L, then T_d. The position lines (one per
        run) are on its twin, the other Axes of ``ax.figure`` sharing its x axis.

    Examples
    --------
    >>> from fuzzimp.design.simulation.simulate import simulate
    >>> from fuzzimp.specs import load_spec
    >>> ax = plot_response(simulate(load_spec(None, ["scenario.duration=2"])))
    >>> ax.get_ylabel(), len(ax.figure.axes)
    ('torque [N m]', 2)
    """
    ax = _axes(ax)
    time, stiffness = response.time, np.atleast_1d(response.env_stiffness)
    for k, torque in enumerate(np.atleast_2d(response.torque)):
        ax.plot(time, torque, lw=1.0, label=f"T_L ({_stiffness_label(stiffness[k])})")
    ax.plot(response.reference.time, response.reference.signals[_DESIRED], color=LIMIT_COLOUR, ls="--", lw=1.1,
            label="T_d")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("torque [N m]")
    ax.grid(alpha=0.3)
    right = ax.twinx()
    for position in np.atleast_2d(response.position):
        right.plot(time, position, color=POSITION_COLOUR, lw=0.8, alpha=0.8)
    right.set_ylabel("position θ [rad]", color=POSITION_COLOUR)
    ax.legend(loc="upper left", fontsize=8)
    return ax


def plot_sweep(run: VerificationRun, ax: plt.Axes | None = None) -> plt.Axes:
    """The response sweep's contact torque at every stiffness of the grid, coloured by K_e.

    Parameters
    ----------
    run : VerificationRun
        Its ``traces`` (``time``, ``torque`` (n_grid, N), ``grid``), as :func:`fuzzimp.verify` returns them.
    ax : matplotlib Axes, optional
        Drawn into; a new figure when None.

    Returns
    -------
    matplotlib Axes
        One line per grid stiffness (``traces["torque"][k]`` against ``traces["time"]``), in grid
        order, then T_d when the verified spec is recorded.

    Examples
    --------
    >>> from fuzzimp.verify.verdict import Verdict
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> run = VerificationRun(Verdict(()), {"time": t, "torque": np.vstack([t, 2 * t]), "grid": np.array([1.0, 10.0])})
    >>> [line.get_label() for line in plot_sweep(run).get_lines()]
    ['K_e = 1 N m/rad', 'K_e = 10 N m/rad']
    """
    ax = _axes(ax)
    time, torque, grid = run.traces["time"], np.atleast_2d(run.traces["torque"]), np.asarray(run.traces["grid"])
    norm, cmap = stiffness_norm(grid), plt.get_cmap(STIFFNESS_CMAP)
    for stiffness, row in zip(grid, torque, strict=True):
        ax.plot(time, row, color=cmap(norm(stiffness)), lw=0.9, label=_stiffness_label(stiffness))
    spec = run.verdict.provenance.get("spec", {})
    desired = spec.get("scenario", {}).get("desired_torque") if isinstance(spec, dict) else None
    _limit_line(ax, desired, "T_d")
    ax.figure.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="K_e [N m/rad]")
    ax.set_title(f"Response sweep over {grid.size} stiffnesses")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("contact torque T_L [N m]")
    ax.grid(alpha=0.3)
    return ax


def goal_worst_cases(verdict: Verdict) -> list[Check]:
    """Each goal's worst check: of its sweep and search checks, the one with the least margin.

    Examples
    --------
    >>> sweep = Check.decide("sweep_iae", "IAE", 0.02, 0.05, "<=", "N m s")
    >>> search = Check.decide("search_iae", "IAE", 0.03, 0.05, "<=", "N m s")
    >>> [c.name for c in goal_worst_cases(Verdict((sweep, search)))]
    ['search_iae']
    """
    out = []
    for goal in GOALS:
        checks = [c for c in verdict.checks if c.name in (f"sweep_{goal.name}", f"search_{goal.name}")]
        if checks:
            out.append(min(checks, key=lambda c: c.margin if np.isfinite(c.margin) else -np.inf))
    return out


def plot_worst_cases(result: Verdict | VerificationRun, ax: plt.Axes | None = None) -> plt.Axes:
    """Each goal's worst case as a share of its limit (bars; the limit is 1), failing bars red.

    Parameters
    ----------
    result : Verdict or VerificationRun
    ax : matplotlib Axes, optional
        Drawn into; a new figure when None.

    Returns
    -------
    matplotlib Axes
        One horizontal bar per goal (:func:`goal_worst_cases` order), of width value / limit (a
        zero limit: 0 when the value is 0, else the value itself), labelled with the value, the
        limit and the check that found it.

    Examples
    --------
    >>> check = Check.decide("sweep_peak_torque", "peak", 0.09, 0.075, "<=", "N m")
    >>> ax = plot_worst_cases(Verdict((check,)))
    >>> round(float(ax.patches[0].get_width()), 6), ax.get_yticklabels()[0].get_text()
    (1.2, 'peak_torque (sweep)')
    """
    verdict = result.verdict if isinstance(result, VerificationRun) else result
    ax = _axes(ax)
    checks = goal_worst_cases(verdict)
    shares = [_share(c) for c in checks]
    positions = np.arange(len(checks))
    colours = [PASS_COLOUR if c.passed else FAIL_COLOUR for c in checks]
    ax.barh(positions, shares, color=colours, height=0.6)
    ax.axvline(1.0, color=LIMIT_COLOUR, ls="--", lw=1.1, label="limit")
    for y, share, check in zip(positions, shares, checks, strict=True):
        text = f" {check.value_text} {check.unit} / {format_quantity(check.limit, check.unit)}"
        ax.text(share if np.isfinite(share) else 0.0, y, text, va="center", fontsize=8)
    ax.set_yticks(positions, [_goal_label(c) for c in checks])
    ax.invert_yaxis()
    ax.set_xlabel("worst case / limit")
    ax.set_title(f"Goals' worst cases ({verdict.summary()})")
    ax.grid(alpha=0.3, axis="x")
    return ax


def _share(check: Check) -> float:
    if check.limit:
        return check.value / check.limit
    return check.value


def _goal_label(check: Check) -> str:
    kind, _, goal = check.name.partition("_")
    return f"{goal} ({kind})"
