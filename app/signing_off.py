"""``fimp signoff`` as a library call: design -> verify -> report into one run folder.

The folder is written as one transaction (:func:`fuzzimp.reports.rundir.run_transaction`): it
holds the new run's files and nothing of an earlier one, except a design record that is carried
over on purpose (the manifest says from where).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fuzzimp import notices
from fuzzimp.app.inputs import PathLike, as_signing_key, as_spec, design_input
from fuzzimp.design.optimisation.optimise import Design, optimise, draft_design_problem
from fuzzimp.design.spec import Spec
from fuzzimp.errors import SpecError
from fuzzimp.notices import Progress
from fuzzimp.reports.design_file import read_design, write_design, write_design_record
from fuzzimp.reports.rundir import claim_run_folder, run_transaction
from fuzzimp.reports.signature import SigningKey
from fuzzimp.reports.verdict_files import signer, write_run_files
from fuzzimp.verify.run import VerificationRun, certify_design
from fuzzimp.verify.run import verify as verify_spec

__all__ = ["OPTIMISE", "SignoffResult", "signoff"]

OPTIMISE = "optimise"  # signoff's design source: run the design stage


@dataclass(frozen=True, slots=True)
class SignoffResult:
    """What :func:`signoff` wrote and decided."""

    out: Path
    run: VerificationRun
    record: dict | None  # the design.json (or design.infeasible.json) record, None without a design stage
    design: Design | None  # the optimiser's answer, when the design stage ran
    reproduction: object | None = None  # with reproduce=True: the recomputation (fuzzimp.reports.reproduce)

    @property
    def reproduced(self) -> bool:
        """The recomputation found no difference (True when none was asked for)."""
        return self.reproduction is None or self.reproduction.reproduced

    @property
    def passed(self) -> bool:
        """Signed off: every check of the verdict passed (and, when asked, the verification reproduced)."""
        return self.run.verdict.passed and self.reproduced

    def _repr_html_(self) -> str:
        from fuzzimp.design.display import status_html, table_html

        head = table_html([("sign-off", status_html(self.passed, "" if self.reproduced else "not reproduced"),
                            str(self.out))], header=("", "decision", "run folder"), caption="fimp signoff")
        return head + self.run.verdict._repr_html_()

    def __repr__(self) -> str:
        verdict = self.run.verdict
        failed = [c.name for c in verdict.checks if not c.passed]
        return (f"SignoffResult({'SIGNED OFF' if self.passed else 'NOT SIGNED OFF'}: {self.out}; "
                f"{len(verdict.checks) - len(failed)} of {len(verdict.checks)} checks pass"
                + (f", failed: {', '.join(failed[:6])}{', ...' if len(failed) > 6 else ''}" if failed else "")
                + ("" if self.reproduced else "; NOT REPRODUCED") + ")")


def signoff(spec: Spec | PathLike | None = None, out: PathLike = "runs/signoff", *,
            design: Design | dict | PathLike | None = OPTIMISE, draft: bool = False,
            sign: SigningKey | None = None, reproduce: bool = False,
            progress: Progress | None = None) -> SignoffResult:
    """Design, verify and write the sign-off report of ``spec`` into ``out``: ``fimp signoff``.

    Parameters
    ----------
    spec : Spec, path or None
    out : path
        The run folder; written as one step (a failure leaves the previous contents).
    design : "optimise", Design, design.json record, path or None
        ``"optimise"`` runs the design stage (:func:`fuzzimp.optimise`); a design (as
        :func:`fuzzimp.verify` takes it) signs off that design; ``None`` the spec's own parameters.
    draft : bool
        A draft design stage (:func:`fuzzimp.design.optimisation.optimise.draft_design_problem`):
        verified and reported like any design, it signs off only if it meets every goal. Only
        with ``design="optimise"``.
    sign : SigningKey or path, optional
        Sign the folder (``signature.json`` over its manifest, which hashes every file, the
        report included; :mod:`fuzzimp.reports.signature`).
    reproduce : bool
        A final step: recompute the written verification from the folder's own spec and design
        (:func:`fuzzimp.app.verifying.reproduce`); a difference fails the sign-off.
    progress : callable, optional
        One line of text per stage; nothing is printed.

    Returns
    -------
    SignoffResult
        ``passed`` is the sign-off decision; an infeasible design is verified for the report but
        cannot be signed off (design_feasible fails).

    Examples
    --------
    The seed's own parameters (no design stage) are not signed off: eq. 22 and the overshoot fail.

    >>> import tempfile
    >>> import fuzzimp
    >>> spec = fuzzimp.load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5"])
    >>> result = fuzzimp.signoff(spec, tempfile.mkdtemp(), design=None)
    >>> result.passed, sorted(p.name for p in result.out.iterdir())
    (False, ['junit.xml', 'manifest.json', 'report.html', 'report.pdf', 'traces.npz', 'verdict.json'])
    """
    key = as_signing_key(sign)  # a bad key is refused before any work
    spec = as_spec(spec)
    say = progress or (lambda _text: None)
    optimising = isinstance(design, str) and design == OPTIMISE
    if draft and not optimising:
        raise SpecError("draft", draft, "False when a design is given (a draft is a design stage's; "
                        "there is none to draft)")
    stages = 2 if design is None else 3
    found = None
    with notices.reporting_to(progress), claim_run_folder(out):  # checked and locked before any work
        given = design_input(None if optimising else design, spec)
        carry, records = given.carried()
        record = given.record
        with run_transaction(out, command="signoff", carry=carry, sign=signer(key)) as stage:
            for name, data in records.items():
                write_design_record(stage / name, data)
            if optimising:
                say("stage 1/3: design optimisation")
                problem = draft_design_problem(spec) if draft else spec
                found = certify_design(optimise(problem, progress=progress))
                record = read_design(write_design(stage, found, problem), require_feasible=False)
            elif design is not None:
                say(f"stage 1/3: design from {design} (no optimisation)" if given.file else
                    "stage 1/3: the design given (no optimisation)")
            run = _verify_and_report(stage, spec, record, stages, say, progress, key)
    reproduction = None
    if reproduce:
        from fuzzimp.app.verifying import reproduce as recompute

        say("final step: the verification recomputed from the folder's own spec and design")
        reproduction = recompute(out, progress=progress)
    return SignoffResult(Path(out), run, record, found, reproduction)


def _verify_and_report(stage: Path, spec: Spec, record: dict | None, stages: int, say: Progress,
                       progress: Progress | None, sign: SigningKey | None = None) -> VerificationRun:
    say(f"stage {stages - 1}/{stages}: verification")
    run = verify_spec(spec, progress=progress, design=record)
    say(f"stage {stages}/{stages}: sign-off report (HTML, PDF)")
    write_run_files(stage, run)
    from fuzzimp.reports.report import write_report  # matplotlib and fpdf2: only when a report is drawn

    write_report(stage, "signoff", sign)
    return run
