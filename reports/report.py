"""Sign-off report of a verification run folder: ``report.html`` and ``report.pdf``.

:func:`render_report` reads only the run folder's files (``verdict.json``, ``traces.npz``,
optional ``design.json``) and never recomputes a verdict number: every value shown is the
value in ``verdict.json``, formatted by one rule (:func:`reports.formatting.format_number`).

Pipeline: :func:`reports.run_inputs.read_run_folder` (validate) ->
:func:`reports.content.build_document` (format-neutral document, figures via
:mod:`reports.plots`) -> :func:`reports.html.render_html` and :func:`reports.pdf.render_pdf`.
Both files are rendered completely in memory, written into a hidden staging folder inside the
run folder and only then renamed into place, so a failure never leaves a report that looks
valid: it also removes a stale ``report.html``/``report.pdf`` of an earlier rendering, since
that one no longer describes the folder's (now unreadable) verdict.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from fuzzimp.reports.content import build_document
from fuzzimp.reports.html import render_html
from fuzzimp.reports.pdf import render_pdf
from fuzzimp.reports.run_inputs import read_run_folder

__all__ = ["render_report", "REPORT_HTML", "REPORT_PDF"]

REPORT_HTML, REPORT_PDF = "report.html", "report.pdf"


def _remove_stale(run_dir: Path) -> None:
    for name in (REPORT_HTML, REPORT_PDF):
        try:
            (run_dir / name).unlink()
        except FileNotFoundError:
            pass


def render_report(run_dir: Path) -> tuple[Path, Path]:
    """Write the sign-off report of a run folder.

    Parameters
    ----------
    run_dir : Path
        Folder written by ``fimp verify --out`` (``verdict.json``, ``traces.npz``, and
        optionally ``design.json``).

    Returns
    -------
    html_path, pdf_path : Path
        ``run_dir / "report.html"`` (self-contained) and ``run_dir / "report.pdf"``.

    Raises
    ------
    RunFolderError
        A required file is missing or corrupt (the message names the file and the problem).
        Nothing is written, and an earlier report in the folder is removed.

    Examples
    --------
    >>> import tempfile
    >>> from fuzzimp.reports.signoff import write_verification
    >>> from fuzzimp.specs import load_spec
    >>> from fuzzimp.verify import verify
    >>> spec = load_spec(None, ["verify.grid_points=3", "verify.monte_carlo_samples=2", "scenario.duration=5"])
    >>> html, pdf = render_report(write_verification(tempfile.mkdtemp(), verify(spec)))
    >>> html.name, pdf.name, "NOT SIGNED OFF" in html.read_text(encoding="utf-8")
    ('report.html', 'report.pdf', True)
    """
    run_dir = Path(run_dir)
    try:
        run = read_run_folder(run_dir)
        document = build_document(run)
        html_text = render_html(document)
        pdf_bytes = render_pdf(document, created=str(run.provenance.get("date", "")))
    except BaseException:
        if run_dir.is_dir():
            _remove_stale(run_dir)
        raise
    html_path, pdf_path = run_dir / REPORT_HTML, run_dir / REPORT_PDF
    stage = Path(tempfile.mkdtemp(prefix=".report.partial-", dir=run_dir))
    try:
        (stage / REPORT_HTML).write_text(html_text, encoding="utf-8")
        (stage / REPORT_PDF).write_bytes(pdf_bytes)
        os.replace(stage / REPORT_HTML, html_path)
        os.replace(stage / REPORT_PDF, pdf_path)
    except BaseException:
        _remove_stale(run_dir)  # never leave a new HTML beside an old PDF
        raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return html_path, pdf_path
