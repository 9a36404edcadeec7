"""The main job as a library call: design -> verify -> report into one run folder.

:func:`signoff` does exactly what ``fimp signoff`` does (the CLI only parses, prints and maps
the exit code); :func:`write_verification` is ``fimp verify``'s writing step.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fuzzimp.design.optimisation.optimise import Design, optimise, quick_design_problem
from fuzzimp.design.spec import Spec
from fuzzimp.reports.design_file import DESIGN_FILE, INFEASIBLE_DESIGN_FILE, read_design, write_design
from fuzzimp.reports.provenance import environment
from fuzzimp.reports.report import render_report
from fuzzimp.reports.rundir import staged_run_dir
from fuzzimp.reports.verdict_files import FUZZY_FILE, write_junit, write_traces, write_verdict
from fuzzimp.verify.run import VerificationRun, verify

__all__ = ["OPTIMISE", "SIGNOFF_FILES", "SignoffResult", "signoff", "write_verification"]

OPTIMISE = "optimise"  # signoff's design source: run the design stage
SIGNOFF_FILES = (DESIGN_FILE, INFEASIBLE_DESIGN_FILE, "verdict.json", "junit.xml", "traces.npz", FUZZY_FILE,
                 "report.html", "report.pdf")
# A verification rewrites its folder's verdict; an earlier run's FIS record or report would not match it.
VERIFY_REPLACES = (FUZZY_FILE, "report.html", "report.pdf")

Progress = Callable[[str], None]


def write_verification(folder: str | os.PathLike[str], run: VerificationRun, *,
                       replaces: tuple[str, ...] = VERIFY_REPLACES) -> Path:
    """Write verdict.json, junit.xml and traces.npz (and fuzzy.json) into ``folder`` as one step.

    Examples
    --------
    >>> import tempfile
    >>> from fuzzimp.specs import load_spec
    >>> spec = load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5"])
    >>> folder = write_verification(tempfile.mkdtemp(), verify(spec))
    >>> sorted(p.name for p in folder.iterdir())
    ['junit.xml', 'traces.npz', 'verdict.json']
    """
    with staged_run_dir(folder, replaces=replaces) as stage:
        _write_run(stage, run)
    return Path(folder)


def _write_run(stage: Path, run: VerificationRun) -> None:
    write_verdict(stage, run, environment())
    write_junit(stage, run)
    write_traces(stage, run)


@dataclass(frozen=True, slots=True)
class SignoffResult:
    """What :func:`signoff` wrote and decided."""

    out: Path
    run: VerificationRun
    record: dict | None  # the design.json (or design.infeasible.json) record, None without a design stage
    design: Design | None  # the optimiser's answer, when the design stage ran

    @property
    def passed(self) -> bool:
        """Signed off: every check of the verdict passed."""
        return self.run.verdict.passed


def signoff(spec: Spec, out: str | os.PathLike[str], *, design: str | os.PathLike[str] | None = OPTIMISE,
            quick: bool = False, progress: Progress | None = None) -> SignoffResult:
    """Design, verify and write the sign-off report of ``spec`` into ``out``.

    Parameters
    ----------
    spec : Spec
    out : path
        The run folder; written as one step (a failure leaves the previous contents).
    design : "optimise", path or None
        ``"optimise"`` runs the design stage; a path signs off that design.json (or folder
        holding one); ``None`` signs off the spec's own parameters.
    quick : bool
        A quick design stage (:func:`fuzzimp.design.optimisation.optimise.quick_design_problem`).
    progress : callable, optional
        One-line messages per stage.

    Returns
    -------
    SignoffResult
        ``passed`` is the sign-off decision; an infeasible design is verified for the report but
        cannot be signed off (design_feasible fails).

    Examples
    --------
    The seed's own parameters (no design stage) are not signed off: eq. 22 and the overshoot fail.

    >>> import tempfile
    >>> from fuzzimp.specs import load_spec
    >>> spec = load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5"])
    >>> result = signoff(spec, tempfile.mkdtemp(), design=None)
    >>> result.passed, sorted(p.name for p in result.out.iterdir())
    (False, ['junit.xml', 'report.html', 'report.pdf', 'traces.npz', 'verdict.json'])
    """
    say = progress or (lambda _text: None)
    stages = 2 if design is None else 3
    found, record = None, None
    with staged_run_dir(out, replaces=SIGNOFF_FILES) as stage:
        if design == OPTIMISE:
            say("stage 1/3: design optimisation")
            problem = quick_design_problem(spec) if quick else spec
            found = optimise(problem, progress=progress)
            record = read_design(write_design(stage, found, problem), require_feasible=False)
        elif design is not None:
            say(f"stage 1/3: design from {design} (no optimisation)")
            source = Path(design)
            source = source / DESIGN_FILE if source.is_dir() else source
            record = read_design(source, require_feasible=False)
            shutil.copyfile(source, stage / (DESIGN_FILE if record["feasible"] else INFEASIBLE_DESIGN_FILE))
        say(f"stage {stages - 1}/{stages}: verification")
        run = verify(spec, progress=progress, design=record)
        say(f"stage {stages}/{stages}: sign-off report (HTML, PDF)")
        _write_run(stage, run)
        render_report(stage)
    return SignoffResult(Path(out), run, record, found)
