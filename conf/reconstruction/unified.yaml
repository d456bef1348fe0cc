# The paper's joint body-hand optimisation (eq. 4). Fields come from the UnifiedConfig
# schema (base_unified): weights.{body,hand_2d,hand_3d,prior,temporal},
# scales.{body_px,hand_px,local_3d,arm_rad,hand_block,cam_m,accel_arm_m,accel_hand_m,
# accel_cam_m}, robust cauchy|huber|l2, arm_iterations, hand_iterations, threads,
# hand_init tracker|framewise. The human model is the run's `human=` choice.
defaults:
  - base_unified
  - _self_
human: ${human}
