"""Every document the toolkit writes: run folders, simulation files, verdicts, reports."""

from fuzzimp.reports.report import REPORT_HTML, REPORT_PDF, render_report
from fuzzimp.reports.rundir import claim_run_folder, manifest_problems, run_transaction

__all__ = ["render_report", "REPORT_HTML", "REPORT_PDF", "claim_run_folder", "run_transaction", "manifest_problems"]
