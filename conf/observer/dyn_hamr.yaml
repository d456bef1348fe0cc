# Saved Dyn-HaMR outputs: track_preds/<seq>/<tid>/<frame>_keypoints.json (000 = left hand,
# 001 = right) and <seq>_<iter>_world_results.npz (with exported MANO 'joints' for 3D hands).
# Fields (schema DynHamrConfig, base_dyn_hamr):
#   path (required), sequence, results (default: highest iteration; none = 2D only), frames,
#   first_frame, min_conf, fps, focal_px (default: results' intrins), image_size (required),
#   principal_px
defaults:
  - base_dyn_hamr
  - _self_
