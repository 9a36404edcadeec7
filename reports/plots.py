"""Figures of the sign-off report, drawn from the run folder's files only (matplotlib, Agg).

Every function takes the :class:`~reports.run_inputs.RunInputs` of a run folder and returns a
:class:`Plot` (PNG bytes plus a title and caption), or None when the data it needs is absent
(an older or reduced verdict): the report then says so instead of drawing an empty axis.
Limits drawn as lines are the limits written in ``verdict.json``; nothing is recomputed.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from fuzzimp.reports.mpl import plt
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402

from fuzzimp.design.requirements import LAW_TOLERANCES, PLANT_SYMBOLS  # noqa: E402
from fuzzimp.reports.formatting import as_float, format_number, format_stiffness  # noqa: E402
from fuzzimp.reports.run_inputs import RunInputs  # noqa: E402

__all__ = [
    "Plot",
    "plot_force_responses",
    "plot_goal_sweeps",
    "plot_stability",
    "plot_pole_map",
    "plot_bode",
    "plot_monte_carlo",
    "plot_lmi",
    "plot_membership_functions",
    "FIGURE_DPI",
    "stiffness_norm",
]

FIGURE_DPI = 110  # ~1100 px wide figures: sharp on a laptop, ~140 dpi at A4 text width
WIDE = 10.0  # [in] figure width
PASS_COLOUR, FAIL_COLOUR, LIMIT_COLOUR = "#1e7d45", "#b3261e", "#222222"
STIFFNESS_CMAP = "viridis"  # colour = K_e in every figure of a stiffness grid


@dataclass(frozen=True, slots=True)
class Plot:
    """A rendered figure.

    Attributes
    ----------
    key : str
        Stable identifier (HTML anchor, test handle), e.g. ``"force_responses"``.
    title, caption : str
        Heading and one-paragraph explanation (plain text).
    png : bytes
        The figure as PNG.
    """

    key: str
    title: str
    caption: str
    png: bytes


def _layout(fig: plt.Figure, *, left: float = 0.8, right: float = 0.25, top: float = 0.4, bottom: float = 0.55,
            hspace: float = 0.5, wspace: float = 0.3) -> None:
    """A fixed layout: margins in inches (so a label keeps its room whatever the figure's size),
    gaps as fractions of an axes. Matplotlib's constrained layout measured every tick label of
    every axes before drawing: 45 % of a report's figure time (1.3 of 3.0 s, the 7 figures of a
    verification report), for margins these fixed ones give as well."""
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=left / width, right=1 - right / width, top=1 - top / height, bottom=bottom / height,
                        hspace=hspace, wspace=wspace)


def _array(raw: Any) -> np.ndarray:
    """Evidence list (JSON nulls allowed) as a float array, null -> nan."""
    try:
        return np.array(raw, dtype=float)
    except (TypeError, ValueError):
        return np.array([], dtype=float)


def _png(fig: plt.Figure) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=FIGURE_DPI, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()


def _limit_line(ax: plt.Axes, value: float | None, label: str, horizontal: bool = True) -> None:
    if value is None:
        return
    draw = ax.axhline if horizontal else ax.axvline
    draw(value, color=LIMIT_COLOUR, ls="--", lw=1.1, label=label)


def _spec_number(run: RunInputs, section: str, key: str) -> float | None:
    part = run.spec.get(section)
    return as_float(part.get(key)) if isinstance(part, dict) else None


def _damping_varies(damping: np.ndarray | None) -> bool:
    return damping is not None and bool(np.any(np.ptp(damping, axis=1) > 0))


def stiffness_norm(grid: np.ndarray) -> Normalize:
    """The colour scale of a stiffness grid's traces: logarithmic over positive K_e, else linear."""
    positive = grid[grid > 0]
    return (LogNorm(positive.min(), max(positive.max(), positive.min() * 1.0001)) if positive.size == grid.size
            else Normalize(grid.min(), grid.max()))


