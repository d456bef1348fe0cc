# @package _global_
# Table III, "Gaussian conditioning": raw frame-wise IK commands (baseline) vs the
# symmetric Gaussian filter (sigma = 1.25 frames).
# What retarget-report compares in this sweep (its named rows and table); a sweep of the
# same override without the preset gets the same rows.
experiment:
  comparisons:
    gaussian_conditioning:
      name: Gaussian conditioning
      key: filter
      baseline: "none"
      variant: gaussian
      table: III
      headline:
        - temporal.max_joint_step_deg
        - temporal.p95_second_diff_deg
        - temporal.max_second_diff_deg
        - retarget.upper_arm_deg_mean
        - retarget.forearm_deg_mean
        - retarget.palm_deg_mean
hydra:
  sweeper:
    params:
      filter: none,gaussian
