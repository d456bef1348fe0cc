# resample=none: keep the input time axis. No options (the NoResampleConfig schema,
# base_none).
defaults:
  - base_none
  - _self_
