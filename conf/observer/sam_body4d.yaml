# Saved SAM-Body4D outputs (mhr_params/<frame>_data.npz, optional <frame>_id.npz): video-level
# MHR70 2D keypoints and frame validity. Needs allow_pickle=true for its pickled lists.
# Fields (schema SamBody4dConfig, base_sam_body4d): as sam3d_body, plus
#   validity: optional per-frame 0/1 file (.json list or {obj_id: flags}, .npz/.npy 'valid')
defaults:
  - base_sam_body4d
  - _self_