def plot_force_responses(run: RunInputs) -> Plot | None:
    """Contact torque (and position, and B(k) if it varies) of every stiffness-grid simulation, overlaid.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder.

    Returns
    -------
    Plot or None
        The figure, or None when the verdict holds no evidence for it.
    """
    t, grid, torque = run.traces["time"], run.traces["grid"], run.traces["torque"]
    panels = [(torque, "contact torque T_L [N m]")]
    fixed = run.traces.get("torque_fixed")
    if fixed is not None and fixed.shape == torque.shape:
        panels.append((fixed, "T_L with fixed B_t [N m]"))
    if run.traces.get("position") is not None:
        panels.append((run.traces["position"], "position θ [rad]"))
    if _damping_varies(run.traces.get("damping")):
        panels.append((run.traces["damping"], "damping B(k) [N m s/rad]"))
    fig, axes = plt.subplots(len(panels), 1, figsize=(WIDE, 2.6 * len(panels) + 1.2), sharex=True, squeeze=False)
    _layout(fig, right=0.75, hspace=0.12)
    norm, cmap = stiffness_norm(grid), plt.get_cmap(STIFFNESS_CMAP)
    for ax, (values, ylabel) in zip(axes[:, 0], panels, strict=True):
        lines = LineCollection([np.column_stack([t, row]) for row in values], cmap=cmap, norm=norm, lw=0.9)
        lines.set_array(grid)
        ax.add_collection(lines)
        ax.autoscale_view()
        ax.set_ylabel(ylabel, fontsize=9)
        ax.grid(alpha=0.3)
    desired = _spec_number(run, "scenario", "desired_torque")
    peak = run.check("sweep_peak_torque")
    torque_axes = [axes[0, 0]] + ([axes[1, 0]] if len(panels) > 1 and panels[1][0] is fixed else [])
    for ax in torque_axes:
        _limit_line(ax, desired, "desired torque T_d")
        if peak is not None and peak.limit is not None:
            ax.axhline(peak.limit, color=FAIL_COLOUR, ls=":", lw=1.2, label="peak-torque goal")
    if axes[0, 0].get_legend_handles_labels()[0]:
        axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title(f"Force responses over the stiffness grid ({grid.size} simulations)")
    axes[-1, 0].set_xlabel("t [s]")
    fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes[:, 0].tolist(), label="K_e [N m/rad]",
                 fraction=0.03, pad=0.015, aspect=20 * len(panels))  # the full height of the panels
    caption = (f"Nonlinear simulations of the scenario at {grid.size} environment stiffnesses "
               f"K_e = {format_stiffness(grid.min())} … {format_stiffness(grid.max())} N m/rad (traces.npz), "
               "colour = K_e.")
    if len(panels) > 1 and panels[1][0] is fixed:
        caption += " Second panel: the same grid with fixed damping B_t, for comparison (not what is verified)."
    return Plot("force_responses", "Force responses across the stiffness grid", caption, _png(fig))


