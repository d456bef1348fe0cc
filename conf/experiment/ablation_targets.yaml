# @package _global_
# Table II, "Relative geometry": absolute-position transfer (baseline) vs the paper's
# relative geometric targets. Run with
#   retarget -m +robot=haier_s01 +solver=placo +experiment=ablation_targets
# then `retarget-report <sweep dir>`.
hydra:
  sweeper:
    params:
      targets: absolute_position,relative_geometry
