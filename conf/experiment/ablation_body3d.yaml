# @package _global_
# The frame-wise 3D body as evidence in the unified objective (the arm landmarks relative to
# the neck, reconstruction.weights.body_3d) vs the paper's eq. 4 without it (0). The lighter
# temporal weight and the iteration budget stay the defaults in both runs. Score it with the
# truth.* metrics, e.g.
#   retarget -m +robot=haier_s01 +solver=batched +experiment=ablation_body3d
# What retarget-report compares in this sweep (its named rows and table); a sweep of the
# same override without the preset gets the same rows.
experiment:
  comparisons:
    3d_body_evidence:
      name: 3D body evidence
      key: reconstruction.weights.body_3d
      baseline: "0"
      variant: "1"
      table: I
      headline:
        - truth.upper_arm_deg_mean
        - truth.forearm_deg_mean
        - truth.elbow_bend_dir_deg_mean
        - truth.palm_deg_mean
        - task.wrist_approach_deg
hydra:
  sweeper:
    params:
      reconstruction.weights.body_3d: 0,1