def _grid_axes(count: int, ncols: int = 3, height: float = 2.7) -> tuple[plt.Figure, list[plt.Axes]]:
    nrows = -(-count // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(WIDE, height * nrows + 0.3), squeeze=False)
    _layout(fig, top=0.3, bottom=0.5, hspace=0.5, wspace=0.32)
    flat = list(axes.ravel())
    for ax in flat[count:]:
        ax.set_visible(False)
    return fig, flat[:count]


def plot_goal_sweeps(run: RunInputs) -> Plot | None:
    """Each goal's metric against K_e from the sweep checks' evidence, with the goal line.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder.

    Returns
    -------
    Plot or None
        The figure, or None when the verdict holds no evidence for it.
    """
    sweeps = [c for c in run.checks if c.name.startswith("sweep_") and "values" in c.evidence]
    if not sweeps:
        return None
    fig, axes = _grid_axes(len(sweeps))
    for ax, check in zip(axes, sweeps, strict=True):
        k = _array(check.evidence.get("env_stiffness"))
        values = _array(check.evidence.get("values"))
        if k.shape != values.shape or k.size == 0:
            ax.text(0.5, 0.5, "evidence incomplete", ha="center", transform=ax.transAxes)
            continue
        ok = np.isfinite(values) & (values <= (check.limit if check.limit is not None else np.inf))
        ax.plot(k, values, color="#555555", lw=0.8)
        fixed = _array(check.evidence.get("fixed_damping_values"))
        if fixed.shape == k.shape:
            ax.plot(k, fixed, color="#8a8a8a", ls="--", lw=0.9, label="fixed B_t")
            ax.legend(fontsize=7)
        ax.scatter(k[ok], values[ok], s=10, color=PASS_COLOUR, zorder=3)
        ax.scatter(k[~ok & np.isfinite(values)], values[~ok & np.isfinite(values)], s=12, color=FAIL_COLOUR,
                   zorder=3)
        _limit_line(ax, check.limit, "goal")
        ax.set_xscale("log")
        ax.set_title(check.name.removeprefix("sweep_"), fontsize=9)
        ax.set_xlabel("K_e [N m/rad]", fontsize=8)
        ax.set_ylabel(check.unit, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3, which="both")
    return Plot("goal_sweeps", "Goal metrics across the stiffness grid",
                "Worst-case evidence of each sweep check: metric per grid stiffness, dashed line = goal; "
                "red points miss it (grey dashed, when present: the same loop with fixed damping B_t).", _png(fig))


def plot_stability(run: RunInputs) -> Plot | None:
    """Eq. (22) damping ratio, exact spectral radius and decay rate against K_e.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder.

    Returns
    -------
    Plot or None
        The figure, or None when the verdict holds no evidence for it.
    """
    eq22, exact = run.check("eq22_stability_bound"), run.check("exact_spectral_radius")
    if eq22 is None and exact is None:
        return None
    fig, axes = plt.subplots(1, 3, figsize=(WIDE, 3.3))
    _layout(fig, left=0.65, top=0.3, wspace=0.35)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("K_e [N m/rad]")
        ax.grid(alpha=0.3, which="both")
    # eq. 22 from its check, or (design.stability = "exact") from the exact check's evidence, as information
    informational = eq22 is None and exact is not None and exact.evidence.get("eq22_required") is False
    if eq22 is not None or informational:
        source = eq22.evidence if eq22 is not None else exact.evidence
        k, ratio = _array(source.get("env_stiffness")), _array(source.get("ratio" if eq22 is not None else "eq22_ratio"))
        if k.size and k.shape == ratio.shape:
            axes[0].plot(k, ratio, color="#1f5fa8", marker=".", lw=1)
            if np.all(ratio[np.isfinite(ratio)] > 0):
                axes[0].set_yscale("log")
        bound = eq22.limit if eq22 is not None else 1.0  # the information carries no limit: B_low/B_required >= 1
        _limit_line(axes[0], bound, "eq. 22 bound" + (" (information)" if informational else " (required)"))
        axes[0].set_title("eq. (22): B_low / B_required" + (", not required" if informational else ""), fontsize=9)
        axes[0].legend(fontsize=7)
    if exact is not None:
        k = _array(exact.evidence.get("env_stiffness"))
        radius, decay = _array(exact.evidence.get("spectral_radius")), _array(exact.evidence.get("decay_rate"))
        if k.size and k.shape == radius.shape:
            axes[1].plot(k, radius, color="#1f5fa8", marker=".", lw=1, label="ρ(A)")
        _limit_line(axes[1], exact.limit, "limit")
        axes[1].axhline(1.0, color=FAIL_COLOUR, lw=0.8, label="unit circle")
        axes[1].ticklabel_format(axis="y", useOffset=False)
        axes[1].set_title("exact sampled loop: spectral radius ρ(A)", fontsize=9)
        axes[1].legend(fontsize=7)
        if k.size and k.shape == decay.shape:
            axes[2].plot(k, decay, color="#1f5fa8", marker=".", lw=1, label="−ln ρ / T_s")
        _limit_line(axes[2], _spec_number(run, "verify", "min_decay_rate"), "min decay rate")
        axes[2].set_title("slowest-mode decay rate [1/s]", fontsize=9)
        axes[2].legend(fontsize=7)
    return Plot("stability", "Stability against environment stiffness",
                "Left: eq. (22) damping ratio B_low/B_required (≥ 1 meets it; information only when the spec's "
                "design.stability is \"exact\"). Middle: spectral radius of the exact "
                "linearised sampled loop with its limit. Right: decay rate of the slowest mode.", _png(fig))


def plot_pole_map(run: RunInputs) -> Plot | None:
    """Closed-loop z-plane poles at the stored stiffnesses, with the unit circle and a zoom near z = 1.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder.

    Returns
    -------
    Plot or None
        The figure, or None when the verdict holds no evidence for it.
    """
    exact = run.check("exact_spectral_radius")
    poles = exact.evidence.get("poles") if exact is not None else None
    if not isinstance(poles, dict) or not poles:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(WIDE, 4.4))
    _layout(fig, top=0.3, wspace=0.22)
    circle = np.exp(1j * np.linspace(0, 2 * np.pi, 2000))
    colours = plt.get_cmap("plasma")(np.linspace(0.0, 0.8, len(poles)))
    near = []
    for (label, entry), colour in zip(poles.items(), colours, strict=True):
        z = _array(entry.get("real") if isinstance(entry, dict) else None)
        y = _array(entry.get("imag") if isinstance(entry, dict) else None)
        if z.shape != y.shape:
            continue
        for ax in axes:
            ax.scatter(z, y, marker="x", s=36, color=colour, label=f"K_e = {label} N m/rad", zorder=3)
        keep = np.hypot(z, y) > 0.9
        near.append(np.column_stack([z[keep], y[keep]]))
    for ax in axes:
        ax.plot(circle.real, circle.imag, color=LIMIT_COLOUR, lw=0.8)
        ax.axhline(0, color="#999999", lw=0.5)
        ax.axvline(0, color="#999999", lw=0.5)
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        ax.grid(alpha=0.3)
    axes[0].set_aspect("equal")
    axes[0].set_title("z-plane, unit circle", fontsize=9)
    axes[0].legend(fontsize=7, loc="lower left")
    points = np.vstack(near) if near else np.empty((0, 2))
    if points.size:
        lo, hi = points.min(axis=0), points.max(axis=0)
        pad = max(0.25 * float(np.max(hi - lo)), 2e-3)
        axes[1].set_xlim(lo[0] - pad, max(hi[0], 1.0) + pad)
        axes[1].set_ylim(lo[1] - pad, hi[1] + pad)
        axes[1].ticklabel_format(useOffset=False)
        axes[1].set_title("zoom on the poles with |z| > 0.9", fontsize=9)
    return Plot("pole_map", "Closed-loop pole map",
                "Eigenvalues of the exact sampled-loop transition matrix at the ends and middle of the stiffness "
                "range (verdict evidence); stable iff inside the unit circle.", _png(fig))


