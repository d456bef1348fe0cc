# sink=metrics: metrics.json. No options (the MetricsSinkConfig schema, base_metrics).
defaults:
  - base_metrics
  - _self_
