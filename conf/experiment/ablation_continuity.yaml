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
hydra:
  sweeper:
    params:
      solver.continuity: none,viterbi