def plot_bode(run: RunInputs) -> Plot | None:
    """Inner-loop open-loop Bode diagrams, with the margins written in the verdict.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder.

    Returns
    -------
    Plot or None
        The figure, or None when the verdict holds no evidence for it.
    """
    gain = run.check("inner_gain_margin")
    bode = gain.evidence.get("bode") if gain is not None else None
    if not isinstance(bode, dict) or not bode:
        return None
    phase = run.check("inner_phase_margin")
    gm = gain.evidence.get("gain_margin_db", {})
    pm = phase.evidence.get("phase_margin_deg", {}) if phase is not None else {}
    fig, (mag_ax, ph_ax) = plt.subplots(2, 1, figsize=(WIDE, 5.6), sharex=True)
    _layout(fig, hspace=0.1)
    for case, data in bode.items():
        if not isinstance(data, dict):
            continue
        w, mag, ph = (_array(data.get(k)) for k in ("frequency", "magnitude_db", "phase_deg"))
        if not (w.size and w.shape == mag.shape == ph.shape):
            continue
        label = (f"{case}: GM {format_number(gm.get(case) if isinstance(gm, dict) else None)} dB, "
                 f"PM {format_number(pm.get(case) if isinstance(pm, dict) else None)}°")
        mag_ax.semilogx(w, mag, lw=1.2, label=label)
        ph_ax.semilogx(w, ph, lw=1.2, label=case)
    mag_ax.axhline(0.0, color=LIMIT_COLOUR, ls="--", lw=0.9)
    ph_ax.axhline(-180.0, color=LIMIT_COLOUR, ls="--", lw=0.9)
    mag_ax.set_ylabel("|C P| [dB]")
    ph_ax.set_ylabel("phase [deg]")
    ph_ax.set_xlabel("ω [rad/s] (up to Nyquist)")
    mag_ax.set_title("Inner position loop C(z) P(z), open loop", fontsize=10)
    mag_ax.legend(fontsize=8)
    for ax in (mag_ax, ph_ax):
        ax.grid(alpha=0.3, which="both")
    limits = [f"{c.name} limit {format_number(c.limit)} {c.unit}" for c in (gain, phase) if c is not None]
    return Plot("bode", "Inner-loop Bode diagram and margins",
                "Discrete PID × ZOH plant, in free space and pressing on the stiffest environment; "
                "dashed lines at 0 dB and −180°. " + "; ".join(limits) + ".", _png(fig))


