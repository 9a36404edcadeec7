"""The main job as a library call: design -> verify -> report into one run folder.

:func:`signoff` does exactly what ``fimp signoff`` does (the CLI only parses, prints and maps
the exit code); :func:`write_verification` and :func:`write_design_run` are ``fimp verify``'s
and ``fimp design``'s writing steps. Every folder is written as one transaction
(:func:`fuzzimp.reports.rundir.run_transaction`): it holds the new run's files and nothing of an
earlier one, except a design record that is carried over on purpose (the manifest says from where).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fuzzimp.design.optimisation.optimise import Design, optimise, quick_design_problem
from fuzzimp.design.spec import Spec
from fuzzimp.reports.design_file import DESIGN_FILE, INFEASIBLE_DESIGN_FILE, read_design, write_design
from fuzzimp.reports.provenance import environment
from fuzzimp.reports.rundir import claim_run_folder, run_transaction
from fuzzimp.reports.signature import SigningKey, sign_folder
from fuzzimp.reports.verdict_files import write_junit, write_traces, write_verdict
from fuzzimp.verify.run import VerificationRun, certify_design, verify

__all__ = ["OPTIMISE", "SignoffResult", "signoff", "write_verification", "write_design_run", "design_source"]

OPTIMISE = "optimise"  # signoff's design source: run the design stage

Progress = Callable[[str], None]


def design_source(path: str | os.PathLike[str]) -> tuple[Path, dict]:
    """The design file a ``--design`` path names (a folder: its design.json), and its validated record.

    Examples
    --------
    >>> from importlib import resources
    >>> path, record = design_source(resources.files("fuzzimp.specs") / "default.design.json")
    >>> path.name, record["feasible"]
    ('default.design.json', True)
    """
    source = Path(path)
    source = source / DESIGN_FILE if source.is_dir() else source
    return source, read_design(source, require_feasible=False)


def _carried_design(source: Path | None, record: dict | None) -> dict[str, Path]:
    if source is None or record is None:
        return {}
    return {DESIGN_FILE if record["feasible"] else INFEASIBLE_DESIGN_FILE: source}


def write_design_run(folder: str | os.PathLike[str], design: Design, spec: Spec) -> Path:
    """``fimp design``'s folder as one step: design.json (or design.infeasible.json); returns its path.

    Examples
    --------
    >>> import tempfile
    >>> from importlib import resources
    >>> from fuzzimp.specs import load_spec
    >>> spec = load_spec(resources.files("fuzzimp.specs") / "quick.toml")  # a 1 s design problem
    >>> path = write_design_run(tempfile.mkdtemp(), optimise(spec), spec)
    >>> sorted(p.name for p in path.parent.iterdir())
    ['design.json', 'manifest.json']
    """
    with run_transaction(folder, command="design") as stage:
        name = write_design(stage, design, spec).name
    return Path(folder) / name


def write_verification(folder: str | os.PathLike[str], run: VerificationRun, *,
                       design: str | os.PathLike[str] | tuple[Path, dict] | None = None,
                       sign: SigningKey | None = None) -> Path:
    """Write verdict.json, junit.xml and traces.npz (and fuzzy.json) into ``folder`` as one step.

    ``design``: the design file (or folder) that was verified, or the ``(file, record)`` pair
    :func:`design_source` returned for it (the file is then not read a second time); it is
    carried into the folder, so the run holds the design its verdict is about. ``sign``: a key
    (:func:`reports.signature.load_signing_key`) that signs the folder's manifest
    (``signature.json``).

    Examples
    --------
    >>> import tempfile
    >>> from fuzzimp.specs import load_spec
    >>> spec = load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5"])
    >>> folder = write_verification(tempfile.mkdtemp(), verify(spec))
    >>> sorted(p.name for p in folder.iterdir())
    ['junit.xml', 'manifest.json', 'traces.npz', 'verdict.json']
    """
    if isinstance(design, tuple):
        source, record = design
    else:
        source, record = design_source(design) if design is not None else (None, None)
    with run_transaction(folder, command="verify", carry=_carried_design(source, record), sign=_signer(sign)) as stage:
        _write_run(stage, run)
    return Path(folder)


def _signer(key: SigningKey | None) -> Callable[[Path], object] | None:
    return None if key is None else (lambda stage: sign_folder(stage, key))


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
            quick: bool = False, progress: Progress | None = None, sign: SigningKey | None = None) -> SignoffResult:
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
    sign : SigningKey, optional
        Sign the folder (``signature.json`` over its manifest, which hashes every file, the
        report included; :mod:`reports.signature`).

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
    (False, ['junit.xml', 'manifest.json', 'report.html', 'report.pdf', 'traces.npz', 'verdict.json'])
    """
    say = progress or (lambda _text: None)
    stages = 2 if design is None else 3
    found, record, source = None, None, None
    with claim_run_folder(out):  # checked and locked before the design is read or anything computed
        if design not in (None, OPTIMISE):
            source, record = design_source(design)
        with run_transaction(out, command="signoff", carry=_carried_design(source, record),
                             sign=_signer(sign)) as stage:
            if design == OPTIMISE:
                say("stage 1/3: design optimisation")
                problem = quick_design_problem(spec) if quick else spec
                found = certify_design(optimise(problem, progress=progress))
                record = read_design(write_design(stage, found, problem), require_feasible=False)
            elif design is not None:
                say(f"stage 1/3: design from {design} (no optimisation)")
            run = _verify_and_report(stage, spec, record, stages, say, progress, sign)
    return SignoffResult(Path(out), run, record, found)


def _verify_and_report(stage: Path, spec: Spec, record: dict | None, stages: int, say: Progress,
                       progress: Progress | None, sign: SigningKey | None = None) -> VerificationRun:
    say(f"stage {stages - 1}/{stages}: verification")
    run = verify(spec, progress=progress, design=record)
    say(f"stage {stages}/{stages}: sign-off report (HTML, PDF)")
    _write_run(stage, run)
    from fuzzimp.reports.report import write_report  # matplotlib and fpdf2: only when a report is drawn

    write_report(stage, "signoff", sign)
    return run
