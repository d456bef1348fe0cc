# @package _global_
# Table III, "Gaussian conditioning": raw frame-wise IK commands (baseline) vs the
# symmetric Gaussian filter (sigma = 1.25 frames).
hydra:
  sweeper:
    params:
      filter: none,gaussian
