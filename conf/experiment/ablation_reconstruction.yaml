# @package _global_
# Table I: the reconstruction baselines (frame-wise, video-level, late hand fusion) vs the
# unified body-hand optimisation.
# What retarget-report compares in this sweep (its named rows and table); a sweep of the
# same override without the preset gets the same rows.
experiment:
  comparisons:
    unified_vs_framewise:
      name: Unified vs framewise
      key: reconstruction
      baseline: framewise
      variant: unified
      table: I
      headline:
        - reconstruction.hand_2d_px_mean
        - reconstruction.local_3d_mean
    unified_vs_video_level:
      name: Unified vs video-level
      key: reconstruction
      baseline: video_level
      variant: unified
      table: I
      headline:
        - reconstruction.hand_2d_px_mean
        - reconstruction.local_3d_mean
    unified_vs_late_fusion:
      name: Unified vs late-fusion
      key: reconstruction
      baseline: late_fusion
      variant: unified
      table: I
      headline:
        - reconstruction.hand_2d_px_mean
        - reconstruction.local_3d_mean
hydra:
  sweeper:
    params:
      reconstruction: framewise,video_level,late_fusion,unified
