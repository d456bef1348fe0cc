# @package _global_
# IK selection across time: the paper's per-frame lowest residual (baseline) vs the
# Viterbi selection over each frame's candidates (retarget_framework.continuity). Score
# it with the temporal metrics and the truth.* fidelity, e.g.
#   retarget -m +robot=haier_s01 +solver=placo +experiment=ablation_continuity observer.sequence=everything
# The row that isolates the selection is temporal.max_joint_step_deg_before (after the
# filter, before the velocity limits): the limits that follow cap both variants, so
# temporal.max_joint_step_deg moves little (demo, S01, batched, 2026-12-22: before
# 23.9 -> 11.0 deg/frame, after 6.64 -> 6.64; only the 3 of 28 sequences whose per-frame
# choice flips branches differ, so the interval reaches 0).
# The default solver.continuity_tolerance (4.0) comes from the demo's overhead sequence
# (2026-12-22), where no configuration reaches the targets:
#   retarget +robot=haier_s01 +solver=placo observer.sequence=hands_above_frame solver.continuity_tolerance=4.0
# truth upper arm 5.27 deg at 4.0, 7.04 at 1.0, 11.56 with solver.continuity=none.
# What retarget-report compares in this sweep (its named rows and table); a sweep of the
# same override without the preset gets the same rows.
experiment:
  comparisons:
    ik_continuity:
      name: IK continuity
      key: solver.continuity
      baseline: "none"
      variant: viterbi
      table: III
      headline:
        - temporal.max_joint_step_deg_before
        - temporal.p95_joint_step_deg_before
        - temporal.max_joint_step_deg
        - temporal.p95_second_diff_deg
        - temporal.max_second_diff_deg
        - temporal.p95_joint_step_deg
        - retarget.upper_arm_deg_mean
        - retarget.forearm_deg_mean
        - retarget.palm_deg_mean
        - truth.upper_arm_deg_mean
        - truth.forearm_deg_mean
        - truth.palm_deg_mean
hydra:
  sweeper:
    params:
      solver.continuity: none,viterbi
