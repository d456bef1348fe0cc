# sink=plots: PNG plots embedded in report.md. Fields come from the PlotsSinkConfig schema
# (base_plots): enabled, dpi.
defaults:
  - base_plots
  - _self_
