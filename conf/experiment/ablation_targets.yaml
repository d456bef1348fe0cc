# @package _global_
# Table II, "Relative geometry": absolute-position transfer (baseline) vs the paper's
# relative geometric targets. Run with
#   retarget -m +robot=haier_s01 +solver=placo +experiment=ablation_targets
# then `retarget-report <sweep dir>`.
# What retarget-report compares in this sweep (its named rows and table); a sweep of the
# same override without the preset gets the same rows.
experiment:
  comparisons:
    relative_geometry:
      name: Relative geometry
      key: targets
      baseline: absolute_position
      variant: relative_geometry
      table: II
      headline:
        - retarget.forearm_deg_mean
        - retarget.palm_deg_mean
hydra:
  sweeper:
    params:
      targets: absolute_position,relative_geometry
