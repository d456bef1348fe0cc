# The paper's joint body-hand optimisation (eq. 4) with the frame-wise 3D body as evidence
# (weights.body_3d=0 is eq. 4 alone). Fields come from the UnifiedConfig schema
# (base_unified): weights.{body,body_3d,hand_2d,hand_3d,prior,temporal},
# scales.{body_px,body_3d_m,hand_px,local_3d,arm_rad,hand_block,cam_m,accel_arm_m,
# accel_hand_m,accel_cam_m,accel_arm_rad}, robust cauchy|huber|l2, arm_iterations, hand_iterations, threads,
# hand_init tracker|framewise. The human model is the run's `human=` choice.
defaults:
  - base_unified
  - _self_
human: ${human}
