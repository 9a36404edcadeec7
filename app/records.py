"""``fimp report`` and ``fimp certificate check`` as library calls: what a reviewer runs on a
record. Neither recomputes anything, and this module imports neither CasADi nor cvxpy (the
checker is numpy alone, so a reviewer's machine needs no solver)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from fuzzimp.app.inputs import PathLike, as_path
from fuzzimp.errors import RunFolderError, SpecError
from fuzzimp.reports.rundir import evidence_problems, refuse_links
from fuzzimp.reports.signature import SignatureStatus, check_signature, load_trusted_keys

__all__ = ["report", "check_certificate", "CertificateCheck", "ReportResult", "trusted_keys", "require_run_folder"]

def trusted_keys(trust: PathLike | list | tuple | dict | None) -> dict[str, str] | None:
    """``trust`` as {fingerprint: key}: public key files (one or several) read, a mapping kept,
    None (no trust asked) kept. An empty list is refused: it would silently ask for no trust."""
    if trust is None or isinstance(trust, dict):
        return trust
    if isinstance(trust, (str, os.PathLike)):
        return load_trusted_keys([trust])
    if not isinstance(trust, (list, tuple)) or not all(isinstance(t, (str, os.PathLike)) for t in trust):
        raise SpecError("trust", trust, "public key file paths (a path or a list of them), a {fingerprint: key} "
                        "mapping, or None")
    if not trust:
        raise SpecError("trust", trust, "at least one public key file (None asks for no trust)")
    return load_trusted_keys(list(trust))


def require_run_folder(run_dir: PathLike, name: str = "run_dir") -> Path:
    """``run_dir`` as a Path: a folder itself, not a link to one, and holding no link (every
    reader of a record refuses the same)."""
    as_path(run_dir, name, "a run folder's path")
    folder = Path(run_dir)
    if folder.is_symlink():
        raise RunFolderError(f"{run_dir}: a symbolic link; give the run folder itself (a record is never read "
                             "through a link)")
    if not folder.is_dir():
        raise RunFolderError(f"{run_dir}: not a folder; expected a run folder written by `fimp verify`")
    refuse_links(folder, str(run_dir))
    return folder


@dataclass(frozen=True, slots=True)
class ReportResult:
    """The report :func:`report` drew, and the signature state its banner shows."""

    html: Path
    pdf: Path
    signature: SignatureStatus
    trust_asked: bool

    @property
    def passed(self) -> bool:
        """The folder's signature meets the trust asked for (``fimp report`` exits 0)."""
        return self.signature.meets(self.trust_asked)


def report(run_dir: PathLike, *, trust: PathLike | list | dict | None = None) -> ReportResult:
    """Render report.html and report.pdf of a run folder (never recomputes): ``fimp report``.

    ``trust``: public key file(s) whose signatures are trusted (the banner says NOT TRUSTED
    unless the folder is signed by one of them and every signed file holds).

    Examples
    --------
    >>> import tempfile
    >>> import fuzzimp
    >>> spec = fuzzimp.load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5",
    ...                                    "verify.search_starts=0"])
    >>> folder = tempfile.mkdtemp()
    >>> _ = fuzzimp.verify(spec, out=folder)
    >>> drawn = fuzzimp.report(folder)
    >>> drawn.html.name, drawn.pdf.name, drawn.signature.state, drawn.passed
    ('report.html', 'report.pdf', 'unsigned', True)
    """
    from fuzzimp.reports.report import render_report

    folder = require_run_folder(run_dir)
    if (folder / "identify.json").is_file() and not (folder / "verdict.json").is_file():  # (a commission has both)
        raise RunFolderError(f"{run_dir}: an identification (fimp identify) has no report; its "
                             "identify.json, identified.toml and fit.png or contact.png are the result "
                             "(docs/identify.md)")
    trusted = trusted_keys(trust)
    signature = check_signature(folder, trusted).after_report()
    html, pdf = render_report(folder, trusted=trusted, signature=signature)
    return ReportResult(html, pdf, signature, trusted is not None)


@dataclass(frozen=True, slots=True)
class CertificateCheck:
    """What :func:`check_certificate` found: every claim re-checked, and the folder's signature."""

    findings: tuple  # of fuzzimp.certificate.Finding, the manifest's problems first
    signature: SignatureStatus
    trust_asked: bool

    @property
    def failed(self) -> tuple:
        return tuple(f for f in self.findings if not f.ok)

    @property
    def trusted(self) -> bool:
        return self.signature.meets(self.trust_asked)

    @property
    def passed(self) -> bool:
        """Every claim holds and the signature meets the trust asked for (exit 0)."""
        return not self.failed and self.trusted

    @property
    def ranged(self) -> bool:
        """The record holds range-certificate cells (re-checked too), not only stiffness points."""
        return any(f.where.startswith("cell ") for f in self.findings)

    def __repr__(self) -> str:
        return (f"CertificateCheck({len(self.findings) - len(self.failed)} of {len(self.findings)} claims hold; "
                f"signature {self.signature.state})")

    SHOWN = 20  # failed claims a notebook table lists (the count says how many more)

    def _repr_html_(self) -> str:
        from fuzzimp.design.display import status_html, table_html

        rows = [("claims", status_html(not self.failed), f"{len(self.findings) - len(self.failed)} of "
                 f"{len(self.findings)} hold (numpy only)"),
                ("signature", status_html(self.trusted), self.signature.line())]
        rows += [(f.where, status_html(False), f.text) for f in self.failed[:self.SHOWN]]
        if len(self.failed) > self.SHOWN:
            rows.append(("", "", f"... and {len(self.failed) - self.SHOWN} more failed claims"))
        return table_html(rows, header=("", "result", ""), caption="fimp certificate check")


def check_certificate(run_dir: PathLike, *, trust: PathLike | list | dict | None = None) -> CertificateCheck:
    """Re-verify every claim of a run folder's certificates with numpy alone: ``fimp certificate check``
    (:func:`fuzzimp.certificate.check_run`), the folder against its manifest and its signature.

    ``trust``: public key file(s); then the record must also be signed by one of them.

    Examples
    --------
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> import fuzzimp
    >>> spec = fuzzimp.load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5",
    ...                                    "verify.search_starts=0"])
    >>> folder = Path(tempfile.mkdtemp())
    >>> _ = fuzzimp.verify(spec, out=folder)
    >>> fuzzimp.check_certificate(folder).passed
    True
    >>> verdict = json.loads((folder / "verdict.json").read_text())
    >>> verdict["checks"][0]["value"] *= 0.5  # a claim edited after its run
    >>> _ = (folder / "verdict.json").write_text(json.dumps(verdict))
    >>> found = fuzzimp.check_certificate(folder)
    >>> found.passed, found.failed[0].where
    (False, 'manifest.json')
    """
    from fuzzimp.certificate import Finding, check_run

    folder = require_run_folder(run_dir)  # never read through a link
    trusted = trusted_keys(trust)
    folder_problems = evidence_problems(folder)  # the whole folder against its manifest, as report reads it
    signature = check_signature(folder, trusted)
    try:
        findings = check_run(folder)
    except ValueError as exc:
        raise RunFolderError(str(exc)) from None
    findings = [Finding("manifest.json", False, problem) for problem in folder_problems] + findings
    return CertificateCheck(tuple(findings), signature, trusted is not None)
