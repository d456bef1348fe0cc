# sink=report: report.md. No options (the ReportSinkConfig schema, base_report).
defaults:
  - base_report
  - _self_
