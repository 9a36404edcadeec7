"""``fimp design`` and ``fimp design --pareto`` as library calls.

:func:`design` is the optimiser (:func:`fuzzimp.design.optimisation.optimise.optimise`) with every
post-check the command adds, the LMI certificates under ``design.stability = "exact"``
(:func:`fuzzimp.verify.run.certify_design`); :func:`pareto` traces the trade-off fronts. Given
``out``, each writes its run folder as one transaction, exactly the files the command writes.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from fuzzimp import notices
from fuzzimp.app.inputs import PathLike, as_spec, design_input
from fuzzimp.design.optimisation.optimise import Design, draft_design_problem
from fuzzimp.design.optimisation.optimise import optimise as solve
from fuzzimp.design.optimisation.pareto import (
    Front, check_points, fixed_counterpart, parse_goal_pair, seed_from_fixed, trace_front)
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SpecError
from fuzzimp.notices import Progress
from fuzzimp.reports.design_file import write_design_run
from fuzzimp.reports.pareto import FRONT_CSV, PARETO_FILE, pareto_csv, pareto_to_dict, point_folder
from fuzzimp.reports.rundir import claim_run_folder, run_transaction
from fuzzimp.verify.run import certify_design

__all__ = ["design", "optimise", "pareto", "ParetoStudy", "write_pareto_run"]


def _warm(warm_start: Design | dict | PathLike | None) -> Design | dict | None:
    """A warm start as the optimiser takes it: a Design, or a validated design.json record (its
    restart block included: the optimiser restarts the final solve exactly from it)."""
    if warm_start is None or isinstance(warm_start, Design):
        return warm_start
    if not isinstance(warm_start, (dict, str, os.PathLike)):
        raise SpecError("warm_start", warm_start, "an earlier Design, a design.json record or its path, or None")
    return design_input(warm_start).record


def optimise(spec: Spec | PathLike | None = None, *, out: PathLike | None = None, draft: bool = False,
           warm_start: Design | dict | PathLike | None = None, progress: Progress | None = None) -> Design:
    """Optimise the spec's ``[design]`` variables against its ``[goals]``: ``fimp design``.

    Parameters
    ----------
    spec : Spec, path or None
        The design problem (``None``: the embedded default spec).
    out : path, optional
        Write the run folder (``design.json``, or ``design.infeasible.json`` when no feasible
        design was found, and ``manifest.json``) as one step; claimed before any work.
    draft : bool
        A draft design: one worst-case round, one start, at most 3 stiffness samples
        (:func:`~fuzzimp.design.optimisation.optimise.draft_design_problem`): a first look at a
        new spec, not a design expected to sign off.
    warm_start : Design, design.json record or path, optional
        Start from an earlier design (a record's restart block restarts its final solve exactly).
    progress : callable, optional
        Receives one line of text per stage (and the compile notes); nothing is printed.

    Returns
    -------
    Design
        ``feasible`` and ``violated`` include every post-check: the exact spectral radius, the
        inner-loop margins and, under ``design.stability = "exact"``, the LMI certificates at
        the grid points and over the whole stiffness range.

    Examples
    --------
    >>> import tempfile
    >>> from importlib import resources
    >>> import fuzzimp
    >>> folder = tempfile.mkdtemp()
    >>> found = fuzzimp.optimise(resources.files("fuzzimp.specs") / "quick.toml", out=folder)  # ~1 s
    >>> found.feasible, sorted(p.name for p in Path(folder).iterdir())
    (True, ['design.json', 'manifest.json'])
    """
    problem = as_spec(spec)
    problem = draft_design_problem(problem) if draft else problem
    warm = _warm(warm_start)
    with notices.reporting_to(progress):
        if out is None:
            return certify_design(solve(problem, progress=progress, warm_start=warm))
        with claim_run_folder(out):
            found = certify_design(solve(problem, progress=progress, warm_start=warm))
            write_design_run(out, found, problem)
    return found


design = optimise  # fimp design's name in app/ (fuzzimp.optimise at the top: fuzzimp.design is the package)


@dataclass(frozen=True, slots=True)
class ParetoStudy:
    """The trade-off study of :func:`pareto`: the fronts (the spec's law first), and its folder."""

    objective: str  # goal A, minimised
    constrained: str  # goal B, bounded by ε
    fronts: tuple[Front, ...]
    out: Path | None = None

    @property
    def feasible(self) -> bool:
        """Every front has a feasible point (``fimp design --pareto`` exits 0)."""
        return all(any(p.feasible for p in front.points) for front in self.fronts)

    def __repr__(self) -> str:
        laws = ", ".join(f"{f.law}: {sum(p.feasible for p in f.points)}/{len(f.points)} feasible" for f in self.fronts)
        return f"ParetoStudy(least worst {self.objective} against worst {self.constrained}; {laws})"


def pareto(spec: Spec | PathLike | None = None, goals: str | tuple[str, str] = ("iae", "max_overshoot_pct"), *,
           points: int = 5, out: PathLike | None = None, draft: bool = False,
           warm_start: Design | dict | PathLike | None = None, progress: Progress | None = None) -> ParetoStudy:
    """The trade-off front between two goals: ``fimp design --pareto A,B``.

    Least worst ``goals[0]`` (A) with worst ``goals[1]`` (B) at most ε, ε from B's value at
    A's least down to B's least; each point a full design (:func:`design`). A fuzzy spec also
    gets the fixed-damping front on the same axis, and its own front is re-solved from the
    fixed one wherever that beats it.

    Parameters
    ----------
    spec : Spec, path or None
    goals : "A,B" or (A, B)
        Two different goal names of ``[goals]``.
    points : int
        Designs per front, anchors included (2 to ``MAX_POINTS``).
    out : path, optional
        Write ``pareto.json``, ``front.csv``, ``points/<law>-<k>/design.json`` and the report.
    draft, warm_start, progress
        As :func:`design` (the warm start seeds the spec's own front).

    Returns
    -------
    ParetoStudy

    Examples
    --------
    >>> from importlib import resources
    >>> import fuzzimp
    >>> study = fuzzimp.pareto(resources.files("fuzzimp.specs") / "quick.toml", "iae,settling_time", points=2)
    >>> study.feasible, [(front.law, len(front.points)) for front in study.fronts]
    (True, [('fixed', 2)])
    """
    objective, constrained = parse_goal_pair(goals if isinstance(goals, str) else ",".join(goals), field="goals")
    count = check_points(points)
    problem = as_spec(spec)
    problem = draft_design_problem(problem) if draft else problem
    warm = _warm(warm_start)
    problems = [problem] + ([fixed_counterpart(problem)] if problem.fuzzy.enabled else [])

    def trace() -> list[Front]:
        fronts = [trace_front(p, objective, constrained, count, progress=progress, finish=certify_design,
                              warm_start=warm if p is problem else None) for p in problems]
        if len(fronts) == 2:  # the fuzzy front never left above the fixed one where a re-solve can help
            fronts[0] = seed_from_fixed(fronts[0], fronts[1], progress=progress, finish=certify_design)
        return fronts

    with notices.reporting_to(progress):
        if out is None:
            return ParetoStudy(objective, constrained, tuple(trace()))
        with claim_run_folder(out):
            fronts = trace()
            write_pareto_run(out, fronts, problem)
    return ParetoStudy(objective, constrained, tuple(fronts), Path(out))


def write_pareto_run(folder: PathLike, fronts: list[Front], spec: Spec) -> Path:
    """Write the study into ``folder`` as one step (pareto.json, front.csv, every point's design
    record, report.html and report.pdf); returns pareto.json's path. An interrupt or an error
    leaves the folder's earlier contents as they were."""
    from fuzzimp.reports.design_file import write_design
    from fuzzimp.reports.report import write_report  # matplotlib and fpdf2: only when a report is drawn

    if not fronts:
        raise ValueError("no front to write")
    with run_transaction(folder, command="design --pareto") as stage:
        designs = {}
        for front in fronts:
            for k, p in enumerate(front.points):
                if p.design is not None:
                    path = write_design(stage / point_folder(front.law, k), p.design, p.problem)
                    designs[(front.law, k)] = path.relative_to(stage).as_posix()
        record = pareto_to_dict(fronts, spec, designs)
        (stage / PARETO_FILE).write_text(json.dumps(record, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        (stage / FRONT_CSV).write_text(pareto_csv(record), encoding="utf-8")
        write_report(stage, "design --pareto")
    return Path(folder) / PARETO_FILE
