# resample=resample: linear time resampling to a new fps/speed. Fields come from the
# ResampleConfig schema (base_resample): fps, speed.
defaults:
  - base_resample
  - _self_
