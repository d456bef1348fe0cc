# 3D joint sequences with their truth: .npy/.npz arrays (T, J, 3) or BVH files.
# Fields (schema MocapObserverConfig, base_mocap):
#   path (required): a .npy, .npz (key `joints`, optional `fps`, `layout`) or .bvh file;
#     model-parameter files (AMASS poses/betas/trans) are refused: export joints first
#   layout: smplx (127) | smplx55 | smplh (52) | mano2 (42) | mediapipe_world (33) | bvh;
#     null = inferred from the joint count (or BVH)
#   units: m | cm | mm;  up: x | y | z | -x | -y | -z (the file's up axis)
#   fps [frames/s]: null = the file's (npz fps/mocap_framerate, BVH Frame Time)
#   camera: none (the mocap is the reconstruction and the truth) | virtual (filmed)
#   virtual.{distance_m [m], height_m [m, above the shoulders], yaw_deg [deg],
#     focal_px [px], image_size [w, h] px}: the virtual camera
#   perception: exact | realistic (the demo's perception model; camera=virtual only)
#   seed: the perception noise's seed
# camera=none gives the exact 3D and its exact projections, and this preset retargets the
# mocap as it is: it selects reconstruction=framewise and repair=none (the command line can
# choose others). observer=mocap_virtual films it instead, with the run's reconstruction.
defaults:
  - base_mocap
  - override /reconstruction@_global_.reconstruction: framewise
  - override /repair@_global_.repair: none
  - _self_
camera: none
