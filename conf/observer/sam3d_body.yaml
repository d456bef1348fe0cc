# Saved SAM 3D Body outputs: one .npz per frame (np.savez(f, **person_dict)) or SAM-Body4D's
# mhr_params/<frame>_data.npz (needs allow_pickle=true: restricted unpickler, arrays only).
# Fields (schema Sam3dBodyConfig, base_sam3d_body):
#   path (required), sequence, fps [frames/s], focal_px [px] (default: the files'
#   focal_length), image_size [w, h] px (default: a saved mask's size), principal_px
#   [cx, cy] (default: image centre), person_id / person_index, allow_pickle
defaults:
  - base_sam3d_body
  - _self_
