"""Every document the toolkit writes: run folders, simulation files, verdicts, reports.

The report renderer (matplotlib, fpdf2) is imported when first named, not with the package: a
command that writes a verdict or a .fis file does not pay for it.
"""

from fuzzimp.reports.rundir import claim_run_folder, manifest_problems, run_transaction

__all__ = ["render_report", "REPORT_HTML", "REPORT_PDF", "claim_run_folder", "run_transaction", "manifest_problems"]

_FROM_REPORT = ("render_report", "REPORT_HTML", "REPORT_PDF")


def __getattr__(name: str):
    if name in _FROM_REPORT:
        from fuzzimp.reports import report

        return getattr(report, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
