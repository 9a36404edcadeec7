"""Orchestration callable from a notebook exactly as the CLI calls it (pure: no files, no printing).

:func:`design_and_check` is ``fimp design``: the optimiser, then the verification's linear
checks the NLP does not constrain (the exact sampled-loop decay and the inner-loop margins). A
design either rejects is returned infeasible, with the failing check's name in ``violated``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from fuzzimp.design.optimisation.optimise import Design, optimise
from fuzzimp.design.spec import Spec
from fuzzimp.design.requirements import stiffness_grid
from fuzzimp.verify.checks import check_eq22, check_exact_stability, check_inner_margins
from fuzzimp.verify.verdict import Check

__all__ = ["CheckedDesign", "design_and_check", "quick_design_problem"]


@dataclass(frozen=True, slots=True)
class CheckedDesign:
    """A design and the post-checks that judged it (``design.feasible`` includes them)."""

    design: Design
    postchecks: tuple[Check, ...]


def quick_design_problem(spec: Spec) -> Spec:
    """The ``--quick`` design problem: one worst-case round, one start, at most 3 stiffness samples."""
    return dataclasses.replace(spec, design=dataclasses.replace(
        spec.design, max_rounds=1, multistart=1, stiffness_samples=min(3, spec.design.stiffness_samples)))


def design_and_check(spec: Spec, *, progress: Callable[[str], None] | None = None,
                     warm_start: Design | Mapping[str, object] | None = None) -> CheckedDesign:
    """Optimise the spec's ``[design]`` variables, then post-check the answer.

    Parameters
    ----------
    spec : Spec
        The design problem (``[design]``, ``[goals]``, the axis).
    progress : callable, optional
        Receives one-line progress messages.
    warm_start : Design or mapping, optional
        As :func:`fuzzimp.design.optimisation.optimise.optimise`.

    Returns
    -------
    CheckedDesign
        ``design.feasible`` is False, with the post-check's name in ``design.violated``, when
        the exact spectral radius or an inner-loop margin check fails.

    Examples
    --------
    >>> from fuzzimp.specs import load_spec
    >>> from importlib import resources
    >>> spec = load_spec(resources.files("fuzzimp.specs") / "quick.toml")  # a 1 s design problem
    >>> result = design_and_check(spec)
    >>> result.design.feasible, [c.name for c in result.postchecks]
    (True, ['exact_spectral_radius', 'inner_gain_margin', 'inner_phase_margin'])
    """
    design = optimise(spec, progress=progress, warm_start=warm_start)
    grid = stiffness_grid(design.spec, design.spec.verify.grid_points)
    spectral, _ = check_exact_stability(design.spec, grid, check_eq22(design.spec, grid))
    margins, _ = check_inner_margins(design.spec)
    postchecks = (spectral, *margins)
    failed = tuple(c.name for c in postchecks if not c.passed)
    if failed:
        design = dataclasses.replace(design, feasible=False, violated=tuple(design.violated) + failed)
    return CheckedDesign(design, postchecks)
