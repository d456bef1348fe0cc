# filter=gaussian: symmetric Gaussian command conditioning (sigma = 1.25 frames). Fields
# come from the GaussianFilterConfig schema (base_gaussian): sigma_frames, truncate, mode.
defaults:
  - base_gaussian
  - _self_
