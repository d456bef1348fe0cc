# observer=paper's sam3d_body source: the sam3d_body preset with the shared options of observer=paper.
defaults:
  - /observer@_here_: sam3d_body
  - _self_

fps: ${...fps}
image_size: ${oc.select:...image_size,null}
focal_px: ${...focal_px}
allow_pickle: ${...allow_pickle}
