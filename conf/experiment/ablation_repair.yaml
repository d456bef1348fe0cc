# @package _global_
# Section IV-C, model-space hand repair: without (baseline) vs with round-trip repair.
# What retarget-report compares in this sweep (its named rows and table); a sweep of the
# same override without the preset gets the same rows.
experiment:
  comparisons:
    model_space_repair:
      name: Model-space repair
      key: repair
      baseline: "none"
      variant: roundtrip
      table: repair
      headline:
        - reconstruction.roundtrip_outliers_after
        - reconstruction.local_3d_mean
        - reconstruction.accel_mm_mean
hydra:
  sweeper:
    params:
      repair: none,roundtrip
