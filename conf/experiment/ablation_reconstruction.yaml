# @package _global_
# Table I: the reconstruction baselines (frame-wise, video-level, late hand fusion) vs the
# unified body-hand optimisation.
hydra:
  sweeper:
    params:
      reconstruction: framewise,video_level,late_fusion,unified
