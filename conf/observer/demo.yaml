# Synthetic signs and reach-to-grasp motions with ground truth: the default, file-free
# input. Every field comes from the DemoObserverConfig schema (base_demo):
#   sequence: a set or one name.
#     sets: all (the paper's 16, the default) | hard (the 12 below) | everything (both)
#     the paper's: person | you | can | name | good | work | meeting | i | love |
#             thank_you | grasp_right_mid | grasp_right_high | grasp_right_low |
#             grasp_right_center | grasp_left_mid | grasp_left_high
#     hard (torso turned/leaning, oblique or close cameras, straight arms, a start far
#     from neutral, hands close together, hands leaving the image):
#             turn_point_you | turned_meeting | lean_forward_can | side_camera_thank_you |
#             high_camera_work | straight_arms_sweep | fists_at_face | box_turn |
#             hands_above_frame | sweep_out_side | grasp_turned_right | grasp_leaning_left
#   seed, fps [frames/s], noise_m [m] (3D initialisation), noise_px [px] (2D),
#   frames_scale (time stretch), perception: realistic (simulated sources: noisy
#   frame-wise 3D, noisy 2D, hand-tracker misses and artifacts; the default) | exact.
#   In either, keypoints outside the image are unseen (confidence 0, NaN hand values).
defaults:
  - base_demo
  - _self_
# Runs see what real sources would give (the schema's own default stays `exact`, the
# projections of the truth, for unit tests that need exact observations).
perception: realistic
