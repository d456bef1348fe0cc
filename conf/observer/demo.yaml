# Synthetic signs and reach-to-grasp motions with ground truth: the default, file-free
# input. Every field comes from the DemoObserverConfig schema (base_demo):
#   sequence: all | person | you | can | name | good | work | meeting | i | love |
#             thank_you | grasp_right_mid | grasp_right_high | grasp_right_low |
#             grasp_right_center | grasp_left_mid | grasp_left_high
#   seed, fps [frames/s], noise_m [m] (3D initialisation), noise_px [px] (2D),
#   frames_scale (time stretch), perception: realistic (simulated sources: noisy
#   frame-wise 3D, noisy 2D, hand-tracker misses and artifacts; the default) | exact
defaults:
  - base_demo
  - _self_
# Runs see what real sources would give (the schema's own default stays `exact`, the
# projections of the truth, for unit tests that need exact observations).
perception: realistic
