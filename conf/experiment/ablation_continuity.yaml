# @package _global_
# IK selection across time: the paper's per-frame lowest residual (baseline) vs the
# Viterbi selection over each frame's candidates (retarget_framework.continuity). Score
# it with the temporal metrics (max joint step) and the truth.* fidelity, e.g.
#   retarget -m +robot=haier_s01 +solver=placo +experiment=ablation_continuity observer.sequence=hard
hydra:
  sweeper:
    params:
      solver.continuity: none,viterbi
