# @package _global_
# The frame-wise 3D body as evidence in the unified objective (the arm landmarks relative to
# the neck, reconstruction.weights.body_3d) vs the paper's eq. 4 without it (0). The lighter
# temporal weight and the iteration budget stay the defaults in both runs. Score it with the
# truth.* metrics, e.g.
#   retarget -m +robot=haier_s01 +solver=batched +experiment=ablation_body3d
hydra:
  sweeper:
    params:
      reconstruction.weights.body_3d: 0,1
