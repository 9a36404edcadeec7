"""Every document the toolkit writes: run folders, simulation files, verdicts, reports."""

from fuzzimp.reports.report import REPORT_HTML, REPORT_PDF, render_report
from fuzzimp.reports.rundir import staged_run_dir

__all__ = ["render_report", "REPORT_HTML", "REPORT_PDF", "staged_run_dir"]