def plot_monte_carlo(run: RunInputs) -> Plot | None:
    """Histogram of every goal's metric over the Monte Carlo draws, with the goal limit.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder.

    Returns
    -------
    Plot or None
        The figure, or None when the verdict holds no evidence for it.
    """
    monte = run.check("monte_carlo")
    values = monte.evidence.get("values") if monte is not None else None
    if not isinstance(values, dict) or not values:
        return None
    rates = monte.evidence.get("pass_rates", {})
    fig, axes = _grid_axes(len(values))
    for ax, (goal, raw) in zip(axes, values.items(), strict=True):
        data = _array(raw)
        finite = data[np.isfinite(data)]
        sweep = run.check(f"sweep_{goal}")
        limit = sweep.limit if sweep is not None else _spec_number(run, "goals", goal)
        if finite.size:
            ax.hist(finite, bins=min(30, max(5, finite.size // 3)), color="#7a9cc6", edgecolor="#33527a", lw=0.5)
        _limit_line(ax, limit, "goal", horizontal=False)
        rate = rates.get(goal) if isinstance(rates, dict) else None
        title = f"{goal}: pass rate {format_number(rate)}"
        if data.size - finite.size:
            title += f" ({data.size - finite.size} not computable)"
        ax.set_title(title, fontsize=8)
        ax.set_ylabel("draws", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    samples = monte.evidence.get("samples", "?")
    drawn = monte.evidence.get("parameters")
    law = [PLANT_SYMBOLS[f] for f in LAW_TOLERANCES if isinstance(drawn, dict) and f in drawn]
    return Plot("monte_carlo", "Monte Carlo over plant uncertainty",
                f"{samples} seeded draws of J, b, K_T/K_em, R, L" + "".join(f", {s}" for s in law)
                + " and log-uniform K_e "
                f"(seed {monte.evidence.get('seed', '?')}); dashed line = goal limit.", _png(fig))


def plot_lmi(run: RunInputs) -> Plot | None:
    """Spectral radius of each LMI vertex matrix against 1 and the certified decay rate.

    Parameters
    ----------
    run : RunInputs
        Validated files of the run folder.

    Returns
    -------
    Plot or None
        The figure, or None when the verdict holds no evidence for it.
    """
    lmi = run.check("lmi_common_lyapunov")
    points = (lmi.evidence.get("points") or []) if lmi is not None else []
    if lmi is None or not points:
        return None
    k = np.array([as_float(p.get("env_stiffness")) for p in points], dtype=float)
    rates = np.array([as_float(p.get("decay_rate")) if p.get("feasible") else np.nan for p in points], dtype=float)
    failed = np.array([not p.get("feasible") for p in points])
    fig, ax = plt.subplots(figsize=(WIDE, 3.2))
    _layout(fig, left=1.0, top=0.3)
    ax.semilogx(k[~failed], rates[~failed], "o", color=PASS_COLOUR, label="certified decay rate ρ")
    if failed.any():
        ax.semilogx(k[failed], np.ones(int(failed.sum())), "x", color=FAIL_COLOUR, ms=9, label="no certificate")
    ax.axhline(1.0, color=FAIL_COLOUR, lw=0.9, label="unit circle")
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.set(xlabel="K_e [N m/rad]", ylabel="ρ per sample")
    ax.set_title("Lyapunov certificate over the damping range, per stiffness", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    return Plot("lmi", "LMI certificate per stiffness",
                "At each stiffness one P must contract the loop at every damping vertex in [B_min, B_max]; a cross "
                "marks a stiffness where no such P was found (only sufficient: not a proof of instability).",
                _png(fig))


def plot_membership_functions(variables: Sequence[dict[str, Any]]) -> tuple[Plot | None, list[str]]:
    """Membership functions of the fuzzy variables listed in ``design.json``.

    Parameters
    ----------
    variables : sequence of dict
        Each ``{"name": str, "range": [min, max], "terms": [{"name", "shape" (or "type"),
        "params"}, ...]}`` with MATLAB shape names and parameter order.

    Returns
    -------
    plot : Plot or None
        One panel per drawable variable; None if none could be drawn.
    notes : list of str
        Why a variable or term was skipped.
    """
    from fuzzimp.errors import SpecError
    from fuzzimp.design.fuzzy.membership import membership_value

    notes: list[str] = []
    drawable = []
    for number, variable in enumerate(variables, start=1):
        name = str(variable.get("name", f"variable {number}")) if isinstance(variable, dict) else f"variable {number}"
        span = _array(variable.get("range")) if isinstance(variable, dict) else np.array([])
        terms = variable.get("terms") if isinstance(variable, dict) else None
        if span.shape != (2,) or not np.all(np.isfinite(span)) or span[0] >= span[1] or not isinstance(terms, list):
            notes.append(f"{name}: needs a 'range' [min, max] and a list of 'terms'; not drawn")
            continue
        drawable.append((name, span, terms))
    if not drawable:
        return None, notes
    fig, axes = _grid_axes(len(drawable), ncols=min(2, len(drawable)), height=2.6)
    for ax, (name, span, terms) in zip(axes, drawable, strict=True):
        x = np.linspace(span[0], span[1], 801)
        for term in terms:
            if not isinstance(term, dict):
                continue
            label = str(term.get("name", "?"))
            try:
                grades = np.asarray(membership_value(str(term.get("shape", term.get("type", ""))), x,
                                                     [float(p) for p in term.get("params", [])]), float)
            except (SpecError, TypeError, ValueError) as exc:
                notes.append(f"{name}.{label}: {exc}; not drawn")
                continue
            ax.plot(x, grades, lw=1.2, label=label)
        ax.set_ylim(-0.05, 1.35)  # head-room for the legend row above the curves
        ax.set_yticks(np.linspace(0.0, 1.0, 6))
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("membership", fontsize=8)
        ax.legend(fontsize=7, ncols=min(7, max(1, len(terms))), loc="upper center", frameon=False)
        ax.grid(alpha=0.3)
    return Plot("membership_functions", "Membership functions",
                "Fuzzy variables of the run folder (fuzzy.json, else design.json).", _png(fig)), notes


def plot_fuzzy_surface(fis: dict[str, Any]) -> Plot | None:
    """The control surface ΔB(E, EC) recorded in ``fuzzy.json`` (the seed's Fig. 6 view)."""
    surface = fis.get("surface") if isinstance(fis, dict) else None
    if not isinstance(surface, dict):
        return None
    x, y, z = (_array(surface.get(k)) for k in ("x", "y", "z"))
    if x.ndim != 1 or y.ndim != 1 or z.shape != (y.size, x.size) or not np.all(np.isfinite(z)):
        return None
    names = [str(v.get("name", "")) for v in fis.get("inputs", []) if isinstance(v, dict)][:2]
    out = [str(v.get("name", "")) for v in fis.get("outputs", []) if isinstance(v, dict)][:1]
    X, Y = np.meshgrid(x, y)
    fig = plt.figure(figsize=(9.0, 3.8))
    _layout(fig, left=0.1, right=0.1, top=0.15, bottom=0.5, wspace=0.45)  # room for the 3-D axes' z label
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot_surface(X, Y, z, cmap="viridis", linewidth=0, antialiased=True)
    ax.set_xlabel(names[0] if names else "input 1", fontsize=8)
    ax.set_ylabel(names[1] if len(names) > 1 else "input 2", fontsize=8)
    ax.set_zlabel(out[0] if out else "output", fontsize=8)
    ax.tick_params(labelsize=7)
    ax2 = fig.add_subplot(1, 2, 2)
    image = ax2.contourf(X, Y, z, levels=21, cmap="viridis")
    fig.colorbar(image, ax=ax2, shrink=0.9).ax.tick_params(labelsize=7)
    ax2.set_xlabel(names[0] if names else "input 1", fontsize=8)
    ax2.set_ylabel(names[1] if len(names) > 1 else "input 2", fontsize=8)
    ax2.tick_params(labelsize=7)
    return Plot("fuzzy_surface", "Fuzzy control surface",
                f"ΔB over the input universes, {surface.get('mode', '')} evaluation recorded in fuzzy.json "
                f"({surface.get('note', '')}).", _png(fig))
