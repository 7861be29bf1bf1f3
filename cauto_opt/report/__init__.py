"""Study reports: self-contained HTML, PNG/SVG figures, CSV tables and summary.json."""

from cauto_opt.report.build import build_report, report_run

__all__ = ["build_report", "report_run"]
