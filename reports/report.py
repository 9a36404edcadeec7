"""Sign-off report of a verification run folder: ``report.html`` and ``report.pdf``.

:func:`render_report` reads only the run folder's files (``verdict.json``, ``traces.npz``,
optional ``design.json``) and never recomputes a verdict number: every value shown is the
value in ``verdict.json``, formatted by one rule (:func:`reports.formatting.format_number`).

Pipeline: :func:`reports.run_inputs.read_run_folder` (validate) ->
:func:`reports.content.build_document` (format-neutral document, figures via
:mod:`reports.plots`) -> :func:`reports.html.render_html` and :func:`reports.pdf.render_pdf`.
Both files are rendered completely in memory and added to the run folder as one transaction
(:func:`reports.rundir.run_transaction`, the folder's other files carried over), so a failure or
an interrupt never leaves a report that looks valid beside files it does not describe. A folder
whose verdict can no longer be read loses its earlier ``report.html``/``report.pdf``: that
report no longer describes it.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path

from fuzzimp.reports.content import build_document
from fuzzimp.reports.html import render_html
from fuzzimp.reports.pdf import render_pdf
from fuzzimp.errors import RunFolderError
from fuzzimp.reports.rundir import SIGNATURE, claim_run_folder, manifest_of, run_transaction
from fuzzimp.reports.signature import SignatureStatus, SigningKey, check_signature
from fuzzimp.reports.run_inputs import read_run_folder, require_as_written
from fuzzimp.reports.pareto import PARETO_FILE, build_pareto_document, read_pareto

__all__ = ["render_report", "write_report", "REPORT_HTML", "REPORT_PDF"]

REPORT_HTML, REPORT_PDF = "report.html", "report.pdf"


def _render(folder: Path, manifest: dict | None = None, signature: SignatureStatus | None = None,
            trust_asked: bool = False) -> tuple[str, bytes]:
    if (folder / PARETO_FILE).exists() and not (folder / "verdict.json").exists():  # a trade-off study
        require_as_written(folder, "fimp design --pareto A,B --out")
        record = read_pareto(folder)
        document = build_pareto_document(record)
        return render_html(document), render_pdf(document, created=str(record.get("date", "")))
    run = read_run_folder(folder)
    if manifest is not None:  # drawn inside the transaction that will write this manifest
        run = dataclasses.replace(run, manifest=manifest)
    document = build_document(run, signature, trust_asked)
    return render_html(document), render_pdf(document, created=str(run.provenance.get("date", "")))


def _write(folder: Path, html_text: str, pdf_bytes: bytes) -> tuple[Path, Path]:
    html_path, pdf_path = folder / REPORT_HTML, folder / REPORT_PDF
    html_path.write_text(html_text, encoding="utf-8")
    pdf_path.write_bytes(pdf_bytes)
    return html_path, pdf_path


def write_report(folder: str | os.PathLike[str], command: str, signing: SigningKey | None = None) -> tuple[Path, Path]:
    """Render the report of a folder another transaction is writing (signoff's staging folder):
    its provenance shows the manifest that transaction (``command``) will write for the files now
    in the folder, and its banner the key that transaction signs with (``signing``), if any.

    Use :func:`render_report` for a run folder on disk: it writes as a transaction of its own.
    """
    folder = Path(folder)
    signature = (SignatureStatus("unsigned", f"no {SIGNATURE} (sign with --sign KEYFILE)") if signing is None else
                 SignatureStatus("signing", fingerprint=signing.fingerprint))
    return _write(folder, *_render(folder, manifest_of(folder, command), signature))


def render_report(run_dir: str | os.PathLike[str], *, trusted: Mapping[str, str] | None = None,
                  signature: SignatureStatus | None = None) -> tuple[Path, Path]:
    """Write the sign-off report of a run folder.

    Parameters
    ----------
    run_dir : path
        Folder written by ``fimp verify --out`` (``verdict.json``, ``traces.npz``, and
        optionally ``design.json``), or a trade-off study of ``fimp design --pareto``
        (``pareto.json``: :mod:`reports.pareto`).
    trusted : mapping, optional
        Trusted public keys (:func:`reports.signature.load_trusted_keys`): the banner says NOT
        TRUSTED unless the folder is signed by one of them and every signed file holds.
    signature : SignatureStatus, optional
        The folder's signature already checked against ``trusted`` by the caller (the CLI prints
        it); checked here when not given.

    Returns
    -------
    html_path, pdf_path : Path
        ``run_dir / "report.html"`` (self-contained) and ``run_dir / "report.pdf"``.

    Raises
    ------
    RunFolderError
        The folder is missing, a required file is missing or corrupt (the message names the
        file and the problem), or another fimp run is writing it. Nothing is written, and an
        earlier report in the folder is removed: it no longer describes the folder's verdict.

    Examples
    --------
    >>> import tempfile
    >>> from fuzzimp.reports.verdict_files import write_verification
    >>> from fuzzimp.specs import load_spec
    >>> from fuzzimp.verify import verify
    >>> spec = load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5"])
    >>> html, pdf = render_report(write_verification(tempfile.mkdtemp(), verify(spec)))
    >>> html.name, pdf.name, "NOT SIGNED OFF" in html.read_text(encoding="utf-8")
    ('report.html', 'report.pdf', True)
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunFolderError(f"{run_dir}: not a folder; expected a run folder written by `fimp verify`")
    with claim_run_folder(run_dir, replaces=False):
        if signature is None:
            signature = check_signature(run_dir, trusted)
        signature = signature.after_report()  # the report drawn now is not covered by the signature
        try:
            html_text, pdf_bytes = _render(run_dir, None, signature, trusted is not None)
        except RunFolderError:
            _drop_report(run_dir)
            raise
        with run_transaction(run_dir, command="report", keep=True) as stage:
            _write(stage, html_text, pdf_bytes)
    return run_dir / REPORT_HTML, run_dir / REPORT_PDF


def _drop_report(run_dir: Path) -> None:
    if not any((run_dir / name).exists() for name in (REPORT_HTML, REPORT_PDF)):
        return
    with run_transaction(run_dir, command="report removed", keep=True, record=False) as stage:
        for name in (REPORT_HTML, REPORT_PDF):
            (stage / name).unlink(missing_ok=True)
