"""Pictures of a fuzzy system: membership functions and the control surface (seed Figs. 2-6)."""

from __future__ import annotations

from pathlib import Path

from fuzzimp.reports.mpl import plt
import numpy as np  # noqa: E402

from fuzzimp.design.fuzzy import FuzzySystem, evaluate, membership_value  # noqa: E402

__all__ = ["plot_memberships", "plot_surface", "summary_text"]


def summary_text(fis: FuzzySystem) -> str:
    """Human-readable summary: variables, terms, operators, rule count."""
    lines = [f"FIS {fis.name!r}: Mamdani, {len(fis.inputs)} inputs, {len(fis.outputs)} outputs, "
             f"{len(fis.rules)} rules",
             f"  AND={fis.and_method} OR={fis.or_method} implication={fis.implication} "
             f"aggregation={fis.aggregation} defuzzification={fis.defuzzification}"]
    for kind, variables in (("input", fis.inputs), ("output", fis.outputs)):
        for v in variables:
            terms = ", ".join(f"{t.name}:{t.shape}{list(t.params)}" for t in v.terms)
            lines.append(f"  {kind} {v.name} range {list(v.range)}: {terms}")
    return "\n".join(lines)


def plot_memberships(folder: Path, fis: FuzzySystem) -> Path:
    """One panel per variable with all its membership functions."""
    variables = list(fis.inputs) + list(fis.outputs)
    fig, axes = plt.subplots(len(variables), 1, figsize=(7, 2.2 * len(variables)), dpi=110)
    for ax, var in zip(np.atleast_1d(axes), variables):
        x = np.linspace(var.range[0], var.range[1], 401)
        for term in var.terms:
            ax.plot(x, membership_value(term.shape, x, term.params), label=term.name, lw=1.2)
        ax.set(title=var.name, ylim=(-0.05, 1.05), ylabel="μ")
        ax.grid(alpha=0.3)
        ax.legend(ncol=len(var.terms), fontsize=7, loc="upper center")
    fig.tight_layout()
    path = folder / "memberships.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_surface(folder: Path, fis: FuzzySystem, mode: str = "matlab", points: int = 41) -> Path | None:
    """Control surface of a two-input FIS (None for other input counts)."""
    if len(fis.inputs) != 2:
        return None
    a, b = fis.inputs
    X, Y = np.meshgrid(np.linspace(*a.range, points), np.linspace(*b.range, points))
    Z = evaluate(fis, np.column_stack([X.ravel(), Y.ravel()]), mode=mode)[:, 0].reshape(X.shape)
    fig = plt.figure(figsize=(6.5, 5), dpi=110)
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(X, Y, Z, cmap="viridis", linewidth=0)
    ax.set(xlabel=a.name, ylabel=b.name, zlabel=fis.outputs[0].name, title=f"Control surface ({mode})")
    fig.tight_layout()
    path = folder / "surface.png"
    fig.savefig(path)
    plt.close(fig)
    return path
